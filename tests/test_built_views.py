"""Training images rebuilt as the runtime's virtual view (forest.built_views) and vote tables learnt per joint from
different images (forest.votes.merged_votes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depthskel.camera import KINECT_V1, world_from_camera_look_at
from depthskel.dataset import Dataset, read_shard
from depthskel.errors import ConfigError, DataError
from depthskel.joints import JOINT_IDS, N_JOINTS
from depthskel.parts import PART_IDS
from forest import built_views, testdata, votes

DISTANCE = 3.0
"""metres: camera to the board's centre line, on the floor plane."""
HEIGHT = 1.5
"""metres: camera height."""
HALF_WIDTH, TOP = 0.2, 1.75
"""metres: the board (a person-sized plane at x = 0 facing +x, whose left is +y) is 0.4 m wide, 1.75 m tall."""


def board_image(yaw_deg: float):
    """A camera at ``yaw_deg`` around the board (0: in front of it), the depth and labels it sees (ray casting).

    The board's upper 0.25 m is head, the rest chest_left (y > 0) and chest_right.
    """
    a = np.radians(yaw_deg)
    position = np.array([DISTANCE * np.cos(a), DISTANCE * np.sin(a), HEIGHT])
    pose = world_from_camera_look_at(position, np.array([0.0, 0.0, 1.0]))
    intr = KINECT_V1
    rows, cols = np.mgrid[0:intr.height, 0:intr.width].astype(np.float64)
    rays_cam = np.stack([(cols - intr.cx) / intr.fx, (rows - intr.cy) / intr.fy, np.ones_like(cols)], axis=-1)
    rays = rays_cam @ pose[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -position[0] / rays[..., 0]  # camera z of the hit on the plane x = 0
    hit = position + t[..., None] * rays
    on = (t > 0) & (np.abs(hit[..., 1]) < HALF_WIDTH) & (hit[..., 2] > 0.0) & (hit[..., 2] < TOP)
    depth = np.where(on, t, 0.0).astype(np.float32)
    labels = np.zeros(depth.shape, np.uint8)
    labels[on & (hit[..., 1] > 0)] = PART_IDS["chest_left"]
    labels[on & (hit[..., 1] <= 0)] = PART_IDS["chest_right"]
    labels[on & (hit[..., 2] > TOP - 0.25)] = PART_IDS["head"]
    view = {"distance_m": DISTANCE, "camera_height_m": HEIGHT,
            "pitch_deg": float(np.degrees(np.arctan2(HEIGHT - 1.0, DISTANCE)))}
    return depth, labels, intr, pose, view


def test_a_board_seen_from_the_front_is_rebuilt_where_it_was():
    depth, labels, intr, pose, view = board_image(0.0)
    built, built_labels, world_from_virtual = built_views.built_view(depth, labels, intr, pose, np.array([0, 0, 1.0]),
                                                                     0.0, view)
    # the virtual camera stands where the source camera did
    np.testing.assert_allclose(world_from_virtual[:3, 3], pose[:3, 3], atol=0.01)
    src, out = depth > 0, built > 0
    assert (src & out).sum() / (src | out).sum() > 0.9  # the hole filling grows the outline by a few pixels
    shared = src & out
    assert np.abs(built[shared] - depth[shared]).mean() < 0.01  # voxel grid of 2 cm
    assert (built_labels[shared] == labels[shared]).mean() > 0.95


def test_a_board_seen_at_45_degrees_is_rebuilt_frontal_with_its_left_on_the_right():
    depth, labels, intr, pose, view = board_image(45.0)
    built, built_labels, _ = built_views.built_view(depth, labels, intr, pose, np.array([0, 0, 1.0]), 45.0, view)
    # seen at 45 degrees the 0.4 m board is 0.4 cos 45 wide; frontal, 0.4 m: 70 pixels at 3 m
    def width_px(d):
        return np.median((d > 0).sum(axis=1)[(d > 0).sum(axis=1) > 0])
    assert width_px(depth) == pytest.approx(0.4 * np.cos(np.radians(45)) * intr.fx / DISTANCE, abs=4)
    assert width_px(built) == pytest.approx(0.4 * intr.fx / DISTANCE, abs=6)
    # the person's left (+y) shows on the image's right, as in every frontal training view
    cols = np.nonzero(built_labels == PART_IDS["chest_left"])[1]
    right_cols = np.nonzero(built_labels == PART_IDS["chest_right"])[1]
    assert cols.mean() > right_cols.mean() + 20


def test_a_back_view_is_left_out_and_the_facing_error_is_the_new_yaw(tmp_path):
    front, labels, intr, pose, view = board_image(10.0)
    arrays = {
        "depth": np.stack([np.rint(front * 1000).astype(np.uint16)] * 2),
        "labels": np.stack([labels] * 2),
        "intrinsics": np.tile([intr.fx, intr.fy, intr.cx, intr.cy], (2, 1)),
        "world_from_camera": np.stack([pose] * 2),
        "joints_world": np.zeros((2, N_JOINTS, 3), np.float32) + np.array([0, 0, 1.0], np.float32),
        "yaw_deg": np.array([10.0, 150.0], np.float32),
        "pitch_deg": np.full(2, view["pitch_deg"], np.float32),
        "distance_m": np.full(2, DISTANCE, np.float32),
        "camera_height_m": np.full(2, HEIGHT, np.float32),
        "image_index": np.arange(2),
        "meta_json": np.array([json.dumps({"body": 0})] * 2),
    }
    out = built_views.build_shard(arrays, 0.001, shard_seed=3, facing_error_deg=5.0)
    assert len(out["depth"]) == 1 and out["image_index"].tolist() == [0]
    meta = json.loads(str(out["meta_json"][0]))["built_view"]
    assert meta["source_yaw_deg"] == pytest.approx(10.0)
    assert float(out["yaw_deg"][0]) == pytest.approx(-meta["facing_error_deg"], abs=1e-3)
    assert (out["labels"][0] > 0).sum() > 0.8 * (labels > 0).sum() / np.cos(np.radians(10))


def _shard_of(images, yaws, bodies):
    """The arrays of a shard holding the board images ``images`` ((depth, labels, intr, pose, view) tuples)."""
    n = len(images)
    intr, view = images[0][2], images[0][4]
    return {
        "depth": np.stack([np.rint(im[0] * 1000).astype(np.uint16) for im in images]),
        "labels": np.stack([im[1] for im in images]),
        "intrinsics": np.tile([intr.fx, intr.fy, intr.cx, intr.cy], (n, 1)),
        "world_from_camera": np.stack([im[3] for im in images]),
        "joints_world": np.stack([np.zeros((N_JOINTS, 3), np.float32) + np.array([0, 0, 1.0 + 0.1 * b], np.float32)
                                  for b in bodies]),
        "yaw_deg": np.array(yaws, np.float32),
        "pitch_deg": np.full(n, view["pitch_deg"], np.float32),
        "distance_m": np.full(n, DISTANCE, np.float32),
        "camera_height_m": np.full(n, HEIGHT, np.float32),
        "image_index": np.arange(n),
        "meta_json": np.array([json.dumps({"body": b}) for b in bodies]),
    }


def test_two_cameras_that_each_see_half_the_board_fuse_into_the_whole_board():
    # camera A (30 degrees to the board's left) misses the board's right half (an occluder), camera B (-30) the left
    left_cam, right_cam = board_image(30.0), board_image(-30.0)
    a_depth, a_labels = left_cam[0].copy(), left_cam[1].copy()
    b_depth, b_labels = right_cam[0].copy(), right_cam[1].copy()
    for depth, lab, hidden in ((a_depth, a_labels, "chest_right"), (b_depth, b_labels, "chest_left")):
        gone = lab == PART_IDS[hidden]
        depth[gone], lab[gone] = 0.0, 0
    arrays = _shard_of([(a_depth, a_labels, *left_cam[2:]), (b_depth, b_labels, *right_cam[2:]), board_image(0.0)],
                       [30.0, -30.0, 0.0], [0, 0, 1])
    groups = built_views.pose_groups(arrays)
    assert [g.tolist() for g in groups] == [[0, 1], [2]]
    fused = built_views.build_fused_shard(arrays, 0.001, shard_seed=1, cameras=(2, 2), facing_error_deg=0.0)
    alone = built_views.build_shard(arrays, 0.001, shard_seed=1, facing_error_deg=0.0)
    # one fused view, of the pose both cameras saw (the third image's pose has one view: none)
    assert len(fused["depth"]) == 1
    meta = json.loads(str(fused["meta_json"][0]))["built_view"]
    assert meta["cameras"] == 2 and sorted(meta["source_images"]) == [0, 1]
    whole = (board_image(0.0)[1] > 0).sum()
    for part in ("chest_left", "chest_right", "head"):
        assert (fused["labels"][0] == PART_IDS[part]).sum() > 0.35 * whole * (0.5 if part != "head" else 0.15)
    # each camera alone rebuilds half the board; the fused view has about the whole of it
    assert (fused["labels"][0] > 0).sum() > 0.85 * whole
    assert (alone["labels"][0] > 0).sum() < 0.65 * whole and (alone["labels"][1] > 0).sum() < 0.65 * whole
    # frontal, at the board's distance: the virtual camera is in front of the true facing (+x)
    shared = fused["depth"][0] > 0
    assert np.median(fused["depth"][0][shared]) / 1000 == pytest.approx(DISTANCE, abs=0.08)
    assert np.nonzero(fused["labels"][0] == PART_IDS["chest_left"])[1].mean() > \
        np.nonzero(fused["labels"][0] == PART_IDS["chest_right"])[1].mean() + 20


def test_fused_views_skip_a_network_that_sees_only_the_back_and_check_their_arguments(tmp_path):
    arrays = _shard_of([board_image(170.0), board_image(-160.0)], [170.0, -160.0], [0, 0])
    assert len(built_views.build_fused_shard(arrays, 0.001, shard_seed=0, cameras=(2, 2))["depth"]) == 0
    src = testdata.toy_dataset(tmp_path / "src", images=2, seed=2, shard_size=2)
    with pytest.raises(ConfigError, match="cameras"):
        built_views.main(src, tmp_path / "built", cameras=(3, 2), progress=False)
    with pytest.raises(ConfigError, match="views_per_pose"):
        built_views.main(src, tmp_path / "built", cameras=(2, 3), views_per_pose=0, progress=False)


def test_a_built_dataset_is_a_dataset_and_a_rerun_keeps_its_shards(tmp_path):
    src = testdata.toy_dataset(tmp_path / "src", images=6, seed=2, shard_size=3)
    first = built_views.main(src, tmp_path / "built", progress=False)
    assert first["complete"] and len(first["shards"]) == 2
    ds = Dataset(tmp_path / "built")
    arrays = read_shard(ds.shards[0], ds.image_shape)
    assert arrays["depth"].dtype == np.uint16 and (arrays["labels"] > 0).any()
    stamp = ds.shards[0].stat().st_mtime_ns
    again = built_views.main(src, tmp_path / "built", progress=False)
    assert again["shards"] == first["shards"] and ds.shards[0].stat().st_mtime_ns == stamp
    with pytest.raises(DataError, match="built with other settings"):
        built_views.main(src, tmp_path / "built", facing_error_deg=9.0, progress=False)
    with pytest.raises(ConfigError, match="max_source_yaw_deg"):
        built_views.main(src, tmp_path / "other", max_source_yaw_deg=0.0, progress=False)
    with pytest.raises(ConfigError, match="is the source dataset"):
        built_views.main(src, src, progress=False)


def test_merged_votes_take_each_joint_from_its_own_source():
    leaves = np.zeros((50, 1), np.int64)
    head, knee = JOINT_IDS["head"], JOINT_IDS["knee_left"]
    a = np.full((50, N_JOINTS, 3), 5.0, np.float32)  # 5 m: beyond every joint's radius
    b = a.copy()
    a[:, head], a[:, knee] = [0.1, 0.0, 0.0], [0.0, 0.3, 0.0]
    b[:, head], b[:, knee] = [0.0, 0.0, 0.2], [0.0, 0.0, 0.4]
    others = [j for j in range(N_JOINTS) if j != head]
    vo, vw, vj = votes.merged_votes([(leaves, a, [head]), (leaves, b, others)], n_leaves=1)
    got = {int(j): vo[0, k].astype(float) for k, j in enumerate(vj[0]) if j >= 0}
    np.testing.assert_allclose(got[head], [0.1, 0.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(got[knee], [0.0, 0.0, 0.4], atol=1e-3)
    with pytest.raises(ValueError, match="exactly once"):
        votes.merged_votes([(leaves, a, [head]), (leaves, b, list(range(N_JOINTS)))], n_leaves=1)


def test_cli_build_views_and_its_errors(tmp_path, capsys):
    from forest import cli

    src = testdata.toy_dataset(tmp_path / "src", images=3, seed=1, shard_size=3)
    assert cli.main(["build-views", "--data", str(src), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert "forest build-views: 3 images read" in capsys.readouterr().out
    assert cli.main(["build-views", "--data", str(src), "--out", str(tmp_path / "c"), "--facing-error-deg", "-1",
                     "--quiet"]) == 2
    assert "facing_error_deg" in capsys.readouterr().err
    assert cli.main(["votes", "--model", "m.onnx", "--data", str(src), "--out", str(tmp_path / "v.onnx"),
                     "--data-joint", "head"]) == 2
    assert "given without joint_data" in capsys.readouterr().err
    assert cli.main(["votes", "--model", "m.onnx", "--data", str(src), "--out", str(tmp_path / "v.onnx"),
                     "--joint-data", str(src), "--data-joint", "nose"]) == 2
    assert "'nose' not joint names" in capsys.readouterr().err
