"""Tests aimed at plausible one-line bugs in the pipeline's pure functions.

Each test below was checked by hand against the bug named in its docstring:
with the bug in place the test fails, without it it passes. The mutations
tried (one line each):

- runtime/joints.py, neck rule: ``p[:, 2] <= median`` -> ``>= median``;
- runtime/alphabeta.py: ``ok = measured & self.live`` (gate dropped);
- runtime/detect.py, ``split_by_heads``: distances on ``[:, :]`` instead of ``[:, :2]``;
- runtime/detect.py, ``detect_people``: ``norm(centroid - origin) > max_distance``;
- depthskel/camera.py, ``points_from_pixels``: ``y = (rows - cy) * z / fx``.
"""

import dataclasses

import numpy as np
import pytest

from depthskel.camera import (
    KINECT_V1,
    Intrinsics,
    points_from_pixels,
    project,
    transform_points,
    world_from_camera_look_at,
)
from depthskel.config import load
from depthskel.joints import JOINT_IDS, JOINT_NAMES
from depthskel.rig import CameraSpec
from runtime.alphabeta import AlphaBetaFilter
from runtime.cloud import camera_cloud, points_from_depth_strided
from runtime.config import RuntimeConfig
from runtime.detect import detect_people
from runtime.joints import extract_joints
from support.mannequin import Mannequin, Scene, render

# Kinect v1 as calibrated (Burrus's published depth-camera values): fx != fy
# and an off-centre principal point, so swapping fx and fy or cx and cy shows.
KINECT_V1_CALIBRATED = Intrinsics(width=640, height=480, fx=594.21, fy=591.04, cx=339.5, cy=242.7)


@pytest.fixture
def cfg():
    return load(RuntimeConfig, None)


# --- back-projection: y uses fy, x uses fx -----------------------------------------------------------


def test_backprojection_uses_fy_for_rows_and_fx_for_columns():
    """Bug: ``y = (row - cy) z / fx``."""
    depth = np.full((480, 640), 2.5, np.float32)
    pixels = np.array([[0, 0], [479, 639], [242, 339]])
    pts = points_from_pixels(depth, pixels, KINECT_V1_CALIBRATED)
    # hand-solved: X = (col - 339.5) 2.5 / 594.21, Y = (row - 242.7) 2.5 / 591.04
    assert pts[0] == pytest.approx([-339.5 * 2.5 / 594.21, -242.7 * 2.5 / 591.04, 2.5], abs=1e-12)
    assert pts[1] == pytest.approx([299.5 * 2.5 / 594.21, 236.3 * 2.5 / 591.04, 2.5], abs=1e-12)
    assert pts[2] == pytest.approx([-0.5 * 2.5 / 594.21, -0.7 * 2.5 / 591.04, 2.5], abs=1e-12)
    # projecting back lands on the same pixel centres
    assert np.abs(project(pts, KINECT_V1_CALIBRATED) - pixels[:, ::-1]).max() < 1e-9


def test_strided_cloud_of_a_wall_with_unequal_focal_lengths():
    """The runtime's own cloud (points_from_depth_strided) on a fronto-parallel wall 3 m away."""
    depth = np.full((480, 640), 3.0, np.float32)
    pts, px = points_from_depth_strided(depth, KINECT_V1_CALIBRATED, 1)
    top = pts[px[:, 0] == 0]
    assert np.allclose(top[:, 1], -242.7 * 3.0 / 591.04, atol=1e-9)
    left = pts[px[:, 1] == 0]
    assert np.allclose(left[:, 0], -339.5 * 3.0 / 594.21, atol=1e-9)


def test_person_seen_by_a_camera_with_unequal_focal_lengths_has_the_right_height(cfg):
    """A cloud back-projected with the wrong focal length stretches the person vertically."""
    cam = CameraSpec("c", Intrinsics(fx=600.0, fy=450.0), world_from_camera_look_at([0, -3.0, 1.0], [0, 0, 1.0]))
    depth, _ = render(Scene(people=[Mannequin(0.0, 0.0, -90.0)]), cam)
    cloud = camera_cloud(depth, "c", cam.intrinsics, cam.world_from_camera, cfg.cloud)
    (det,) = detect_people(cloud, cfg.detect)
    assert det.height == pytest.approx(1.75, abs=0.03)


# --- alpha-beta: the outlier gate ---------------------------------------------------------------------


def test_alpha_beta_gate_ignores_a_jump_and_keeps_tracking():
    """Bug: the gate test dropped, so a 2 m jump is blended in."""
    f = AlphaBetaFilter([0.5], [0.1], gate=0.5, max_coast=3)
    dt = 1 / 30
    v = np.array([0.9, 0.0, 0.0])  # walking at 0.9 m/s
    for k in range(30):
        f.update((v * k * dt)[None], [1.0], dt)
    expected = f.predict(dt)[0]
    x, c = f.update((v * 30 * dt + [0.0, 2.0, 0.0])[None], [1.0], dt)  # a 2 m outlier
    # the outlier is treated as missing: the prediction is kept and confidence halves
    assert np.array_equal(x[0], expected)
    assert x[0, 1] == 0.0
    assert c[0] == pytest.approx(0.5)
    assert f.coast[0] == 1
    x, c = f.update((v * 31 * dt)[None], [1.0], dt)  # back on track
    assert x[0] == pytest.approx(v * 31 * dt, abs=1e-3)
    assert c[0] == 1.0 and f.coast[0] == 0
    # a step inside the gate is accepted and blended with gain alpha
    x, _ = f.update((v * 32 * dt + [0.0, 0.4, 0.0])[None], [1.0], dt)
    assert x[0, 1] == pytest.approx(0.5 * 0.4, abs=1e-9)


# --- detection: floor-plane distances ---------------------------------------------------------------


def test_two_people_0_45_m_apart_of_different_heights_are_two(cfg):
    """Bug: head sub-clustering measures distances in 3D instead of on the floor plane."""
    cam = CameraSpec("c", KINECT_V1, world_from_camera_look_at([0.0, -3.5, 2.5], [0, 0, 1.0]))
    tall, short = Mannequin(-0.225, 0.0, -90.0, height=1.85), Mannequin(0.225, 0.0, -90.0, height=1.6)
    depth, _ = render(Scene(people=[tall, short]), cam)
    cloud = camera_cloud(depth, "c", cam.intrinsics, cam.world_from_camera, cfg.cloud)
    dets = sorted(detect_people(cloud, cfg.detect), key=lambda d: d.floor_xy[0])
    assert len(dets) == 2
    assert dets[0].floor_xy[0] == pytest.approx(-0.225, abs=0.1)
    assert dets[1].floor_xy[0] == pytest.approx(0.225, abs=0.1)
    assert dets[0].height == pytest.approx(1.85, abs=0.05)
    assert dets[1].height == pytest.approx(1.6, abs=0.05)
    # each keeps its own feet: the lowest points lie under its own head
    for det, m in zip(dets, (tall, short), strict=True):
        feet = det.cloud[det.cloud[:, 2] < 0.3]
        assert len(feet) > 20
        assert np.abs(feet[:, 0] - m.x).max() < 0.2


def test_detection_range_is_measured_on_the_floor(cfg):
    """Bug: ``max_distance`` compared with the 3D distance from the camera (2.6 m up)."""
    cam = CameraSpec("c", KINECT_V1, world_from_camera_look_at([0.0, -3.0, 2.6], [0, 0, 1.0]))
    depth, _ = render(Scene(people=[Mannequin(0.0, 0.0, -90.0)]), cam)
    cloud = camera_cloud(depth, "c", cam.intrinsics, cam.world_from_camera, cfg.cloud)
    (det,) = detect_people(cloud, cfg.detect)
    floor = float(np.linalg.norm(det.centroid[:2] - [0.0, -3.0]))
    slant = float(np.linalg.norm(det.centroid - [0.0, -3.0, 2.6]))
    assert slant > floor + 0.3  # the two measures disagree by more than the margins below
    inside = dataclasses.replace(cfg.detect, max_distance=floor + 0.1)
    outside = dataclasses.replace(cfg.detect, max_distance=floor - 0.1)
    assert len(detect_people(cloud, inside)) == 1
    assert detect_people(cloud, outside) == []


# --- joints: per-joint bounds on labelled views with known joints ------------------------------------

# metres: the largest error of each joint over the three views below, measured on
# commit 36a1ef4 (head 15, neck 35, torso 39, shoulders 39, elbows 14, wrists 29,
# hips 50, knees 24, ankles 71 mm), plus about 1 cm.
JOINT_BOUNDS = {
    "head": 0.025, "neck": 0.045, "torso": 0.045, "shoulder_left": 0.05, "shoulder_right": 0.05,
    "elbow_left": 0.025, "elbow_right": 0.025, "wrist_left": 0.04, "wrist_right": 0.04,
    "hip_left": 0.06, "hip_right": 0.06, "knee_left": 0.035, "knee_right": 0.035,
    "ankle_left": 0.08, "ankle_right": 0.08,
}


@pytest.mark.parametrize("yaw, height", [(-90.0, 1.75), (-60.0, 1.6), (-110.0, 1.9)])
def test_joints_of_a_labelled_view_within_per_joint_bounds(cfg, yaw, height):
    """Bug: the neck from the upper instead of the lower half of the neck blob (neck 35 -> 75 mm)."""
    m = Mannequin(0.3, 0.2, yaw, height=height)
    cam = CameraSpec("v", KINECT_V1, world_from_camera_look_at([0, -2.8, 1.3], [0, 0, 1.0]))
    depth, labels = render(Scene(people=[m]), cam)
    rows, cols = np.nonzero(labels > 0)
    world = transform_points(cam.world_from_camera, points_from_pixels(depth, np.stack([rows, cols], 1),
                                                                       cam.intrinsics))
    joints, conf = extract_joints(world, labels[rows, cols], np.full(len(rows), 0.9),
                                  cam.world_from_camera[:3, 3], cfg.joints)
    gt = m.joints()
    err = np.linalg.norm(joints - gt, axis=1)
    over = {n: round(float(e), 3) for n, e in zip(JOINT_NAMES, err, strict=True) if not e <= JOINT_BOUNDS[n]}
    assert not over, over
    # the neck joint is at the base of the neck, level with the shoulders' top
    assert abs(joints[JOINT_IDS["neck"], 2] - gt[JOINT_IDS["neck"], 2]) < 0.04


def test_two_heads_on_a_diagonal_are_two_people(cfg):
    """Bug: the height map's peaks were maxima of a square window, whose corners reach 1.4 x head_separation:
    two people 0.46 m apart along a diagonal (0.33 m in x and in y, as in the close_pair recording), the shorter
    one's crown was not a peak beside the taller one's and the pair was one detection in every camera."""
    cam = CameraSpec("c", KINECT_V1, world_from_camera_look_at([2.2, -2.2, 2.3], [0, 0, 1.0]))
    tall, short = Mannequin(-0.165, -0.165, 135.0, height=1.75), Mannequin(0.165, 0.165, 135.0, height=1.56)
    depth, _ = render(Scene(people=[tall, short]), cam)
    cloud = camera_cloud(depth, "c", cam.intrinsics, cam.world_from_camera, cfg.cloud)
    dets = sorted(detect_people(cloud, cfg.detect), key=lambda d: -d.height)
    assert len(dets) == 2, [d.height for d in dets]
    for det, m in zip(dets, (tall, short), strict=True):
        assert np.linalg.norm(det.floor_xy - [m.x, m.y]) < 0.12
