"""The whole runtime on hand-made people: Tracker, methods, the track command and bad input."""

import logging

import numpy as np
import pytest

from depthskel.config import load
from depthskel.errors import DataError
from depthskel.joints import JOINT_IDS
from depthskel.parts import PART_IDS
from depthskel.rig import frame_path, read_rig
from depthskel.skeletons import read_skeletons
from runtime import cli, track
from runtime.alphabeta import AlphaBetaFilter
from runtime.config import RuntimeConfig
from runtime.evaluation import methods
from runtime.fuse import fuse
from runtime.tracker import Track, Tracker, sure_of_birth
from support.mannequin import Box, Mannequin, Scene, SilhouetteClassifier, render, ring_rig, write_recording


def _frames(rig, scene):
    return {c.name: render(scene, c)[0] for c in rig.cameras}


def test_person_turning_round_keeps_front_and_id():
    """Carried heading: yaw steps of 30 degrees every 0.125 s (240 deg/s) over a full turn, front never flips."""
    rig = ring_rig(3)
    cfg = load(RuntimeConfig, None, {"frontalize.birth_facing": "feet"})
    tracker = Tracker(rig, SilhouetteClassifier(), cfg)
    ids = set()
    for k in range(13):
        yaw = -90.0 + 30.0 * k
        persons = tracker.process(_frames(rig, Scene(people=[Mannequin(0.1, 0.0, yaw)])), k, k * 0.125)
        (view,) = tracker.last_views
        got = np.degrees(np.arctan2(view.facing[1], view.facing[0]))
        assert abs((got - yaw + 180) % 360 - 180) < 10.0, (k, yaw, got)
        ids.update(p.id for p in persons)
    assert ids == {0}


def _facing_deg(tracker) -> float:
    (view,) = tracker.last_views
    return float(np.degrees(np.arctan2(view.facing[1], view.facing[0])))


def _gap_deg(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


def test_wrong_front_is_turned_round_by_walking_forward():
    """Born facing the camera (wrong: the person faces away), then walking forward at 1 m/s flips it."""
    rig = ring_rig(2)
    tracker = Tracker(rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"frontalize.birth_facing": "camera"}))
    got = []
    for k in range(18):  # 1.2 s at 15 fps along +y, the way the person faces
        tracker.process(_frames(rig, Scene(people=[Mannequin(0.0, -0.6 + k / 15, 90.0)])), k, k / 15)
        got.append(_facing_deg(tracker))
    assert _gap_deg(got[0], -90.0) < 15.0  # the camera rule got it wrong at birth
    assert all(_gap_deg(g, 90.0) < 15.0 for g in got[-3:]), got


def test_wrong_front_of_a_standing_person_is_turned_round_by_the_feet():
    """Born facing the camera (wrong), standing still: feet pointing the other way flip it within 0.8 s."""
    rig = ring_rig(2)
    tracker = Tracker(rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"frontalize.birth_facing": "camera"}))
    got = []
    for k in range(12):
        tracker.process(_frames(rig, Scene(people=[Mannequin(0.0, 0.2, 90.0)])), k, k / 15)
        got.append(_facing_deg(tracker))
    assert _gap_deg(got[0], -90.0) < 15.0
    assert all(_gap_deg(g, 90.0) < 15.0 for g in got[-3:]), got


def test_one_frame_swing_of_the_shoulder_line_does_not_flip_the_front():
    """A standing person whose cloud turns 80 degrees for one frame: the heading moves at most 12 degrees."""
    rig = ring_rig(3)
    tracker = Tracker(rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"frontalize.birth_facing": "feet"}))
    yaws = [20.0] * 4 + [100.0] + [20.0] * 3
    got = []
    for k, yaw in enumerate(yaws):
        tracker.process(_frames(rig, Scene(people=[Mannequin(0.1, 0.0, yaw)])), k, k / 30)
        got.append(_facing_deg(tracker))
    assert _gap_deg(got[4], 20.0) <= 12.0 + 8.0, got
    assert all(_gap_deg(g, 20.0) < 10.0 for g in got[5:]), got


def test_fused_skeleton_is_near_truth_left_right_correct():
    rig = ring_rig(2)
    m = Mannequin(0.2, -0.1, 40.0)
    tracker = methods.multi_fused(
        rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"frontalize.birth_facing": "feet"})
    )
    frames = _frames(rig, Scene(people=[m], boxes=[Box(1.3, 0.6)]))
    for k in range(3):
        persons = tracker.process(frames, k, k / 30)
    (p,) = persons
    err = np.linalg.norm(p.joints - m.joints(), axis=1)
    assert np.median(err) < 0.06 and err.max() < 0.15, err
    # swapping left and right would cost the shoulder distance (0.38 m)
    swap = np.linalg.norm(p.joints[JOINT_IDS["shoulder_left"]] - m.joints()[JOINT_IDS["shoulder_right"]])
    assert err[JOINT_IDS["shoulder_left"]] < swap


def test_two_people_keep_their_ids_while_walking():
    rig = ring_rig(2)
    tracker = Tracker(rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"frontalize.birth_facing": "feet"}))
    seen = {}
    for k in range(6):
        a = Mannequin(-0.8 + 0.05 * k, 0.0, 0.0)
        b = Mannequin(0.8, -0.05 * k, 90.0, height=1.65)
        for p in tracker.process(_frames(rig, Scene(people=[a, b])), k, k / 30):
            seen.setdefault(p.id, []).append(p.joints[JOINT_IDS["torso"], :2])
    assert len(seen) == 2
    for path in seen.values():
        assert len(path) == 6  # the stand-in is sure of both bodies: confirmed from the first frame on
        assert np.max(np.linalg.norm(np.diff(path, axis=0), axis=1)) < 0.15


def test_camera_threads_do_not_change_the_result():
    """Each camera's stage touches only its own state: side by side or one after another, the same persons."""
    rig = ring_rig(3)
    out = {}
    for threads in (1, 3):
        cfg = load(RuntimeConfig, None, {"frontalize.birth_facing": "feet", "camera_threads": threads})
        tracker = Tracker(rig, SilhouetteClassifier(), cfg)
        persons = []
        for k in range(4):
            scene = Scene(people=[Mannequin(-0.6 + 0.05 * k, 0.1, 0.0), Mannequin(0.7, -0.05 * k, 90.0, height=1.65)])
            persons += tracker.process(_frames(rig, scene), k, k / 30)
        out[threads] = persons
    assert len(out[1]) == len(out[3]) >= 6
    for a, b in zip(out[1], out[3], strict=True):
        assert a.id == b.id and np.array_equal(a.joints, b.joints, equal_nan=True)


def _method_errors(rig, m, camera="cam0", frames_n=3):
    frames = _frames(rig, Scene(people=[m]))
    out = {}
    for name in methods.METHODS:
        tracker = methods.make(name, rig, SilhouetteClassifier(), camera=camera)
        for k in range(frames_n):
            persons = tracker.process(frames, k, k / 30)
        assert len(persons) == 1, name
        assert persons[0].joints.shape == (15, 3)
        out[name] = (tracker, np.linalg.norm(persons[0].joints - m.joints(), axis=1))
    return out


def test_single_view_raw_and_no_frontalize_variants_run():
    """Each method does what its name says, seen in its joint errors (measured, mm, in the comments)."""
    rig = ring_rig(2)
    # side-on to both cameras: the silhouette classifier only reads frontal views, so
    # frontalization is what makes the fused skeleton right (median 38 vs 91 mm, 4 joints lost)
    side = _method_errors(rig, Mannequin(0.3, -0.2, 0.0))
    fused = side["multi-fused"][1]
    assert np.median(fused) < 0.05 and fused.max() < 0.13, fused
    assert np.array_equal(side["multi-icp"][1], fused)  # noise-free views: ICP moves nothing...
    assert [n for n, (t, _) in side.items() if t.config.fuse.icp] == ["multi-icp"]  # ...but it is on
    assert [n for n, (t, _) in side.items() if not t.config.frontalize.enabled] == ["multi-no-frontalize"]
    flat = side["multi-no-frontalize"][1]
    assert np.isnan(flat).any() or np.nanmedian(flat) > 2 * np.median(fused), flat
    # 45 degrees from camera 0: the single view alone is enough (median 27 mm), the raw
    # camera image without a virtual frontal view is not (median 158 mm)
    oblique = _method_errors(rig, Mannequin(0.3, -0.2, -45.0))
    tracker, single = oblique["single-detect"]
    assert tracker.cameras == ["cam0"]
    assert np.median(single) < 0.045 and single.max() < 0.1, single
    raw_tracker, raw = oblique["single-raw"]
    assert raw_tracker.cameras == [rig.reference]
    assert np.nanmedian(raw) > 2 * np.median(oblique["multi-fused"][1]), raw
    assert methods.single_detect(rig, SilhouetteClassifier(), "cam1").cameras == ["cam1"]
    assert set(methods.per_camera(rig, SilhouetteClassifier())) == {"cam0", "cam1"}
    with pytest.raises(ValueError, match="single-raw"):
        methods.make("single_raw", rig, SilhouetteClassifier())


def test_dropped_camera_frame_is_skipped():
    rig = ring_rig(2)
    frames = _frames(rig, Scene(people=[Mannequin(0.0, 0.0, -90.0)]))
    tracker = Tracker(rig, SilhouetteClassifier())
    tracker.process(frames, 0, 0.0)
    persons = tracker.process({"cam1": frames["cam1"]}, 1, 1 / 30)
    assert len(persons) == 1
    assert tracker.process({}, 2, 2 / 30) == []


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    rig = ring_rig(2)
    scenes = [Scene(people=[Mannequin(0.05 * k, 0.0, -90.0 + 10 * k)]) for k in range(4)]
    return write_recording(folder, rig, scenes, noise=True, random_state=1)


def test_track_main_writes_skeletons_config_and_video(recording, tmp_path):
    cfg = load(RuntimeConfig, None, {"recording": str(recording), "out": str(tmp_path / "out"), "video": True})
    res = track.main(cfg, classifier=SilhouetteClassifier())
    frames = read_skeletons(res["skeletons"])
    assert [f.frame for f in frames] == [0, 1, 2, 3]
    assert [len(f.persons) for f in frames] == [1, 1, 1, 1]  # sure of the body from the first frame
    gt = read_skeletons(recording / "gt.jsonl")
    err = np.linalg.norm(frames[3].persons[0].joints - gt[3].persons[0].joints, axis=1)
    assert np.nanmedian(err) < 0.08
    assert load(RuntimeConfig, res["config"]).video is True
    assert res["video"].stat().st_size > 10_000
    assert "classify" in res["times"].median_ms()
    assert 0 < res["fps"] < 1000


def test_unreadable_png_in_the_middle_is_skipped(recording, tmp_path, caplog):
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(recording, rec)
    frame_path(rec, "cam0", 2).write_bytes(b"not a png")
    cfg = load(RuntimeConfig, None, {"recording": str(rec), "out": str(tmp_path / "out")})
    with caplog.at_level(logging.WARNING):
        res = track.main(cfg, classifier=SilhouetteClassifier())
    assert "not a readable PNG" in caplog.text
    assert len(read_skeletons(res["skeletons"])) == 4


def _cli(args, capsys):
    code = cli.main(args)
    return code, capsys.readouterr().err


def test_bad_inputs_give_clear_errors_and_keep_old_output(recording, tmp_path, capsys):
    import shutil

    import cv2

    out = tmp_path / "out"
    out.mkdir()
    (out / "skeletons.jsonl").write_text("previous\n")
    # no rig.json
    empty = tmp_path / "empty"
    empty.mkdir()
    code, err = _cli(["track", str(empty), "--out", str(out)], capsys)
    assert code == 2 and "rig.json not found" in err
    # a frame of the wrong size
    bad = tmp_path / "bad_size"
    shutil.copytree(recording, bad)
    cv2.imwrite(str(frame_path(bad, "cam1", 0)), np.zeros((240, 320), np.uint16))
    code, err = _cli(["track", str(bad), "--out", str(out)], capsys)
    assert code == 2 and "expected a 640x480 image" in err
    # 8-bit PNGs
    cv2.imwrite(str(frame_path(bad, "cam1", 0)), np.zeros((480, 640), np.uint8))
    code, err = _cli(["track", str(bad), "--out", str(out)], capsys)
    assert code == 2 and "16-bit single-channel" in err
    # a transform that is not rigid
    shear = tmp_path / "shear"
    shutil.copytree(recording, shear)
    text = (shear / "rig.json").read_text()
    obj = __import__("json").loads(text)
    obj["cameras"][1]["world_from_camera"][0][1] += 0.3
    (shear / "rig.json").write_text(__import__("json").dumps(obj))
    code, err = _cli(["track", str(shear), "--out", str(out)], capsys)
    assert code == 2 and "not a rigid transform" in err
    # a model file of the wrong kind
    fake = tmp_path / "model.onnx"
    fake.write_bytes(b"\x00garbage")
    code, err = _cli(["track", str(recording), "--out", str(out), "--model", str(fake)], capsys)
    assert code == 2 and str(fake) in err
    code, err = _cli(["track", str(recording), "--out", str(out), "--cameras", "cam0,cam9"], capsys)
    assert code == 2 and "cam9" in err
    assert (out / "skeletons.jsonl").read_text() == "previous\n"
    assert not (out / "config.toml").exists()
    assert read_rig(recording).names == ["cam0", "cam1"]


def test_tracker_rejects_a_classifier_without_training_view():
    class Bare:
        def predict(self, depth, pixels):
            raise AssertionError

    with pytest.raises(DataError, match="training_view"):
        Tracker(ring_rig(1), Bare())


def test_cameras_behind_the_person_can_be_left_out_of_the_virtual_view():
    """max_camera_angle_deg: a ring of 3 cameras, the person facing cam0; at 60 degrees only cam0's points remain."""
    rig = ring_rig(3)
    person = Mannequin(0.0, 0.0, -90.0)  # cam0 is on the -y side
    frames = _frames(rig, Scene(people=[person]))
    for limit, expect_all in ((180.0, True), (60.0, False)):
        cfg = load(RuntimeConfig, None, {"frontalize.birth_facing": "feet", "virtual.max_camera_angle_deg": limit})
        tracker = Tracker(rig, SilhouetteClassifier(), cfg)
        people = fuse(tracker._detections(frames), tracker.order, cfg.fuse)
        (fused,) = people
        assert len(fused.detections) == 3
        cloud = tracker._front_cloud(fused, np.array([0.0, -1.0]))
        if expect_all:
            assert cloud is fused.cloud
        else:
            (cam0,) = [d for d in fused.detections if d.camera == "cam0"]
            assert 0 < len(cloud) <= len(cam0.cloud) < len(fused.cloud)


def test_a_track_the_forest_does_not_recognise_as_a_body_is_not_reported():
    """``track.min_forest_confidence``: the suite's coat stand was classified at 0.35-0.40, people at 0.42-0.80."""
    rig = ring_rig(2)
    frames = _frames(rig, Scene(people=[Mannequin(0.2, 0.1, -30.0)]))
    reported = {}
    for confidence in (0.3, 0.9):  # the stand-in's max-probability of every pixel
        tracker = Tracker(rig, SilhouetteClassifier(confidence=confidence), load(RuntimeConfig, None))
        reported[confidence] = sum(len(tracker.process(frames, k, k / 30)) for k in range(4))
        assert len(tracker.tracks.tracks) == 1  # tracked either way: only what is reported differs
    assert reported == {0.3: 0, 0.9: 4}  # 0.9 >= track.sure_birth_confidence: from the first frame on
    off = Tracker(rig, SilhouetteClassifier(confidence=0.3),
                  load(RuntimeConfig, None, {"track.min_forest_confidence": 0.0}))
    assert sum(len(off.process(frames, k, k / 30)) for k in range(4)) == 2  # confirmed at birth_hits (3)
    unsure = Tracker(rig, SilhouetteClassifier(confidence=0.45), load(RuntimeConfig, None))  # a person, not sure
    assert sum(len(unsure.process(frames, k, k / 30)) for k in range(4)) == 2


def test_a_tracks_stature_is_the_tallest_head_top_its_head_joint_allows():
    # a head top 30 cm over the head joint (hands over the head, which the head search can take for the head)
    # does not make the person taller; kneeling (lower head tops) does not make them shorter
    track = Track(id=0, position=None, joints=AlphaBetaFilter(np.full(15, 0.6), np.full(15, 0.15)))
    truth = Mannequin(0.0, 0.0, 0.0, height=1.60).joints()
    track.see_head_top(1.60)  # no head joint yet: taken as it is
    track.joints.update(truth, np.ones(15), 1 / 30)
    track.see_head_top(1.90)
    assert track.standing_height == pytest.approx(1.60, abs=0.07)
    track.see_head_top(1.20)
    assert track.standing_height == pytest.approx(1.60, abs=0.07)


def test_a_sure_track_is_confirmed_at_birth_unless_beside_a_reported_person():
    """``track.sure_birth_confidence``: the suite's one-frame splits of a person lay 0.12-0.16 m from it."""
    person = Track(id=0, position=None, joints=None, confirmed=True, xy=np.array([1.0, 2.0]))

    def fresh(xy, confidence):
        return Track(id=1, position=None, joints=None, xy=np.array(xy), forest_confidence=confidence, views=1)

    assert sure_of_birth(fresh([3.0, 2.0], 0.6), [person], 0.5)  # alone: reported at once
    assert not sure_of_birth(fresh([1.15, 2.0], 0.6), [person], 0.5)  # a split beside a reported person
    assert not sure_of_birth(fresh([3.0, 2.0], 0.45), [person], 0.5)  # not sure enough: birth_hits
    assert not sure_of_birth(fresh([3.0, 2.0], 0.6), [person], 0.0)  # off
    unconfirmed = Track(id=2, position=None, joints=None, xy=np.array([3.1, 2.0]))
    assert sure_of_birth(fresh([3.0, 2.0], 0.6), [unconfirmed], 0.5)  # two people seen in the same first frame


class _FirstViewSwapped(SilhouetteClassifier):
    """The stand-in with left and right exchanged on the first view classified after :meth:`new_frame` (the
    fused view: the cameras' own views come after it)."""

    def new_frame(self):
        self.calls = 0

    def predict(self, depth, pixels):
        labels, probs = super().predict(depth, pixels)
        self.calls += 1
        if self.calls == 1:
            names = {v: k for k, v in PART_IDS.items()}
            swap = {k: PART_IDS[n.replace("_left", "_TMP").replace("_right", "_left").replace("_TMP", "_right")]
                    for k, n in names.items()}
            labels = np.array([swap[int(x)] for x in labels], np.uint8)
        return labels, probs


def test_each_cameras_own_view_outvotes_a_wrong_fused_view():
    """``fuse.camera_views``: the fused view's skeleton is combined with the cameras' own, joint by joint."""
    rig = ring_rig(3)
    m = Mannequin(0.1, 0.0, -80.0)
    frames = _frames(rig, Scene(people=[m]))
    errors = {}
    for views in (False, True):
        clf = _FirstViewSwapped()
        # the stand-in's labels are the silhouette's geometry, already without speckle: averaging its flat
        # probabilities over 6 cm eats the mannequin's thin arms (the forest's case is tests/test_smoothing.py)
        cfg = load(RuntimeConfig, None, {"fuse.camera_views": views, "frontalize.birth_facing": "feet",
                                         "track.birth_hits": 1, "track.skeleton": False,
                                         "classify.smooth_radius_m": 0.0})
        tracker = Tracker(rig, clf, cfg)
        clf.new_frame()
        (p,) = tracker.process(frames, 0, 0.0)
        assert clf.calls == (4 if views else 1)  # the fused view, then one per camera
        errors[views] = np.linalg.norm(p.joints - m.joints(), axis=1)
    arms = [JOINT_IDS[n] for n in ("shoulder_left", "shoulder_right", "elbow_left", "elbow_right")]
    assert errors[False][arms].min() > 0.2  # the fused view alone: arms swapped
    assert errors[True][arms].max() < 0.1  # two right views of three outvote it


def test_a_confirmed_track_without_a_single_joint_is_not_reported():
    """Bug: once the fit was refused as implausible and the joint filters had coasted out, the track was
    reported as a person whose 15 joints were all null (the fresh oblique recording's frames 32-33: each scored
    as one spurious and one missed person)."""
    from depthskel.camera import KINECT_V1
    from runtime.virtual import VirtualView

    rig = ring_rig(2)
    tracker = Tracker(rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"track.skeleton": False,
                                                                               "track.min_forest_confidence": 0.0}))
    (track,) = tracker.tracks.step(np.array([[0.0, 0.0]]), 1 / 30)
    track.confirmed = True
    view = VirtualView(np.zeros((KINECT_V1.height, KINECT_V1.width), np.float32), KINECT_V1, np.eye(4),
                       (0, KINECT_V1.height, 0, KINECT_V1.width))
    no_pixels = np.zeros((0, 2), np.int64)
    facing = np.array([1.0, 0.0])
    assert tracker._emit(track, np.full((15, 3), np.nan), np.zeros(15), 1 / 30, view, no_pixels,
                         np.zeros(0, np.uint8), facing) == []
    seen = np.tile([0.0, 0.0, 1.0], (15, 1))
    (person,) = tracker._emit(track, seen, np.ones(15), 1 / 30, view, no_pixels, np.zeros(0, np.uint8), facing)
    assert np.isfinite(person.joints).all()


def test_track_uses_the_camera_process_on_long_recordings_only():
    cfg = load(RuntimeConfig, None)
    assert not track.uses_camera_process(cfg, cfg.camera_process_min_frames - 1)
    assert track.uses_camera_process(cfg, cfg.camera_process_min_frames)
    assert not track.uses_camera_process(load(RuntimeConfig, None, {"camera_process": False}), 10_000)
    assert not track.uses_camera_process(load(RuntimeConfig, None, {"method": "single-raw"}), 10_000)


def test_track_through_the_camera_process_writes_what_one_process_writes(recording, tmp_path):
    outs = {}
    for name, overrides in (("one", {"camera_process": False}), ("two", {"camera_process_min_frames": 0})):
        cfg = load(RuntimeConfig, None, {"recording": str(recording), "out": str(tmp_path / name), **overrides})
        outs[name] = track.main(cfg, classifier=SilhouetteClassifier())
    assert (tmp_path / "one" / "skeletons.jsonl").read_bytes() == (tmp_path / "two" / "skeletons.jsonl").read_bytes()
    assert outs["two"]["background"].is_file() and outs["two"]["frames"] == 4


def test_cameras_of_another_focal_length_give_the_forest_its_training_view():
    """A person seen by Kinect v2 cameras (fx 365) is drawn in the virtual view as large as by Kinect v1 ones (fx
    525, the stand-in forest's training view): the forest's probes are offsets in pixel-metres learnt at 525."""
    from depthskel.camera import KINECT_V1, KINECT_V2

    scene = Scene(people=[Mannequin(0.1, 0.2, 30.0)])
    heights = {}
    for name, intr in (("v1", KINECT_V1), ("v2", KINECT_V2)):
        rig = ring_rig(2, intrinsics=intr)
        tracker = methods.multi_fused(rig, SilhouetteClassifier(), load(RuntimeConfig, None))
        frames = _frames(rig, scene)
        for k in range(3):
            tracker.process(frames, k, k / 30)
        (view,) = [v.view for v in tracker.last_views]
        assert view.depth.shape == (480, 640) and view.intrinsics.fx == 525.0
        rows = np.nonzero((view.depth > 0).any(axis=1))[0]
        heights[name] = rows.max() - rows.min()
    # at the reference camera's 365 px the body would be 0.70 as tall
    assert abs(heights["v2"] - heights["v1"]) <= 0.05 * heights["v1"], heights


def test_a_lower_resolution_camera_samples_the_body_as_densely():
    """cloud.pixel_stride holds at fx 525: a 320x240 camera (fx 262.5) takes every 2nd pixel (1.5 rounded up), not
    every 3rd. Its detection of the same person has 9 / 16 of a 640x480 camera's points (every 3rd would be 9 / 36)."""
    from depthskel.camera import KINECT_V1

    scene = Scene(people=[Mannequin(0.1, 0.2, 30.0)])
    points = {}
    for name, intr in (("full", KINECT_V1), ("half", KINECT_V1.scaled(0.5))):
        rig = ring_rig(1, intrinsics=intr)
        tracker = methods.multi_fused(rig, SilhouetteClassifier(), load(RuntimeConfig, None))
        (det,) = tracker.camera_stage("cam0", _frames(rig, scene)["cam0"])
        points[name] = len(det.points_cam)
        assert tracker.background["cam0"].stride == {"full": 3, "half": 2}[name]
    assert 0.45 < points["half"] / points["full"] < 0.7, points


def test_a_camera_that_cuts_the_legs_off_gives_no_legs_to_the_combination():
    """``fuse.view_edge_m``: a camera 1.5 m from the person, 1.4 m up, sees them down to about 0.5 m; its own
    view's knees and ankles are at its image's edge (in the world frame the tracker fused, floor correction
    included), the far camera's and the cut camera's upper body are not; the fused view's knees and ankles are
    lost only when that camera is the one on the view's side."""
    from depthskel.camera import KINECT_V1, world_from_camera_look_at
    from depthskel.rig import CameraSpec, Rig

    far = ring_rig(2).cameras[1]
    near = CameraSpec("cam0", KINECT_V1,
                      world_from_camera_look_at(np.array([0.0, -1.5, 1.4]), np.array([0.0, 0.0, 1.2])))
    rig = Rig(cameras=(near, far), fps=30.0, reference="cam0")
    m = Mannequin(0.0, 0.0, -90.0)
    tracker = Tracker(rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"track.birth_hits": 1}))
    (p,) = tracker.process(_frames(rig, Scene(people=[m])), 0, 0.0)
    (person,) = tracker.last_fused
    legs = [JOINT_IDS[n] for n in ("knee_left", "knee_right", "ankle_left", "ankle_right")]
    cut = {d.camera: tracker._at_image_edge(d, np.eye(4), m.joints()[None])[0] for d in person.detections}
    assert np.nonzero(cut["cam0"])[0].tolist() == legs
    assert not cut["cam1"].any()
    assert np.linalg.norm(p.joints[legs] - m.joints()[legs], axis=1).max() < 0.1  # from the far camera
    # the fused view's legs: lost where the one camera on the virtual camera's side cuts them off (the far
    # camera sees their back), kept where the camera on that side sees them
    toward = {c.name: c.world_from_camera[:2, 3] - person.floor_xy for c in rig.cameras}
    assert np.nonzero(tracker._fused_legs_cut(person, m.joints()[None], toward["cam0"])[0])[0].tolist() == legs
    assert not tracker._fused_legs_cut(person, m.joints()[None], toward["cam1"]).any()


def test_each_view_is_fitted_on_its_own_before_the_combination():
    """``fuse.fit_views``: a view's wrist a metre from its elbow is pulled to forearm length before the views are
    combined, an implausible view (head below the hips) gives no estimates, and each view keeps its own lengths."""
    from runtime.skeleton import BONES, limb_prior

    rig = ring_rig(3)
    tracker = Tracker(rig, SilhouetteClassifier(), load(RuntimeConfig, None, {"track.birth_hits": 1}))
    track = tracker.tracks._new(np.zeros(2))
    track.standing_height = 1.75
    truth = Mannequin(0.0, 0.0, 0.0).joints()
    elbow, wrist = JOINT_IDS["elbow_left"], JOINT_IDS["wrist_left"]
    far = truth.copy()
    far[wrist] = truth[elbow] + np.array([0.0, 0.0, -1.0])  # one metre straight down from the elbow
    conf = np.full((1, len(truth)), 0.9)
    predicted = np.full(truth.shape, np.nan)
    joints, out_conf = tracker._fitted_view(track, "cam1", far[None], conf, predicted, 1 / 30, np.array([1.0, 0]))
    forearm = limb_prior(1.75)[BONES.index((elbow, wrist))]
    assert np.linalg.norm(joints[0, wrist] - joints[0, elbow]) <= 1.15 * forearm + 1e-6
    assert joints[0, wrist, 2] < truth[elbow, 2]  # still below the elbow, where the view saw it
    assert np.allclose(joints[0, JOINT_IDS["head"]], far[JOINT_IDS["head"]], atol=0.05)
    assert set(track.view_skeletons) == {"cam1"}
    upside_down = truth.copy()
    upside_down[:, 2] = 2.0 - upside_down[:, 2]
    joints, out_conf = tracker._fitted_view(track, "", upside_down[None], conf, predicted, 1 / 30, np.array([1.0, 0]))
    assert np.isnan(joints).all() and (out_conf == 0).all()
    assert set(track.view_skeletons) == {"cam1", ""}
