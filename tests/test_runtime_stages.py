"""Runtime stages on hand-made inputs with known answers."""

import dataclasses

import numpy as np
import pytest

from depthskel.camera import KINECT_V1, world_from_camera_look_at
from depthskel.config import load
from depthskel.joints import JOINT_IDS
from depthskel.rig import CameraSpec
from runtime.alphabeta import AlphaBetaFilter
from runtime.cloud import camera_cloud, cell_components, fit_floor, points_from_depth_strided, voxel_downsample
from runtime.config import RuntimeConfig
from runtime.detect import _split_until_people, detect_people, merge_floating_parts, person_test, shape_descriptors
from runtime.frontalize import (
    choose_by_feet,
    choose_by_heading,
    facing_candidates,
    front_evidence,
    frontalize,
    turn_toward,
    virtual_pose,
    walking_vote,
)
from runtime.fuse import associate, fuse, icp_point_to_point
from runtime.joints import extract_joints
from runtime.tracker import HAND_JOINTS, TrackSet
from runtime.virtual import fill_holes, render_virtual, zbuffer
from support.mannequin import DEFAULT_TRAINING_VIEW, Box, Mannequin, Scene, render, ring_rig


@pytest.fixture
def cfg():
    return load(RuntimeConfig, None)


def _cloud(scene, cam, cfg, noise=False, seed=0):
    depth, labels = render(scene, cam, noise=noise, random_state=seed)
    return camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera, cfg.cloud), depth, labels


def test_backprojection_of_fronto_parallel_plane():
    depth = np.full((480, 640), 2.5, np.float32)
    pts, px = points_from_depth_strided(depth, KINECT_V1, 1)
    assert len(pts) == 480 * 640
    assert np.allclose(pts[:, 2], 2.5)
    # corner pixel (0, 0): X = (0 - 319.5) * 2.5 / 525
    assert np.allclose(pts[0], [-319.5 * 2.5 / 525, -239.5 * 2.5 / 525, 2.5])
    assert np.array_equal(px[0], [0, 0])


def test_floor_seen_by_tilted_camera_is_at_zero(cfg):
    cam = CameraSpec("c", KINECT_V1, world_from_camera_look_at([0, -3, 2.5], [0, 0, 0]))
    cloud, _, _ = _cloud(Scene(), cam, cfg)
    assert len(cloud.points_world) > 1000
    assert np.abs(cloud.points_world[:, 2]).max() < 1e-6


def test_floor_refit_corrects_a_calibration_off_by_5cm(cfg):
    true = world_from_camera_look_at([0, -3, 2.5], [0, 0, 0])
    cam = CameraSpec("c", KINECT_V1, true)
    depth, _ = render(Scene(), cam)
    wrong = true.copy()
    wrong[2, 3] += 0.05  # the calibration says 2.55 m high
    cloud = camera_cloud(depth, "c", KINECT_V1, wrong, cfg.cloud)
    assert np.median(cloud.points_world[:, 2]) == pytest.approx(0.05, abs=1e-3)
    corr = fit_floor(cloud.points_world, cfg.floor)
    fixed = cloud.points_world @ corr[:3, :3].T + corr[:3, 3]
    assert np.abs(fixed[:, 2]).max() < 1e-3


def test_voxel_grid_one_point_per_leaf():
    pts = np.array([[0.001, 0.001, 0.001], [0.019, 0.001, 0.001], [0.021, 0.0, 0.0]])
    cent, inv = voxel_downsample(pts, 0.02)
    assert len(cent) == 2
    assert inv[0] == inv[1] != inv[2]


@pytest.mark.parametrize("yaw", [0.0, 75.0, -140.0])
def test_person_found_and_tall_box_rejected(cfg, yaw):
    rig = ring_rig(1)
    scene = Scene(people=[Mannequin(-0.4, 0.0, yaw)], boxes=[Box(0.8, 0.2, (0.5, 0.5, 1.8), 20.0)])
    cloud, _, _ = _cloud(scene, rig.cameras[0], cfg, noise=True, seed=3)
    dets = detect_people(cloud, cfg.detect)
    assert len(dets) == 1
    assert np.linalg.norm(dets[0].floor_xy - [-0.4, 0.0]) < 0.2
    assert dets[0].height == pytest.approx(1.75, abs=0.05)
    assert len(dets[0].pixels) == len(dets[0].points_cam) > 100


def _side_on_person(torso_half_depth: float, torso_bulge: float, seed: int = 0) -> np.ndarray:
    """Points a camera far along -x sees of a 1.75 m person side-on, one arm held out towards it.

    Each body section is the near half of an ellipse: ``half_depth`` across the body's depth (y), ``bulge`` towards
    the camera (x); so the torso spans 0.26 m in y and only 0.12 m in x, and the arm makes x the cloud's main axis.
    """
    g = np.random.default_rng(seed)

    def arc(n, half_depth, bulge, z0, z1):
        t, z = g.uniform(-np.pi / 2, np.pi / 2, n), g.uniform(z0, z1, n)
        return np.stack([-bulge * np.cos(t), half_depth * np.sin(t), z], axis=1)

    head = g.normal(size=(3000, 3))
    head /= np.linalg.norm(head, axis=1, keepdims=True)
    head = head[head[:, 0] < 0.2] * 0.1 + [0.0, 0.0, 1.65]
    t, a = g.uniform(0, 1, 2000), g.uniform(-np.pi / 2, np.pi / 2, 2000)
    arm = np.stack([-0.17 - 0.6 * t, 0.05 * np.sin(a), 1.38 + 0.05 * np.cos(a)], axis=1)
    return np.concatenate([arc(3000, 0.07, 0.06, 0.05, 0.85), arc(5000, torso_half_depth, torso_bulge, 0.85, 1.45),
                           head, arm])


def test_a_person_seen_side_on_with_an_arm_out_keeps_a_torso(cfg):
    """Oblique recording, frames 4-14: the torso measured along the cloud's main axis (the arm's) was 0.11 m and
    the camera lost the person; the torso's depth is its width seen from the side."""
    vox, _ = voxel_downsample(_side_on_person(0.13, 0.12), cfg.detect.voxel)
    desc = shape_descriptors(vox, cfg.detect)
    assert desc["torso_min_width"] == pytest.approx(0.26, abs=0.03)
    assert person_test(desc, cfg.detect) == (True, "")
    # a pole in the torso's place is still one, whichever way it is measured
    pole, _ = voxel_downsample(_side_on_person(0.03, 0.03), cfg.detect.voxel)
    ok, reason = person_test(shape_descriptors(pole, cfg.detect), cfg.detect)
    assert not ok and reason.startswith("torso width")


def _block(x, y, z, step=0.02):
    """Points on a 2 cm grid filling a box (x, y, z ranges in metres, world, floor at z = 0)."""
    axes = [np.arange(lo, hi + 1e-9, step) for lo, hi in (x, y, z)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _people(*blocks):
    """(points, voxels = points, inverse, people) for :func:`merge_floating_parts`: one person per block."""
    points = np.concatenate(blocks)
    ends = np.cumsum([len(b) for b in blocks])
    people = [(np.arange(e - len(b), e), {}) for b, e in zip(blocks, ends, strict=True)]
    return points, points, np.arange(len(points)), people


def test_an_arm_cut_off_beside_its_body_joins_it_and_a_person_behind_another_does_not(cfg):
    camera = np.array([0.0, -3.0, 1.5])
    body = _block((-0.15, 0.15), (-0.1, 0.1), (0.05, 1.75))
    arm = _block((0.35, 0.6), (-0.04, 0.04), (1.1, 1.5))  # 0.2 m from the body, nothing under it
    points, voxels, inverse, people = _people(body, arm)
    merged = merge_floating_parts(points, camera, voxels, inverse, people, cfg.detect.max_float,
                                  cfg.detect.feet_height)
    assert len(merged) == 1 and len(merged[0][0]) == len(body) + len(arm)
    # the upper body of a person whose legs the nearer one hides (both seen from y = -3): stays a person
    behind = _block((0.3, 0.6), (0.4, 0.6), (0.95, 1.75))
    near = _block((0.1, 0.8), (-0.1, 0.1), (0.05, 1.75))
    points, voxels, inverse, people = _people(near, behind)
    kept = merge_floating_parts(points, camera, voxels, inverse, people, cfg.detect.max_float,
                                cfg.detect.feet_height)
    assert [len(sel) for sel, _ in kept] == [len(near), len(behind)]


def test_a_person_under_raised_hands_is_measured_from_their_own_head(cfg):
    """turn_arms frames 48-55: the hands held together beside and above the head are the cluster's top 'head' and
    fail the head test; the cluster, given to the head that remains, was then measured from the hands again."""
    rig = ring_rig(1)
    cam = rig.cameras[0]
    depth, _ = render(Scene(people=[Mannequin(0.0, 0.0, 90.0)]), cam)  # facing the camera
    cloud = camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera, cfg.cloud)
    body = cloud.points_world[cloud.points_world[:, 2] > cfg.detect.floor_clearance]
    g = np.random.default_rng(0)
    hands = np.stack([g.uniform(0.2, 0.6, 3000), g.uniform(-0.12, -0.08, 3000), g.uniform(1.72, 1.84, 3000)], 1)
    arm = np.stack([g.uniform(0.19, 0.25, 1500), g.uniform(-0.12, -0.08, 1500), g.uniform(1.35, 1.75, 1500)], 1)
    vox, _ = voxel_downsample(np.concatenate([body, hands, arm]), cfg.detect.voxel)
    near = np.linalg.norm(vox[:, :2] - [0.0, -0.05], axis=1) < 0.1
    heads = np.array([vox[np.argmax(vox[:, 2])], vox[near][np.argmax(vox[near][:, 2])]])  # the hands', the head's
    assert heads[0, 2] > heads[1, 2] + 0.05
    groups, descs = _split_until_people(vox, heads, cfg.detect)
    assert len(groups) == 1 and len(groups[0]) == len(vox)
    assert descs[0]["head_width"] < 0.25 and descs[0]["head_top"] == pytest.approx(heads[1, 2])


def test_tall_box_alone_is_no_person(cfg):
    rig = ring_rig(1)
    for size in [(0.5, 0.5, 1.8), (0.3, 0.3, 1.7), (0.6, 0.4, 1.5)]:
        cloud, _, _ = _cloud(Scene(boxes=[Box(0.0, 0.0, size, 30.0)]), rig.cameras[0], cfg)
        assert detect_people(cloud, cfg.detect) == []


def test_person_beyond_max_distance_is_not_detected(cfg):
    rig = ring_rig(1)
    cam_xy = rig.cameras[0].world_from_camera[:2, 3]
    cloud, _, _ = _cloud(Scene(people=[Mannequin(0.0, 0.0, 0.0)]), rig.cameras[0], cfg)
    distance = float(np.linalg.norm(cam_xy))
    assert len(detect_people(cloud, cfg.detect)) == 1
    near = dataclasses.replace(cfg.detect, max_distance=distance - 0.5)
    assert detect_people(cloud, near) == []


def test_two_people_0_6_m_apart_are_two(cfg):
    rig = ring_rig(1)
    scene = Scene(people=[Mannequin(-0.3, 0.0, 90.0), Mannequin(0.3, 0.0, 90.0, height=1.7)])
    cloud, _, _ = _cloud(scene, rig.cameras[0], cfg)
    dets = sorted(detect_people(cloud, cfg.detect), key=lambda d: d.floor_xy[0])
    assert len(dets) == 2
    assert dets[0].floor_xy[0] == pytest.approx(-0.3, abs=0.12)
    assert dets[1].floor_xy[0] == pytest.approx(0.3, abs=0.12)


def test_association_and_fusion_of_two_views(cfg):
    rig = ring_rig(2)
    scene = Scene(people=[Mannequin(0.0, 0.0, 0.0), Mannequin(1.5, 0.5, 0.0)])
    dets = {c.name: detect_people(_cloud(scene, c, cfg)[0], cfg.detect) for c in rig.cameras}
    assert [len(v) for v in dets.values()] == [2, 2]
    people = fuse(dets, rig.names, cfg.fuse)
    assert len(people) == 2
    assert all(sorted(p.cameras) == ["cam0", "cam1"] for p in people)
    # a gate of 1 cm refuses to match the front and back views (their centroids differ)
    assert len(associate(dets, rig.names, 0.01)) == 4


def test_icp_recovers_a_small_shift():
    rng = np.random.default_rng(0)
    target = rng.uniform(-0.3, 0.3, size=(2000, 3)) * [1, 0.6, 3]
    shift = np.eye(4)
    shift[:3, 3] = [0.02, -0.015, 0.01]
    source = target - shift[:3, 3]
    t = icp_point_to_point(source, target, 10, 0.1)
    assert np.allclose(t[:3, 3], shift[:3, 3], atol=2e-3)


@pytest.mark.parametrize("yaw", [0.0, 35.0, 120.0, -100.0, 179.0])
def test_frontalization_returns_the_yaw_and_the_front(cfg, yaw):
    rig = ring_rig(3)
    m = Mannequin(0.2, -0.3, yaw)
    dets = {c.name: detect_people(_cloud(Scene(people=[m]), c, cfg)[0], cfg.detect) for c in rig.cameras}
    (person,) = fuse(dets, rig.names, cfg.fuse)
    cands = facing_candidates(person.cloud)
    k = choose_by_feet(person.cloud, cands)
    frontal = frontalize(person.cloud, cands[k], DEFAULT_TRAINING_VIEW)
    err = (frontal.yaw_deg - yaw + 180) % 360 - 180
    assert abs(err) < 8.0
    # the virtual camera stands in front of the person, at the training distance
    cam_xy = frontal.world_from_virtual[:2, 3]
    facing = np.array([np.cos(np.radians(yaw)), np.sin(np.radians(yaw))])
    assert (cam_xy - [0.2, -0.3]) @ facing == pytest.approx(DEFAULT_TRAINING_VIEW["distance_m"], abs=0.15)


def test_heading_carry_picks_the_continuous_candidate():
    cands = np.array([[0.0, 1.0], [0.0, -1.0]])
    assert choose_by_heading(cands, [0.3, -0.9]) == 1
    assert choose_by_heading(cands, [-0.3, 0.2]) == 0


def test_heading_turns_at_a_bounded_rate_the_short_way():
    east = np.array([1.0, 0.0])
    # 60 degrees asked, 20 allowed; through +-180 the short way (170 -> -170 is +20)
    got = turn_toward(east, [np.cos(np.radians(60)), np.sin(np.radians(60))], np.radians(20))
    assert np.degrees(np.arctan2(got[1], got[0])) == pytest.approx(20.0)
    h170 = [np.cos(np.radians(170)), np.sin(np.radians(170))]
    got = turn_toward(h170, [np.cos(np.radians(-170)), np.sin(np.radians(-170))], np.radians(45))
    assert np.degrees(np.arctan2(got[1], got[0])) == pytest.approx(-170.0)
    assert np.linalg.norm(turn_toward(east, [0.0, -3.0], np.radians(5))) == pytest.approx(1.0)


def test_walking_votes_along_the_facing_axis_only_and_fast():
    north = np.array([0.0, 1.0])
    assert walking_vote(north, [0.1, -0.8], 0.4) == -1  # 7 degrees off straight back
    assert walking_vote(north, [0.0, 0.9], 0.4) == 1  # forward
    assert walking_vote(north, [0.1, -0.3], 0.4) == 0  # too slow
    assert walking_vote(north, [0.8, -0.1], 0.4) == 0  # sideways: decides nothing


def test_walking_outranks_the_feet_and_unseen_feet_say_nothing():
    assert front_evidence(-1, 1) == -1 and front_evidence(1, -1) == 1
    assert front_evidence(0, -1) == -1 and front_evidence(0, None) == 0


def test_virtual_image_of_a_square_at_known_distance(cfg):
    view = DEFAULT_TRAINING_VIEW
    pose = virtual_pose(np.zeros(2), np.array([0.0, -1.0]), dict(view, pitch_deg=0.0))
    # a vertical 0.4 x 0.6 m square of 1 cm points at the person's position, facing the camera
    xs, zs = np.meshgrid(np.arange(-0.2, 0.2, 0.01), np.arange(1.0, 1.6, 0.01))
    square = np.stack([xs.ravel(), np.zeros(xs.size), zs.ravel()], axis=1)
    behind = square + [0.0, 0.3, 0.0]  # a second square 30 cm farther: hidden
    vv = render_virtual(
        np.concatenate([square, behind[::7]]), pose, KINECT_V1, dataclasses.replace(cfg.virtual, splat_m=0.02)
    )
    d = view["distance_m"]
    valid = vv.depth > 0
    assert np.allclose(vv.depth[valid], d, atol=1e-4)
    # equation 10 grows the silhouette by up to the hole radius, the splats by half a voxel
    r = cfg.virtual.hole_radius_px + round(525 * 0.02 / 2 / d)
    expected_px = (0.4 * 525 / d + 2 * r) * (0.6 * 525 / d + 2 * r)
    assert valid.sum() == pytest.approx(expected_px, rel=0.05)
    # the camera is 1.3 m high, looking level: the image centre sees the square's middle
    assert vv.depth[240, 320] == pytest.approx(d, abs=1e-4)
    assert vv.depth[5, 5] == 0.0


def test_zbuffer_keeps_nearest_and_fill_holes_radius():
    uv = np.array([[1, 1], [1, 1], [3, 1]])
    depth = zbuffer(uv, np.array([2.0, 1.5, 3.0]), (4, 6))
    assert depth[1, 1] == 1.5 and depth[1, 3] == 3.0 and depth[0, 0] == 0
    filled = fill_holes(depth, 1.0)
    assert filled[1, 2] in (1.5, 3.0) and filled[0, 1] == 1.5 and filled[3, 5] == 0


def _hand_labelled(m, cam):
    depth, labels = render(Scene(people=[m]), cam)
    rows, cols = np.nonzero(labels > 0)
    z = depth[rows, cols].astype(np.float64)
    i = cam.intrinsics
    pc = np.stack([(cols - i.cx) * z / i.fx, (rows - i.cy) * z / i.fy, z], axis=1)
    world = pc @ cam.world_from_camera[:3, :3].T + cam.world_from_camera[:3, 3]
    return world, labels[rows, cols]


def test_joint_extraction_from_a_hand_labelled_image(cfg):
    m = Mannequin(0.0, 0.0, -90.0)  # faces -y, towards a camera at y = -2.8
    cam = CameraSpec("v", KINECT_V1, world_from_camera_look_at([0, -2.8, 1.3], [0, 0, 1.0]))
    world, labels = _hand_labelled(m, cam)
    joints, conf = extract_joints(world, labels, np.full(len(labels), 0.9), cam.world_from_camera[:3, 3],
                                  cfg.joints)
    err = np.linalg.norm(joints - m.joints(), axis=1)
    assert np.all(np.isfinite(joints)) and np.all(conf > 0)
    assert err.max() < 0.08, err
    # left is the person's own left: +x for someone facing -y
    assert joints[JOINT_IDS["shoulder_left"], 0] > joints[JOINT_IDS["shoulder_right"], 0]
    assert joints[JOINT_IDS["ankle_left"], 0] > joints[JOINT_IDS["ankle_right"], 0]


def test_joint_extraction_rules_fall_back_and_reject_far_blobs(cfg):
    m = Mannequin(0.0, 0.0, -90.0)
    cam = CameraSpec("v", KINECT_V1, world_from_camera_look_at([0, -2.8, 1.3], [0, 0, 1.0]))
    world, labels = _hand_labelled(m, cam)
    labels = labels.copy()
    labels[labels == 10] = 9  # no elbow_left blob: farthest upper-arm point from the shoulder
    stray = np.array([[2.0, 0.0, 1.0]] * 30)  # a far blob labelled head must not win
    world = np.concatenate([world, stray])
    labels = np.concatenate([labels, np.full(30, 1, np.uint8)])
    joints, conf = extract_joints(world, labels, np.ones(len(labels)), cam.world_from_camera[:3, 3], cfg.joints)
    gt = m.joints()
    assert np.linalg.norm(joints[JOINT_IDS["head"]] - gt[JOINT_IDS["head"]]) < 0.08
    assert np.linalg.norm(joints[JOINT_IDS["elbow_left"]] - gt[JOINT_IDS["elbow_left"]]) < 0.1
    assert conf[JOINT_IDS["elbow_left"]] < conf[JOINT_IDS["elbow_right"]]
    # nothing labelled: every joint null with confidence 0
    j, c = extract_joints(np.zeros((0, 3)), np.zeros(0, np.uint8), np.zeros(0), np.zeros(3), cfg.joints)
    assert np.isnan(j).all() and np.all(c == 0)


def test_alpha_beta_converges_on_constant_velocity():
    f = AlphaBetaFilter([0.5, 0.9], [0.1, 0.4])
    v = np.array([0.6, -0.3, 0.0])
    dt = 1 / 30
    for k in range(200):
        x, c = f.update(np.stack([v * k * dt, v * k * dt + 1.0]), None, dt)
    assert np.allclose(x, np.stack([v * 199 * dt, v * 199 * dt + 1.0]), atol=1e-6)
    assert np.allclose(f.v, v, atol=1e-6)


def test_hand_gains_differ_and_track_a_step_faster(cfg):
    tracks = TrackSet(cfg.track)
    (t,) = tracks.step(np.zeros((1, 2)), 1 / 30)
    assert np.all(t.joints.alpha[list(HAND_JOINTS)] == cfg.track.hand_alpha)
    assert cfg.track.hand_alpha != cfg.track.alpha
    z = np.zeros((15, 3))
    t.joints.update(z, None, 1 / 30)
    x, _ = t.joints.update(z + [0.1, 0, 0], None, 1 / 30)
    assert x[HAND_JOINTS[0], 0] == pytest.approx(0.1 * cfg.track.hand_alpha)
    assert x[JOINT_IDS["head"], 0] == pytest.approx(0.1 * cfg.track.alpha)


def test_missing_joint_coasts_then_is_null():
    f = AlphaBetaFilter([0.5], [0.1], max_coast=2)
    f.update(np.zeros((1, 3)), [0.8], 0.1)
    for _, alive in ((1, True), (2, True), (3, False)):
        x, c = f.update(np.full((1, 3), np.nan), None, 0.1)
        assert np.isfinite(x).all() == alive
        assert (c[0] > 0) == alive


def test_track_birth_identity_and_death(cfg):
    tracks = TrackSet(cfg.track)
    a, b = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    ids = None
    for k in range(5):
        out = tracks.step(np.stack([a + [0.02 * k, 0], b - [0.02 * k, 0]]), 1 / 30)
        assert [t.confirmed for t in out] == [k + 1 >= cfg.track.birth_hits] * 2
        ids = ids or [t.id for t in out]
        assert [t.id for t in out] == ids
    for _ in range(cfg.track.death_misses):
        tracks.step(np.zeros((0, 2)), 1 / 30)
    assert tracks.tracks == []


def _column(x, y, z0, z1, radius, step=0.02):
    """Points on the camera-facing half of a vertical cylinder (a crown, a pot, a stem)."""
    zs = np.arange(z0, z1, step)
    angles = np.linspace(np.pi / 2, 3 * np.pi / 2, max(3, int(np.pi * radius / step)))
    zz, aa = np.meshgrid(zs, angles)
    return np.column_stack([x + radius * np.cos(aa.ravel()), y + radius * np.sin(aa.ravel()), zz.ravel()])


def test_crown_on_a_seen_stem_stands_on_something_but_hidden_legs_do_not():
    from runtime.detect import stands_on_something

    camera = np.array([-3.0, 0.0, 2.5])  # looking along +x at the object at the origin
    crown = _column(0.0, 0.0, 0.8, 1.6, 0.3)
    pot = _column(0.0, 0.0, 0.03, 0.4, 0.2)
    stem = _column(0.0, 0.0, 0.4, 0.8, 0.025, step=0.01)
    member = np.r_[np.ones(len(crown), bool), np.zeros(len(pot) + len(stem), bool)]
    assert stands_on_something(np.r_[crown, pot, stem], camera, member, 0.3)
    # the same gap behind a nearer occluder 0.7 m in front, as high as the lines of sight: hidden, not a stand
    occluder = _column(-0.7, 0.0, 0.03, 1.3, 0.3)
    pts = np.r_[crown, pot, stem, occluder]
    assert not stands_on_something(pts, camera, np.r_[member, np.zeros(len(occluder), bool)], 0.3)
    # feet below a long coat (nothing above DetectConfig.feet_height in the gap) carry nothing
    feet = _column(0.0, 0.0, 0.03, 0.25, 0.15)
    assert not stands_on_something(np.r_[crown, feet], camera, np.r_[np.ones(len(crown), bool),
                                                                   np.zeros(len(feet), bool)], 0.3)
    # a cluster reaching the floor never floats
    assert not stands_on_something(crown - [0, 0, 0.75], camera, np.ones(len(crown), bool), 0.3)



@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dims,reach", [(2, 1), (3, 1), (3, 3)])
def test_cell_components_equal_labelling_the_grown_grid(seed, dims, reach):
    """The sparse components equal scipy's labelling of the grid grown by (reach - 1) / 2 cells."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    ijk = rng.integers(0, 14, size=(300, dims))
    got = cell_components(ijk, reach)
    grid = np.zeros((14,) * dims, dtype=bool)
    grid[tuple(ijk.T)] = True
    cube = np.ones((3,) * dims, dtype=bool)
    grow = (reach - 1) // 2
    grown = ndimage.binary_dilation(grid, cube, iterations=grow) if grow else grid
    lab, _ = ndimage.label(grown, structure=cube)
    want = lab[tuple(ijk.T)]
    # the same partition of the rows (component numbers may differ)
    pairs = {(a, b) for a, b in zip(got, want, strict=True)}
    assert len(pairs) == len(set(got)) == len(set(want))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_cell_components_sweep_equals_the_kd_tree_labels(seed, monkeypatch):
    """The numba sweep and the k-d tree pairs give the same labels, numbered alike (blob order depends on it)."""
    import runtime.cloud as cloud_module

    if cloud_module._sweep_kernel() is None:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(40):
        dims, n, span = int(rng.choice([2, 3])), int(rng.integers(1, 300)), int(rng.integers(1, 30))
        # negative and far-off cells, repeats, thin shapes (one axis of span 1)
        ijk = rng.integers(-span, span, (n, dims)) + rng.integers(-500, 500, dims)
        if rng.random() < 0.3:
            ijk[:, int(rng.integers(dims))] = 7
        cases.append((ijk, int(rng.integers(1, 5))))
    swept = [cell_components(ijk, reach) for ijk, reach in cases]
    monkeypatch.setattr(cloud_module, "_sweep_kernel", lambda: None)
    for (ijk, reach), got in zip(cases, swept, strict=True):
        assert np.array_equal(got, cell_components(ijk, reach)), (ijk.shape, reach)


def test_splat_covers_the_voxel_footprint_and_hides_the_far_side():
    from runtime.virtual import splat, zbuffer

    # f = 525 px, 2 cm voxel: at 1.75 m half a voxel is 3 px, at 3.5 m 1.5 -> 2 px (rounded)
    uv = np.array([[20, 20], [20, 20], [5, 5]])
    z = np.array([1.75, 1.95, 3.5])
    out_uv, out_z = splat(uv, z, 525.0 * 0.02 / 2.0, (40, 40))
    assert (out_z == 1.75).sum() == 49 and (out_z == 1.95).sum() == 49 and (out_z == 3.5).sum() == 25
    depth = zbuffer(out_uv, out_z, (40, 40))
    assert np.all(depth[17:24, 17:24] == np.float32(1.75))  # the near point hides the far one behind it
    assert (depth > 0).sum() == 49 + 25
    # clipped at the image border, no growth with a zero width
    assert splat(np.array([[0, 0]]), np.array([1.75]), 5.25, (40, 40))[0].shape == (16, 2)
    assert splat(uv, z, 0.0, (40, 40))[0].shape == (3, 2)


def test_floor_spill_is_dropped_and_the_feet_are_kept():
    from runtime.fuse import drop_floor_spill

    rng = np.random.default_rng(3)
    shins = np.column_stack([rng.normal(0.0, 0.03, 200), rng.normal(0.1, 0.03, 200), rng.uniform(0.15, 0.4, 200)])
    feet = np.column_stack([rng.uniform(0.0, 0.2, 60), rng.normal(0.1, 0.03, 60), rng.uniform(0.0, 0.1, 60)])
    floor = np.column_stack([rng.uniform(0.5, 1.5, 80), rng.uniform(-0.5, 0.5, 80), rng.uniform(0.03, 0.06, 80)])
    keep = drop_floor_spill(np.vstack([shins, feet, floor]))
    assert keep[:260].all() and not keep[260:].any()
    # legs not seen: nothing is dropped
    assert drop_floor_spill(np.vstack([feet, floor])).all()


def test_joints_where_the_image_cuts_the_person_off():
    """A camera 1 m from a person, 1 m up, looking level (fy 525, 480 rows): at 1 m its bottom row sees
    1 - 240 / 525 = 0.544 m up. A person cut there: the ankle (0.1 m) projects beyond the image, the knee
    (0.62 m, row 439) within 0.15 m (79 px at 1 m) of its bottom, the hip (0.9 m, row 292) is seen."""
    from runtime.fuse import joints_at_image_edge

    pose = world_from_camera_look_at(np.array([0.0, -1.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    camera_from_world = np.linalg.inv(pose)
    knee, ankle, hip = JOINT_IDS["knee_left"], JOINT_IDS["ankle_left"], JOINT_IDS["hip_left"]
    joints = np.full((1, 15, 3), np.nan)
    joints[0, [hip, knee, ankle]] = [[0.0, 0.0, 0.9], [0.0, 0.0, 0.62], [0.0, 0.0, 0.1]]
    joints[0, JOINT_IDS["head"]] = [0.0, 0.0, 1.6]
    pixels = np.array([[120, 300], [300, 320], [477, 310], [477, 330]])  # down to the last row of a 3-px grid
    cut = joints_at_image_edge(joints, camera_from_world, KINECT_V1, pixels, np.array([1.5, 1.0, 0.55, 0.56]),
                               3, 0.15)
    assert cut[0].tolist() == [j in (knee, ankle) for j in range(15)]
    # a tighter band: the knee 40 px above the bottom row is seen
    cut = joints_at_image_edge(joints, camera_from_world, KINECT_V1, pixels, np.array([1.5, 1.0, 0.55, 0.56]),
                               3, 0.05)
    assert np.nonzero(cut[0])[0].tolist() == [ankle]
    # the camera's bottom row shows the feet on the floor: it sees the legs, nothing is cut
    feet = np.array([1.5, 1.0, 0.06, 0.08])
    assert not joints_at_image_edge(joints, camera_from_world, KINECT_V1, pixels, feet, 3, 0.15).any()
    # the person does not reach the bottom: the ankle beyond the image is not at an edge the person runs off
    inside = pixels[:2]
    assert not joints_at_image_edge(joints, camera_from_world, KINECT_V1, inside, feet[:2], 3, 0.15).any()
    # a person running off the image's left side: a wrist within 0.15 m of it is at the edge
    wrist = JOINT_IDS["wrist_right"]
    joints[0, wrist] = [-0.5, 0.0, 1.0]  # column 319.5 - 525 * 0.5 = 57: 0.11 m from the left border at 1 m
    side = np.array([[200, 1], [240, 100]])
    cut = joints_at_image_edge(joints, camera_from_world, KINECT_V1, side, np.array([1.0, 1.0]), 3, 0.15)
    assert np.nonzero(cut[0])[0].tolist() == [wrist]
    assert not joints_at_image_edge(joints, camera_from_world, KINECT_V1, pixels, np.full(4, 0.55), 3, 0.0).any()
    with pytest.raises(ValueError, match="heights"):
        joints_at_image_edge(joints, camera_from_world, KINECT_V1, pixels, np.ones(3), 3, 0.15)


def test_leg_parts_height_prior():
    from depthskel.parts import PART_IDS
    from runtime.joints import HEIGHT_REJECT, HEIGHT_SPREAD, height_factor

    knee, head = PART_IDS["knee_left"], PART_IDS["head"]
    assert height_factor(knee, 0.29 * 1.8, 1.8) == pytest.approx(1.0)
    assert height_factor(knee, 0.29 * 1.8 + HEIGHT_SPREAD * 1.8, 1.8) == pytest.approx(np.exp(-0.5))
    assert height_factor(knee, 0.29 * 1.8 + (HEIGHT_REJECT + 0.1) * HEIGHT_SPREAD * 1.8, 1.8) == 0.0
    assert height_factor(head, 0.2, 1.8) == 1.0 and height_factor(knee, 1.5, 0.0) == 1.0


@pytest.mark.parametrize("radius", [1.0, 2.5, 4.0])
def test_fill_holes_takes_the_nearest_filled_pixel_as_the_distance_transform_finds_it(radius):
    # a sparse lattice of projected voxels (3 % filled, as a virtual view's points): every empty pixel takes a
    # pixel at the distance transform's distance, ties by the smaller row then column offset; farther stays 0
    from scipy import ndimage

    rng = np.random.default_rng(int(radius * 10))
    depth = np.where(rng.random((60, 70)) < 0.03, rng.uniform(1.5, 4.0, (60, 70)), 0.0).astype(np.float32)
    out = fill_holes(depth, radius)
    dist = ndimage.distance_transform_edt(depth <= 0)
    assert np.array_equal(out > 0, dist <= radius)
    r = int(radius)
    offsets = sorted((dr * dr + dc * dc, dr, dc) for dr in range(-r, r + 1) for dc in range(-r, r + 1)
                      if dr * dr + dc * dc <= radius * radius)
    for row, col in zip(*np.nonzero((depth <= 0) & (dist <= radius)), strict=True):
        want = next(depth[row + dr, col + dc] for _, dr, dc in offsets
                    if 0 <= row + dr < 60 and 0 <= col + dc < 70 and depth[row + dr, col + dc] > 0)
        assert out[row, col] == want
    assert np.array_equal(out[depth > 0], depth[depth > 0])
