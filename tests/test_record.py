"""``synth record``: camera network, room, motion scripts, and recordings with ground truth."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from depthskel import config as dconfig
from depthskel.camera import invert_rigid, project, rigidity_error, transform_points
from depthskel.errors import ConfigError
from depthskel.io import read_depth_png
from depthskel.rig import Recording, read_rig
from depthskel.skeletons import read_skeletons
from runtime.evaluation.scoring import relative_yaw_deg
from synth import record, room

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "record"

DEPTH_MARGIN_M = 0.015
"""metres: a projected joint's pixel may be this much farther than the joint (mm rounding, pixel offset)."""

MEDIAN_SURFACE_DEPTH_M = 0.15
"""metres: typical distance from the body surface seen at a joint's pixel to the joint centre
(a limb in front of the body can make single joints much deeper: self-occlusion)."""


def tiny(**overrides) -> record.RecordConfig:
    """A small recording config: 320x240, one person, two cameras, no noise."""
    data = {
        "seed": 5_900_100,
        "seed_range": [5_900_000, 5_900_999],
        "frames": 3,
        "fps": 15.0,
        "write_labels": True,
        "cameras": {"count": 2, "image_scale": 0.5},
        "people": {"count": 1},
        "noise": {"model": "none"},
    }
    for key, value in overrides.items():
        node = data
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return dconfig.from_dict(record.RecordConfig, data, "<test>")


# -- pure parts ---------------------------------------------------------------


def test_suite_configs_load_and_keep_seeds_apart():
    names = {p.stem for p in CONFIGS.glob("*.toml")}
    assert {"frontal", "oblique", "two_person", "cameras_1", "cameras_2", "cameras_3", "cameras_4"} <= names
    for path in CONFIGS.glob("*.toml"):
        cfg = dconfig.load(record.RecordConfig, path)
        assert cfg.seed >= record.RECORDING_SEED_MIN > record.TRAINING_SEED_LIMIT
        assert cfg.seed_range[0] <= cfg.seed <= cfg.seed_range[1]
        if path.stem not in ("tiny", "demo"):  # the evaluation suite's recordings
            assert 60 <= cfg.frames <= 90 and 15 <= cfg.fps <= 30
    series = [dconfig.load(record.RecordConfig, CONFIGS / f"cameras_{n}.toml") for n in (1, 2, 3, 4)]
    assert [c.cameras.count for c in series] == [1, 2, 3, 4]
    assert len({c.seed for c in series}) == 1


def test_training_seeds_are_refused():
    with pytest.raises(ConfigError, match="seed"):
        tiny(seed=999_999)
    with pytest.raises(ConfigError, match="seed_range"):
        tiny(seed=5_901_000)


def test_camera_network_geometry():
    cfg = tiny(**{"cameras.count": 4}).cameras
    slots = record.camera_poses(cfg, np.random.default_rng(3))
    for az, pose in slots:
        assert rigidity_error(pose) < 1e-9
        pos = pose[:3, 3]
        assert cfg.height_m[0] <= pos[2] <= cfg.height_m[1]
        assert cfg.distance_m[0] <= np.hypot(*pos[:2]) <= cfg.distance_m[1]
        forward = pose[:3, 2]
        pitch_down = np.degrees(np.arcsin(-forward[2]))
        assert 10.0 < pitch_down < 45.0  # tilted down at the area
        # The optical axis passes near the area centre (aim offset <= 0.3 m).
        t = -pos[:2] @ forward[:2] / (forward[:2] @ forward[:2])
        assert np.linalg.norm(pos[:2] + t * forward[:2]) < 0.35
        assert np.degrees(np.arctan2(pos[1], pos[0])) == pytest.approx(az, abs=1e-6)
    offsets = [record.wrap_deg(az - slots[0][0]) for az, _ in slots]
    for got, want in zip(offsets, [0.0, 180.0, 90.0, -90.0], strict=True):
        assert abs(record.wrap_deg(got - want)) <= 2 * cfg.azimuth_jitter_deg + 1e-9


def test_camera_series_shares_cameras():
    rigs = [record.make_rigs(tiny(**{"cameras.count": n}), 5_900_100)[0] for n in (1, 2, 3, 4)]
    for k in range(4):
        poses = [r.cameras[k].world_from_camera for r in rigs if len(r.cameras) > k]
        assert all(np.array_equal(poses[0], p) for p in poses)
    assert rigs[3].names == ["cam0", "cam1", "cam2", "cam3"] and rigs[0].reference == "cam0"


@pytest.mark.parametrize("rot_deg, shift_m", [(0.0, 0.0), (2.0, 0.05), (7.5, 0.3)])
def test_calibration_error_has_the_configured_size(rot_deg, shift_m):
    cfg = tiny(**{"cameras.count": 3, "cameras.calibration_rotation_deg": rot_deg,
                  "cameras.calibration_translation_m": shift_m})
    true, written, _ = record.make_rigs(cfg, 5_900_100)
    for a, b in zip(true.cameras, written.cameras, strict=True):
        assert rigidity_error(b.world_from_camera) < 1e-9
        delta = b.world_from_camera[:3, :3] @ a.world_from_camera[:3, :3].T
        assert np.degrees(Rotation.from_matrix(delta).magnitude()) == pytest.approx(rot_deg, abs=1e-6)
        assert np.linalg.norm(b.world_from_camera[:3, 3] - a.world_from_camera[:3, 3]) == pytest.approx(
            shift_m, abs=1e-9
        )


@pytest.mark.parametrize("yaw", [0.0, 30.0, -75.0, 135.0, 180.0])
def test_yaw_helpers_agree_with_the_scorer(yaw):
    cam = np.array([3.0, 0.5, 2.5])
    xy = np.array([0.4, -0.7])
    heading = record.heading_for_yaw(xy, yaw, cam[:2])
    assert record.yaw_to_camera_deg(xy, heading, cam[:2]) == pytest.approx(yaw, abs=1e-9)
    # A skeleton facing `heading` (left shoulder on its left) gets the same yaw from runtime.evaluation.scoring.
    c, s = np.cos(heading), np.sin(heading)
    joints = np.tile(np.r_[xy, 1.2], (15, 1))
    joints[3, :2] += 0.18 * np.array([-s, c])  # shoulder_left
    joints[4, :2] -= 0.18 * np.array([-s, c])  # shoulder_right
    got = relative_yaw_deg(joints, cam)
    assert abs(record.wrap_deg(got - yaw)) < 1e-6


def test_room_has_walls_and_clutter_clear_of_people_and_cameras():
    cfg = tiny().room
    az = [0.0, 180.0, 90.0, 270.0]
    r = room.build_room(cfg, np.random.default_rng(11), camera_azimuths_deg=az)
    assert r.names[:1] == ["floor"] and sum(n.startswith("wall_") for n in r.names) == 4
    assert set(room.CLUTTER_KINDS) <= set(r.names)
    floor = r.meshes[0]
    assert floor.bounds[1, 2] == pytest.approx(0.0)
    for name, mesh in zip(r.names, r.meshes, strict=True):
        if name in room.CLUTTER_KINDS:
            assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # stands on the floor
            assert np.all(np.abs(mesh.bounds[:, :2]) <= r.half_extent + 1e-9)
    tall = {n: m.bounds[1, 2] for n, m in zip(r.names, r.meshes, strict=True) if n in ("coat_stand", "plant", "boxes")}
    assert all(1.4 <= h <= 2.0 for h in tall.values())  # person-sized
    for x, y, radius in r.footprints:
        assert np.hypot(x, y) - radius >= tiny().people.area_radius_m - 0.5
        gap = min(abs(record.wrap_deg(np.degrees(np.arctan2(y, x)) - a)) for a in az)
        assert gap >= cfg.camera_keepout_deg
    two = room.build_room(dconfig.from_dict(room.RoomConfig, {"walls": 2, "clutter": []}), np.random.default_rng(1),
                          reference_azimuth_deg=0.0)
    assert two.names == ["floor", "wall_-x", "wall_+y"] or two.names == ["floor", "wall_-x", "wall_-y"]


def _plan(cfg: record.RecordConfig, seed: int, n_people: int):
    """Motion scripts of n people (planner only: stature fixed, no body built)."""
    true, _, _ = record.make_rigs(cfg, seed)
    r = room.build_room(cfg.room, record.stream_rng(seed, record.STREAM_ROOM), camera_azimuths_deg=[0, 180, 90, 270])
    cam_xy = true.reference_camera.world_from_camera[:2, 3]
    tracks = []
    for k in range(n_people):
        planner = record._Planner(cfg, record.stream_rng(seed, record.STREAM_PEOPLE, k), r, cam_xy, tracks, 1.75, None)
        poses, motions = planner.script(cfg.frames)
        tracks.append(record.Track(k + 1, None, poses, motions))
    return tracks, cam_xy, r


@pytest.mark.parametrize("name", ["frontal", "oblique"])
def test_scripts_keep_the_configured_yaw(name):
    cfg = dconfig.load(record.RecordConfig, CONFIGS / f"{name}.toml")
    lo, hi = cfg.people.yaw_range_deg
    for seed in (cfg.seed_range[0], cfg.seed_range[0] + 1):
        (track,), cam_xy, _ = _plan(cfg, seed, 1)
        assert len(track.poses) == cfg.frames
        yaw = np.abs(record.yaw_to_camera_deg(track.positions, track.headings, cam_xy))
        held = np.array([m in ("still", "arms", "crouch") for m in track.motions])
        walking = np.array([m == "walk" for m in track.motions])
        assert np.all((yaw[held] >= lo - 1e-6) & (yaw[held] <= hi + 1e-6))
        # Walks start with a turn on the spot, then stay within the band (+ drift slack).
        in_band = (yaw >= lo - record.YAW_SLACK_DEG) & (yaw <= hi + record.YAW_SLACK_DEG)
        assert in_band[walking].mean() > 0.6 if walking.any() else True
        assert np.all(np.linalg.norm(track.positions, axis=1) <= cfg.people.area_radius_m + 1e-9)
        assert len(set(track.motions)) >= 2
        steps = np.linalg.norm(np.diff(track.positions, axis=0), axis=1)
        assert steps.max() <= cfg.people.walk_speed_mps[1] / cfg.fps + 1e-9  # no teleporting


def test_two_people_keep_apart_and_clear_of_furniture():
    cfg = dconfig.load(record.RecordConfig, CONFIGS / "two_person.toml")
    tracks, _, r = _plan(cfg, cfg.seed, 2)
    d = np.linalg.norm(tracks[0].positions - tracks[1].positions, axis=1)
    assert d.min() >= cfg.people.min_separation_m
    for t in tracks:
        for x, y, radius in r.footprints:
            assert np.min(np.hypot(t.positions[:, 0] - x, t.positions[:, 1] - y)) >= radius + record.BODY_RADIUS_M
    assert {"walk"} <= set(tracks[0].motions) | set(tracks[1].motions)


# -- recordings (rendered) ----------------------------------------------------


@pytest.fixture(scope="module")
def clean_recording(tmp_path_factory):
    """3 frames, 2 cameras, 320x240, one person, no clutter, no noise, labels written."""
    out = tmp_path_factory.mktemp("rec") / "clean"
    cfg = tiny(**{"room.clutter": []})
    record.main(cfg, out, progress=False)
    return out, cfg


def test_recording_layout_and_ground_truth(clean_recording):
    out, cfg = clean_recording
    rec = Recording(out)
    assert rec.n_frames == cfg.frames and rec.rig.names == ["cam0", "cam1"] and rec.rig.reference == "cam0"
    assert rec.rig.fps == cfg.fps
    assert (rec.rig.cameras[0].intrinsics.width, rec.rig.cameras[0].intrinsics.height) == (320, 240)
    gt = read_skeletons(out / "gt.jsonl")
    assert [f.frame for f in gt] == list(range(cfg.frames))
    assert all(len(f.persons) == 1 and f.persons[0].id == 1 and np.isfinite(f.persons[0].joints).all() for f in gt)
    assert gt[1].time == pytest.approx(1 / cfg.fps, abs=1e-6)
    meta = [json.loads(line) for line in (out / "gt_meta.jsonl").read_text().splitlines()]
    assert [m["frame"] for m in meta] == list(range(cfg.frames))
    # The scorer's skeleton-based yaw agrees with the body's heading (shoulders may twist a little).
    cam = read_rig(out / "rig_true.json").reference_camera.world_from_camera[:3, 3]
    for f, m in zip(gt, meta, strict=True):
        assert abs(record.wrap_deg(relative_yaw_deg(f.persons[0].joints, cam) - m["persons"][0]["yaw_deg"])) < 30.0
    saved = dconfig.load(record.RecordConfig, out / "config.toml")
    assert saved == cfg
    joints = gt[0].persons[0].joints
    assert 1.3 < joints[0, 2] < 2.0 and 0.0 < joints[13, 2] < 0.2  # head up, ankles near the floor


def test_calibration_written_equals_the_one_rendered(clean_recording):
    out, _ = clean_recording
    written = read_rig(out / "rig.json")
    true = read_rig(out / "rig_true.json")
    for a, b in zip(written.cameras, true.cameras, strict=True):
        assert np.allclose(a.world_from_camera, b.world_from_camera, atol=1e-12)


def test_ground_truth_projects_onto_the_person(clean_recording):
    out, cfg = clean_recording
    rec = Recording(out)
    gt = read_skeletons(out / "gt.jsonl")
    below_surface = []
    for cam in rec.rig.cameras:
        intr = cam.intrinsics
        for f in gt:
            depth = rec.depth(cam.name, f.frame)
            labels = cv2.imread(str(record.labels_path(out, cam.name, f.frame)), cv2.IMREAD_UNCHANGED)
            assert labels.shape == depth.shape and labels.dtype == np.uint8
            assert np.array_equal(labels > 0, (labels > 0) & (depth > 0))
            assert (labels == 0).sum() > 0 and (depth[labels == 0] > 0).mean() > 0.5  # the room is there
            pts = transform_points(invert_rigid(cam.world_from_camera), f.persons[0].joints)
            uv = np.rint(project(pts, intr)).astype(int)
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < intr.width) & (uv[:, 1] >= 0) & (uv[:, 1] < intr.height)
            for (u, v), z in zip(uv[inside], pts[inside, 2], strict=True):
                d = depth[v, u]
                assert labels[v, u] > 0, f"{cam.name} frame {f.frame}: joint pixel ({u}, {v}) not on the person"
                assert d <= z + DEPTH_MARGIN_M
                below_surface.append(z - d)
    assert len(below_surface) >= 15  # the person is in view
    assert 0.0 < np.median(below_surface) < MEDIAN_SURFACE_DEPTH_M


def test_resume_rerenders_only_what_is_missing(clean_recording, tmp_path):
    out, cfg = clean_recording
    target = out / "cam1" / "000001.png"
    before = target.read_bytes()
    stamp = (out / "cam0" / "000000.png").stat().st_mtime_ns
    target.unlink()
    record.main(cfg, out, progress=False)
    assert target.read_bytes() == before
    assert (out / "cam0" / "000000.png").stat().st_mtime_ns == stamp  # kept, not re-rendered
    with pytest.raises(ConfigError, match="fps"):
        record.main(tiny(**{"room.clutter": [], "fps": 30.0}), out, progress=False)


def test_calibration_noise_changes_only_rig_json(tmp_path):
    base = tiny(**{"frames": 2, "cameras.image_scale": 0.25, "noise.model": "kinect_v1", "write_labels": False})
    noisy = dconfig.from_dict(record.RecordConfig, {
        **dconfig.to_dict(base), "cameras": {**dconfig.to_dict(base)["cameras"],
                                             "calibration_rotation_deg": 3.0, "calibration_translation_m": 0.1}})
    a = record.main(base, tmp_path / "a", progress=False)
    b = record.main(noisy, tmp_path / "b", progress=False)
    written, true = read_rig(b / "rig.json"), read_rig(b / "rig_true.json")
    for w, t, ta in zip(written.cameras, true.cameras, read_rig(a / "rig.json").cameras, strict=True):
        assert np.array_equal(t.world_from_camera, ta.world_from_camera)
        delta = w.world_from_camera[:3, :3] @ t.world_from_camera[:3, :3].T
        assert np.degrees(Rotation.from_matrix(delta).magnitude()) == pytest.approx(3.0, abs=1e-4)
        assert np.linalg.norm(w.world_from_camera[:3, 3] - t.world_from_camera[:3, 3]) == pytest.approx(0.1, abs=1e-4)
    # Frames are rendered with the true poses: identical with and without calibration error.
    for cam in ("cam0", "cam1"):
        for i in range(2):
            pa, pb = a / cam / f"{i:06d}.png", b / cam / f"{i:06d}.png"
            assert pa.read_bytes() == pb.read_bytes()
            units = read_depth_png(pa)
            assert units.shape == (120, 160) and units.max() > 0
    assert (a / "gt.jsonl").read_text() == (b / "gt.jsonl").read_text()


def test_bvh_clips_drive_a_script():
    data = Path(__file__).resolve().parent / "data"
    cfg = tiny(**{"frames": 90, "people.motions": ["bvh", "still"], "people.motion_weights": [6.0, 1.0],
                  "people.bvh_dir": str(data)})
    from synth.bvh import load_bvh_dir

    clips = load_bvh_dir(data)
    true, _, _ = record.make_rigs(cfg, cfg.seed)
    r = room.build_room(cfg.room, record.stream_rng(cfg.seed, record.STREAM_ROOM))
    planner = record._Planner(cfg, np.random.default_rng(4), r, true.reference_camera.world_from_camera[:2, 3], [],
                              1.75, clips)
    poses, motions = planner.script(cfg.frames)
    assert len(poses) == cfg.frames and "bvh" in motions
    assert all(np.hypot(*p.position_xy) <= cfg.people.area_radius_m + 1e-9 for p in poses)
    # The clips' own joint rotations are played: past the blend-in, every 'bvh' frame
    # is exactly some frame of one clip, and the clip frames advance at the clip's rate.
    frames = [(c, k, clip.pose(k).local_rotations()) for c, clip in enumerate(clips) for k in range(clip.n_frames)]
    blend = int(round(record.BLEND_S * cfg.fps))
    played = []
    for i, (pose, motion) in enumerate(zip(poses, motions, strict=True)):
        if motion != "bvh":
            continue
        R = pose.local_rotations()
        c, k, dist = min(((c, k, np.abs(R - Rk).max()) for c, k, Rk in frames), key=lambda t: t[2])
        if dist < 1e-12:
            played.append((i, c, k))
    n_bvh = motions.count("bvh")
    n_segments = sum(1 for i, m in enumerate(motions) if m == "bvh" and (i == 0 or motions[i - 1] != "bvh"))
    assert len(played) >= n_bvh - n_segments * blend and len(played) >= 5
    for (i0, c0, k0), (i1, c1, k1) in itertools.pairwise(played):
        if i1 == i0 + 1 and c1 == c0 and k1 > k0:  # one segment: the clip moves on by fps_clip / fps
            assert k1 - k0 == pytest.approx(clips[c0].fps / cfg.fps, abs=1)
    assert len({k for _, _, k in played}) > 1  # not one frozen frame
    with pytest.raises(ConfigError, match="bvh_dir"):
        tiny(**{"people.motions": ["bvh"], "people.motion_weights": [1.0]})
