"""forest.smoothing: part probabilities averaged over neighbours on the same surface."""

import numpy as np
import pytest

from depthskel.parts import N_PARTS, PART_IDS
from forest.smoothing import disc_offsets, smooth_probabilities

FX = 525.0
"""pixels: a Kinect v1's focal length."""

TORSO, ARM, HIP = PART_IDS["chest_left"], PART_IDS["forearm_left"], PART_IDS["hip_left"]


def one_hot(labels: np.ndarray, sure: float = 0.7) -> np.ndarray:
    """(n, 24) probabilities: ``sure`` on the label, the rest spread evenly."""
    probs = np.full((len(labels), N_PARTS), (1 - sure) / (N_PARTS - 1), np.float32)
    probs[np.arange(len(labels)), labels - 1] = sure
    return probs


def scene(rng, speckle: float = 0.15):
    """A 120 x 120 view at 2.5 m: torso above, hips below, and a forearm 0.3 m nearer held across the
    torso; a share ``speckle`` of the pixels labelled as a random other part (the forest's speckle)."""
    depth = np.full((120, 120), 2.5, np.float32)
    truth = np.where(np.arange(120)[:, None] < 60, TORSO, HIP) * np.ones((1, 120), int)
    depth[20:32, 10:110] = 2.2
    truth[20:32, 10:110] = ARM
    pixels = np.argwhere(depth > 0).astype(np.int64)
    true = truth[pixels[:, 0], pixels[:, 1]]
    noisy = true.copy()
    flip = rng.random(len(true)) < speckle
    noisy[flip] = rng.integers(1, N_PARTS + 1, flip.sum())
    return depth, pixels, true, one_hot(noisy)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_speckle_is_removed_and_the_arm_in_front_keeps_its_label(seed):
    depth, pixels, true, probs = scene(np.random.default_rng(seed))
    before = (probs.argmax(1) + 1 == true).mean()
    # 0.06 m at 2.5 m is 12.6 pixels
    out = smooth_probabilities(depth, pixels, probs, FX, 0.06, 0.1)
    after = out.argmax(1) + 1
    assert before < 0.9 and (after == true).mean() > 0.97
    np.testing.assert_allclose(out.sum(axis=1), 1.0, atol=1e-5)
    # the forearm is 12 pixels tall, inside the torso's disc: without the depth test the torso would take it
    arm = true == ARM
    assert (after[arm] == ARM).mean() > 0.97
    blind = smooth_probabilities(depth, pixels, probs, FX, 0.06, 1.0).argmax(1) + 1
    assert (blind[arm] == ARM).mean() < 0.9


def test_a_stride_grid_is_averaged_on_its_own_pixels():
    depth, pixels, true, probs = scene(np.random.default_rng(3))
    on_grid = (pixels[:, 0] % 4 == 0) & (pixels[:, 1] % 4 == 0)
    out = smooth_probabilities(depth, pixels[on_grid], probs[on_grid], FX, 0.06, 0.1, stride=4)
    assert ((out.argmax(1) + 1) == true[on_grid]).mean() > 0.95
    # no neighbour on the grid within the radius: unchanged
    alone = smooth_probabilities(depth, pixels[on_grid], probs[on_grid], FX, 0.01, 0.1, stride=4)
    np.testing.assert_allclose(alone, probs[on_grid], atol=1e-6)


def test_radius_zero_and_single_pixels_are_unchanged():
    depth, pixels, _, probs = scene(np.random.default_rng(4))
    np.testing.assert_array_equal(smooth_probabilities(depth, pixels, probs, FX, 0.0, 0.1), probs)
    np.testing.assert_array_equal(smooth_probabilities(depth, pixels[:1], probs[:1], FX, 0.06, 0.1), probs[:1])


def test_disc_offsets_are_symmetric_and_on_the_grid():
    for radius, stride in ((12.6, 1), (10.5, 4), (3.0, 6), (40.0, 2)):
        off = disc_offsets(radius, stride)
        assert [0, 0] in off.tolist()
        assert np.all(off % stride == 0) and np.all((off**2).sum(axis=1) <= radius**2)
        assert sorted(map(tuple, (-off).tolist())) == sorted(map(tuple, off.tolist()))
        assert len(np.unique(off[:, 0])) <= 2 * 5 + 1


def test_shapes_are_checked():
    depth, pixels, _, probs = scene(np.random.default_rng(5))
    with pytest.raises(ValueError, match="probs: expected shape"):
        smooth_probabilities(depth, pixels, probs[:-1], FX, 0.06, 0.1)
    with pytest.raises(ValueError, match="pixels: expected shape"):
        smooth_probabilities(depth, pixels[:, :1], probs, FX, 0.06, 0.1)
