"""The surfaces renderer of the virtual view (runtime.virtual.render_surfaces).

The mannequin is ray-cast exactly into real cameras (Kinect v1 intrinsics, 2.5 m high, 3.5 m away) and
directly into the virtual camera, so the virtual view built from the cameras can be compared pixel by
pixel with the ideal one.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from depthskel.camera import KINECT_V1, world_from_camera_look_at
from depthskel.config import load
from depthskel.rig import CameraSpec
from runtime.cloud import camera_cloud
from runtime.config import RuntimeConfig
from runtime.detect import detect_people
from runtime.fuse import fuse
from runtime.virtual import (
    SurfacePatch,
    grid_triangles,
    merge_layers,
    rasterize_triangles,
    render_surfaces,
)
from support.mannequin import Ellipsoid, Mannequin, Scene, render, ring_rig


@pytest.fixture
def cfg():
    return load(RuntimeConfig, None)


def _patches(scene, cameras, cfg, noise=False):
    """Detect, fuse and mesh what each camera sees of the scene's one person."""
    dets = {}
    for k, cam in enumerate(cameras):
        depth, _ = render(scene, cam, noise=noise, random_state=k)
        dets[cam.name] = detect_people(camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera,
                                                    cfg.cloud), cfg.detect)
    (person,) = fuse(dets, [c.name for c in cameras], cfg.fuse)
    patches = []
    for det in person.detections:
        tris = grid_triangles(det.pixels, det.points_cam[:, 2], cfg.cloud.pixel_stride, cfg.virtual.mesh_max_step_m)
        cam = next(c for c in cameras if c.name == det.camera)
        footprint = cfg.cloud.pixel_stride * det.points_cam[:, 2] / cam.intrinsics.fx
        patches.append(SurfacePatch(det.camera, det.points_world, tris, footprint))
    return person, patches


def _virtual_camera(target_xy, facing_deg, distance=3.1, height=1.7):
    f = np.array([np.cos(np.radians(facing_deg)), np.sin(np.radians(facing_deg))])
    pos = np.array([target_xy[0] + distance * f[0], target_xy[1] + distance * f[1], height])
    return world_from_camera_look_at(pos, np.array([target_xy[0], target_xy[1], 1.0]))


def test_grid_triangles_join_neighbours_and_break_at_depth_steps():
    # a 3x3 grid of stride 2: 4 cells, 8 triangles; a 10 cm step at the centre pixel breaks the 6 that use it
    rr, cc = np.mgrid[0:6:2, 10:16:2]
    px = np.stack([rr.ravel(), cc.ravel()], axis=1)
    flat = np.full(9, 2.0)
    assert len(grid_triangles(px, flat, 2, 0.05)) == 8
    step = flat.copy()
    step[4] = 2.1
    kept = grid_triangles(px, step, 2, 0.05)
    assert len(kept) == 2 and not (kept == 4).any()
    # every triangle winds counter-clockwise in (col, row): it faces the source camera
    t = grid_triangles(px, flat, 2, 0.05)
    u, v = px[t][..., 1].astype(float), px[t][..., 0].astype(float)
    area = (u[:, 1] - u[:, 0]) * (v[:, 2] - v[:, 0]) - (u[:, 2] - u[:, 0]) * (v[:, 1] - v[:, 0])
    assert (area > 0).all()


def test_rasterized_plane_has_the_depth_of_the_plane():
    # a plane tilted in depth: z = 2 + 0.01 u, two triangles covering the square 0..10
    def z(u):
        return 2.0 + 0.01 * u

    quad = np.array([[0, 0], [10, 0], [0, 10], [10, 10]], float)
    tris = np.array([[0, 1, 2], [1, 3, 2]])
    uvz = np.concatenate([quad, z(quad[:, :1])], axis=1)[tris]
    # perspective-correct interpolation: 1/z is linear in the image for a plane, z itself is not
    inv = 1.0 / z(quad[:, 0])
    uvz[..., 2] = 1.0 / inv[tris]
    d = rasterize_triangles(uvz, (12, 12), 16)
    assert (d[0:11, 0:11] > 0).all() and (d[11:, :] == 0).all() and (d[:, 11:] == 0).all()
    u = np.arange(11)
    expected = 1.0 / (inv[0] + (inv[1] - inv[0]) * u / 10.0)
    np.testing.assert_allclose(d[5, 0:11], expected, rtol=1e-5)
    # boxes wider than max_px are skipped (stretched across a depth edge)
    assert (rasterize_triangles(uvz, (12, 12), 8) == 0).all()


def test_merge_layers_averages_close_surfaces_and_hides_far_ones():
    a = np.array([[2.00, 0.00, 2.00, 0.0]], np.float32)
    b = np.array([[2.02, 3.00, 2.50, 0.0]], np.float32)
    np.testing.assert_allclose(merge_layers([a, b], 0.03), [[2.01, 3.0, 2.0, 0.0]], atol=1e-6)


def _front_pair_rig(spread_deg=30.0, radius=3.5, height=2.5):
    """Two Kinect v1 cameras on the +y side, ``spread_deg`` either side of the y axis, looking at (0, 0, 1)."""
    cams = []
    for k, a in enumerate((90.0 - spread_deg, 90.0 + spread_deg)):
        pos = np.array([radius * np.cos(np.radians(a)), radius * np.sin(np.radians(a)), height])
        cams.append(CameraSpec(f"cam{k}", KINECT_V1, world_from_camera_look_at(pos, np.array([0.0, 0.0, 1.0]))))
    return cams


@pytest.mark.parametrize("cameras", ["front_and_back", "front_pair"])
def test_two_cameras_give_the_view_of_the_body_rendered_directly(cfg, cameras):
    # the mannequin faces +y (yaw 90) and the virtual camera is in front of it; the cameras are either in
    # front and behind (ring of 2) or both in front, 30 degrees either side (their surfaces are merged)
    scene = Scene(people=[Mannequin(0.0, 0.0, 90.0)])
    cams = ring_rig(2).cameras if cameras == "front_and_back" else _front_pair_rig()
    person, patches = _patches(scene, cams, cfg)
    assert len(patches) == 2
    wfv = _virtual_camera((0.0, 0.0), 90.0)
    view = render_surfaces(patches, wfv, KINECT_V1, cfg.virtual)
    ideal, _ = render(Scene(people=scene.people, floor=False), CameraSpec("virtual", KINECT_V1, wfv))
    built, truth = view.depth > 0, ideal > 0
    both = built & truth
    iou = both.sum() / (built | truth).sum()
    err = np.abs(view.depth[both] - ideal[both])
    assert iou > 0.85  # the outlines differ by about a pixel (1500 px of outline around 13,000 px)
    assert np.median(err) < 0.01
    assert np.mean(err > 0.05) < 0.01  # nothing of the far side shows through


@dataclasses.dataclass
class _HandBehindTheBack(Mannequin):
    """A mannequin facing -y with a forearm (2.5 cm radius) held across its back, 5 cm behind it."""

    def primitives(self):
        back = 0.115 * self.scale  # the torso's semi-axis towards the back
        bar = Ellipsoid("forearm_left", np.array([self.x, self.y + back + 0.05, 1.1]),
                        np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), np.array([0.025, 0.025, 0.15]))
        return super().primitives() + [bar]


def test_a_thin_part_seen_from_behind_does_not_show_through_the_front(cfg):
    # camera 1 (behind the person) sees the forearm; from the front it is hidden by the torso everywhere
    person = _HandBehindTheBack(0.0, 0.0, -90.0)
    scene = Scene(people=[person])
    rig = ring_rig(2)
    fused, patches = _patches(scene, rig.cameras, cfg)
    wfv = _virtual_camera((0.0, 0.0), -90.0)
    ideal, _ = render(Scene(people=[person], floor=False), CameraSpec("virtual", KINECT_V1, wfv))
    surfaces = render_surfaces(patches, wfv, KINECT_V1, cfg.virtual).depth
    both = (surfaces > 0) & (ideal > 0)
    behind = both & (surfaces > ideal + 0.05)
    assert behind.sum() <= 0.002 * both.sum()
    # without culling the back faces, the forearm's surface (seen by camera 1) is drawn where the front is
    # missing or sparse, which is what the culling is for
    no_cull = render_surfaces(patches, wfv, KINECT_V1, dataclasses.replace(cfg.virtual, cull_back_faces=False)).depth
    both_n = (no_cull > 0) & (ideal > 0)
    assert (both_n & (no_cull > ideal + 0.05)).sum() > behind.sum()


def test_noisy_cameras_still_give_a_close_view(cfg):
    # Kinect v1 noise (about 1.5 cm at 3.5 m) on both cameras of the front pair, person turned 20 degrees
    scene = Scene(people=[Mannequin(0.0, 0.0, 70.0)])
    person, patches = _patches(scene, _front_pair_rig(), cfg, noise=True)
    wfv = _virtual_camera((0.0, 0.0), 70.0)
    view = render_surfaces(patches, wfv, KINECT_V1, cfg.virtual)
    ideal, _ = render(Scene(people=scene.people, floor=False), CameraSpec("virtual", KINECT_V1, wfv))
    both = (view.depth > 0) & (ideal > 0)
    assert both.sum() / ((view.depth > 0) | (ideal > 0)).sum() > 0.8
    assert np.median(np.abs(view.depth[both] - ideal[both])) < 0.02
