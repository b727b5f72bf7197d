"""``synth generate`` / ``preview`` / ``demo`` with the real procedural body:
label coverage and correctness, determinism across workers and backends,
resume, bad input; and the viewpoint sampler."""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import json
import math
from pathlib import Path

import numpy as np
import pytest

from depthskel import config as cfglib
from depthskel.camera import Intrinsics, invert_rigid, points_from_depth, project, transform_points
from depthskel.dataset import FORMAT, SHARD_ARRAYS, Dataset
from depthskel.errors import ConfigError, DataError
from depthskel.joints import JOINT_IDS
from depthskel.parts import N_PARTS, PALETTE, PART_IDS, colorize
from synth import cli, generate, preview
from synth.views import ViewsConfig, sample_view, view_metadata, wrap_deg

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "synth" / "tiny.toml"
DEFAULT = ROOT / "configs" / "synth" / "default.toml"

# Limb parts and the joint each must be nearest to (own left/right).
SIDE_CHECKS = {
    "hand_left": ("wrist_left", "wrist_right"),
    "hand_right": ("wrist_right", "wrist_left"),
    "foot_left": ("ankle_left", "ankle_right"),
    "foot_right": ("ankle_right", "ankle_left"),
    "elbow_left": ("elbow_left", "elbow_right"),
    "elbow_right": ("elbow_right", "elbow_left"),
    "knee_left": ("knee_left", "knee_right"),
    "knee_right": ("knee_right", "knee_left"),
    "shoulder_left": ("shoulder_left", "shoulder_right"),
    "shoulder_right": ("shoulder_right", "shoulder_left"),
}


def tiny_config(**overrides) -> generate.SynthConfig:
    return cfglib.load(generate.SynthConfig, TINY, overrides)


def shard_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("shard-*.npz"))}


@pytest.fixture(scope="module")
def clean_set(tmp_path_factory):
    """24 noise-free images at 160x120 (6 bodies), sampler poses only (mocap poses: tests/test_mocap_poses.py)."""
    out = tmp_path_factory.mktemp("clean")
    cfg = tiny_config(**{"noise.model": "none", "output.shard_size": 12, "poses.pose_set_fraction": 0.0})
    generate.main(cfg, out, images=24, seed=11, workers=1)
    return out


@pytest.fixture(scope="module")
def reference_set(tmp_path_factory):
    """8 noisy images in 2 shards, one worker: the bytes every other run must match."""
    out = tmp_path_factory.mktemp("ref")
    generate.main(tiny_config(), out, images=8, seed=5, workers=1)
    return out


def test_dataset_layout_and_manifest(clean_set):
    manifest = json.loads((clean_set / "manifest.json").read_text())
    assert manifest["format"] == FORMAT
    assert manifest["image_shape"] == [120, 160] and manifest["depth_scale"] == 0.001
    assert manifest["seed"] == 11 and manifest["images"] == 24 and manifest["shard_size"] == 12
    assert [e["name"] for e in manifest["shards"]] == ["shard-00000.npz", "shard-00001.npz"]
    assert manifest["label_table"][1] == "head" and len(manifest["label_table"]) == 25
    assert manifest["config"]["noise"]["model"] == "none"
    assert cfglib.load(generate.SynthConfig, clean_set / "config.toml") == tiny_config(
        **{"noise.model": "none", "output.shard_size": 12, "poses.pose_set_fraction": 0.0}
    )
    ds = Dataset(clean_set)
    assert ds.n_images == 24
    for _, arrays in ds.iter_shards():
        assert list(arrays) == list(SHARD_ARRAYS)
        meta = json.loads(str(arrays["meta_json"][0]))
        assert meta["noise"] == "none" and "shape" in meta and meta["pose_kind"]


def test_every_part_appears_and_labels_match_depth(clean_set):
    seen = set()
    for _, arrays in Dataset(clean_set).iter_shards():
        depth, labels = arrays["depth"], arrays["labels"]
        # No floor or background in generate: a label exactly where depth.
        np.testing.assert_array_equal(labels > 0, depth > 0)
        assert labels.max() <= N_PARTS
        seen |= set(np.unique(labels).tolist())
        assert np.all((labels > 0).sum(axis=(1, 2)) >= generate.MIN_PERSON_PIXELS)
    assert seen == set(range(N_PARTS + 1))


def test_left_right_parts_on_the_body_own_side(clean_set):
    near_3d = {name: [0, 0] for name in SIDE_CHECKS}
    near_2d = {name: [0, 0] for name in SIDE_CHECKS}
    for _, arrays in Dataset(clean_set).iter_shards():
        for i in range(arrays["depth"].shape[0]):
            fx, fy, cx, cy = arrays["intrinsics"][i]
            intr = Intrinsics(160, 120, fx, fy, cx, cy)
            world_from_camera = arrays["world_from_camera"][i]
            joints = arrays["joints_world"][i].astype(np.float64)
            depth = arrays["depth"][i] * 0.001
            points, pixels = points_from_depth(depth, intr)
            world = transform_points(world_from_camera, points)
            labels = arrays["labels"][i][pixels[:, 0], pixels[:, 1]]
            uv = project(transform_points(invert_rigid(world_from_camera), joints), intr)
            for name, (own, other) in SIDE_CHECKS.items():
                sel = labels == PART_IDS[name]
                if not sel.any():
                    continue
                j_own, j_other = JOINT_IDS[own], JOINT_IDS[other]
                d_own = np.linalg.norm(world[sel] - joints[j_own], axis=1)
                d_other = np.linalg.norm(world[sel] - joints[j_other], axis=1)
                near_3d[name][0] += int(np.sum(d_own < d_other))
                near_3d[name][1] += int(sel.sum())
                px = pixels[sel][:, ::-1].astype(np.float64)  # (u, v)
                e_own = np.linalg.norm(px - uv[j_own], axis=1)
                e_other = np.linalg.norm(px - uv[j_other], axis=1)
                near_2d[name][0] += int(np.sum(e_own < e_other))
                near_2d[name][1] += int(sel.sum())
    for name in SIDE_CHECKS:
        hits, total = near_3d[name]
        assert total > 0, name
        assert hits / total > 0.97, (name, hits, total)
        hits, total = near_2d[name]
        # In the image, crossed limbs and side views blur the picture a little.
        assert hits / total > 0.8, (name, hits, total)


def test_view_metadata_matches_poses(clean_set):
    for _, arrays in Dataset(clean_set).iter_shards():
        for i in range(arrays["depth"].shape[0]):
            wfc = arrays["world_from_camera"][i]
            assert arrays["camera_height_m"][i] == pytest.approx(wfc[2, 3], abs=1e-5)
            pitch = math.degrees(math.asin(-wfc[2, 2]))
            assert arrays["pitch_deg"][i] == pytest.approx(pitch, abs=1e-3)
            assert -180 < arrays["yaw_deg"][i] <= 180
            assert 0.5 <= arrays["distance_m"][i] <= 5.5


def test_same_bytes_with_two_workers_and_after_resume(reference_set, tmp_path):
    ref = shard_bytes(reference_set)
    assert len(ref) == 2
    two = tmp_path / "two"
    generate.main(tiny_config(), two, images=8, seed=5, workers=2, backend="loky")
    assert shard_bytes(two) == ref
    # Simulated crash: one shard lost, a temporary file left behind.
    (two / "shard-00001.npz").unlink()
    (two / ".shard-00001.npz.abc123.tmp").write_bytes(b"partial")
    before = (two / "shard-00000.npz").stat().st_mtime_ns
    generate.main(tiny_config(), two, images=8, seed=5, workers=1)
    assert shard_bytes(two) == ref
    assert (two / "shard-00000.npz").stat().st_mtime_ns == before  # finished shard not redone
    assert not list(two.glob(".*.tmp"))
    # A corrupt shard under its final name is detected (sha256) and redone.
    (two / "shard-00000.npz").write_bytes(b"corrupt")
    generate.main(tiny_config(), two, images=8, seed=5, workers=1)
    assert shard_bytes(two) == ref
    manifest = json.loads((two / "manifest.json").read_text())
    assert manifest["complete"] and [e["images"] for e in manifest["shards"]] == [4, 4]


def test_killed_run_resumes_to_the_same_shards(reference_set, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "synth.cli",
        "generate",
        "--config",
        str(TINY),
        "--out",
        str(out),
        "--images",
        "16",
        "--seed",
        "5",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not (out / "shard-00000.npz").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert (out / "shard-00000.npz").exists()
    # Whatever was on disk at the kill is either complete under its final name or a temporary.
    for p in out.iterdir():
        assert p.name in ("manifest.json", "config.toml") or p.name.startswith("shard-") or p.name.endswith(".tmp")
    json.loads((out / "manifest.json").read_text())
    generate.main(tiny_config(), out, images=16, seed=5, workers=1)
    got = shard_bytes(out)
    assert len(got) == 4 and not list(out.glob(".*.tmp"))
    ref = shard_bytes(reference_set)
    assert {k: got[k] for k in ref} == ref
    assert Dataset(out).n_images == 16


def test_shard_content_depends_only_on_config_seed_and_index(reference_set, tmp_path):
    # A larger dataset with the same config and seed starts with the same shards.
    more = tmp_path / "more"
    generate.main(tiny_config(), more, images=12, seed=5, workers=2, backend="threading")
    got = shard_bytes(more)
    assert {k: got[k] for k in shard_bytes(reference_set)} == shard_bytes(reference_set)
    other = tmp_path / "other"
    generate.main(tiny_config(), other, images=4, seed=6, workers=1)
    assert shard_bytes(other)["shard-00000.npz"] != shard_bytes(reference_set)["shard-00000.npz"]


def test_dask_backend_matches_local(reference_set, tmp_path, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")

    def not_here(*args, **kwargs):
        raise AssertionError("a dask shard was rendered in the client process")

    # Only this (client) process is patched: the cluster's worker process
    # imports synth.generate afresh and must do the rendering.
    monkeypatch.setattr(generate, "render_shard", not_here)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        generate.main(
            tiny_config(), out, images=8, seed=5, workers=2, backend="dask", scheduler=cluster.scheduler_address
        )
    assert shard_bytes(out) == shard_bytes(reference_set)


def test_refuses_to_resume_with_another_config_or_seed(reference_set, tmp_path):
    out = tmp_path / "copy"
    out.mkdir()
    for p in reference_set.iterdir():
        (out / p.name).write_bytes(p.read_bytes())
    before = shard_bytes(out)
    with pytest.raises(ConfigError, match="views.frontal_fraction"):
        generate.main(tiny_config(**{"views.frontal_fraction": 0.9}), out, images=8, seed=5)
    with pytest.raises(ConfigError, match="seed"):
        generate.main(tiny_config(), out, images=8, seed=6)
    assert shard_bytes(out) == before
    generate.main(tiny_config(**{"views.frontal_fraction": 0.9}), out, images=4, seed=5, overwrite=True)
    assert list(shard_bytes(out)) == ["shard-00000.npz"]


def test_bad_config_and_output_errors(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[views]\nfrontal_fraktion = 0.5\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*views\.frontal_fraktion"):
        generate.main(bad, tmp_path / "x", images=2, seed=0)
    bad.write_text("[views]\ndistance_m = [1.0, 50.0]\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*views\.distance_m"):
        generate.main(bad, tmp_path / "x", images=2, seed=0)
    bad.write_text("[poses]\nkinds = ['stand', 'moonwalk']\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*poses\.kinds.*moonwalk"):
        generate.main(bad, tmp_path / "x", images=2, seed=0)
    bad.write_text("[camera\nwidth = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        generate.main(bad, tmp_path / "x", images=2, seed=0)
    with pytest.raises(ConfigError, match="not found"):
        generate.main(tmp_path / "missing.toml", tmp_path / "x", images=2, seed=0)
    assert not (tmp_path / "x").exists()  # nothing written on bad input
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(DataError, match="not writable"):
        generate.main(tiny_config(), blocker / "sub", images=2, seed=0)
    with pytest.raises(ConfigError, match="images"):
        generate.main(tiny_config(), tmp_path / "y", images=0, seed=0)
    with pytest.raises(ConfigError, match="seed"):
        generate.main(tiny_config(), tmp_path / "y", images=2, seed=generate.TRAINING_SEED_LIMIT)
    # The command line turns these into a message and exit code 2.
    bad.write_text("[noise]\nmodel = 'kinect_v9'\n")
    code = cli.main(["generate", "--config", str(bad), "--out", str(tmp_path / "z"), "--images", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "noise.model" in err and "bad.toml" in err


def test_preview_and_cli(reference_set, tmp_path, capsys):
    import cv2

    sheet = tmp_path / "sheet.png"
    assert cli.main(["preview", str(reference_set), "--out", str(sheet), "--n", "6"]) == 0
    image = cv2.imread(str(sheet))
    assert image is not None and image.shape[1] == 4 * (2 * round(160 * preview.PANEL_HEIGHT / 120)) + 5 * preview.GAP
    # Each tile shows that image's depth and labels: the panels are the dataset's
    # images, coloured and scaled by nearest neighbour, at the tile's place in the grid.
    rgb = image[:, :, ::-1]
    ds = Dataset(reference_set)
    shown = [(a["depth"][i], a["labels"][i]) for _, a in ds.iter_shards() for i in range(len(a["depth"]))][:6]
    pw, ph = round(160 * preview.PANEL_HEIGHT / 120), preview.PANEL_HEIGHT
    th = ph + preview.TEXT_HEIGHT
    for k, (units, labels) in enumerate(shown):
        r, c = divmod(k, preview.COLUMNS)
        y, x = preview.GAP + r * (th + preview.GAP), preview.GAP + c * (2 * pw + preview.GAP)
        want_depth = cv2.resize(
            preview.depth_colormap(units * ds.depth_scale), (pw, ph), interpolation=cv2.INTER_NEAREST
        )
        want_labels = cv2.resize(colorize(labels), (pw, ph), interpolation=cv2.INTER_NEAREST)
        assert np.array_equal(rgb[y : y + ph, x : x + pw], want_depth), k
        assert np.array_equal(rgb[y : y + ph, x + pw : x + 2 * pw], want_labels), k
        assert (labels > 0).sum() > 100  # a person is in every tile, so the check is not of empty panels
    # the seventh and eighth places of the second row are empty, and the legend shows every part colour
    y = preview.GAP + th + preview.GAP
    assert np.all(rgb[y : y + th, preview.GAP + 2 * (2 * pw + preview.GAP) :] == preview.SHEET_BACKGROUND)
    legend = rgb[2 * th + 3 * preview.GAP :].reshape(-1, 3)
    assert all(np.any(np.all(legend == PALETTE[part], axis=1)) for part in range(1, 25))
    assert "preview" in capsys.readouterr().out
    assert cli.main(["preview", str(tmp_path / "nothing"), "--out", str(sheet)]) == 2


def test_bvh_poses_and_bad_bvh(tmp_path, capsys):
    data = ROOT / "tests" / "data"
    out = tmp_path / "bvh"
    generate.main(tiny_config(**{"poses.bvh_fraction": 1.0}), out, images=4, seed=2, bvh=data)
    (_, arrays), = Dataset(out).iter_shards()
    sources = [json.loads(str(m))["pose_source"] for m in arrays["meta_json"]]
    assert all(s.startswith("bvh:") and s.split(":")[1].split("#")[0].endswith(".bvh") for s in sources)
    assert np.all((arrays["labels"] > 0).sum(axis=(1, 2)) >= generate.MIN_PERSON_PIXELS)
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["bvh"]["files"]) == {p.name for p in data.glob("*.bvh")}
    # A malformed file: an error naming the file and line, nothing written.
    bad = tmp_path / "badbvh"
    bad.mkdir()
    (bad / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zero\n")
    with pytest.raises(DataError, match=r"broken\.bvh.*line"):
        generate.main(tiny_config(), tmp_path / "never", images=2, seed=0, bvh=bad)
    assert not (tmp_path / "never").exists()
    code = cli.main(
        ["generate", "--config", str(TINY), "--out", str(tmp_path / "never"), "--images", "2", "--bvh", str(bad)]
    )
    assert code == 2 and "broken.bvh" in capsys.readouterr().err


def test_pose_kinds_from_config(tmp_path):
    out = tmp_path / "crouch"
    generate.main(tiny_config(**{"poses.kinds": ["crouch"], "poses.pose_set_fraction": 0.0}), out, images=2, seed=1)
    (_, arrays), = Dataset(out).iter_shards()
    assert [json.loads(str(m))["pose_kind"] for m in arrays["meta_json"]] == ["crouch", "crouch"]


def test_default_config_file_is_the_defaults():
    assert cfglib.load(generate.SynthConfig, DEFAULT) == generate.SynthConfig()


def test_depth_colormap_fixed_range():
    d = np.array([[0.0, 0.5, 6.0, 9.0]], np.float32)
    rgb = preview.depth_colormap(d)
    assert tuple(rgb[0, 0]) == (0, 0, 0)
    assert not np.array_equal(rgb[0, 1], rgb[0, 2])
    np.testing.assert_array_equal(rgb[0, 2], rgb[0, 3])  # clipped beyond the range


# -- viewpoints ---------------------------------------------------------------


def standing_joints(heading_rad: float = 0.0) -> np.ndarray:
    """Rough joints of a 1.75 m person at the origin (only torso joints matter here)."""
    joints = np.zeros((15, 3))
    joints[:, 2] = 1.0
    joints[JOINT_IDS["neck"]] = [0, 0, 1.45]
    joints[JOINT_IDS["torso"]] = [0, 0, 1.2]
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    left = np.array([-s, c, 0.0])  # the body's left when it faces (c, s)
    joints[JOINT_IDS["hip_left"]] = [0, 0, 0.95] + 0.1 * left
    joints[JOINT_IDS["hip_right"]] = [0, 0, 0.95] - 0.1 * left
    return joints


@pytest.mark.parametrize("heading_deg", [0.0, 120.0, -75.0])
def test_views_ranges_and_frontal_fraction(heading_deg):
    rng = np.random.default_rng(0)
    heading = math.radians(heading_deg)
    joints = standing_joints(heading)
    cfg = ViewsConfig(frontal_fraction=0.5)
    views = [sample_view(joints, heading, cfg, rng) for _ in range(400)]
    yaw = np.array([v.yaw_deg for v in views])
    assert np.all((yaw > -180) & (yaw <= 180))
    assert all(1.0 <= v.distance_m <= 5.0 and 0.5 <= v.camera_height_m <= 3.0 for v in views)
    frontal = np.mean(np.abs(yaw) <= 30)
    # 0.5 frontal by construction + 0.5 * 60/360 of the uniform share.
    assert frontal == pytest.approx(0.5 + 0.5 / 6, abs=0.07)
    for v in views[:20]:
        # The camera looks at the torso: the target projects near the image centre.
        target = joints[JOINT_IDS["torso"]]
        cam = transform_points(invert_rigid(v.world_from_camera), target[None])[0]
        assert cam[2] > 0
        assert abs(math.degrees(math.atan2(cam[0], cam[2]))) < 15
        # Targets lie between the hips (0.95 m) and 0.8 of the way to the neck.
        if v.camera_height_m > 1.45 + 0.2:
            assert v.pitch_deg > 0
        elif v.camera_height_m < 0.95 - 0.2:
            assert v.pitch_deg < 0


def test_yaw_sign_and_zero_when_facing():
    joints = standing_joints(0.0)
    from depthskel.camera import world_from_camera_look_at

    front = world_from_camera_look_at([3.0, 0.0, 1.2], [0.0, 0.0, 1.2])
    left = world_from_camera_look_at([0.0, 3.0, 1.2], [0.0, 0.0, 1.2])  # body faces +x: +y is its left
    behind = world_from_camera_look_at([-3.0, 0.0, 2.2], [0.0, 0.0, 1.2])
    assert view_metadata(front, joints, 0.0)[0] == pytest.approx(0.0)
    assert view_metadata(left, joints, 0.0)[0] == pytest.approx(90.0)
    yaw, pitch, dist, height = view_metadata(behind, joints, 0.0)
    assert yaw == pytest.approx(180.0) and pitch == pytest.approx(math.degrees(math.atan2(1.0, 3.0)))
    assert dist == pytest.approx(3.0) and height == pytest.approx(2.2)
    assert wrap_deg(-180.0) == 180.0 and wrap_deg(190.0) == -170.0
