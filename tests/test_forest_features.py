"""Depth features of hand-made images against hand-computed values."""

import numpy as np
import pytest

from depthskel.tolerances import BACKGROUND_DEPTH
from forest import features

BG = np.float32(BACKGROUND_DEPTH)


def image():
    """6 x 8 image: depth 2 m everywhere except a 4 m column 5 and a hole at (2, 2)."""
    d = np.full((6, 8), 2.0, dtype=np.float32)
    d[:, 5] = 4.0
    d[2, 2] = 0.0
    return d


def feat(depth, pixel, u, v=(0.0, 0.0)):
    off = np.array([[u[0], u[1], v[0], v[1]]], dtype=np.float32)
    return features.depth_features(depth, np.array([pixel], dtype=np.int64), off)[0, 0]


def test_offset_is_divided_by_pixel_depth():
    d = image()
    # at 2 m, u = (0, 6) pixel-metres is 3 columns: (1, 2) -> (1, 5), depth 4 m; v = 0 reads the pixel (2 m)
    assert feat(d, (1, 2), (0.0, 6.0)) == pytest.approx(4.0 - 2.0)
    # the same u from a 4 m pixel is 1.5 -> rounds half up to 2 columns: (1, 5) -> (1, 7), depth 2 m
    assert feat(d, (1, 5), (0.0, 6.0)) == pytest.approx(2.0 - 4.0)


def test_rounding_is_half_up_in_both_directions():
    d = image()
    # +0.5 pixel rounds to +1 (row 0 -> 1), -0.5 rounds to 0 (stays on the pixel)
    assert feat(d, (0, 2), (1.0, 0.0)) == pytest.approx(2.0 - 2.0)
    assert feat(d, (1, 2), (1.0, 0.0)) == pytest.approx(BG - 2.0)  # (1,2) + 1 row = hole (2, 2)
    assert feat(d, (3, 2), (-1.0, 0.0)) == pytest.approx(2.0 - 2.0)  # -0.5 -> 0: stays at (3, 2)
    assert feat(d, (3, 2), (-1.02, 0.0)) == pytest.approx(BG - 2.0)  # -0.51 -> -1: hole (2, 2)


def test_probes_off_the_image_and_on_holes_read_background():
    d = image()
    assert feat(d, (0, 0), (-2.0, 0.0)) == pytest.approx(BG - 2.0)  # row -1
    assert feat(d, (5, 7), (0.0, 2.0)) == pytest.approx(BG - 2.0)  # col 8
    assert feat(d, (0, 0), (0.0, -1e6), (1e6, 0.0)) == 0.0  # both far off: BG - BG
    assert feat(d, (2, 1), (0.0, 2.0)) == pytest.approx(BG - 2.0)  # lands on the hole


def test_pixel_without_depth_normalises_by_background():
    d = image()
    # pixel (2, 2) has no depth: d = 10 m, u = (0, 30) -> 3 columns -> (2, 5) = 4 m; v = 0 reads BG
    assert feat(d, (2, 2), (0.0, 30.0)) == pytest.approx(4.0 - BG)


def test_nan_depth_reads_background():
    d = image()
    d[0, 3] = np.nan
    assert feat(d, (0, 2), (0.0, 2.0)) == pytest.approx(BG - 2.0)


def reference_feature(depth, row, col, off):
    """The probe rule of FOREST.md written out for one pixel and one offset pair, in plain float32 steps."""
    h, w = depth.shape

    def read(r, c):
        if 0 <= r < h and 0 <= c < w and depth[r, c] > 0:  # NaN > 0 is false
            return np.float32(depth[r, c])
        return BG

    d = read(row, col)

    def probe(dr, dc):
        r = int(np.floor(np.float32(dr) / d + np.float32(row + 1.5))) - 1
        c = int(np.floor(np.float32(dc) / d + np.float32(col + 1.5))) - 1
        return read(r, c)

    return np.float32(probe(off[0], off[1]) - probe(off[2], off[3]))


def test_pool_matches_the_written_out_rule_and_rejects_outside_pixels(monkeypatch):
    rng = np.random.default_rng(3)
    d = image()
    d[4, 6] = np.nan
    off = features.draw_offsets(40, 20.0, 0.3, rng)
    pix = np.array([[r, c] for r in range(6) for c in range(8)], dtype=np.int64)
    # small chunks: the pool is computed in several passes that must join up
    monkeypatch.setattr(features, "FEATURE_CHUNK", 7 * 40 + 3)
    pool = features.depth_features(d, pix, off)
    assert pool.shape == (48, 40) and pool.dtype == np.float32
    want = np.array([[reference_feature(d, r, c, o) for o in off] for r, c in pix], dtype=np.float32)
    assert np.array_equal(pool, want)
    assert (pool == 0).mean() < 0.9 and np.any(pool == BG - 2.0) and np.any(pool == 2.0)  # not a trivial image
    with pytest.raises(ValueError, match="inside"):
        features.depth_features(d, np.array([[6, 0]]), off)


def test_offsets_lie_in_the_disc_and_some_are_unary():
    rng = np.random.default_rng(5)
    off = features.draw_offsets(5000, 129.0, 0.25, rng)
    assert off.dtype == np.float32 and off.shape == (5000, 4)
    assert np.hypot(off[:, 0], off[:, 1]).max() <= 129.0 + 0.05
    unary = np.all(off[:, 2:] == 0, axis=1).mean()
    assert 0.2 < unary < 0.3
    assert np.all(off * 16 == np.round(off * 16))
