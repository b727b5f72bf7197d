"""Sensor noise models: statistics against the published formulas, geometry of
shadows and grazing angles, and label consistency."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from depthskel.camera import KINECT_V1
from synth.noise import (
    KinectV1Noise,
    NoiseConfig,
    apply_noise,
    axial_sigma_kinect_v1,
    disparity_step,
    incidence_cosine,
    projector_shadow,
    quantise_disparity,
)

INTR = KINECT_V1  # 640x480, f = 525


def wall(z: float, label: int = 5):
    return np.full((INTR.height, INTR.width), z, np.float32), np.full((INTR.height, INTR.width), label, np.uint8)


def box_in_front_of_wall(z_box=1.5, z_wall=3.0, rows=(150, 330), cols=(250, 390)):
    """A person-labelled box (label 6) in front of a background wall (label 0)."""
    depth, labels = wall(z_wall, 0)
    depth[rows[0] : rows[1], cols[0] : cols[1]] = z_box
    labels[rows[0] : rows[1], cols[0] : cols[1]] = 6
    return depth, labels


def config(model: str, **v1) -> NoiseConfig:
    cfg = NoiseConfig(model=model)
    if v1:
        cfg.kinect_v1 = dataclasses.replace(cfg.kinect_v1, **v1)
    return cfg


@pytest.mark.parametrize("z", [1.0, 2.0, 3.5])
def test_kinect_v1_axial_sigma_on_flat_wall(z):
    rng = np.random.default_rng(1)
    depth, labels = wall(z)
    noisy, _ = apply_noise(depth, labels, INTR, config("kinect_v1", blob_rate=0.0), rng)
    values = noisy[noisy > 0].astype(np.float64)
    assert values.size > 0.95 * depth.size
    expected = 0.0012 + 0.0019 * (z - 0.4) ** 2  # Nguyen et al. 2012
    assert expected == pytest.approx(axial_sigma_kinect_v1(z))
    assert values.std() == pytest.approx(expected, rel=0.2)
    assert abs(values.mean() - z) < 0.25 * expected


def test_kinect_v1_depth_on_disparity_steps():
    rng = np.random.default_rng(2)
    depth, labels = wall(2.0)
    noisy, _ = apply_noise(depth, labels, INTR, config("kinect_v1"), rng)
    k = 580.0 * 0.075 * 8  # disparity steps times depth, metres
    steps = k / noisy[noisy > 0].astype(np.float64)
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-3)
    # Depth resolution at 2 m is 4 / (580 * 0.075 * 8) = 11.5 mm.
    assert disparity_step(2.0, 580.0, 0.075, 8) == pytest.approx(4.0 / 348.0)
    levels = np.unique(noisy[noisy > 0])
    assert np.diff(levels).min() == pytest.approx(disparity_step(2.0, 580.0, 0.075, 8), rel=0.05)


def test_quantise_keeps_zero_and_rounds():
    d = np.array([[0.0, 2.0, 2.004]], np.float32)
    q = quantise_disparity(d, 580.0, 0.075, 8)
    assert q[0, 0] == 0
    assert q[0, 1] == q[0, 2]  # 4 mm apart at 2 m: same disparity step


def test_kinect_v2_axial_sigma():
    rng = np.random.default_rng(3)
    depth, labels = wall(1.0)
    noisy, _ = apply_noise(depth, labels, INTR, NoiseConfig(model="kinect_v2"), rng)
    values = noisy[noisy > 0].astype(np.float64)
    assert values.std() == pytest.approx(0.0015, rel=0.2)  # ~1.5 mm at 1 m


def test_none_leaves_depth_untouched():
    depth, labels = box_in_front_of_wall()
    out_d, out_l = apply_noise(depth, labels, INTR, NoiseConfig(model="none"), np.random.default_rng(0))
    np.testing.assert_array_equal(out_d, depth)
    np.testing.assert_array_equal(out_l, labels)


@pytest.mark.parametrize("model", ["kinect_v1", "kinect_v2", "none"])
def test_no_depth_means_label_zero_and_labels_stay_near_the_person(model):
    rng = np.random.default_rng(4)
    depth, labels = box_in_front_of_wall()
    depth[200:210, 300:310] = 0  # a hole the renderer left
    out_d, out_l = apply_noise(depth, labels, INTR, NoiseConfig(model=model), rng)
    assert not out_l[out_d == 0].any()
    # Edge jitter moves labels by at most one pixel.
    near = np.zeros_like(labels, dtype=bool)
    near[149:331, 249:391] = True
    assert not out_l[~near].any()
    assert np.count_nonzero(out_l == 6) > 0.8 * np.count_nonzero(labels == 6)


def test_kinect_v1_jitter_moves_depth_and_label_together():
    rng = np.random.default_rng(5)
    depth, labels = box_in_front_of_wall()
    labels[labels == 0] = 0
    cfg = config("kinect_v1", edge_jitter_probability=1.0, blob_rate=0.0)
    out_d, out_l = apply_noise(depth, labels, INTR, cfg, rng)
    valid = out_d > 0
    person = out_l == 6
    # Box pixels keep box depths, wall pixels wall depths (noise << 1.5 m gap).
    assert np.all(np.abs(out_d[valid & person] - 1.5) < 0.1)
    assert np.all(np.abs(out_d[valid & ~person] - 3.0) < 0.3)
    # The outline became ragged: some pixels moved across the old edge.
    changed = (out_l == 6) != (labels == 6)
    assert 50 < np.count_nonzero(changed & valid) < 2000


def test_projector_shadow_band_width_and_side():
    depth, _ = box_in_front_of_wall(z_box=1.5, z_wall=3.0)
    shadow = projector_shadow(depth, INTR.fx, 0.075, "right")
    # Band left of the box: f b (1/1.5 - 1/3) = 525 * 0.075 / 3 = 13.1 px wide.
    row = shadow[240]
    band = np.flatnonzero(row)
    assert abs(band.size - 13.1) <= 1.2
    assert band.max() == 249 and band.min() == 250 - band.size
    assert not shadow[:, 390:].any() and not shadow[:, :230].any()
    assert not shadow[150:330, 250:390].any()  # the box itself is lit
    left = projector_shadow(depth, INTR.fx, 0.075, "left")
    assert np.flatnonzero(left[240]).min() == 390  # mirrored: band on the right
    assert not projector_shadow(depth, INTR.fx, 0.0).any()


def test_kinect_v1_drops_the_shadow_band():
    depth, labels = box_in_front_of_wall()
    out_d, _ = apply_noise(
        depth, labels, INTR, config("kinect_v1", edge_jitter_probability=0.0, blob_rate=0.0), np.random.default_rng(6)
    )
    assert np.count_nonzero(out_d[200:280, 238:248]) == 0
    assert np.count_nonzero(out_d[200:280, 395:420]) > 0.95 * 80 * 25


def test_incidence_cosine_of_tilted_plane():
    # Plane through (0, 0, 2) with normal n = (sin a, 0, -cos a) in camera coords.
    a = np.radians(70.0)
    n = np.array([np.sin(a), 0.0, -np.cos(a)])
    v, u = np.mgrid[0 : INTR.height, 0 : INTR.width]
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones(u.shape)], -1)
    depth = (np.dot(n, [0, 0, 2.0]) / (rays @ n)).astype(np.float32)
    depth[(depth < 0) | (depth > 20)] = 0
    cos = incidence_cosine(depth, INTR)
    expected = np.abs(rays @ n) / np.linalg.norm(rays, axis=-1)
    # Beyond EDGE_ANGLE_DEG (cos < 0.05) a slope counts as edge-on (cos 0).
    inner = (depth > 0)[1:-1, 1:-1] & (expected[1:-1, 1:-1] > 0.06)
    np.testing.assert_allclose(cos[1:-1, 1:-1][inner], expected[1:-1, 1:-1][inner], atol=0.01)


def test_grazing_surface_is_dropped():
    # A plane at 84 degrees to the optical axis: cos ~ 0.1 near the centre.
    a = np.radians(84.0)
    n = np.array([np.sin(a), 0.0, -np.cos(a)])
    v, u = np.mgrid[0 : INTR.height, 0 : INTR.width]
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones(u.shape)], -1)
    depth = (np.dot(n, [0, 0, 2.0]) / (rays @ n)).astype(np.float32)
    depth[(depth < 0.5) | (depth > 5.0)] = 0
    labels = (depth > 0).astype(np.uint8) * 5
    cos = np.abs(rays @ n) / np.linalg.norm(rays, axis=-1)
    out_d, out_l = apply_noise(depth, labels, INTR, config("kinect_v1", blob_rate=0.0), np.random.default_rng(7))
    steep = (cos < 0.12) & (depth > 0)
    flat = (cos > 0.3) & (depth > 0)
    assert steep.sum() > 1000 and flat.sum() > 1000
    assert np.mean(out_d[steep] > 0) < 0.02
    assert np.mean(out_d[flat] > 0) > 0.9
    assert not out_l[out_d == 0].any()


@pytest.mark.parametrize("model", ["kinect_v1", "kinect_v2"])
def test_range_limits(model):
    far, labels = wall(7.0)
    out_d, out_l = apply_noise(far, labels, INTR, NoiseConfig(model=model), np.random.default_rng(8))
    assert not out_d.any() and not out_l.any()
    near, labels = wall(0.3)
    out_d, _ = apply_noise(near, labels, INTR, NoiseConfig(model=model), np.random.default_rng(8))
    assert not out_d.any()


def test_kinect_v2_flying_pixels_between_the_two_sides():
    depth, labels = box_in_front_of_wall()
    cfg = NoiseConfig(model="kinect_v2")
    cfg.kinect_v2 = dataclasses.replace(cfg.kinect_v2, flying_probability=1.0, blob_rate=0.0)
    out_d, out_l = apply_noise(depth, labels, INTR, cfg, np.random.default_rng(9))
    between = (out_d > 1.6) & (out_d < 2.9)
    assert 200 < np.count_nonzero(between) < 2000  # about the outline's length (640 px) times 2 sides
    # A flying pixel takes the label of the side its depth is nearer to.
    nearer_box = between & (out_d < 2.25)
    assert np.all(out_l[nearer_box] == 6)
    assert np.all(out_l[between & (out_d > 2.25)] == 0)


def test_same_rng_same_output_and_random_holes():
    depth, labels = box_in_front_of_wall()
    cfg = config("kinect_v1", blob_rate=20.0)
    a = apply_noise(depth, labels, INTR, cfg, np.random.default_rng(10))
    b = apply_noise(depth, labels, INTR, cfg, np.random.default_rng(10))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    clean = apply_noise(depth, labels, INTR, config("kinect_v1", blob_rate=0.0), np.random.default_rng(10))
    assert np.count_nonzero(a[0] == 0) > np.count_nonzero(clean[0] == 0) + 100


def test_config_validation():
    from depthskel.config import from_dict
    from depthskel.errors import ConfigError

    with pytest.raises(ConfigError, match="noise.kinect_v1.blob_radius_px"):
        from_dict(NoiseConfig, {"kinect_v1": {"blob_radius_px": [3.0, 1.0]}}, "test.toml", prefix="noise.")
    with pytest.raises(ConfigError, match="model"):
        from_dict(NoiseConfig, {"model": "kinect_v3"}, "test.toml")
    assert isinstance(from_dict(NoiseConfig, {}, "x").kinect_v1, KinectV1Noise)
