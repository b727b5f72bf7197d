"""Issue 15: every bad input a clear error (file, line, key), every run's output whole.

Each case of the issue is one test here, its fixture made in the test: a
two-camera Kinect v1 rig (fx = fy = 525 at 640x480, cameras 2.5 m high
looking at the area centre), frames written as 16-bit PNGs.
"""

from __future__ import annotations

import json
import os
import shutil
import signal

import cv2
import numpy as np
import pytest

from depthskel import validate
from depthskel.config import load
from depthskel.errors import ConfigError, DataError, Interrupted
from depthskel.outputs import MANIFEST
from depthskel.rig import Recording, frame_path, read_rig, write_frame, write_rig
from depthskel.skeletons import Frame, Person, read_skeletons, write_skeletons
from runtime import cli, track
from runtime.config import RuntimeConfig
from runtime.evaluation import evaluate
from support.fixtures import BVH_CHANNELS, BVH_HIERARCHY
from support.mannequin import Mannequin, Scene, SilhouetteClassifier, render, ring_rig

N_FRAMES = 6


def _write(folder, n_frames=N_FRAMES, skip=(), people=False):
    """A 2-camera recording of ``n_frames`` frames (``skip``: (camera, frame) pairs not written) with gt.jsonl."""
    folder.mkdir(parents=True, exist_ok=True)
    rig = ring_rig(2)
    write_rig(folder, rig)
    person = Mannequin(0.1, 0.0, -90.0)
    for cam in rig.cameras:
        depth = render(Scene(people=[person]), cam)[0] if people else np.zeros((480, 640), np.float32)
        for i in range(n_frames):
            if (cam.name, i) not in skip:
                write_frame(folder, cam, i, depth)
    write_skeletons(folder / "gt.jsonl", [Frame(i, i / 30, [Person(1, person.joints())]) for i in range(n_frames)])
    return folder


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("rec") / "rec")


@pytest.fixture(scope="module")
def people(tmp_path_factory):
    """The same rig with a standing mannequin in every frame (the tracker finds one person)."""
    return _write(tmp_path_factory.mktemp("rec") / "people", n_frames=4, people=True)


def _copy(recording, tmp_path, name="rec"):
    return shutil.copytree(recording, tmp_path / name)


def _edit_rig(folder, edit):
    obj = json.loads((folder / "rig.json").read_text())
    edit(obj)
    (folder / "rig.json").write_text(json.dumps(obj, indent=2))


def _track_config(rec, out, **kw):
    return load(RuntimeConfig, None, {"recording": str(rec), "out": str(out), **kw})


def _cli(args, capsys):
    code = cli.main(args)
    captured = capsys.readouterr()
    return code, captured.err


# ---------------------------------------------------------------------------
# rig.json: wrong types, names, principal point
# ---------------------------------------------------------------------------


def test_rig_fps_string_names_file_line_and_key(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    _edit_rig(rec, lambda o: o.update(fps="fast"))
    line = next(n for n, text in enumerate((rec / "rig.json").read_text().splitlines(), 1) if '"fps"' in text)
    with pytest.raises(DataError, match=rf"rig.json:{line}: key 'fps' is 'fast'; expected a number > 0"):
        read_rig(rec)


def test_rig_depth_scale_null_is_an_error(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    _edit_rig(rec, lambda o: o["cameras"][1].update(depth_scale=None))
    with pytest.raises(DataError,
                       match=r"cameras\[1\] \(camera 'cam1'\): key 'depth_scale' is None; expected a number"):
        read_rig(rec)


@pytest.mark.parametrize("name", [".", "..", "a/b", "", "-x", ".hidden", "x" * 65, 7])
def test_camera_names_must_be_path_safe(recording, tmp_path, name):
    rec = _copy(recording, tmp_path)
    _edit_rig(rec, lambda o: o["cameras"][0].update(name=name))
    with pytest.raises(DataError,
                       match=r"rig.json:\d+ cameras\[0\]: key 'name' is .*; expected (a folder name|a string)"):
        read_rig(rec)


def test_principal_point_far_outside_the_image_is_an_error(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    _edit_rig(rec, lambda o: o["cameras"][0].update(cx=-1e9))
    with pytest.raises(DataError, match=r"key 'cx' is -1000000000.0; expected a principal point inside or near "
                                        r"the image: in \[-320, 960\]"):
        read_rig(rec)
    _edit_rig(rec, lambda o: o["cameras"][0].update(cx=-10.0, cy=500.0))  # off-centre but near: a cropped sensor
    assert read_rig(rec).camera("cam0").intrinsics.cx == -10.0


@pytest.mark.parametrize("edit, key", [
    (lambda o: o["cameras"][0].update(width=640.5), "width"),
    (lambda o: o["cameras"][0].update(fx=True), "fx"),
    (lambda o: o["cameras"][0].update(fy=-525.0), "fy"),
    (lambda o: o["cameras"][0]["world_from_camera"][2].__setitem__(1, "0"), r"world_from_camera\[2\]\[1\]"),
    (lambda o: o.update(cameras={}), "cameras"),
    (lambda o: o.update(reference="cam7"), "reference"),
    (lambda o: o.update(format=1), "format"),
])
def test_rig_field_types(recording, tmp_path, edit, key):
    rec = _copy(recording, tmp_path)
    _edit_rig(rec, edit)
    with pytest.raises(DataError, match=rf"rig.json:\d+.*key '{key}'"):
        read_rig(rec)


def test_rig_json_not_utf8_or_nan(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    (rec / "rig.json").write_bytes((rec / "rig.json").read_bytes().replace(b'"cam0"', b'"cam\xe90"'))
    with pytest.raises(DataError, match=r"rig.json:\d+: byte 0xe9 at offset \d+ is not UTF-8"):
        read_rig(rec)
    _copy(recording, tmp_path, "nan")
    _edit_rig(tmp_path / "nan", lambda o: o.update(fps=float("nan")))  # json.dumps writes NaN, which is not JSON
    with pytest.raises(DataError, match="not valid JSON: NaN is not a JSON number"):
        read_rig(tmp_path / "nan")


# ---------------------------------------------------------------------------
# skeletons/1 and gt.jsonl
# ---------------------------------------------------------------------------

GOOD_PERSON = {"id": 1, "joints": [[0.1, 0.2, 1.0]] * 15, "confidence": [0.5] * 15}


@pytest.mark.parametrize("line, key, expected", [
    ({"frame": "3", "persons": []}, "frame", "an integer >= 0"),
    ({"frame": 2.7, "persons": []}, "frame", "an integer >= 0"),
    ({"frame": -1, "persons": []}, "frame", "an integer >= 0"),
    ({"frame": 0, "time": None, "persons": []}, "time", "a number"),
    ({"frame": 0, "persons": 3}, "persons", "a list of persons"),
    ({"frame": 0, "persons": [dict(GOOD_PERSON, id="a")]}, "id", "an integer"),
    ({"frame": 0, "persons": [dict(GOOD_PERSON, id=1.5)]}, "id", "an integer"),
    ({"frame": 0, "persons": [dict(GOOD_PERSON, joints="head")]}, "joints", "a list of 15 joints"),
    ({"frame": 0, "persons": [dict(GOOD_PERSON, joints=[["0", 0, 1]] * 15)]}, r"joints\[0\]\[0\]", "a number"),
    ({"frame": 0, "persons": [dict(GOOD_PERSON, confidence=["high"] * 15)]}, r"confidence\[0\]", "a number"),
    ({"frame": 0, "persons": [dict(GOOD_PERSON, confidence=[1.5] * 15)]}, r"confidence\[0\]", "a number >= 0"),
    ({"frame": 0, "persons": [GOOD_PERSON, GOOD_PERSON]}, "persons", "each person id at most once"),
])
def test_skeleton_lines_of_the_wrong_type_name_line_and_key(tmp_path, line, key, expected):
    path = tmp_path / "gt.jsonl"
    path.write_text(json.dumps(line) + "\n")
    with pytest.raises(DataError, match=rf"gt.jsonl:1.*key '{key}' is .*; expected {expected}"):
        read_skeletons(path)


def test_integral_float_frame_is_that_frame(tmp_path):
    path = tmp_path / "p.jsonl"
    path.write_text('{"frame": 2.0, "time": 0.066, "persons": []}\n')
    assert read_skeletons(path)[0].frame == 2


def test_empty_binary_and_non_utf8_skeleton_files(tmp_path):
    path = tmp_path / "gt.jsonl"
    path.write_text("\n\n")
    with pytest.raises(DataError, match=r"gt.jsonl: no frames \(an empty skeletons/1 file\)"):
        read_skeletons(path)
    assert read_skeletons(path, allow_empty=True) == []
    path.write_bytes(b'{"frame": 0, "persons": []}\n\x00\x01\x02\x03')
    with pytest.raises(DataError, match=r"gt.jsonl:2: a binary file \(NUL byte at offset \d+\)"):
        read_skeletons(path)
    path.write_bytes('{"frame": 0, "persons": []}\n{"frame": 1, "time": 0.1, "persons": []} # caf\xe9\n'
                     .encode("latin-1"))
    with pytest.raises(DataError, match=r"gt.jsonl:2: byte 0xe9 at offset \d+ is not UTF-8"):
        read_skeletons(path)


def test_eval_rejects_empty_binary_and_out_of_range_ground_truth(recording, tmp_path, capsys):
    rec = _copy(recording, tmp_path)
    out = tmp_path / "rep"
    (rec / "gt.jsonl").write_text("")
    code, err = _cli(["eval", str(rec), "--out", str(out), "--methods", "single-raw"], capsys)
    assert code == 2 and "gt.jsonl: no frames" in err
    write_skeletons(rec / "gt.jsonl", [Frame(100, 3.3, [])])
    code, err = _cli(["eval", str(rec), "--out", str(out), "--methods", "single-raw"], capsys)
    assert code == 2 and "no ground-truth frame among the recording's frames 0..5" in err
    shutil.copy(recording / "gt.jsonl", rec / "gt.jsonl")
    pred = tmp_path / "pred.jsonl"
    cv2.imwrite(str(pred.with_suffix(".png")), np.zeros((4, 4), np.uint16))
    pred.write_bytes(pred.with_suffix(".png").read_bytes())  # a binary file given as the prediction
    code, err = _cli(["eval", "--pred", str(pred), str(rec), "--out", str(out)], capsys)
    assert code == 2 and "pred.jsonl:3: a binary file (NUL byte" in err  # a PNG: its signature holds 2 newlines
    assert not out.exists() or not any(out.iterdir())


# ---------------------------------------------------------------------------
# TOML configs
# ---------------------------------------------------------------------------


def test_config_not_utf8_names_file_and_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"video = true\n# caf\xe9\nmax_frames = 3\n")
    with pytest.raises(ConfigError, match=r"bad.toml:2: byte 0xe9 at offset 18 is not UTF-8"):
        load(RuntimeConfig, path)


def test_min_depth_above_max_depth_is_an_error_with_line(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[cloud]\n# metres\nmin_depth = 4.0\nmax_depth = 3.0\n")
    with pytest.raises(ConfigError,
                       match=r"c.toml:3: key 'cloud.min_depth' is 4.0; expected < cloud.max_depth \(3.0\)"):
        load(RuntimeConfig, path)
    with pytest.raises(ConfigError, match=r"key 'detect.head_width_range' is \[0.3, 0.1\]; expected \(low, high\)"):
        load(RuntimeConfig, None, {"detect.head_width_range": [0.3, 0.1]})


def test_config_wrong_type_names_line_and_a_table_overridden_by_a_value(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('video = true\n\n[track]\nalpha = "high"\n')
    with pytest.raises(ConfigError, match=r"c.toml:4: key 'track.alpha' is 'high'; expected a number in \[0.0, 1.0\]"):
        load(RuntimeConfig, path)
    path.write_text("fuse = 3\n")
    with pytest.raises(ConfigError, match=r"key 'fuse' is 3; expected a table"):
        load(RuntimeConfig, path, {"fuse.icp": True})


# ---------------------------------------------------------------------------
# Frame listing: gaps, no frames, bad frames anywhere, dropped and unreadable frames
# ---------------------------------------------------------------------------


def test_stray_far_frame_is_an_error_naming_it(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    shutil.copy(frame_path(rec, "cam0", 0), frame_path(rec, "cam0", 999999))
    with pytest.raises(DataError, match=r"cam0/999999.png: frame 999999 comes 999993 frames after frame 5.*"
                                        r"at most 30 frames \(max_frame_gap\)"):
        Recording(rec)


def test_gap_limit_is_settable(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    for i in (2, 3, 4):
        for cam in ("cam0", "cam1"):
            frame_path(rec, cam, i).unlink()
    with pytest.raises(DataError, match=r"cam0/000005.png: frame 5 comes 3 frames after frame 1"):
        Recording(rec, max_gap=2)
    assert Recording(rec, max_gap=3).n_frames == N_FRAMES
    with pytest.raises(ConfigError, match="max_frame_gap"):
        load(RuntimeConfig, None, {"max_frame_gap": -1})


def test_misnamed_frame_file_is_an_error(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    shutil.copy(frame_path(rec, "cam1", 0), rec / "cam1" / "12.png")
    with pytest.raises(DataError, match=r"cam1/12.png: not a frame file name"):
        Recording(rec)


def test_recording_without_frame_files_is_an_error(tmp_path, capsys):
    rec = tmp_path / "rec"
    rig = ring_rig(2)
    write_rig(rec, rig)
    for cam in rig.names:
        (rec / cam).mkdir()
    code, err = _cli(["track", str(rec), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and "recording has no frame files (expected cam0/000000.png ...)" in err
    assert not (tmp_path / "out" / "skeletons.jsonl").exists()


NOT_DEPTH = "expected a 16-bit single-channel depth PNG,"


@pytest.mark.parametrize("bad, message", [
    (np.zeros((480, 640), np.uint8), f"{NOT_DEPTH} got a 640x480 8-bit PNG with 1 channel"),
    (np.zeros((480, 640, 3), np.uint16), f"{NOT_DEPTH} got a 640x480 16-bit PNG with 3 channel"),
    (np.zeros((240, 320), np.uint16), "expected a 640x480 image as rig.json says for camera 'cam1', got 320x240"),
])
def test_bad_frame_late_in_the_recording_stops_before_anything_is_written(recording, tmp_path, capsys, bad, message):
    rec = _copy(recording, tmp_path)
    cv2.imwrite(str(frame_path(rec, "cam1", 5)), bad)
    out = tmp_path / "out"
    out.mkdir()
    (out / "skeletons.jsonl").write_text("previous\n")
    code, err = _cli(["track", str(rec), "--out", str(out)], capsys)
    assert code == 2 and "cam1/000005.png: " + message in err
    assert sorted(p.name for p in out.iterdir()) == ["skeletons.jsonl"]  # no .tmp, nothing new
    assert (out / "skeletons.jsonl").read_text() == "previous\n"


def test_dropped_and_unreadable_frames_are_counted_per_camera(recording, tmp_path, capsys, caplog):
    rec = _copy(recording, tmp_path)
    frame_path(rec, "cam1", 2).unlink()
    frame_path(rec, "cam1", 4).unlink()
    body = frame_path(rec, "cam0", 3).read_bytes()
    frame_path(rec, "cam0", 3).write_bytes(body[: validate.PNG_HEADER_BYTES + 10])  # header fine, body cut
    frame_path(rec, "cam0", 1).write_bytes(b"")  # not even a header
    res = track.main(_track_config(rec, tmp_path / "out"), classifier=SilhouetteClassifier())
    assert res["frame_counts"] == {"cam0": {"dropped": 0, "unreadable": 2}, "cam1": {"dropped": 2, "unreadable": 0}}
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "dropped frames cam0 0, cam1 2; unreadable cam0 2, cam1 0" in line
    assert len(read_skeletons(res["skeletons"])) == N_FRAMES
    assert "frame skipped for camera cam0" in caplog.text


def test_no_readable_frame_at_all_is_an_error(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    for cam in ("cam0", "cam1"):
        for i in range(N_FRAMES):
            frame_path(rec, cam, i).write_bytes(b"junk")
    with pytest.raises(DataError, match="no frame file of cameras cam0, cam1 is readable"):
        Recording(rec)


# ---------------------------------------------------------------------------
# BVH
# ---------------------------------------------------------------------------



def _bvh(frames: str, motion_lines: list[str]) -> str:
    return BVH_HIERARCHY + frames + "\nFrame Time: 0.033333\n" + "\n".join(motion_lines) + "\n"


def test_bvh_zero_frames_and_absurd_frame_counts(tmp_path):
    from synth.bvh import load_bvh

    row = " ".join(["0"] * BVH_CHANNELS)
    good = tmp_path / "good.bvh"
    good.write_text(_bvh("Frames: 2", [row, row]))
    assert load_bvh(good).n_frames == 2
    zero = tmp_path / "zero.bvh"
    zero.write_text(_bvh("Frames: 0", []))
    with pytest.raises(DataError, match=r"zero.bvh: line 15: 'Frames: 0'; expected at least one frame"):
        load_bvh(zero)
    huge = tmp_path / "huge.bvh"
    huge.write_text(_bvh("Frames: 100000000000", [row, row]))  # 10^11 frames claimed, 2 there: no MemoryError
    with pytest.raises(DataError, match=r"huge.bvh: line 18: expected 100000000000 frames of 27 values, "
                                        r"the file ends in frame 2"):
        load_bvh(huge)
    many = tmp_path / "many.bvh"
    many.write_text(_bvh("Frames: " + "9" * 5000, [row]))
    with pytest.raises(DataError, match=r"many.bvh: line 15: expected the number of frames"):
        load_bvh(many)
    nan = tmp_path / "nan.bvh"
    nan.write_text(_bvh("Frames: 1", [" ".join(["nan"] * BVH_CHANNELS)]))
    with pytest.raises(DataError, match=r"nan.bvh: line 17: expected a channel value .*\(a finite number\)"):
        load_bvh(nan)


def test_bvh_folder_without_bvh_files_is_an_error(tmp_path, capsys):
    from synth import cli as synth_cli
    from synth.bvh import load_bvh_dir

    motions = tmp_path / "motions"
    motions.mkdir()
    (motions / "notes.txt").write_text("no motion here")
    with pytest.raises(DataError, match=r"motions: no BVH file in the folder"):
        load_bvh_dir(motions)
    code = synth_cli.main(["generate", "--out", str(tmp_path / "data"), "--images", "2", "--bvh", str(motions)])
    assert code == 2 and "no BVH file in the folder" in capsys.readouterr().err
    assert not (tmp_path / "data").exists()


# ---------------------------------------------------------------------------
# ONNX models: the graph, not only the metadata
# ---------------------------------------------------------------------------


def _foreign_model(path, inputs, outputs, nodes, inits=()):
    import onnx
    from onnx import helper

    from forest.onnx_export import FORMAT
    from support.mannequin import DEFAULT_TRAINING_VIEW

    graph = helper.make_graph(nodes, "foreign", inputs, outputs, initializer=list(inits))
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {"format": FORMAT, "training_view": json.dumps(DEFAULT_TRAINING_VIEW)})
    onnx.save(model, str(path))
    return path


def test_foreign_graph_with_our_metadata_is_rejected(tmp_path):
    from onnx import TensorProto, helper

    from runtime.classify import load_classifier

    identity = _foreign_model(
        tmp_path / "identity.onnx",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["n"])],
        [helper.make_node("Identity", ["x"], ["y"])])
    with pytest.raises(DataError,
                       match=r"identity.onnx: key 'graph inputs' is \['x'\]; expected \['depth', 'pixels'\]"):
        load_classifier(identity)


def test_graph_with_our_signature_that_computes_something_else_is_rejected(tmp_path):
    from onnx import TensorProto, helper, numpy_helper

    from runtime.classify import load_classifier

    fake = _foreign_model(
        tmp_path / "fake.onnx",
        [helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["h", "w"]),
         helper.make_tensor_value_info("pixels", TensorProto.INT64, ["n", 2])],
        [helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, ["n", 24]),
         helper.make_tensor_value_info("label", TensorProto.UINT8, ["n"])],
        [helper.make_node("Cast", ["pixels"], ["pf"], to=TensorProto.FLOAT),
         helper.make_node("MatMul", ["pf", "w"], ["probabilities"]),
         helper.make_node("ArgMax", ["probabilities"], ["am"], axis=1, keepdims=0),
         helper.make_node("Cast", ["am"], ["label"], to=TensorProto.UINT8)],
        [numpy_helper.from_array(np.ones((2, 24), np.float32), "w")])
    with pytest.raises(DataError, match=r"fake.onnx: on a test image the model returned labels \[0, 0, 0, 0\]"):
        load_classifier(fake)


def test_graph_fixed_to_one_image_size_is_rejected():
    from runtime.classify import GRAPH_OUTPUTS, check_graph

    inputs = [("depth", "tensor(float)", (480, 640)), ("pixels", "tensor(int64)", ("n", 2))]
    outputs = [(n, t, tuple("n" if d is None else d for d in s)) for n, t, s in GRAPH_OUTPUTS]
    with pytest.raises(DataError, match=r"m.onnx: key 'graph input 'depth'' is 'tensor\(float\) \(480, 640\)'"):
        check_graph(inputs, outputs, "m.onnx")
    inputs[0] = ("depth", "tensor(float)", ("h", "w"))
    check_graph(inputs, outputs, "m.onnx")
    outputs[1] = ("label", "tensor(int64)", ("n",))
    with pytest.raises(DataError, match=r"graph output 'label'.*expected tensor\(uint8\)"):
        check_graph(inputs, outputs, "m.onnx")


def test_shipped_model_passes_the_graph_check():
    from runtime.classify import DEFAULT_MODEL, load_classifier

    if not DEFAULT_MODEL.is_file():
        pytest.skip("no shipped model")
    assert load_classifier(DEFAULT_MODEL).training_view["intrinsics"]["width"] > 0


# ---------------------------------------------------------------------------
# Output folders: no mix of old and new files
# ---------------------------------------------------------------------------


def test_rerun_without_video_removes_the_old_video(people, tmp_path):
    out = tmp_path / "out"
    first = track.main(_track_config(people, out, video=True), classifier=SilhouetteClassifier())
    assert first["video"].is_file()
    (out / "notes.txt").write_text("mine")  # not the command's: kept
    second = track.main(_track_config(people, out, max_frames=3), classifier=SilhouetteClassifier())
    assert second["video"] is None and not (out / "video.mp4").exists()
    assert len(read_skeletons(out / "skeletons.jsonl")) == 3
    assert load(RuntimeConfig, out / "config.toml").video is False
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "background.npz", "config.toml", "notes.txt",
                                                       "skeletons.jsonl"]
    assert json.loads((out / MANIFEST).read_text()) == {"command": "runtime track",
                                                        "files": ["background.npz", "config.toml", "skeletons.jsonl"]}


def test_pred_report_replaces_an_earlier_method_report_whole(recording, tmp_path):
    out = tmp_path / "rep"
    cfg = load(evaluate.EvalConfig, None, {"recording": str(recording), "out": str(out), "methods": ["single-raw"]})
    evaluate.main(cfg, SilhouetteClassifier(), progress=False)
    assert (out / "skeletons" / "single-raw.jsonl").is_file()
    pred = tmp_path / "pred.jsonl"
    shutil.copy(recording / "gt.jsonl", pred)
    cfg = load(evaluate.EvalConfig, None, {"recording": str(recording), "out": str(out), "pred": str(pred)})
    evaluate.main(cfg, progress=False)
    assert not (out / "skeletons").exists()
    assert list(json.loads((out / "report.json").read_text())["methods"]) == ["prediction"]


def test_folder_of_another_command_is_refused(people, tmp_path, capsys):
    out = tmp_path / "out"
    track.main(_track_config(people, out), classifier=SilhouetteClassifier())
    pred = tmp_path / "pred.jsonl"
    shutil.copy(people / "gt.jsonl", pred)
    code, err = _cli(["eval", "--pred", str(pred), str(people), "--out", str(out)], capsys)
    assert code == 2 and "holds the outputs of 'runtime track'" in err
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "background.npz", "config.toml", "skeletons.jsonl"]


def test_output_folder_cannot_be_the_recording(recording, tmp_path, capsys):
    rec = _copy(recording, tmp_path)
    code, err = _cli(["track", str(rec), "--out", str(rec)], capsys)
    assert code == 2 and "key 'out' is" in err and "expected a folder other than the input" in err
    assert not (rec / "skeletons.jsonl").exists()


def test_killed_run_leaves_earlier_outputs_and_the_next_run_clears_its_staging(people, tmp_path):
    out = tmp_path / "out"
    track.main(_track_config(people, out), classifier=SilhouetteClassifier())
    before = (out / "skeletons.jsonl").read_bytes()
    stage = out / ".runtime-track.partial"
    stage.mkdir()
    (stage / "skeletons.jsonl.tmp").write_text('{"frame": 0')  # what a SIGKILL mid-run leaves
    assert (out / "skeletons.jsonl").read_bytes() == before
    track.main(_track_config(people, out), classifier=SilhouetteClassifier())
    assert not stage.exists()
    assert (out / "skeletons.jsonl").read_bytes() == before  # the same input tracks to the same bytes


# ---------------------------------------------------------------------------
# SIGINT / SIGTERM
# ---------------------------------------------------------------------------


def _signal_at(monkeypatch, frame: int, signum: int):
    """Send ``signum`` to this process while frame ``frame`` is being processed (the run finishes that frame).

    The frames are read ahead by the reader pool (runtime/reader.py), so the signal is tied to the tracker's
    processing of the frame, not to its reading.
    """
    from runtime.tracker import Tracker

    original, original_stream = Tracker.process, Tracker._person_stages_of

    def signal_then_process(self, depth_by_camera, frame_index, time):
        if frame_index == frame:
            os.kill(os.getpid(), signum)
        return original(self, depth_by_camera, frame_index, time)

    def signal_then_person_stages(self, camera_stages, index, time, next_frame=None):  # runtime track's stream
        if index == frame:
            os.kill(os.getpid(), signum)
        return original_stream(self, camera_stages, index, time, next_frame)

    monkeypatch.setattr(Tracker, "process", signal_then_process)
    monkeypatch.setattr(Tracker, "_person_stages_of", signal_then_person_stages)


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_finishes_the_frame_and_closes_complete_files(people, tmp_path, monkeypatch, signum, code):
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when the suite runs in a background job
    _signal_at(monkeypatch, 2, signum)
    out = tmp_path / "out"
    with pytest.raises(Interrupted) as info:
        track.main(_track_config(people, out, video=True), classifier=SilhouetteClassifier())
    assert info.value.exit_code == code
    assert "skeletons.jsonl is a complete skeletons/1 file of the 3 of 4 frames done" in str(info.value)
    assert [f.frame for f in read_skeletons(out / "skeletons.jsonl")] == [0, 1, 2]
    assert load(RuntimeConfig, out / "config.toml").max_frames == 3
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
    cap.release()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name or "partial" in p.name]
    assert signal.getsignal(signal.SIGINT) is before  # handlers restored


def test_sigint_through_the_cli_exits_130_without_traceback(people, tmp_path, monkeypatch, capsys):
    _signal_at(monkeypatch, 1, signal.SIGINT)
    monkeypatch.setattr(track, "load_classifier", lambda *a, **k: SilhouetteClassifier())
    code, err = _cli(["track", str(people), "--out", str(tmp_path / "out")], capsys)
    assert code == 130
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    # the progress bar writes its lines to stderr too (not a terminal here): the message is a line of its own
    assert any(line.startswith("runtime: interrupted: SIGINT: stopped after frame 1:") for line in err.splitlines())
    assert len(read_skeletons(tmp_path / "out" / "skeletons.jsonl")) == 2


def test_sigterm_during_eval_scores_the_frames_done(people, tmp_path, monkeypatch):
    _signal_at(monkeypatch, 1, signal.SIGTERM)
    out = tmp_path / "rep"
    cfg = load(evaluate.EvalConfig, None, {"recording": str(people), "out": str(out), "methods": ["single-raw"]})
    with pytest.raises(Interrupted) as info:
        evaluate.main(cfg, SilhouetteClassifier(), progress=False)
    assert info.value.exit_code == 143
    report = json.loads((out / "report.json").read_text())
    assert report["meta"]["frames"] == 2 and "SIGTERM after 2 of 4 frames" in report["meta"]["interrupted"]
    assert len(read_skeletons(out / "skeletons" / "single-raw.jsonl")) == 2


def test_signal_before_the_first_frame_keeps_earlier_outputs(people, tmp_path, monkeypatch):
    out = tmp_path / "out"
    track.main(_track_config(people, out), classifier=SilhouetteClassifier())
    before = sorted((p.name, p.read_bytes()) for p in out.iterdir())
    original = track.check_inputs

    def check_then_signal(*a, **k):
        inputs = original(*a, **k)
        os.kill(os.getpid(), signal.SIGINT)
        return inputs

    monkeypatch.setattr(track, "check_inputs", check_then_signal)
    with pytest.raises(Interrupted, match="stopped before the first frame; nothing written"):
        track.main(_track_config(people, out), classifier=SilhouetteClassifier())
    assert sorted((p.name, p.read_bytes()) for p in out.iterdir()) == before
