"""The scorer of ``runtime eval`` on hand-made predictions with known errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depthskel.camera import KINECT_V1, world_from_camera_look_at
from depthskel.joints import JOINT_IDS, JOINT_NAMES, N_JOINTS
from depthskel.rig import CameraSpec, Rig, write_rig
from depthskel.skeletons import Frame, Person, write_skeletons
from runtime.evaluation import report, scoring

# A standing person facing +x in its own frame (forward, left, up), metres; left is +y.
BODY_FRAME_JOINTS = np.array(
    [
        (0.00, 0.00, 1.65),  # head
        (0.00, 0.00, 1.45),  # neck
        (0.00, 0.00, 1.20),  # torso: midpoint of neck and hip centre
        (0.00, 0.18, 1.42),  # shoulder_left
        (0.00, -0.18, 1.42),  # shoulder_right
        (0.02, 0.22, 1.15),  # elbow_left
        (0.02, -0.22, 1.15),
        (0.08, 0.22, 0.90),  # wrist_left
        (0.08, -0.22, 0.90),
        (0.00, 0.10, 0.95),  # hip_left
        (0.00, -0.10, 0.95),
        (0.03, 0.10, 0.50),  # knee_left
        (0.03, -0.10, 0.50),
        (0.00, 0.10, 0.08),  # ankle_left
        (0.00, -0.10, 0.08),
    ]
)

CAMERA_POSITION = np.array([3.0, 0.0, 2.5])


def skeleton(x: float, y: float, heading_deg: float) -> np.ndarray:
    """(15, 3) world joints of the standing person at (x, y) facing heading_deg (0 = +x)."""
    h = np.radians(heading_deg)
    rot = np.array([[np.cos(h), -np.sin(h), 0], [np.sin(h), np.cos(h), 0], [0, 0, 1]])
    return BODY_FRAME_JOINTS @ rot.T + np.array([x, y, 0.0])


def facing_camera(x: float, y: float, yaw_deg: float = 0.0) -> np.ndarray:
    """Skeleton at (x, y) whose yaw relative to the camera is ``yaw_deg``."""
    to_cam = np.degrees(np.arctan2(CAMERA_POSITION[1] - y, CAMERA_POSITION[0] - x))
    return skeleton(x, y, to_cam - yaw_deg)


@pytest.fixture
def rig() -> Rig:
    pose = world_from_camera_look_at(CAMERA_POSITION, np.array([0.0, 0.0, 1.0]))
    return Rig(cameras=(CameraSpec("cam0", KINECT_V1, pose),), fps=30.0)


def gt_track(n_frames: int, people: dict[int, tuple[float, float, float]], speed=(0.02, 0.0)) -> list[Frame]:
    """Ground truth: each person (id -> x, y, yaw) drifting at ``speed`` metres per frame."""
    frames = []
    for t in range(n_frames):
        persons = [
            Person(pid, facing_camera(x + speed[0] * t, y + speed[1] * t, yaw)) for pid, (x, y, yaw) in people.items()
        ]
        frames.append(Frame(t, t / 30.0, persons))
    return frames


def offset(frames: list[Frame], delta, ids: dict[int, int] | None = None) -> list[Frame]:
    """Predictions: the ground truth shifted by ``delta`` (metres), ids remapped."""
    return [
        Frame(
            f.frame,
            f.time,
            [Person((ids or {}).get(p.id, p.id + 100), p.joints + np.asarray(delta)) for p in f.persons],
        )
        for f in frames
    ]


def test_constant_5cm_offset_scores_50mm(rig):
    gt = gt_track(10, {1: (0.0, 0.0, 0.0)})
    s = scoring.score(offset(gt, (0.03, 0.0, 0.04)), gt, rig, fps=25.0)
    assert s["overall_error_mm"] == pytest.approx(50.0, abs=1e-6)
    for name in JOINT_NAMES:
        assert s["joint_error_mm"][name] == pytest.approx(50.0, abs=1e-6)
    assert all(v == pytest.approx(50.0) for v in s["group_error_mm"].values())
    assert s["map_0.1"] == 1.0
    assert (s["missed"], s["spurious"], s["id_switches"]) == (0, 0, 0)
    assert s["matched"] == 10 and s["fps"] == 25.0
    assert s["missing_joint_fraction"] == 0.0
    assert all(f["error_mm"] == pytest.approx(50.0) for f in s["per_frame"])


def test_map_counts_joints_within_10cm(rig):
    gt = gt_track(4, {1: (0.0, 0.0, 0.0)})
    pred = offset(gt, (0.0, 0.0, 0.0))
    for f in pred:  # head 12 cm off, wrists 8 cm off, the rest exact
        f.persons[0].joints[JOINT_IDS["head"]] += (0.0, 0.0, 0.12)
        f.persons[0].joints[[JOINT_IDS["wrist_left"], JOINT_IDS["wrist_right"]]] += (0.08, 0.0, 0.0)
    s = scoring.score(pred, gt, rig)
    assert s["map_0.1"] == pytest.approx(14 / 15)
    assert s["group_error_mm"]["head"] == pytest.approx(120.0)
    assert s["group_error_mm"]["wrist"] == pytest.approx(80.0)
    assert s["overall_error_mm"] == pytest.approx((120.0 + 160.0) / 15)


def test_missing_person_counts_as_missed(rig):
    gt = gt_track(6, {1: (0.0, -0.8, 0.0), 2: (0.0, 0.8, 0.0)})
    pred = [Frame(f.frame, f.time, [p for p in offset([f], (0, 0, 0))[0].persons if p.id == 101]) for f in gt]
    s = scoring.score(pred, gt, rig)
    assert s["missed"] == 6 and s["missed_fraction"] == pytest.approx(0.5)
    assert s["matched"] == 6 and s["spurious"] == 0
    assert s["overall_error_mm"] == pytest.approx(0.0)
    assert all(f["missed"] == 1 for f in s["per_frame"])


def test_no_prediction_frame_means_everyone_missed(rig):
    gt = gt_track(5, {1: (0.0, 0.0, 0.0)})
    pred = offset(gt, (0.0, 0.0, 0.0))[:3]
    s = scoring.score(pred, gt, rig)
    assert s["missed"] == 2 and s["matched"] == 3


def test_extra_person_counts_as_spurious(rig):
    gt = gt_track(5, {1: (0.0, 0.0, 0.0)})
    pred = offset(gt, (0.0, 0.0, 0.0))
    for f in pred:
        f.persons.append(Person(7, facing_camera(-1.5, 1.5)))
    s = scoring.score(pred, gt, rig)
    assert s["spurious"] == 5 and s["missed"] == 0
    assert s["overall_error_mm"] == pytest.approx(0.0)


def test_prediction_outside_gate_is_missed_and_spurious(rig):
    gt = gt_track(3, {1: (0.0, 0.0, 0.0)})
    s = scoring.score(offset(gt, (0.6, 0.0, 0.0)), gt, rig)
    assert (s["matched"], s["missed"], s["spurious"]) == (0, 3, 3)
    assert s["overall_error_mm"] is None
    s = scoring.score(offset(gt, (0.4, 0.0, 0.0)), gt, rig)
    assert s["matched"] == 3 and s["overall_error_mm"] == pytest.approx(400.0)


def test_assignment_is_optimal_not_greedy(rig):
    # Two people 0.5 m apart; predictions shifted 0.3 m towards +y: greedy nearest-first would pair
    # the first prediction with the second person (0.2 m) and leave the other beyond the gate.
    gt = gt_track(1, {1: (0.0, 0.0, 0.0), 2: (0.0, 0.5, 0.0)}, speed=(0, 0))
    s = scoring.score(offset(gt, (0.0, 0.3, 0.0)), gt, rig)
    assert s["matched"] == 2 and s["overall_error_mm"] == pytest.approx(300.0)


def test_swapped_identity_counts_as_switch(rig):
    gt = gt_track(10, {1: (0.0, -0.8, 0.0), 2: (0.0, 0.8, 0.0)})
    pred = offset(gt, (0.0, 0.0, 0.0), ids={1: 11, 2: 12})
    for f in pred[5:]:  # the tracker swaps the two ids from frame 5 on
        for p in f.persons:
            p.id = {11: 12, 12: 11}[p.id]
    s = scoring.score(pred, gt, rig)
    assert s["id_switches"] == 2  # each ground-truth person changes its predicted id once
    assert s["overall_error_mm"] == pytest.approx(0.0)

    pred = offset(gt, (0.0, 0.0, 0.0), ids={1: 11, 2: 12})
    pred[7].persons[0].id = 99  # person 1 gets a new id for one frame: switch to 99 and back
    assert scoring.score(pred, gt, rig)["id_switches"] == 2


def test_switch_after_a_gap(rig):
    gt = gt_track(6, {1: (0.0, 0.0, 0.0)})
    pred = offset(gt, (0.0, 0.0, 0.0), ids={1: 5})
    pred[2].persons = []  # lost for a frame, then found under a new id
    for f in pred[3:]:
        f.persons[0].id = 6
    s = scoring.score(pred, gt, rig)
    assert s["id_switches"] == 1 and s["missed"] == 1


def test_null_joints_are_missing_and_excluded(rig):
    gt = gt_track(8, {1: (0.0, 0.0, 0.0)})
    pred = offset(gt, (0.05, 0.0, 0.0))
    null = [JOINT_IDS["wrist_left"], JOINT_IDS["wrist_right"], JOINT_IDS["ankle_left"]]
    for f in pred:
        f.persons[0].joints[null] = np.nan
    s = scoring.score(pred, gt, rig)
    assert s["missing_joint_fraction"] == pytest.approx(3 / 15)
    assert s["missing_joints"] == 3 * 8 and s["estimated_joints"] == 12 * 8
    assert s["overall_error_mm"] == pytest.approx(50.0)  # the null joints do not pull it up or down
    assert s["group_error_mm"]["wrist"] is None
    assert s["joint_error_mm"]["ankle_left"] is None and s["joint_error_mm"]["ankle_right"] == pytest.approx(50.0)
    assert s["group_error_mm"]["ankle"] == pytest.approx(50.0)
    assert s["map_0.1"] == 1.0 and s["map_0.1_all"] == pytest.approx(12 / 15)


def test_all_null_prediction_is_spurious(rig):
    gt = gt_track(2, {1: (0.0, 0.0, 0.0)})
    pred = [Frame(f.frame, f.time, [Person(1, np.full((N_JOINTS, 3), np.nan))]) for f in gt]
    s = scoring.score(pred, gt, rig)
    assert (s["matched"], s["missed"], s["spurious"]) == (0, 2, 2)


@pytest.mark.parametrize("heading", [0.0, 37.0, -120.0, 180.0])
def test_relative_yaw_from_skeleton(heading):
    # Camera far along +x: the direction to it is 0 degrees, so yaw = -heading.
    cam = np.array([100.0, 0.0, 2.5])
    yaw = scoring.relative_yaw_deg(skeleton(0.0, 0.0, heading), cam)
    expected = (-heading + 180.0) % 360.0 - 180.0
    assert yaw == pytest.approx(180.0 if expected == -180.0 else expected, abs=0.2)


def test_relative_yaw_falls_back_to_hips():
    joints = skeleton(0.0, 0.0, 60.0)
    joints[JOINT_IDS["shoulder_left"]] = np.nan
    assert scoring.relative_yaw_deg(joints, np.array([100.0, 0.0, 2.5])) == pytest.approx(-60.0, abs=0.2)


def test_errors_binned_by_yaw(rig):
    gt = []
    for t, yaw in enumerate([10.0, -20.0, 45.0, 75.0, -80.0, 135.0, 170.0, -179.0]):
        gt.append(Frame(t, t / 30.0, [Person(1, facing_camera(0.0, 0.0, yaw))]))
    pred = offset(gt, (0.0, 0.0, 0.02))
    for f, extra in zip(pred, [0.0, 0.0, 0.02, 0.04, 0.04, 0.06, 0.06, 0.06], strict=True):
        f.persons[0].joints += (0.0, 0.0, extra)
    s = scoring.score(pred, gt, rig)
    by = s["by_yaw"]
    assert list(by) == ["0-30", "30-60", "60-90", "90-180"]
    assert [by[b]["gt_persons"] for b in by] == [2, 1, 2, 3]
    assert [by[b]["overall_error_mm"] for b in by] == pytest.approx([20.0, 40.0, 60.0, 80.0])
    assert s["overall_error_mm"] == pytest.approx((2 * 20 + 40 + 2 * 60 + 3 * 80) / 8)


def test_score_files_and_reports(tmp_path, rig):
    rec = tmp_path / "rec"
    write_rig(rec, rig)
    gt = gt_track(12, {1: (0.0, -0.6, 0.0), 2: (0.5, 0.7, 80.0)})
    write_skeletons(rec / "gt.jsonl", gt)
    write_skeletons(tmp_path / "a.jsonl", offset(gt, (0.0, 0.05, 0.0)))
    pred_b = offset(gt, (0.0, 0.0, 0.1))
    for f in pred_b:
        f.persons = f.persons[:1]
    write_skeletons(tmp_path / "b.jsonl", pred_b)
    a = scoring.score_files(tmp_path / "a.jsonl", rec, fps=30.0)
    b = scoring.score_files(tmp_path / "b.jsonl", rec, fps=12.5)
    assert a["overall_error_mm"] == pytest.approx(50.0, abs=0.05)  # files round to 10 micrometres
    assert b["overall_error_mm"] == pytest.approx(100.0, abs=0.05) and b["missed"] == 12
    assert a["by_yaw"]["60-90"]["gt_persons"] == 12

    md = report.write_report({"method-a": a, "method-b": b}, tmp_path / "report", {"recording": "rec"})
    text = md.read_text()
    assert "| method | head | neck | shoulder | elbow | wrist | hip | knee | ankle | torso | overall" in text
    assert "| method-a | 50.0 | 50.0 |" in text
    assert "12 (50.0%)" in text
    assert "### |yaw| 60-90 degrees" in text
    data = json.loads((tmp_path / "report" / "report.json").read_text())
    assert data["methods"]["method-b"]["fps"] == 12.5 and data["meta"]["recording"] == "rec"
    for png in ("joint_error.png", "error_vs_yaw.png", "error_over_time.png"):
        assert (tmp_path / "report" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    summary = report.write_summary(
        {"rec": tmp_path / "report", "again": {"method-a": a}}, tmp_path / "eval", {"model": "models/forest.onnx"}
    )
    stext = summary.read_text()
    assert "git_commit" in stext and "models/forest.onnx" in stext
    sdata = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert sdata["pooled"]["method-a"]["recordings"] == 2
    assert sdata["pooled"]["method-b"]["missed"] == 12
    assert sdata["pooled"]["method-a"]["overall_error_mm"] == pytest.approx(50.0, abs=0.05)


def test_score_files_needs_ground_truth(tmp_path, rig):
    write_rig(tmp_path, rig)
    with pytest.raises(Exception, match="gt.jsonl"):
        scoring.score_files(tmp_path / "p.jsonl", tmp_path)


def test_bad_yaw_bins_rejected():
    from depthskel.config import from_dict
    from depthskel.errors import ConfigError

    with pytest.raises(ConfigError, match="yaw_bin_edges_deg"):
        from_dict(scoring.ScoreConfig, {"yaw_bin_edges_deg": [0.0, 90.0, 60.0, 180.0]}, "x.toml")


def test_facing_backwards_is_counted_beyond_90_degrees(rig):
    gt = gt_track(10, {1: (0.0, 0.0, 20.0)})
    # frames 0-2 turned 170 degrees (facing backwards), 3-5 turned 80 (side-on, not backwards), the rest right
    turns = [170.0] * 3 + [80.0] * 3 + [0.0] * 4
    pred = []
    for f, turn in zip(gt, turns, strict=True):
        (g,) = f.persons
        pred.append(Frame(f.frame, f.time, [Person(7, facing_camera(0.0, 0.0, 20.0 + turn))]))
    s = scoring.score(pred, gt, rig)
    assert s["facing_off_fraction"] == pytest.approx(0.3)
    assert s["matched"] == 10
    # unknown fronts (no shoulder and no hip line) are left out, not counted right: frames 6-9 only a torso
    blind = []
    for f, p in zip(gt, pred, strict=True):
        joints = p.persons[0].joints.copy()
        if f.frame >= 6:
            torso = joints[JOINT_IDS["torso"]].copy()
            joints[:] = np.nan
            joints[JOINT_IDS["torso"]] = torso
        blind.append(Frame(f.frame, f.time, [Person(7, joints)]))
    s = scoring.score(blind, gt, rig)
    assert s["matched"] == 10
    assert s["facing_off_fraction"] == pytest.approx(3 / 6)


def test_error_axis_turns_log_when_one_method_is_metres_off_and_stays_linear_otherwise():
    from runtime.evaluation.report import LOG_SCALE_RANGE, _error_axis, _figure

    assert LOG_SCALE_RANGE == 10.0
    # single-raw's 2.9 m beside multi-fused's 20 mm: 145 times; a missing value and a zero are ignored
    ax = _figure(4, 3).add_subplot(1, 1, 1)
    _error_axis(ax, [20.2, None, 0.0, 2855.7], "error (mm)")
    assert ax.get_yscale() == "log" and ax.get_ylabel() == "error (mm), log scale"
    # 20-150 mm: 7.5 times, linear
    ax = _figure(4, 3).add_subplot(1, 1, 1)
    _error_axis(ax, [20.2, 150.0, None], "error (mm)")
    assert ax.get_yscale() == "linear" and ax.get_ylabel() == "error (mm)"
