"""``runtime export``: BVH read back by an independent reader (bvhio), and CSV."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from depthskel.config import load
from depthskel.errors import DataError
from depthskel.joints import JOINT_NAMES, N_JOINTS
from depthskel.skeletons import Frame, Person, write_skeletons
from runtime.formats.export import BVH_FROM_WORLD, CM, ExportConfig, kabsch
from runtime.formats.export import main as export_main
from support.mannequin import Mannequin

FPS = 30.0


def _gt_frames():
    """Two people over 6 frames: walking, turning, arms moving (fixed bone lengths, as a real body)."""
    frames = []
    for i in range(6):
        a = Mannequin(x=0.1 * i, y=-0.5, yaw_deg=10.0 + 25.0 * i, arm_abduction_deg=10.0 + 12.0 * i,
                      elbow_flex_deg=5.0 + 15.0 * i)
        b = Mannequin(x=1.0, y=0.8 - 0.05 * i, height=1.62, yaw_deg=-120.0 - 10.0 * i, arm_abduction_deg=60.0 - 8 * i)
        persons = [Person(id=3, joints=a.joints())]
        if i != 2:  # person 7 is not seen in frame 2
            persons.append(Person(id=7, joints=b.joints()))
        frames.append(Frame(frame=i, time=i / FPS, persons=persons))
    return frames


def _bvhio_positions(path, n_frames):
    """(n_frames, 15, 3) joint positions in metres, world frame, as bvhio computes them."""
    import bvhio

    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    out = np.zeros((n_frames, N_JOINTS, 3))
    for f in range(n_frames):
        root.loadPose(f)
        for k, name in enumerate(JOINT_NAMES):
            p = joints[name].PositionWorld
            out[f, k] = BVH_FROM_WORLD.T @ np.array([p.x, p.y, p.z]) / CM
    return out


def test_bvh_round_trip_through_bvhio(tmp_path):
    frames = _gt_frames()
    write_skeletons(tmp_path / "gt.jsonl", frames)
    cfg = load(ExportConfig, None, {"skeletons": str(tmp_path / "gt.jsonl"), "format": "bvh",
                                    "out": str(tmp_path / "walk.bvh")})
    result = export_main(cfg, progress=False)
    assert [p.name for p in result["files"]] == ["walk_id3.bvh", "walk_id7.bvh"]
    text = result["files"][0].read_text()
    assert "Frames: 6" in text
    frame_time = float(text.split("Frame Time:")[1].split()[0])
    assert abs(frame_time - 1 / FPS) < 1e-6  # from the skeletons' times (stored to the microsecond)
    for tid, path in zip((3, 7), result["files"], strict=True):
        pos = _bvhio_positions(path, 6)
        for f in frames:
            person = [p for p in f.persons if p.id == tid]
            if person:
                err = np.linalg.norm(pos[f.frame] - person[0].joints, axis=1).max()
                assert err < 1e-3, (tid, f.frame, err)
    # frame 2 of track 7 is held from frame 1
    pos7 = _bvhio_positions(result["files"][1], 6)
    np.testing.assert_allclose(pos7[2], pos7[1], atol=1e-6)
    assert result["tracks"][7].max_error_m < 1e-5
    # bone lengths are the track's: the 1.62 m person's thigh is shorter
    thigh = JOINT_NAMES.index("knee_left")
    assert result["tracks"][7].offsets[thigh, 1] > result["tracks"][3].offsets[thigh, 1]  # both negative (down)


def test_bvh_of_changing_bone_lengths_reports_the_difference(tmp_path):
    """A tracker's output: the forearm grows by 4 cm in one frame; the BVH keeps one length and says by how much."""
    frames = _gt_frames()[:3]
    j = frames[1].persons[0].joints.copy()
    e, w = JOINT_NAMES.index("elbow_left"), JOINT_NAMES.index("wrist_left")
    d = j[w] - j[e]
    j[w] = j[e] + d * (np.linalg.norm(d) + 0.04) / np.linalg.norm(d)
    frames[1].persons[0] = Person(id=3, joints=j)
    for f in frames:
        f.persons = f.persons[:1]
    write_skeletons(tmp_path / "s.jsonl", frames)
    result = export_main(load(ExportConfig, None, {"skeletons": str(tmp_path / "s.jsonl"), "out":
                                                   str(tmp_path / "o.bvh")}), progress=False)
    # median forearm length is the unchanged one: frame 1's wrist is 4 cm off along the forearm
    assert abs(result["tracks"][3].max_error_m - 0.04) < 1e-4


def test_csv_one_row_per_person_frame(tmp_path):
    frames = _gt_frames()
    frames[0].persons[0].joints[JOINT_NAMES.index("wrist_right")] = np.nan
    write_skeletons(tmp_path / "gt.jsonl", frames)
    export_main(load(ExportConfig, None, {"skeletons": str(tmp_path / "gt.jsonl"), "format": "csv",
                                          "out": str(tmp_path / "s.csv")}), progress=False)
    rows = list(csv.DictReader((tmp_path / "s.csv").open()))
    assert len(rows) == 11  # 6 + 5 person-frames
    assert rows[0]["frame"] == "0" and rows[0]["id"] == "3"
    assert rows[0]["wrist_right_x"] == "" and rows[0]["wrist_right_confidence"] == "0"
    head = frames[5].persons[1].joints[0]
    last = rows[-1]
    assert last["id"] == "7" and abs(float(last["head_z"]) - head[2]) < 1e-5
    assert len(rows[0]) == 3 + 4 * N_JOINTS


def test_kabsch_by_hand():
    rz90 = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    rest = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 2.0]])
    np.testing.assert_allclose(kabsch(rest, rest @ rz90.T), rz90, atol=1e-12)


def test_empty_skeletons_is_an_error(tmp_path):
    write_skeletons(tmp_path / "e.jsonl", [Frame(frame=0, time=0.0, persons=[])])
    with pytest.raises(DataError, match="nothing to export"):
        export_main(load(ExportConfig, None, {"skeletons": str(tmp_path / "e.jsonl"), "out": str(tmp_path / "x.bvh")}),
                    progress=False)
    assert not list(tmp_path.glob("*.bvh"))
