"""Offset joint votes: per-leaf modes (forest.votes), the vote outputs of the ONNX graph, and the joints
they give at run time (runtime.votes)."""

from __future__ import annotations

import numpy as np
import onnx
import pytest

from depthskel.camera import points_from_pixels, transform_points
from depthskel.joints import JOINT_IDS, JOINT_NAMES, N_JOINTS
from forest import classifier, testdata, votes
from runtime.votes import joints_from_votes, strongest_mode, strongest_modes
from support.mannequin import Mannequin, Scene, render, ring_rig


def test_leaf_mode_ignores_outliers_and_far_offsets():
    rng = np.random.default_rng(0)
    s = 100
    leaves = np.zeros((s, 1), np.int64)
    offsets = np.full((s, N_JOINTS, 3), 5.0, np.float32)  # 5 m: beyond every joint's radius
    head = JOINT_IDS["head"]
    offsets[:80, head] = np.array([0.10, 0.0, 0.0]) + 0.01 * rng.standard_normal((80, 3))
    offsets[80:, head] = np.array([0.25, 0.20, 0.0])  # within the 0.35 m radius, outside the mode
    vo, vw, vj = votes.leaf_offsets(leaves, offsets, n_leaves=2)
    assert vj[0, 0] == head and (vj[0, 1:] == -1).all()
    np.testing.assert_allclose(vo[0, 0].astype(float), [0.10, 0.0, 0.0], atol=0.005)
    assert float(vw[0, 0]) == pytest.approx(0.8, abs=0.01)
    assert (vj[1] == -1).all()  # a leaf no sample reached votes for nothing


def test_strongest_mode_takes_the_heavier_of_two_clusters():
    rng = np.random.default_rng(1)
    a = np.array([0.5, 0.2, 0.9]) + 0.02 * rng.standard_normal((60, 3))
    b = np.array([0.5, -0.2, 0.9]) + 0.02 * rng.standard_normal((40, 3))  # the other leg
    mode, share = strongest_mode(np.concatenate([a, b]), np.ones(100), 0.06)
    np.testing.assert_allclose(mode, [0.5, 0.2, 0.9], atol=0.01)
    assert 0.45 < share < 0.7


def test_all_joints_at_once_are_each_joint_alone():
    # three joints' votes shifted together (padded arrays) give what each gives alone; an empty one stays NaN
    rng = np.random.default_rng(3)
    centres = np.array([[0.1, 1.2, 3.0], [0.3, 0.4, 2.8], [-0.2, 0.5, 3.1]])
    sizes = [150, 40, 7]  # unequal: padding, and fewer seed cells than seeds
    pos = np.concatenate([c + 0.03 * rng.standard_normal((n, 3)) for c, n in zip(centres, sizes, strict=True)])
    weight = rng.uniform(0.1, 1.0, len(pos))
    group = np.repeat([0, 2, 3], sizes)
    modes, share = strongest_modes(pos, weight, group, 4, 0.06)
    assert np.isnan(modes[1]).all() and share[1] == 0
    for g, c in zip([0, 2, 3], centres, strict=True):
        alone, alone_share = strongest_mode(pos[group == g], weight[group == g], 0.06)
        np.testing.assert_allclose(modes[g], alone, atol=1e-5)
        assert share[g] == pytest.approx(alone_share, abs=1e-5)
        assert np.linalg.norm(modes[g] - c) < 0.05  # 3 cm noise on as few as 7 votes


def test_exact_votes_of_a_seen_body_put_every_joint_within_4_cm():
    # the mannequin ray-cast into a Kinect v1 camera 3.5 m away and 2.5 m high: every body pixel votes, with
    # 1 cm of noise, for its three nearest joints (camera frame offsets, as the leaves store them)
    rig = ring_rig(1)
    cam = rig.cameras[0]
    person = Mannequin(0.0, 0.0, -90.0)  # faces cam0
    depth, labels = render(Scene(people=[person], floor=False), cam)
    px = np.argwhere(labels > 0)[::3]
    cam_pts = points_from_pixels(depth, px, cam.intrinsics)
    truth_world = person.joints()
    truth_cam = transform_points(np.linalg.inv(cam.world_from_camera), truth_world)
    d = np.linalg.norm(truth_cam[None] - cam_pts[:, None], axis=2)
    nearest = np.argsort(d, axis=1)[:, :3]
    rng = np.random.default_rng(2)
    offs = truth_cam[nearest] - cam_pts[:, None, :] + 0.01 * rng.standard_normal((len(px), 3, 3))
    world_pts = transform_points(cam.world_from_camera, cam_pts)
    joints, conf = joints_from_votes(world_pts, offs[:, None].astype(np.float32), np.ones((len(px), 1, 3), np.float32),
                                     nearest[:, None].astype(np.int32), cam.world_from_camera, 0.06)
    voted = np.isfinite(joints).all(axis=1)
    assert voted.sum() >= 13  # every joint some pixel is nearest to
    err = np.linalg.norm(joints[voted] - truth_world[voted], axis=1)
    assert err.max() < 0.04, dict(zip(np.array(JOINT_NAMES)[voted], np.round(err, 3), strict=True))
    assert (conf[voted] > 0).all()


@pytest.fixture(scope="module")
def toy_forest(tmp_path_factory):
    """A tiny forest on toy images, exported, and a toy dataset whose joints are known in the camera frame."""
    intr = testdata.TINY
    _, m = testdata.toy_forest(images=10, n_trees=2, max_depth=5)
    folder = tmp_path_factory.mktemp("votes")
    path = folder / "toy.onnx"
    path.write_bytes(m.SerializeToString())
    arrays = testdata.toy_arrays(intr, 12, seed=5)
    # a "head joint" 10 cm behind the head's surface, on the body axis (world = camera frame here)
    for i in range(12):
        lab = arrays["labels"][i]
        rows, cols = np.nonzero(lab == 1)
        z = arrays["distance_m"][i]
        x = (cols.mean() - intr.cx) * z / intr.fx
        yy = (rows.mean() - intr.cy) * z / intr.fy
        arrays["joints_world"][i, :] = np.array([x, yy, z + 0.1], np.float32)
    testdata.write_dataset(folder / "data", [arrays])
    return path, folder


def test_votes_ride_in_the_model_and_leave_the_classification_unchanged(toy_forest, tmp_path):
    path, folder = toy_forest
    out = tmp_path / "voted.onnx"
    info = votes.main(path, [folder / "data"], out, pixels_per_image=300, seed=0, progress=False)
    assert info["samples"] > 1000 and info["leaves_with_votes"] > 0.2  # leaves of leg pixels are beyond the radius
    plain, voted = classifier.PartClassifier(path), classifier.PartClassifier(out)
    assert voted.has_votes and not plain.has_votes
    d, lab = testdata.toy_image(testdata.TINY, 2.5, 80.0, np.random.default_rng(9))
    px = np.argwhere(lab > 0)
    labels, probs, v = voted.predict_votes(d, px)
    l0, p0 = plain.predict(d, px)
    np.testing.assert_array_equal(labels, l0)
    np.testing.assert_allclose(probs, p0)
    assert v.offsets.shape == (len(px), 2, votes.VOTES_PER_LEAF, 3)
    # the gathered votes are the tables' rows of each pixel's leaves
    m = onnx.load(str(out))
    table = {i.name: onnx.numpy_helper.to_array(i) for i in m.graph.initializer if i.name.startswith("vote_")}
    import onnxruntime as ort

    leaves = ort.InferenceSession(votes.with_leaf_output(votes.strip_votes(m)).SerializeToString()).run(
        ["leaves"], {"depth": d, "pixels": px})[0]
    np.testing.assert_allclose(v.offsets, table["vote_offset_table"][leaves].astype(np.float32))
    np.testing.assert_array_equal(v.joints, table["vote_joint_table"][leaves])
    # the toy joints sit 10 cm behind the torso axis, on the head's axis: the head pixels' votes reach that
    # depth behind their surface, as the true offsets of this image's head pixels do
    head = lab[px[:, 0], px[:, 1]] == 1
    true_dz = 2.5 + 0.1 - d[px[head, 0], px[head, 1]]
    assert np.median(v.offsets[head][..., 2][v.joints[head] >= 0]) == pytest.approx(np.median(true_dz), abs=0.03)
    # recomputing replaces the tables instead of stacking a second set
    again = votes.main(out, [folder / "data"], tmp_path / "again.onnx", pixels_per_image=300, seed=0,
                       progress=False)
    assert again["samples"] == info["samples"]
    assert len([o for o in onnx.load(str(tmp_path / "again.onnx")).graph.output if o.name.startswith("vote_")]) == 3


def test_a_mirrored_back_view_reflects_the_camera_frame():
    """Flipping the columns about cx (moved to width - 1 - cx) is x -> -x of every pixel's point and joint."""
    intr = testdata.TINY
    rng = np.random.default_rng(3)
    depth = rng.uniform(2.0, 3.0, (intr.height, intr.width)).astype(np.float32)
    labels = rng.integers(1, 25, (intr.height, intr.width)).astype(np.uint8)
    joints = rng.normal(0.0, 0.3, (N_JOINTS, 3)) + [0.0, 0.0, 2.5]
    m_depth, m_labels, m_intr, m_joints = votes.mirrored_back_view(depth, labels, intr, joints)
    px = np.array([[10, 7], [60, 80], [119, 159]])
    flipped_px = px.copy()
    flipped_px[:, 1] = intr.width - 1 - px[:, 1]
    original = points_from_pixels(depth, px, intr)
    mirrored = points_from_pixels(m_depth, flipped_px, m_intr)
    np.testing.assert_allclose(mirrored, original * [-1.0, 1.0, 1.0], atol=1e-6)
    np.testing.assert_array_equal(m_labels[flipped_px[:, 0], flipped_px[:, 1]], labels[px[:, 0], px[:, 1]])
    # offsets (joint minus surface) are reflected alike: the person's left joint stays the left joint
    np.testing.assert_allclose(m_joints[:, None] - mirrored[None], (joints[:, None] - original[None]) * [-1, 1, 1])


def test_seen_from_back_is_a_camera_behind_the_shoulder_line():
    j = Mannequin(0.0, 0.0, 0.0).joints()  # faces +x
    ahead = np.eye(4)
    ahead[:3, 3] = [3.0, 0.5, 1.5]
    assert not votes.seen_from_back(j, ahead)
    behind = np.eye(4)
    behind[:3, 3] = [-3.0, 0.5, 1.5]
    assert votes.seen_from_back(j, behind)


def test_mirrored_tables_ride_beside_the_others_and_serve_reflected_views(toy_forest, tmp_path):
    path, folder = toy_forest
    # the toy joints have no shoulder line: no back views, and the model gets no mirrored tables
    plain = votes.main(path, [folder / "data"], tmp_path / "plain.onnx", pixels_per_image=200, seed=0,
                       progress=False)
    assert "mirror_images" not in plain and not classifier.PartClassifier(tmp_path / "plain.onnx").has_mirror_votes
    # toy images whose camera (at the origin) sits behind the shoulder line on the x-y plane: back views
    arrays = testdata.toy_arrays(testdata.TINY, 6, seed=8)
    for i in range(6):
        z = arrays["distance_m"][i]
        arrays["joints_world"][i, :] = np.array([0.0, 0.3, z], np.float32)
        arrays["joints_world"][i, JOINT_IDS["shoulder_left"]] = [-0.2, 0.3, z]  # front (0, 1): away from (0, 0)
        arrays["joints_world"][i, JOINT_IDS["shoulder_right"]] = [0.2, 0.3, z]
        assert votes.seen_from_back(arrays["joints_world"][i].astype(float), arrays["world_from_camera"][i])
    testdata.write_dataset(tmp_path / "back", [arrays])
    out = tmp_path / "mirror.onnx"
    info = votes.main(path, [folder / "data"], out, pixels_per_image=200, seed=0, progress=False,
                      mirror_data=[tmp_path / "back"])
    assert info["mirror_images"] == 6 and info["mirror_samples"] > 1000
    clf = classifier.PartClassifier(out)
    assert clf.has_votes and clf.has_mirror_votes
    d, lab = testdata.toy_image(testdata.TINY, 2.5, 80.0, np.random.default_rng(9))
    px = np.argwhere(lab > 0)
    _, _, front = clf.predict_votes(d, px)
    labels, _, back = clf.predict_votes(d, px, mirrored=True)
    assert back.offsets.shape == (len(px), 2, votes.MIRROR_VOTES_PER_LEAF, 3)
    assert front.offsets.shape[2] == votes.VOTES_PER_LEAF
    # the runtime asks for them when the view's pose is a reflection
    from runtime.classify import classify_with_votes, load_classifier

    loaded = load_classifier(out, 1)
    reflected = np.diag([-1.0, 1.0, 1.0, 1.0])
    _, _, got = classify_with_votes(loaded, d, px, reflected, testdata.TINY)
    np.testing.assert_array_equal(got.offsets, back.offsets)
    _, _, got = classify_with_votes(loaded, d, px, np.eye(4), testdata.TINY)
    np.testing.assert_array_equal(got.offsets, front.offsets)


def test_modes_are_fixed_points_of_the_mean_shift_on_the_pooled_cells():
    # the compiled shift against the rule written out: pool into 5 cm cells, one more Gaussian step over the
    # cells from the mode moves it by under the convergence step, and no other cell's neighbourhood is stronger
    from runtime import votes as v

    rng = np.random.default_rng(7)
    pos = np.concatenate([[0.2, 1.0, 3.0] + 0.04 * rng.standard_normal((300, 3)),
                          [0.5, 0.9, 3.2] + 0.03 * rng.standard_normal((120, 3))])
    weight = rng.uniform(0.05, 1.0, len(pos))
    mode, share = strongest_mode(pos, weight, 0.06)
    cells = np.floor(pos / v.FINE_CELL)
    _, inverse = np.unique(cells, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    mass = np.bincount(inverse, weights=weight)
    centroids = np.stack([np.bincount(inverse, weights=weight * pos[:, a]) for a in range(3)], axis=1) / mass[:, None]

    def kernel(at):
        return mass * np.exp(-0.5 * ((centroids - at) ** 2).sum(axis=1) / 0.06**2)

    k = kernel(mode)
    step = (k[:, None] * centroids).sum(axis=0) / k.sum() - mode
    assert np.abs(step).max() < v.CONVERGED
    assert share == pytest.approx(k.sum() / weight.sum(), rel=1e-4)
    assert k.sum() >= max(kernel(c).sum() for c in centroids) * 0.999
    np.testing.assert_allclose(mode, [0.2, 1.0, 3.0], atol=0.01)
