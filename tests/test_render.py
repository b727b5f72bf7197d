"""DepthRenderer: camera conventions, depth accuracy, labels, people and static meshes.

These tests use a stand-in "person" made of trimesh primitives (a test
fixture, not the procedural body) so that every expected value is geometric
and hand-solvable.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import math
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from depthskel.camera import (
    KINECT_V1,
    invert_rigid,
    points_from_depth,
    project,
    transform_points,
    world_from_camera_look_at,
)
from synth.render import DepthRenderer, part_groups

INTR = KINECT_V1  # 640x480, f = 525
SMALL = KINECT_V1.scaled(0.25)


def fixture_person(centre, radius=0.3, part=5, split_parts=None):
    """Stand-in person: an icosphere; optionally its faces split in two parts by world y."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    mesh.apply_translation(centre)
    parts = np.full(len(mesh.faces), part, dtype=np.uint8)
    if split_parts is not None:
        left = mesh.triangles_center[:, 1] > centre[1]
        parts[left] = split_parts[0]
        parts[~left] = split_parts[1]
    return SimpleNamespace(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces), face_parts=parts)


@pytest.fixture(scope="module")
def renderer():
    r = DepthRenderer(INTR)
    yield r
    r.close()


# A camera at 1 m height looking along +x: camera x = -world y, camera y = -world z.
CAMERA = world_from_camera_look_at([0.0, 0.0, 1.0], [5.0, 0.0, 1.0])


def test_plane_at_known_distance(renderer):
    wall = trimesh.creation.box(extents=[0.01, 8.0, 8.0])
    wall.apply_translation([2.5 + 0.005, 0.0, 1.0])  # front face at x = 2.5 m
    depth, labels = renderer.render([wall], CAMERA)
    assert depth.dtype == np.float32 and depth.shape == (480, 640)
    assert np.all(depth > 0)
    np.testing.assert_allclose(depth, 2.5, atol=2e-4)  # z, not range along the ray
    assert not labels.any()  # static geometry is label 0


def test_rectangle_edges_land_on_projected_pixels(renderer):
    # A rectangle 3 m away whose edges project to fractional columns/rows.
    cam_from_world = invert_rigid(CAMERA)
    z = 3.0
    u0, u1, v0, v1 = 200.3, 410.7, 100.6, 300.2  # pixel coords of the edges
    corners_cam = np.array(
        [
            [(u - INTR.cx) * z / INTR.fx, (v - INTR.cy) * z / INTR.fy, z]
            for u, v in [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
        ]
    )
    corners_world = transform_points(CAMERA, corners_cam)
    rect = trimesh.Trimesh(vertices=corners_world, faces=[[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]], process=False)
    depth, _ = renderer.render([rect], CAMERA)
    rows, cols = np.nonzero(depth > 0)
    # Pixel centres are at integer coordinates: covered pixels are exactly
    # those whose centre lies inside the projected rectangle.
    assert cols.min() == math.ceil(u0) and cols.max() == math.floor(u1)
    assert rows.min() == math.ceil(v0) and rows.max() == math.floor(v1)
    # And depthskel.camera.project agrees with the corners to within 0.5 px.
    uv = project(transform_points(cam_from_world, corners_world), INTR)
    np.testing.assert_allclose(uv, [[u0, v0], [u1, v0], [u1, v1], [u0, v1]], atol=1e-9)
    assert abs(cols.min() - uv[0, 0]) < 1.0 and abs(cols.max() - uv[1, 0]) < 1.0


def test_sphere_projection_and_back_projection(renderer):
    centre = np.array([2.5, 0.4, 1.2])
    person = fixture_person(centre, radius=0.3, part=5)
    depth, labels = renderer.render(person, CAMERA)
    assert set(np.unique(labels)) == {0, 5}
    # Labels exactly where depth: no static geometry in this scene.
    np.testing.assert_array_equal(labels > 0, depth > 0)
    # Pixels whose ray (through the pixel centre, by depthskel's convention)
    # hits the true sphere: the rendered silhouette must match them.
    v, u = np.mgrid[0 : INTR.height, 0 : INTR.width]
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones(u.shape)], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    c_cam = transform_points(invert_rigid(CAMERA), centre[None])[0]
    along = rays @ c_cam
    hit = np.linalg.norm(rays * along[..., None] - c_cam, axis=-1) < 0.3
    rows, cols = np.nonzero(labels)
    rows_t, cols_t = np.nonzero(hit)
    assert abs(cols.mean() - cols_t.mean()) < 0.05 and abs(rows.mean() - rows_t.mean()) < 0.05
    assert np.count_nonzero(hit != (labels > 0)) < 0.01 * hit.sum()
    # The projected centre is inside the silhouette.
    uv = project(c_cam[None], INTR)[0]
    assert labels[int(round(uv[1])), int(round(uv[0]))] == 5
    # Back-projected depth lies on the sphere surface (icosphere chord error < 1 mm).
    points, _ = points_from_depth(depth, INTR)
    radial = np.linalg.norm(transform_points(CAMERA, points) - centre, axis=1)
    assert np.abs(radial - 0.3).max() < 1.5e-3


def test_left_right_parts_and_person_index(renderer):
    # Two people; person 1 split into parts 9 (world +y half) and 13 (-y half).
    # World +y is camera -x: image left.
    p1 = fixture_person([3.0, 0.5, 1.0], radius=0.25, split_parts=(9, 13))
    p2 = fixture_person([3.0, -0.6, 1.0], radius=0.25, part=1)
    depth, labels, persons = renderer.render([p1, p2], CAMERA, return_persons=True)
    assert set(np.unique(persons)) == {0, 1, 2}
    np.testing.assert_array_equal(persons > 0, labels > 0)
    cols9 = np.nonzero(labels == 9)[1]
    cols13 = np.nonzero(labels == 13)[1]
    # The +y half is on the image left: split line at the plane y = 0.5 seen
    # at the visible surface's depth (2.75 to 3 m): u in [224, 232].
    assert np.mean(cols9 > 233) < 0.01 and np.mean(cols13 < 223) < 0.01
    assert cols9.mean() + 20 < cols13.mean()
    assert set(np.unique(labels[persons == 2])) == {1}
    assert set(np.unique(labels[persons == 1])) == {9, 13}
    assert np.all(np.nonzero(persons == 1)[1] < 320) and np.all(np.nonzero(persons == 2)[1] > 320)


def test_static_mesh_occludes_person_with_label_zero(renderer):
    person = fixture_person([3.0, 0.0, 1.0], radius=0.3, part=7)
    board = trimesh.creation.box(extents=[0.02, 0.2, 2.0])  # thin post in front of the person
    board.apply_translation([2.0, 0.0, 1.0])
    wall = trimesh.creation.box(extents=[0.02, 10.0, 10.0])
    wall.apply_translation([4.0, 0.0, 1.0])
    depth, labels, persons = renderer.render([person, board, wall], CAMERA, return_persons=True)
    centre = (240, 320)
    assert labels[centre] == 0 and persons[centre] == 0
    assert abs(depth[centre] - 1.99) < 1e-3  # the post's front face
    assert np.all(depth > 0)  # the wall fills the rest
    on_person = labels == 7
    assert on_person.sum() > 1000
    assert np.all(depth[on_person] < 3.31) and np.all(depth[~on_person & (depth > 3.5)] > 3.98)


def test_in_place_update_matches_fresh_upload(renderer):
    a = fixture_person([3.0, 0.0, 1.0], radius=0.3, split_parts=(5, 6))
    moved = SimpleNamespace(vertices=a.vertices + [0.0, 0.35, -0.1], faces=a.faces, face_parts=a.face_parts)
    renderer.render(a, CAMERA)
    uploads = renderer.n_uploads
    depth_b, labels_b = renderer.render(moved, CAMERA)
    assert renderer.n_uploads == uploads  # same triangles: buffers rewritten, not re-created
    with DepthRenderer(INTR) as fresh:
        depth_f, labels_f = fresh.render(moved, CAMERA)
    np.testing.assert_array_equal(labels_b, labels_f)
    np.testing.assert_allclose(depth_b, depth_f, atol=1e-6)
    # A different mesh (other triangles) is uploaded anew and rendered right.
    other = fixture_person([3.0, -0.3, 1.0], radius=0.2, part=2)
    other.faces = other.faces[::-1].copy()
    other.face_parts = other.face_parts[::-1].copy()
    _, labels_o = renderer.render(other, CAMERA)
    assert renderer.n_uploads == uploads + 1
    assert set(np.unique(labels_o)) == {0, 2}


def test_person_box_fast_path_matches_full_frame(renderer):
    # Alone, people are read back from their projected bounding box only; a
    # static mesh (here far behind the camera, invisible) forces the full
    # frame path. Both must give the same images, also for a person that
    # is partly outside the image.
    behind = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    behind.apply_translation([-5.0, 0.0, 1.0])
    for centre in ([3.0, 0.2, 1.0], [2.0, 1.2, 0.4]):
        person = fixture_person(centre, radius=0.4, split_parts=(3, 4))
        d_box, l_box = renderer.render([person], CAMERA)
        d_full, l_full = renderer.render([person, behind], CAMERA)
        assert l_box.any()
        np.testing.assert_array_equal(l_box, l_full)
        np.testing.assert_array_equal(d_box, d_full)


def test_scaled_intrinsics_render_consistently():
    centre = np.array([2.5, 0.2, 1.1])
    with DepthRenderer(SMALL) as small:
        depth, labels = small.render(fixture_person(centre, radius=0.3), CAMERA)
    # The same scene at a quarter of the resolution: the small silhouette's
    # centroid maps onto the full-size one by (x + 0.5) / 4 - 0.5.
    with DepthRenderer(INTR) as full:
        _, labels_full = full.render(fixture_person(centre, radius=0.3), CAMERA)
    rows, cols = np.nonzero(labels)
    rows_f, cols_f = np.nonzero(labels_full)
    assert abs(cols.mean() - ((cols_f.mean() + 0.5) / 4 - 0.5)) < 0.1
    assert abs(rows.mean() - ((rows_f.mean() + 0.5) / 4 - 0.5)) < 0.1
    assert depth.shape == (120, 160)


def test_part_groups_reindexing():
    mesh = trimesh.creation.box()
    parts = np.array([3] * 6 + [17] * 6, dtype=np.uint8)
    groups = part_groups(mesh.faces, parts)
    assert groups.parts == [3, 17]
    for vidx, local, p in zip(groups.vertex_index, groups.local_faces, groups.parts, strict=True):
        np.testing.assert_array_equal(vidx[local], mesh.faces[parts == p])
    with pytest.raises(ValueError, match="face_parts"):
        part_groups(mesh.faces, np.zeros(12, dtype=np.uint8))
