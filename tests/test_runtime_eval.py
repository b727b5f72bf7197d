"""``runtime eval`` / ``eval-suite``, the multi-skeleton baseline and the target checks."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from depthskel.config import load
from depthskel.joints import JOINT_IDS, N_JOINTS
from depthskel.rig import write_frame, write_rig
from depthskel.skeletons import Frame, Person, read_skeletons, write_skeletons
from runtime import cli
from runtime.config import RuntimeConfig
from runtime.evaluation import evaluate
from runtime.evaluation.skeleton_fusion import CameraSkeleton, SkeletonFusionConfig, fuse_frame
from runtime.skeleton import DISPUTED_CONFIDENCE, fuse_joint_estimates, weighted_median
from support.mannequin import Mannequin, Scene, SilhouetteClassifier, render, ring_rig

N_FRAMES = 3
FEET = {"frontalize.birth_facing": "feet"}  # the stand-in classifier cannot tell front from back


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 2-camera VGA recording of one standing mannequin, 3 frames, with gt.jsonl."""
    folder = tmp_path_factory.mktemp("rec")
    rig = ring_rig(2)
    person = Mannequin(0.15, -0.1, 35.0)
    write_rig(folder, rig)
    for cam in rig.cameras:
        depth, _ = render(Scene(people=[person]), cam, noise=True, random_state=3)
        for i in range(N_FRAMES):  # a person standing still: the same image every frame
            write_frame(folder, cam, i, depth)
    write_skeletons(folder / "gt.jsonl",
                    [Frame(i, i / rig.fps, [Person(1, person.joints())]) for i in range(N_FRAMES)])
    return folder


def _config(recording, out, methods) -> evaluate.EvalConfig:
    cfg = load(evaluate.EvalConfig, None, {"recording": str(recording), "out": str(out), "methods": methods})
    cfg.runtime = load(RuntimeConfig, None, FEET)
    return cfg


def test_eval_writes_one_row_per_method(recording, tmp_path):
    wanted = ["single-detect", "multi-skeleton", "multi-fused"]
    result = evaluate.main(_config(recording, tmp_path / "rep", wanted), SilhouetteClassifier(), progress=False)
    data = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert list(data["methods"]) == wanted
    md = (tmp_path / "rep" / "report.md").read_text()
    table = md.split("## Mean 3D joint error")[1].split("##")[0]
    assert [line.split("|")[1].strip() for line in table.splitlines() if line.startswith("| ")][1:] == wanted
    assert "multi-skeleton: per camera" in md  # the report says what the baseline does
    for name in ("joint_error.png", "error_vs_yaw.png", "error_over_time.png", "config.toml"):
        assert (tmp_path / "rep" / name).is_file(), name
    for m in wanted:
        s = result["scores"][m]
        assert s["fps"] > 0 and s["frames"] == N_FRAMES
        assert len(read_skeletons(tmp_path / "rep" / "skeletons" / f"{m}.jsonl")) == N_FRAMES
        # the stand-in classifier is sure of the body: reported from frame 0 (track.sure_birth_confidence),
        # except by single-raw (its whole-image view has no forest gate) and multi-skeleton (its tracks are
        # of skeletons, not views): birth after birth_hits
        late = min(N_FRAMES, RuntimeConfig().track.birth_hits - 1) if m in ("single-raw", "multi-skeleton") else 0
        assert (s["matched"], s["missed"], s["spurious"]) == (N_FRAMES - late, late, 0), m
    # two views of a still mannequin with the stand-in classifier: the fused skeleton is near the truth
    assert result["scores"]["multi-fused"]["overall_error_mm"] < 100.0


def test_pred_of_ground_truth_scores_zero(recording, tmp_path):
    pred = tmp_path / "pred.jsonl"
    shutil.copy(recording / "gt.jsonl", pred)
    rc = cli.main(["eval", "--pred", str(pred), str(recording), "--out", str(tmp_path / "rep"), "--name", "copy"])
    assert rc == 0
    s = json.loads((tmp_path / "rep" / "report.json").read_text())["methods"]["copy"]
    assert s["overall_error_mm"] == 0.0
    assert s["map_0.1"] == 1.0 and s["missed"] == 0 and s["spurious"] == 0 and s["id_switches"] == 0


def _skeleton(offset) -> np.ndarray:
    """A hand-made skeleton: joint j at (0.1 j, 0, 0.1 j) plus ``offset``, metres."""
    j = np.arange(N_JOINTS, dtype=np.float64)
    return np.stack([0.1 * j, np.zeros(N_JOINTS), 0.1 * j], axis=1) + np.asarray(offset, dtype=np.float64)


def test_skeleton_fusion_weighted_mean_and_outlier():
    a, b = _skeleton([0.02, 0.0, 0.0]), _skeleton([-0.06, 0.0, 0.0])
    wrist = JOINT_IDS["wrist_left"]
    knee = JOINT_IDS["knee_right"]
    head = JOINT_IDS["head"]
    b[wrist] += [0.0, 0.5, 0.0]  # camera 1 put its wrist half a metre off
    b[knee] = np.nan  # camera 1 did not see the knee
    ca, cb = np.full(N_JOINTS, 0.75), np.full(N_JOINTS, 0.25)
    ca[head] = 0.0  # camera 0 has no confidence in its head
    fused, conf = fuse_joint_estimates(np.stack([a, b]), np.stack([ca, cb]), outlier_m=0.15)
    base = _skeleton([0.0, 0.0, 0.0])
    # joints both cameras agree on (8 cm apart): 0.75 x (+2 cm) + 0.25 x (-6 cm) = 0 cm offset
    others = [k for k in range(N_JOINTS) if k not in (wrist, knee, head)]
    np.testing.assert_allclose(fused[others], base[others], atol=1e-12)
    np.testing.assert_allclose(conf[others], 0.75)
    np.testing.assert_allclose(fused[wrist], a[wrist])  # the outlier is dropped
    np.testing.assert_allclose(fused[knee], a[knee])
    np.testing.assert_allclose(fused[head], b[head])
    assert conf[head] == 0.25 and conf[wrist] == 0.75


def test_outlier_of_the_most_confident_camera_is_outvoted():
    good = _skeleton([0.0, 0.0, 0.0])
    bad = good.copy()
    bad[JOINT_IDS["elbow_left"]] += [0.0, 0.0, -0.4]
    joints = np.stack([bad, good + [0.01, 0, 0], good - [0.01, 0, 0]])
    conf = np.stack([np.full(N_JOINTS, 0.5), np.full(N_JOINTS, 0.4), np.full(N_JOINTS, 0.4)])
    fused, _ = fuse_joint_estimates(joints, conf, outlier_m=0.15)
    np.testing.assert_allclose(fused[JOINT_IDS["elbow_left"]], good[JOINT_IDS["elbow_left"]], atol=1e-12)
    # elsewhere all three agree: weighted mean (0.5 x 0 + 0.4 x 1 cm - 0.4 x 1 cm) / 1.3 = 0
    np.testing.assert_allclose(fused, good, atol=1e-12)


def test_weights_let_one_skeleton_outvote_two_and_leave_the_confidence():
    fused_view = _skeleton([0.0, 0.0, 0.0])
    camera = fused_view.copy()
    camera[JOINT_IDS["hip_left"]] += [0.0, 0.0, 0.3]  # both cameras' own views put the hip 30 cm high
    joints = np.stack([fused_view, camera, camera + [0.01, 0.0, 0.0]])
    conf = np.stack([np.full(N_JOINTS, 0.4), np.full(N_JOINTS, 0.5), np.full(N_JOINTS, 0.5)])
    hip = JOINT_IDS["hip_left"]
    plain, _ = fuse_joint_estimates(joints, conf, outlier_m=0.15)
    assert plain[hip][2] == pytest.approx(fused_view[hip][2] + 0.3)  # 0.4 against 1.0: the cameras win
    # standing for 3 views: 1.2 against 1.0, the fused view is the median and the cameras are outliers
    weighted, weighted_conf = fuse_joint_estimates(joints, conf, outlier_m=0.15, weights=np.array([3.0, 1.0, 1.0]))
    np.testing.assert_allclose(weighted[hip], fused_view[hip], atol=1e-12)
    assert weighted_conf[hip] == pytest.approx(0.4)  # the confidence kept, not its weight
    # where all agree: (1.2 x 0 + 0.5 x 0 + 0.5 x 1 cm) / 2.2 along x
    np.testing.assert_allclose(weighted[JOINT_IDS["head"]][0], fused_view[JOINT_IDS["head"]][0] + 0.005 / 2.2)
    with pytest.raises(ValueError, match="weights"):
        fuse_joint_estimates(joints, conf, weights=np.ones(2))


def test_equal_confidence_disagreement_keeps_the_first_halved():
    a, b = _skeleton([0.0, 0.0, 0.0]), _skeleton([0.0, 0.0, 0.0])
    b[JOINT_IDS["torso"]] += [0.0, 0.4, 0.0]  # 0.2 m from the midpoint: both are outliers
    fused, conf = fuse_joint_estimates(np.stack([a, b]), np.full((2, N_JOINTS), 0.6), outlier_m=0.15)
    np.testing.assert_allclose(fused[JOINT_IDS["torso"]], a[JOINT_IDS["torso"]])
    assert conf[JOINT_IDS["torso"]] == pytest.approx(0.6 * DISPUTED_CONFIDENCE)


def test_weighted_median():
    np.testing.assert_allclose(weighted_median(np.array([[1.0], [3.0]]), np.array([1.0, 1.0])), [2.0])
    np.testing.assert_allclose(weighted_median(np.array([[1.0], [2.0], [3.0]]), np.array([1.0, 1.0, 5.0])), [3.0])
    np.testing.assert_allclose(weighted_median(np.array([[5.0, 0.0], [1.0, 9.0]]), np.array([0.7, 0.3])), [5.0, 0.0])


def test_skeletons_of_two_people_are_associated_across_cameras():
    p, q = _skeleton([0.0, 0.0, 0.0]), _skeleton([0.0, 1.5, 0.0])
    skeletons = {  # camera 1 lists them the other way round, each 4 cm off
        "cam0": [CameraSkeleton("cam0", p, np.full(N_JOINTS, 0.5)), CameraSkeleton("cam0", q, np.full(N_JOINTS, 0.5))],
        "cam1": [CameraSkeleton("cam1", q + [0.04, 0, 0], np.full(N_JOINTS, 0.5)),
                 CameraSkeleton("cam1", p + [0.04, 0, 0], np.full(N_JOINTS, 0.5))],
    }
    fused = fuse_frame(skeletons, ["cam0", "cam1"], SkeletonFusionConfig())
    assert len(fused) == 2
    np.testing.assert_allclose(fused[0][0], p + [0.02, 0, 0], atol=1e-12)
    np.testing.assert_allclose(fused[1][0], q + [0.02, 0, 0], atol=1e-12)
    assert fused[0][2] == ["cam0", "cam1"]


def test_targets_are_computed_from_the_figures():
    reports = {
        "oblique": {"multi-fused": {"overall_error_mm": 60.0}, "multi-skeleton": {"overall_error_mm": 100.0},
                    "single-detect": {"overall_error_mm": 80.0}, "single-raw": {"overall_error_mm": 300.0}},
        "frontal": {"single-detect": {"overall_error_mm": 40.0}, "single-raw": {"overall_error_mm": 200.0}},
        "other": {"single-raw": {"overall_error_mm": 900.0}},  # no single-detect here: left out of both means
    }
    skel, detect, raw = evaluate.check_targets(reports, evaluate.SuiteTargets())
    assert skel["met"] is True and skel["reduction"] == pytest.approx(0.4)
    assert detect["met"] is False and detect["reduction"] == pytest.approx(0.25)
    assert "NOT met (short by 5.0 points)" in evaluate.target_sentence(detect)
    assert "40.0% lower (60.0 mm vs 100.0 mm" in evaluate.target_sentence(skel)
    assert raw["reduction"] == pytest.approx(1 - 60.0 / 250.0) and raw["met"] is True  # means over recordings
    assert (raw["better_mm"], raw["worse_mm"]) == (60.0, 250.0)
    none = evaluate.check_targets({"frontal": reports["frontal"]}, evaluate.SuiteTargets())[0]
    assert none["met"] is None and "not measured" in evaluate.target_sentence(none)


def test_cli_bad_input_exits_2(recording, tmp_path, capsys):
    assert cli.main(["eval", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    assert "nowhere: recording folder not found" in capsys.readouterr().err
    no_gt = tmp_path / "no_gt"
    shutil.copytree(recording, no_gt)
    (no_gt / "gt.jsonl").unlink()
    assert cli.main(["eval", str(no_gt), "--out", str(tmp_path / "o")]) == 2
    assert "no gt.jsonl" in capsys.readouterr().err
    assert cli.main(["eval", str(recording), "--out", str(tmp_path / "o"), "--methods", "multi-fused,bogus"]) == 2
    err = capsys.readouterr().err
    assert "'bogus'" in err and "expected one of single-raw" in err
    assert (
        cli.main(["eval", "--pred", str(tmp_path / "missing.jsonl"), str(recording), "--out", str(tmp_path / "o")]) == 2
    )
    assert "missing.jsonl: skeleton file not found" in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.md").exists()


def test_suite_renders_evaluates_summarises_and_reuses(tmp_path, monkeypatch):
    pytest.importorskip("pyrender")
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    overrides = {"out": str(tmp_path / "reports"), "work": str(tmp_path / "work"), "recordings": ["tiny"],
                 "frames": 3, "methods": ["single-detect", "multi-skeleton", "multi-fused"],
                 "targets.recording": "tiny", "write_skeletons": False, "runtime.frontalize.birth_facing": "feet"}
    cfg = evaluate.load_suite_config(evaluate.DEFAULT_SUITE, overrides)
    first = evaluate.suite_main(cfg, SilhouetteClassifier(), progress=False)
    text = first["summary"].read_text()
    assert "tiny (rendered)" in text and "target: multi-fused vs multi-skeleton (tiny)" in text
    assert (tmp_path / "reports" / "tiny" / "report.md").is_file()
    assert (tmp_path / "reports" / "summary.png").is_file()
    summary = json.loads((tmp_path / "reports" / "summary.json").read_text())
    assert [t["name"] for t in summary["meta"]["targets"]] == [t["name"] for t in first["targets"]]
    assert summary["meta"]["model_sha256"] == "none"
    (work,) = (tmp_path / "work").iterdir()
    assert work.name.startswith("tiny-")
    frames = sorted(p.stat().st_mtime_ns for p in work.rglob("*.png"))
    second = evaluate.suite_main(cfg, SilhouetteClassifier(), progress=False)
    assert "tiny (reused)" in second["summary"].read_text()
    assert sorted(p.stat().st_mtime_ns for p in work.rglob("*.png")) == frames and len(frames) == 2 * 3
