"""Tests that kill the mutants a mutmut pass left alive in the pipeline's pure modules.

Each test pins an exact, hand-solved answer of a function whose earlier tests
only checked part of its output (the image size, a count, one pixel). The
mutmut passes and the survivors left, with the reason for each kind, are in
tests/MUTATION.md.
"""

import dataclasses

import numpy as np
import pytest

from depthskel.camera import Intrinsics
from depthskel.config import load
from runtime.alphabeta import MIN_DT, AlphaBetaFilter
from runtime.config import RuntimeConfig
from runtime.virtual import remove_see_through, render_virtual

# A small virtual camera with fx != fy: 40 x 30 pixels.
SMALL = Intrinsics(width=40, height=30, fx=50.0, fy=30.0, cx=19.5, cy=14.5)


def _at_pixel(col, row, z, intr=SMALL):
    """The camera-frame point that projects onto the centre of (col, row) at depth z."""
    return [(col - intr.cx) * z / intr.fx, (row - intr.cy) * z / intr.fy, z]


def _virtual_config(**changes):
    base = load(RuntimeConfig, None).virtual
    return dataclasses.replace(base, **{"hole_radius_px": 0.0, "splat_m": 0.0, "occlusion_window_px": 3,
                                        "occlusion_margin": 0.1, "margin_px": 2, **changes})


def _scene():
    block = [_at_pixel(c, r, 2.0) for r in range(8, 12) for c in range(10, 15) if (c, r) != (12, 10)]
    hidden = [_at_pixel(12, 9, 3.0)]  # behind the block: the z-buffer keeps the block
    see_through = [_at_pixel(15, 9, 3.0)]  # beside the block, 1 m behind it: removed
    alone = [_at_pixel(20, 20, 3.0)]  # far from everything: kept
    too_near = [_at_pixel(5, 5, 0.03)]  # in front of the 5 cm near cut: dropped
    outside = [_at_pixel(45, 5, 2.0)]  # projects right of the image: dropped
    return np.array(block + hidden + see_through + alone + too_near + outside, dtype=np.float64)


def test_render_virtual_gives_the_hand_solved_image():
    # the virtual camera frame is the world frame: identity pose
    view = render_virtual(_scene(), np.eye(4), SMALL, _virtual_config())
    want = np.zeros((30, 40), np.float32)
    want[8:12, 10:15] = 2.0
    want[10, 12] = 0.0  # the hole in the block (no filling)
    want[20, 20] = 3.0
    assert view.depth.dtype == np.float32 and view.depth.shape == (30, 40)
    assert np.array_equal(view.depth, want)
    # box: rows 8..20 and columns 10..20 of the projected points (the see-through one
    # included, the dropped ones not) with the 2-pixel margin, end exclusive
    assert view.box == (6, 23, 8, 23)
    assert np.array_equal(view.world_from_virtual, np.eye(4)) and view.intrinsics == SMALL


def test_render_virtual_fills_holes_within_the_radius_only():
    view = render_virtual(_scene(), np.eye(4), SMALL, _virtual_config(hole_radius_px=1.0))
    filled = np.zeros((30, 40), np.float32)
    filled[8:12, 10:15] = 2.0
    filled[20, 20] = 3.0
    # radius 1: the hole and every empty 4-neighbour of a filled pixel take its depth
    # (diagonals are sqrt(2) away); pixels outside the box stay empty
    want = filled.copy()
    for r, c in zip(*np.nonzero(filled == 0), strict=True):
        near = [(r + dr, c + dc) for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
                if 0 <= r + dr < 30 and 0 <= c + dc < 40 and filled[r + dr, c + dc] > 0]
        if near and 6 <= r < 23 and 8 <= c < 23:
            want[r, c] = filled[near[0]]
    assert np.array_equal(view.depth, want)


def test_render_virtual_splats_with_fx_and_half_the_leaf():
    # half side rint(fx * splat / 2 / z) = rint(50 * 0.16 / 2 / 2) = 2: a 5 x 5 square
    # (with fy it would be rint(1.2) = 1, with a third of the leaf rint(1.33) = 1)
    view = render_virtual(np.array([_at_pixel(20, 15, 2.0)]), np.eye(4), SMALL, _virtual_config(splat_m=0.16))
    want = np.zeros((30, 40), np.float32)
    want[13:18, 18:23] = 2.0
    assert np.array_equal(view.depth, want)
    assert view.box == (13, 18, 18, 23)  # the box is the projected point's, with its margin


def test_render_virtual_of_nothing_in_view_is_empty():
    pose = np.eye(4)
    for cloud in (np.zeros((0, 3)), np.array([[0.0, 0.0, -1.0]]), np.array([_at_pixel(60, 5, 2.0)])):
        view = render_virtual(cloud, pose, SMALL, _virtual_config())
        assert view.box == (0, 0, 0, 0) and not view.depth.any() and view.depth.shape == (30, 40)


def test_remove_see_through_empties_only_pixels_behind_their_window():
    d = np.zeros((5, 6), np.float32)
    d[1:4, 1:3] = 2.0
    d[2, 3] = 2.05  # within the margin of its window's nearest (2.0): kept
    d[1, 3] = 2.5  # 0.5 m behind: removed
    d[4, 5] = 3.0  # alone in its window: kept
    out = remove_see_through(d, 3, 0.1)
    want = d.copy()
    want[1, 3] = 0.0
    assert np.array_equal(out, want)
    assert d[1, 3] == np.float32(2.5)  # the input is not changed
    # a window of one pixel removes nothing; a margin of 0.6 m keeps the 2.5 m pixel too
    assert np.array_equal(remove_see_through(d, 1, 0.1), d)
    assert np.array_equal(remove_see_through(d, 3, 0.6), d)


def test_alpha_beta_prediction():
    f = AlphaBetaFilter([0.5, 0.5], [0.1, 0.1], max_coast=1)
    before = f.predict(0.1)
    assert before.shape == (2, 1) and np.isnan(before).all()  # nothing measured yet
    f.update(np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 1.0]]), None, 0.1)
    f.v[:] = [[1.0, 0.0, 0.0], [0.0, -2.0, 0.0]]  # a known velocity, m/s
    assert np.array_equal(f.predict(0.5), [[1.5, 2.0, 0.0], [0.0, -1.0, 1.0]])
    # a repeated timestamp predicts MIN_DT ahead, not zero or backwards
    assert np.array_equal(f.predict(0.0), [[1.0 + MIN_DT, 2.0, 0.0], [0.0, -2 * MIN_DT, 1.0]])
    assert np.array_equal(f.predict(-1.0), f.predict(0.0))
    # a row that coasted past max_coast is not live: NaN, the other row still predicted
    for _ in range(2):
        f.update(np.array([[1.0, 2.0, 0.0], [np.nan, np.nan, np.nan]]), None, 0.1)
    p = f.predict(0.1)
    assert np.isnan(p[1]).all() and np.isfinite(p[0]).all()
    assert f.predict(0.1) is not f.x  # a new array: the state is not handed out
    p[0] = 99.0
    assert f.x[0, 0] != 99.0


def test_alpha_beta_rejects_mismatched_gains():
    with pytest.raises(ValueError, match="beta"):
        AlphaBetaFilter([0.5, 0.5], [0.1])


def test_alpha_beta_defaults_and_coasting_confidence_halves_each_frame():
    f = AlphaBetaFilter([0.5], [0.1])
    assert f.gate == np.inf and f.max_coast == 3 and f.coast_confidence == 0.5
    f.update(np.zeros((1, 3)), [0.8], 0.1)
    confs = [f.update(np.full((1, 3), np.nan), None, 0.1)[1][0] for _ in range(4)]
    assert confs == pytest.approx([0.4, 0.2, 0.1, 0.0])  # dropped after max_coast = 3 frames
    # a far measurement is blended in without a gate: 0.5 of a 10 m jump
    g = AlphaBetaFilter([0.5], [0.1])
    g.update(np.zeros((1, 3)), None, 0.1)
    x, _ = g.update(np.array([[10.0, 0.0, 0.0]]), None, 0.1)
    assert x[0, 0] == pytest.approx(5.0)


def _rotation_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def test_icp_recovers_a_rotation_and_a_shift_exactly():
    from runtime.fuse import icp_point_to_point

    rng = np.random.default_rng(1)
    target = rng.uniform(-0.3, 0.3, size=(1500, 3)) * [1.0, 0.6, 3.0]
    true = np.eye(4)
    true[:3, :3] = _rotation_z(2.0)
    true[:3, 3] = [0.02, -0.01, 0.005]
    source = (target - true[:3, 3]) @ true[:3, :3]  # target = R source + t
    t = icp_point_to_point(source, target, 30, 0.1)
    assert np.allclose(t, true, atol=1e-6)
    assert np.linalg.det(t[:3, :3]) == pytest.approx(1.0)  # a rotation, never a reflection


def test_icp_gives_identity_when_too_few_points_pair():
    from runtime.fuse import icp_point_to_point

    rng = np.random.default_rng(2)
    cloud = rng.uniform(-0.3, 0.3, size=(200, 3))
    few = cloud[:5] + 0.01
    assert np.array_equal(icp_point_to_point(few, cloud, 10, 0.1, min_pairs=10), np.eye(4))
    assert np.array_equal(icp_point_to_point(cloud, few, 10, 0.1, min_pairs=10), np.eye(4))
    # every point farther than max_distance from the target: no pair, no move
    assert np.array_equal(icp_point_to_point(cloud + [5.0, 0.0, 0.0], cloud, 10, 0.1), np.eye(4))
    # a single iteration of a pure shift already lands on it
    shift = icp_point_to_point(cloud - [0.001, 0.0, 0.0], cloud, 1, 0.1)  # 1 mm: every pair right
    assert np.allclose(shift[:3, 3], [0.001, 0.0, 0.0], atol=1e-9)


def test_small_enough_bounds_rotation_and_translation():
    from runtime.fuse import small_enough

    t = np.eye(4)
    t[:3, :3] = _rotation_z(4.0)
    t[:3, 3] = [0.03, 0.04, 0.0]  # 5 cm
    assert small_enough(t, 5.0, 0.05)
    assert small_enough(t, 4.0 + 1e-9, 0.05 + 1e-12)
    assert not small_enough(t, 3.9, 0.05)
    assert not small_enough(t, 5.0, 0.049)


def test_draw_offsets_one_feature_and_distinct_radii():
    from forest.features import draw_offsets

    one = draw_offsets(1, 50.0, 0.0, np.random.default_rng(0))
    assert one.shape == (1, 4) and np.hypot(*one[0, :2]) > 0
    off = draw_offsets(400, 50.0, 0.0, np.random.default_rng(1))
    r = np.hypot(off[:, 0], off[:, 1])
    assert len(np.unique(r)) > 300 and r.max() <= 50.0 + 0.05 and r.max() > 45.0
    # uniform in the disc: half the points within radius 50 / sqrt(2)
    assert 0.42 < np.mean(r < 50.0 / np.sqrt(2.0)) < 0.58
    assert np.all(np.any(off[:, 2:] != 0, axis=1))  # no unary features asked for
    with pytest.raises(ValueError, match="n"):
        draw_offsets(0, 50.0, 0.0, np.random.default_rng(0))


def test_draw_offsets_directions_cover_the_whole_circle():
    from forest.features import draw_offsets

    off = draw_offsets(4000, 50.0, 0.0, np.random.default_rng(3))
    for u in (off[:, :2], off[:, 2:]):
        angle = np.arctan2(u[:, 0], u[:, 1])
        counts = np.histogram(angle, bins=8, range=(-np.pi, np.pi))[0]
        assert counts.min() > 0.8 * 500 and counts.max() < 1.2 * 500, counts  # 4000 / 8 each


def test_near_depths_below_one_metre_are_measurements():
    """0.6 m is inside a Kinect's range: it must not read as background."""
    from forest.features import depth_features, padded_background, pixel_depth

    d = np.full((3, 4), 0.6, np.float32)
    d[0, 0] = 0.0
    assert np.array_equal(pixel_depth(d, np.array([[1, 1], [0, 0]])), np.array([0.6, 10.0], np.float32))
    padded = padded_background(d)
    assert padded.shape == (6, 6) and padded.dtype == np.float32
    assert padded[2, 2] == np.float32(0.6) and padded[1, 1] == 10.0
    # u = (0, 0.6) pixel-metres at 0.6 m is one column right: 0.6 - 0.6
    assert depth_features(d, np.array([[1, 1]]), np.array([[0.0, 0.6, 0.0, 0.0]], np.float32))[0, 0] == 0.0


def test_float64_inputs_follow_the_float32_rule():
    from forest.features import depth_features, padded_background, pixel_depth

    rng = np.random.default_rng(4)
    d32 = rng.uniform(0.5, 4.0, (12, 16)).astype(np.float32)
    d64 = d32.astype(np.float64)
    pix = np.argwhere(np.ones((12, 16), bool))
    off = rng.uniform(-40, 40, (30, 4)).round(4)  # float64 offsets not on the 1/16 grid
    a = depth_features(d32, pix, off.astype(np.float32))
    b = depth_features(d64, pix, off)
    assert a.dtype == b.dtype == np.float32 and np.array_equal(a, b)
    assert padded_background(d64).dtype == np.float32 and pixel_depth(d64, pix).dtype == np.float32


def test_pixels_and_offsets_are_checked_with_their_names():
    from forest.features import check_pixels, depth_features

    d = np.full((6, 8), 2.0, np.float32)
    for bad in ([[0, -1]], [[-1, 0]], [[0, 8]], [[6, 0]]):
        with pytest.raises(ValueError, match="inside the 8x6 image"):
            check_pixels(np.array(bad), d.shape)
    check_pixels(np.array([[5, 7], [0, 0]]), d.shape)  # the corners are inside
    with pytest.raises(ValueError, match="pixels: expected integer"):
        check_pixels(np.array([[0.0, 1.0]]), d.shape)
    with pytest.raises(ValueError, match="pixels"):
        check_pixels(np.array([0, 1]), d.shape)
    with pytest.raises(ValueError, match="offsets"):
        depth_features(d, np.array([[0, 0]]), np.zeros((2, 3), np.float32))


def _tilted_floor(tilt_x_deg, tilt_y_deg, offset, n=3000, seed=5):
    """Points of a plane tilted about x then y and raised by ``offset`` (a calibration that is off)."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-2.0, 2.0, (n, 2)) + [0.5, 1.0]
    ax, ay = np.radians(tilt_x_deg), np.radians(tilt_y_deg)
    z = np.tan(ay) * xy[:, 0] - np.tan(ax) * xy[:, 1] + offset
    return np.column_stack([xy, z])


@pytest.mark.parametrize("tilt_x, tilt_y, offset", [(2.0, 0.0, 0.03), (0.0, -1.5, -0.04), (1.2, 2.5, 0.06)])
def test_fit_floor_maps_a_tilted_floor_onto_z0(tilt_x, tilt_y, offset):
    from runtime.cloud import fit_floor

    floor = load(RuntimeConfig, None).floor
    pts = _tilted_floor(tilt_x, tilt_y, offset)
    # a person whose soles are 5 cm up (shoes on a rug): inside the band, outside the inlier distance
    under = np.tan(np.radians(tilt_y)) * 1.0 - np.tan(np.radians(tilt_x)) * 0.5 + offset
    person = np.column_stack([np.full(400, 1.0), np.full(400, 0.5), under + np.linspace(0.05, 1.7, 400)])
    corr = fit_floor(np.vstack([pts, person]), floor)
    assert corr is not None
    rot = corr[:3, :3]
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12) and np.linalg.det(rot) == pytest.approx(1.0)
    fixed = pts @ rot.T + corr[:3, 3]
    assert np.abs(fixed[:, 2]).max() < 1e-9  # the floor is z = 0 again
    # the rotation is the floor's tilt, about a horizontal axis
    normal = np.array([-np.tan(np.radians(tilt_y)), np.tan(np.radians(tilt_x)), 1.0])
    normal /= np.linalg.norm(normal)
    assert np.allclose(rot @ normal, [0.0, 0.0, 1.0], atol=1e-9)
    assert np.degrees(np.arccos((np.trace(rot) - 1) / 2)) == pytest.approx(np.degrees(np.arccos(normal[2])), abs=1e-6)
    # the floor moves onto z = 0 without sliding: the centre of its points inside the band keeps its x, y
    centre = pts[np.abs(pts[:, 2]) < floor.band].mean(axis=0)
    assert np.allclose((rot @ centre + corr[:3, 3])[:2], centre[:2], atol=1e-9)


def test_fit_floor_refuses_implausible_or_thin_floors():
    from runtime.cloud import fit_floor

    floor = load(RuntimeConfig, None).floor  # max tilt 5 deg, max offset 0.10 m, band 0.12 m, 500 points
    assert fit_floor(_tilted_floor(0.0, 0.0, 0.095), floor) is not None
    assert fit_floor(_tilted_floor(0.0, 0.0, 0.105), floor) is None  # too high
    assert fit_floor(_tilted_floor(0.0, 0.0, -0.105), floor) is None  # too low
    lenient = dataclasses.replace(floor, max_tilt_deg=30.0, band=0.5)
    assert fit_floor(_tilted_floor(4.5, 0.0, 0.0, seed=6), lenient) is not None
    strict = dataclasses.replace(lenient, max_tilt_deg=4.0)
    assert fit_floor(_tilted_floor(4.5, 0.0, 0.0, seed=6), strict) is None  # tilted too much
    assert fit_floor(_tilted_floor(0.0, 0.0, 0.02, n=499), floor) is None  # fewer than min_points
    assert fit_floor(_tilted_floor(0.0, 0.0, 0.02, n=500), floor) is not None
    level = fit_floor(_tilted_floor(0.0, 0.0, 0.02), floor)
    assert np.allclose(level[:3, :3], np.eye(3)) and np.allclose(level[:3, 3], [0.0, 0.0, -0.02])


def test_cell_components_with_negative_cells_one_cell_and_the_default_reach():
    from runtime.cloud import cell_components

    ijk = np.array([[-5, -3, 2], [-4, -3, 2], [-2, -3, 2], [-2, -2, 3], [7, 7, 7]])
    assert cell_components(ijk).tolist() == [0, 0, 1, 1, 2]  # reach 1: the 2-cell gap separates
    assert cell_components(ijk, 2).tolist() == [0, 0, 0, 0, 1]
    assert cell_components(ijk + 100).tolist() == cell_components(ijk).tolist()
    one = cell_components(np.array([[3, 4]]))
    assert one.tolist() == [0] and one.dtype == np.int64
    assert cell_components(np.zeros((0, 3), np.int64)).shape == (0,)


def _detection(camera, cloud):
    from runtime.detect import Detection

    return Detection(camera=camera, cloud=cloud, points_cam=cloud.copy(), pixels=np.zeros((len(cloud), 2), np.int64),
                     centroid=cloud.mean(axis=0), height=float(cloud[:, 2].max()), descriptors={})


def _body_points(seed=7):
    """A person-sized block of surface points (0.4 x 0.3 x 1.7 m), 1 cm apart in height, no floor spill."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.2, 0.2, 6000), rng.uniform(-0.15, 0.15, 6000), rng.uniform(0.1, 1.7, 6000)])


def test_fuse_group_aligns_the_other_camera_to_the_reference_with_icp():
    from runtime.fuse import fuse_group

    fuse_cfg = load(RuntimeConfig, None).fuse
    body = _body_points()
    shifted = body + [0.03, -0.02, 0.0]  # cam1's calibration is 3.6 cm off
    group = [_detection("cam1", shifted), _detection("cam0", body)]
    icp = dataclasses.replace(fuse_cfg, icp=True, icp_iterations=30, icp_max_distance=0.1)
    fused = fuse_group(group, icp, reference="cam0")
    assert set(fused.corrections) == {"cam0", "cam1"} and fused.cameras == ["cam1", "cam0"]
    assert np.array_equal(fused.corrections["cam0"], np.eye(4))  # the reference does not move
    assert np.allclose(fused.corrections["cam1"][:3, 3], [-0.03, 0.02, 0.0], atol=2e-3)
    # the fused cloud lies where the reference camera saw the person
    assert np.allclose(fused.floor_xy, body[:, :2].mean(axis=0), atol=3e-3)
    # without ICP, or with a correction larger than allowed, the calibration is kept
    plain = fuse_group(group, fuse_cfg, reference="cam0")
    assert all(np.array_equal(c, np.eye(4)) for c in plain.corrections.values())
    capped = fuse_group(group, dataclasses.replace(icp, icp_max_translation=0.02), reference="cam0")
    assert np.array_equal(capped.corrections["cam1"], np.eye(4))
    assert np.allclose(capped.floor_xy, plain.floor_xy)
    # no reference named: the group's first detection is the reference
    first = fuse_group(group, icp)
    assert np.array_equal(first.corrections["cam1"], np.eye(4))
    assert np.allclose(first.corrections["cam0"][:3, 3], [0.03, -0.02, 0.0], atol=2e-3)


def test_fuse_uses_the_first_camera_of_the_order_as_reference():
    from runtime.fuse import fuse

    fuse_cfg = dataclasses.replace(load(RuntimeConfig, None).fuse, icp=True, icp_iterations=30, icp_max_distance=0.1)
    body = _body_points()
    dets = {"cam0": [_detection("cam0", body)], "cam1": [_detection("cam1", body + [0.03, -0.02, 0.0])]}
    (person,) = fuse(dets, ["cam0", "cam1"], fuse_cfg)
    assert np.array_equal(person.corrections["cam0"], np.eye(4))
    (person,) = fuse(dets, ["cam1", "cam0"], fuse_cfg)
    assert np.array_equal(person.corrections["cam1"], np.eye(4))


def test_associate_gate_is_inclusive_and_cameras_without_detections_are_skipped():
    from runtime.fuse import associate

    a = _detection("cam0", _body_points())
    b = _detection("cam1", _body_points() + [0.5, 0.0, 0.0])
    gate = float(np.linalg.norm(a.floor_xy - b.floor_xy))  # exactly the distance: still one person
    groups = associate({"cam0": [a], "cam1": [b], "cam2": []}, ["cam2", "cam0", "cam1", "cam3"], gate)
    assert len(groups) == 1 and [d.camera for d in groups[0]] == ["cam0", "cam1"]
    assert len(associate({"cam0": [a], "cam1": [b]}, ["cam0", "cam1"], gate * 0.999)) == 2


def test_splat_clips_at_every_border_and_draws_centred_squares():
    from runtime.virtual import splat

    # half side rint(2 / 2) = 1 at 2 m: 3 x 3 squares, at the corners of a 5 x 6 image
    uv = np.array([[0, 0], [5, 4], [2, 2]])
    out, z = splat(uv, np.array([2.0, 2.0, 4.0]), 2.0, (5, 6))
    got = {(int(c), int(r), float(d)) for (c, r), d in zip(out, z, strict=True)}
    want = {(c, r, 2.0) for c in (0, 1) for r in (0, 1)}  # top-left corner: 4 of 9 inside
    want |= {(c, r, 2.0) for c in (4, 5) for r in (3, 4)}  # bottom-right corner
    want |= {(2, 2, 4.0)}  # rint(2 / 4) = rint(0.5) = 0: a single pixel at 4 m
    assert got == want and len(out) == len(want) and z.dtype == np.float64


def test_voxel_downsample_means_and_empty_input():
    from runtime.cloud import voxel_downsample

    pts = np.array([[0.001, 0.001, 0.001], [0.009, 0.003, 0.005], [0.031, 0.0, 0.0]])
    cent, inv = voxel_downsample(pts, 0.02)
    assert np.allclose(cent, [[0.005, 0.002, 0.003], [0.031, 0.0, 0.0]]) and inv.tolist() == [0, 0, 1]
    one, inv1 = voxel_downsample(pts[:1], 0.02)
    assert np.array_equal(one, pts[:1]) and inv1.tolist() == [0]
    empty, inv0 = voxel_downsample(np.zeros((0, 3)), 0.02)
    assert empty.shape == (0, 3) and inv0.shape == (0,) and inv0.dtype == np.int64


def test_fill_holes_fills_near_pixels_of_any_depth():
    from runtime.virtual import fill_holes

    d = np.zeros((3, 5), np.float32)
    d[1, 1] = 0.7  # a near pixel (below 1 m) is data, not a hole
    d[1, 3] = 2.0
    out = fill_holes(d, 1.0)
    assert out.dtype == np.float32
    assert out[1, 2] in (np.float32(0.7), np.float32(2.0)) and out[0, 1] == np.float32(0.7)
    assert out[1, 1] == np.float32(0.7) and out[0, 0] == 0.0  # diagonal: sqrt(2) > 1
    assert np.array_equal(fill_holes(d, 0.0), d)
    full = np.ones((2, 2), np.float32)
    assert np.array_equal(fill_holes(full, 3.0), full)
    assert np.array_equal(fill_holes(np.zeros((2, 2), np.float32), 3.0), np.zeros((2, 2)))


def test_strided_points_keep_depths_at_the_limits():
    from runtime.cloud import points_from_depth_strided

    intr = Intrinsics(width=4, height=2, fx=500.0, fy=480.0, cx=1.5, cy=0.5)
    d = np.array([[0.5, 1.0, 2.0, 0.0], [np.nan, 4.0, 0.8, 3.0]], np.float32)
    pts, px = points_from_depth_strided(d, intr, 1, min_depth=0.5, max_depth=3.0)
    # 0.5 is not above min_depth; 3.0 is within max_depth; 4.0, 0 and NaN are dropped
    assert sorted(map(tuple, px.tolist())) == [(0, 1), (0, 2), (1, 2), (1, 3)]
    pts_all, _ = points_from_depth_strided(d, intr)  # defaults: every pixel, any positive depth
    assert len(pts_all) == 6


def test_render_virtual_keeps_points_on_the_first_and_last_pixels():
    corners = np.array([_at_pixel(0, 0, 2.0), _at_pixel(39, 29, 2.0), _at_pixel(0, 29, 0.9)])
    view = render_virtual(corners, np.eye(4), SMALL, _virtual_config(margin_px=0))
    want = np.zeros((30, 40), np.float32)
    want[0, 0] = want[29, 39] = 2.0
    want[29, 0] = 0.9  # a near point (below 1 m) is rendered like any other
    assert np.array_equal(view.depth, want)
    assert view.box == (0, 30, 0, 40)


def test_see_through_test_and_gate_with_near_depths_and_exact_limits():
    d = np.zeros((1, 3), np.float32)
    d[0] = [0.6, 0.7, 0.0]  # 0.1 m behind its neighbour exactly: not "more than" the margin
    assert np.array_equal(remove_see_through(d, 3, np.float32(0.7) - np.float32(0.6)), d)
    d[0, 1] = 0.9
    assert remove_see_through(d, 3, 0.1)[0].tolist() == pytest.approx([0.6, 0.0, 0.0])
    f = AlphaBetaFilter([1.0], [0.0], gate=0.5)
    f.update(np.zeros((1, 3)), None, 0.1)
    x, _ = f.update(np.array([[0.5, 0.0, 0.0]]), None, 0.1)  # exactly at the gate: accepted
    assert x[0, 0] == 0.5


def test_a_far_detection_does_not_cost_the_near_ones_their_match():
    """Bug: the gate was applied after the assignment. The close_pair recording's frame 0: cam0 sees an object
    far off and person 1, cam1 both people, cam2 both and another object; the cheapest complete assignment paired
    each person with an object (both beyond the gate) and left the cameras' detections of the people unfused."""
    from runtime.assignment import gated_assignment
    from runtime.fuse import associate

    at = {"cam0": [(-1.09, 1.68), (0.56, 0.17)], "cam1": [(0.36, 0.15), (-0.31, 0.53)],
          "cam2": [(-0.18, 0.65), (0.46, 0.27), (1.31, -1.51)]}
    dets = {cam: [_detection(cam, _body_points() + [x, y, 0.0]) for x, y in xys] for cam, xys in at.items()}
    groups = associate(dets, ["cam0", "cam1", "cam2"], 0.6)
    sizes = sorted(len(g) for g in groups)
    assert sizes == [1, 1, 2, 3], sizes  # the two objects alone, person 2 from cam1 and cam2, person 1 from all
    # the rule itself: of two complete assignments the one with more pairs within the gate wins, then the cheaper
    cost = np.array([[1.4, 2.0, 4.0], [0.8, 0.11, 1.9], [0.18, 0.81, 2.7]])
    assert gated_assignment(cost, 0.6) == [(1, 1), (2, 0)]
    assert gated_assignment(np.array([[np.nan, 0.2]]), 0.6) == [(0, 1)]
    assert gated_assignment(np.zeros((0, 3)), 0.6) == []


def test_a_sparse_hip_blob_split_by_its_median_still_gives_a_hip():
    """Bug: the hip rule averaged the points within hip_band of the blob's median height; of two points 0.2 m
    apart in height the median lies midway, 0.1 m from each (band 0.08): an empty mean, NaN and a warning."""
    import warnings

    from depthskel.parts import PART_IDS
    from runtime.joints import Blob, _Frame, hip_rule

    cfg = load(RuntimeConfig, None).joints
    pts = np.array([[0.1, 2.0, 0.85], [0.12, 2.0, 1.05]])
    blob = Blob(PART_IDS["hip_left"], np.arange(2), pts.mean(axis=0), 0.9)
    frame = _Frame(pts, {PART_IDS["hip_left"]: blob}, cfg, 1.0, np.zeros(3), np.full((15, 3), np.nan), np.zeros(15))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hip, conf = hip_rule(frame, "left")
    assert np.isfinite(hip).all() and 0.85 <= hip[2] <= 1.05 and conf > 0  # the point(s) nearest the median


def test_two_agreeing_outliers_restart_the_filter_and_one_does_not():
    """A foot that swings off faster than the filter's velocity: its measurements leave the gate and agree with
    each other; the second of them restarts the row there, moving as they move. A lone outlier still coasts."""
    dt = 1 / 30
    f = AlphaBetaFilter([0.6], [0.15], gate=0.5, max_coast=3, reset=0.3)
    for _ in range(10):
        f.update(np.array([[0.0, 0.0, 0.1]]), [1.0], dt)
    swing = [np.array([[0.6, 0.0, 0.1]]), np.array([[0.8, 0.0, 0.1]])]  # 0.6 m out, then 0.2 m on
    x, c = f.update(swing[0], [1.0], dt)
    assert x[0, 0] == pytest.approx(0.0, abs=1e-9) and f.coast[0] == 1  # rejected: coasting
    x, c = f.update(swing[1], [1.0], dt)
    assert np.allclose(x[0], swing[1][0]) and c[0] == 1.0 and f.coast[0] == 0  # restarted on the measurement
    assert f.v[0, 0] == pytest.approx(0.2 / dt)  # with the motion the two showed
    # a lone outlier between good measurements coasts as before, and the next good one is accepted
    g = AlphaBetaFilter([0.6], [0.15], gate=0.5, max_coast=3, reset=0.3)
    for _ in range(10):
        g.update(np.array([[0.0, 0.0, 0.1]]), [1.0], dt)
    g.update(np.array([[0.7, 0.0, 0.1]]), [1.0], dt)
    x, _ = g.update(np.array([[0.0, 0.0, 0.1]]), [1.0], dt)
    assert np.allclose(x[0], [0.0, 0.0, 0.1]) and g.coast[0] == 0
    # two outliers that disagree (a jump one way, then the other) do not restart it
    g.update(np.array([[0.7, 0.0, 0.1]]), [1.0], dt)
    x, _ = g.update(np.array([[-0.7, 0.0, 0.1]]), [1.0], dt)
    assert np.allclose(x[0], [0.0, 0.0, 0.1]) and g.coast[0] == 2
    # a frame that may not restart (one camera sees the person) keeps coasting on the two agreeing outliers
    h = AlphaBetaFilter([0.6], [0.15], gate=0.5, max_coast=3, reset=0.3)
    for _ in range(10):
        h.update(np.array([[0.0, 0.0, 0.1]]), [1.0], dt)
    h.update(swing[0], [1.0], dt, restarts=False)
    x, _ = h.update(swing[1], [1.0], dt, restarts=False)
    assert x[0, 0] == pytest.approx(0.0, abs=1e-9) and h.coast[0] == 2


def test_a_coasting_row_slows_down_by_coast_velocity_each_frame():
    dt = 1 / 30
    f = AlphaBetaFilter([1.0], [1.0], gate=np.inf, max_coast=3, coast_velocity=0.5)
    f.update(np.array([[0.0, 0.0, 0.0]]), [1.0], dt)
    f.update(np.array([[0.1, 0.0, 0.0]]), [1.0], dt)  # beta 1: the velocity is the last step, 3 m/s
    assert f.v[0, 0] == pytest.approx(0.1 / dt)
    xs = [f.update(np.full((1, 3), np.nan), None, dt)[0][0, 0] for _ in range(3)]
    # each coasting frame moves on by the velocity it has, then halves it: 0.1, 0.05, 0.025 m
    assert np.allclose(np.diff([0.1] + xs), [0.1, 0.05, 0.025])
    g = AlphaBetaFilter([1.0], [1.0], gate=np.inf, max_coast=3)  # 1 (the default): the velocity is kept
    g.update(np.array([[0.0, 0.0, 0.0]]), [1.0], dt)
    g.update(np.array([[0.1, 0.0, 0.0]]), [1.0], dt)
    assert np.allclose(np.diff([0.1] + [g.update(np.full((1, 3), np.nan), None, dt)[0][0, 0] for _ in range(3)]), 0.1)
