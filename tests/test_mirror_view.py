"""The mirrored back view: a person seen only from behind is viewed from behind, reflected (runtime.frontalize)."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from depthskel.camera import Intrinsics, points_from_pixels, project, transform_points
from depthskel.config import load
from runtime.cloud import camera_cloud
from runtime.config import RuntimeConfig
from runtime.detect import detect_people
from runtime.frontalize import MIRROR_X, candidates_mirror_each_other, frontalize, seen_from_back, virtual_pose
from runtime.fuse import fuse
from runtime.virtual import camera_patch, render_surfaces, render_virtual
from support.mannequin import DEFAULT_TRAINING_VIEW, Mannequin, Scene, render, ring_rig

VIEW_INTRINSICS = Intrinsics(**DEFAULT_TRAINING_VIEW["intrinsics"])


@pytest.fixture
def cfg():
    return load(RuntimeConfig, None)


def _person_facing_away(cfg, yaw_from_back_deg=10.0):
    """A mannequin at the origin turned away from the one camera (on the -y side), and that camera."""
    rig = ring_rig(1)
    cam = rig.cameras[0]
    # the camera stands at -y: facing +y (90 degrees) is facing straight away from it
    m = Mannequin(0.0, 0.0, 90.0 + yaw_from_back_deg)
    depth, _ = render(Scene(people=[m]), cam, noise=False)
    det = detect_people(camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera, cfg.cloud), cfg.detect)
    (person,) = fuse({cam.name: det}, [cam.name], cfg.fuse)
    facing = np.array([np.cos(np.radians(90.0 + yaw_from_back_deg)), np.sin(np.radians(90.0 + yaw_from_back_deg))])
    return person, cam, facing


def test_seen_from_back_needs_every_camera_behind_the_shoulder_line():
    north = np.array([0.0, 1.0])
    behind = np.array([[0.3, -3.0], [-2.0, -2.5]])
    assert seen_from_back(north, np.zeros(2), behind)
    assert not seen_from_back(north, np.zeros(2), np.vstack([behind, [[3.0, 0.2]]]))  # one a little in front
    assert not seen_from_back(north, np.zeros(2), np.zeros((0, 2)))


def test_a_person_seen_from_behind_gets_a_reflected_camera_behind_them(cfg):
    person, cam, facing = _person_facing_away(cfg)
    frontal = frontalize(person.cloud, facing, DEFAULT_TRAINING_VIEW, cam.world_from_camera[:2, 3][None])
    assert frontal.mirrored
    assert np.linalg.det(frontal.world_from_virtual[:3, :3]) == pytest.approx(-1.0)
    # the virtual camera stands behind the person (the camera's side), at the training distance
    behind = frontal.world_from_virtual[:2, 3] - frontal.centre
    assert behind @ facing == pytest.approx(-DEFAULT_TRAINING_VIEW["distance_m"], abs=1e-6)
    # the facing reported is still the person's
    assert frontal.yaw_deg == pytest.approx(100.0)
    # without the cameras (or seen from the front) the frontal view is unchanged
    plain = frontalize(person.cloud, facing, DEFAULT_TRAINING_VIEW)
    assert not plain.mirrored
    assert np.allclose(plain.world_from_virtual, virtual_pose(plain.centre, facing, DEFAULT_TRAINING_VIEW))


def test_the_mirrored_view_is_the_back_view_flipped_and_maps_pixels_back_to_the_world(cfg):
    person, cam, facing = _person_facing_away(cfg)
    mirrored = frontalize(person.cloud, facing, DEFAULT_TRAINING_VIEW, cam.world_from_camera[:2, 3][None])
    from_back = mirrored.world_from_virtual @ MIRROR_X  # the unreflected camera behind the person
    vcfg = cfg.virtual
    m = render_virtual(person.cloud, mirrored.world_from_virtual, VIEW_INTRINSICS, vcfg)
    b = render_virtual(person.cloud, from_back, VIEW_INTRINSICS, vcfg)
    assert (m.depth > 0).sum() > 2000
    # cx = (width - 1) / 2: reflecting x is flipping the columns (up to pixel rounding of ties)
    flipped = b.depth[:, ::-1]
    both, either = (m.depth > 0) & (flipped > 0), (m.depth > 0) | (flipped > 0)
    assert both.sum() / either.sum() > 0.97
    assert np.median(np.abs(m.depth[both] - flipped[both])) < 1e-3
    # the person's left hand (on the +x side when facing +y... turned by 10 degrees) lands on the image's right,
    # as in a frontal view: a world point to the person's left projects right of the image centre
    left = np.array([-facing[1], facing[0]])
    probe = np.array([*(mirrored.centre + 0.2 * left), 1.0])
    u, _ = project(transform_points(np.linalg.inv(mirrored.world_from_virtual), probe[None]), VIEW_INTRINSICS)[0]
    assert u > VIEW_INTRINSICS.cx + 20
    # every drawn pixel goes back to a point of the person's cloud (within the voxel and hole filling)
    px = np.argwhere(m.depth > 0)[::50]
    world = transform_points(m.world_from_virtual, points_from_pixels(m.depth, px, VIEW_INTRINSICS))
    gap, _ = cKDTree(person.cloud).query(world)
    assert np.median(gap) < cfg.fuse.voxel


def test_the_surfaces_renderer_culls_the_same_faces_in_a_mirrored_view(cfg):
    person, cam, facing = _person_facing_away(cfg)
    mirrored = frontalize(person.cloud, facing, DEFAULT_TRAINING_VIEW, cam.world_from_camera[:2, 3][None])
    bg = cfg.background
    patches = [camera_patch(d.camera, d.points_cam, d.pixels, d.points_world, cam.intrinsics.fx,
                            cfg.cloud.pixel_stride, cfg.virtual, (bg.sigma_a, bg.sigma_b, bg.sigma_z0))
               for d in person.detections]
    vcfg = dataclasses.replace(cfg.virtual, cull_back_faces=True)
    m = render_surfaces(patches, mirrored.world_from_virtual, VIEW_INTRINSICS, vcfg)
    b = render_surfaces(patches, mirrored.world_from_virtual @ MIRROR_X, VIEW_INTRINSICS, vcfg)
    drawn = b.depth > 0
    assert drawn.sum() > 2000  # the camera's side: its surfaces face the virtual camera and are drawn
    # reversed winding: the mirrored view draws what the unreflected one does, flipped
    flipped = b.depth[:, ::-1]
    same = (m.depth > 0) == (flipped > 0)
    assert same.mean() > 0.99
    both = (m.depth > 0) & (flipped > 0)
    assert np.median(np.abs(m.depth[both] - flipped[both])) < 1e-3


@pytest.mark.parametrize("renderer", ["points", "surfaces"])
def test_one_camera_s_two_facing_candidates_are_one_view_and_its_mirror_image(cfg, renderer):
    # why the forest cannot choose front or back for a person seen by one camera (candidates_mirror_each_other):
    # facing the camera gives the frontal view, facing away the mirrored back view, and both render the same points
    # from the same place, one reflected; with a second camera behind the person the two views differ
    person, cam, facing = _person_facing_away(cfg)
    cands = np.array([facing, -facing])
    seen_by = cam.world_from_camera[:2, 3][None]
    assert candidates_mirror_each_other(cands, person.cloud[:, :2].mean(axis=0), seen_by)
    away, toward = (frontalize(person.cloud, c, DEFAULT_TRAINING_VIEW, seen_by) for c in cands)
    assert away.mirrored and not toward.mirrored
    if renderer == "points":
        a = render_virtual(person.cloud, away.world_from_virtual, VIEW_INTRINSICS, cfg.virtual).depth
        t = render_virtual(person.cloud, toward.world_from_virtual, VIEW_INTRINSICS, cfg.virtual).depth
    else:
        bg = cfg.background
        patches = [camera_patch(d.camera, d.points_cam, d.pixels, d.points_world, cam.intrinsics.fx,
                                cfg.cloud.pixel_stride, cfg.virtual, (bg.sigma_a, bg.sigma_b, bg.sigma_z0))
                   for d in person.detections]
        vcfg = dataclasses.replace(cfg.virtual, cull_back_faces=False)  # as the candidates are classified
        a = render_surfaces(patches, away.world_from_virtual, VIEW_INTRINSICS, vcfg).depth
        t = render_surfaces(patches, toward.world_from_virtual, VIEW_INTRINSICS, vcfg).depth
    flipped = t[:, ::-1]
    both, either = (a > 0) & (flipped > 0), (a > 0) | (flipped > 0)
    # the surfaces renderer's outline is not mirror-symmetric to the pixel (IoU 0.91 here, the depths agree)
    assert (a > 0).sum() > 2000 and both.sum() / either.sum() > (0.97 if renderer == "points" else 0.88)
    assert np.median(np.abs(a[both] - flipped[both])) < 1e-3
    behind_too = np.vstack([seen_by, 2.0 * person.cloud[:, :2].mean(axis=0) - seen_by])  # opposite side
    assert not candidates_mirror_each_other(cands, person.cloud[:, :2].mean(axis=0), behind_too)
