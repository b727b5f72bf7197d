"""The per-camera background model (runtime/background.py) and its place in the tracker.

Scenes are the hand-made mannequin and boxes of ``support.mannequin`` seen by two
Kinect v1 cameras (640x480, fx = fy = 525) 3 m from the centre, 2.5 m high, with
Kinect depth noise; the classifier is the stand-in ``SilhouetteClassifier``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from depthskel.camera import points_from_pixels, transform_points
from depthskel.config import load
from depthskel.errors import DataError
from runtime.background import (
    BackgroundModel,
    BackgroundState,
    depth_tolerance,
    foreground_mask,
    load_models,
    save_models,
    tracked_masks,
    update_state,
    world_rays,
)
from runtime.config import BackgroundConfig, RuntimeConfig
from runtime.tracker import PeopleSnapshot, Tracker
from support.mannequin import (
    Box,
    Mannequin,
    Scene,
    SilhouetteClassifier,
    render,
    ring_rig,
)

CFG = BackgroundConfig()
STRIDE = 3


def _wall(depth: float, shape=(160, 214)) -> np.ndarray:
    return np.full(shape, depth, np.float32)


def _learned(depth: np.ndarray, config: BackgroundConfig = CFG) -> BackgroundState:
    state = BackgroundState.empty(depth.shape)
    update_state(state, depth, np.zeros(depth.shape, bool), config, absorb_frames=10, first=True)
    return state


def test_tolerance_is_the_kinect_noise():
    # 3 x (1.2 mm + 1.9 mm/m^2 x (3 - 0.4)^2) + 15 mm = 3 x 14.044 mm + 15 mm
    assert depth_tolerance(np.array([3.0]), CFG)[0] == pytest.approx(0.057132, abs=1e-5)
    assert depth_tolerance(np.array([0.4]), CFG)[0] == pytest.approx(3 * 0.0012 + 0.015, abs=1e-6)


def test_foreground_is_what_stands_in_front():
    rng = np.random.default_rng(1)
    state = _learned(_wall(3.0))
    assert state.known.all()
    frame = _wall(3.0) + rng.normal(0, 0.014, (160, 214)).astype(np.float32)  # 1 sigma of noise at 3 m
    frame[40:100, 50:80] = 2.5  # an object 50 cm in front
    frame[10, 10] = 2.5  # one stray pixel: noise, not an object
    fg = foreground_mask(frame, state, CFG)
    assert fg[42:98, 52:78].all()
    assert not fg[10, 10]
    assert fg.sum() <= 60 * 30  # the wall, noise included, is background
    frame[:] = 0.0
    assert not foreground_mask(frame, state, CFG).any()  # no measurement is never foreground


def test_depth_edges_that_jitter_by_a_pixel_are_background():
    depth = _wall(4.0)
    depth[:, :100] = 2.0  # a cupboard's edge at column 100
    state = _learned(depth)
    jittered = depth.copy()
    jittered[:, 100] = 2.0  # the edge pixel takes its neighbour's depth
    assert not foreground_mask(jittered, state, CFG).any()


def test_unknown_pixels_are_foreground_until_seen_free():
    config = dataclasses.replace(CFG, first_frame=False, learn_frames=3)
    state = BackgroundState.empty((160, 214))
    person = np.zeros((160, 214), bool)
    person[50:120, 90:120] = True
    wall = _wall(3.0)
    for _ in range(5):  # the person stands there every frame: never learned
        update_state(state, wall, person, config, absorb_frames=10)
    assert not state.known[person].any() and state.known[~person].all()
    assert foreground_mask(wall, state, config)[55:115, 95:115].all()
    for k in range(3):  # then the place is seen free
        update_state(state, wall, np.zeros_like(person), config, absorb_frames=10)
        assert state.known.all() == (k == 2)


def test_a_person_missed_now_and_then_is_not_learned():
    config = dataclasses.replace(CFG, first_frame=False, learn_frames=5, person_penalty=1)
    state = BackgroundState.empty((20, 20))
    person = np.ones((20, 20), bool)
    for k in range(60):  # detected in 2 of 3 frames
        update_state(state, _wall(2.0, (20, 20)), person if k % 3 else ~person, config, absorb_frames=1000)
    assert not state.known.any()


def test_what_was_in_front_and_left_is_replaced_by_the_farther_depth():
    depth = _wall(3.0)
    depth[50:100, 50:100] = 2.0  # a box at learning time
    state = _learned(depth)
    for _ in range(CFG.far_confirm_frames):
        assert np.all(state.depth[60, 60] == pytest.approx(2.0))
        update_state(state, _wall(3.0), np.zeros(depth.shape, bool), CFG, absorb_frames=10)
    assert state.depth[60, 60] == pytest.approx(3.0)


def test_a_new_static_surface_is_absorbed_after_the_set_frames():
    state = _learned(_wall(3.0))
    moved = _wall(3.0)
    moved[50:100, 50:100] = 2.2  # a chair pushed into view
    none = np.zeros(moved.shape, bool)
    for k in range(8):
        assert foreground_mask(moved, state, CFG)[55:95, 55:95].all(), k
        update_state(state, moved, none, CFG, absorb_frames=8)
    assert not foreground_mask(moved, state, CFG).any()


def test_tracked_masks_find_the_cylinder():
    rig = ring_rig(1, radius=3.0)
    cam = rig.cameras[0]
    people = Scene(people=[Mannequin(0.0, 0.0)])
    depth, labels = render(people, cam)
    empty, _ = render(Scene(), cam)
    grid, bg = depth[::STRIDE, ::STRIDE], empty[::STRIDE, ::STRIDE]
    rays, origin = world_rays(cam.intrinsics, cam.world_from_camera, STRIDE), cam.world_from_camera[:3, 3]
    reading, background = tracked_masks(grid, bg, np.array([[0.0, 0.0]]), [True], rays, origin, 0.4, (0.1, 2.3))
    body = labels[::STRIDE, ::STRIDE] > 0
    rows, cols = np.nonzero(body)
    pts = transform_points(cam.world_from_camera,
                           points_from_pixels(depth, np.stack([rows * STRIDE, cols * STRIDE], 1), cam.intrinsics))
    truth = (np.linalg.norm(pts[:, :2], axis=1) < 0.4) & (pts[:, 2] > 0.1) & (pts[:, 2] < 2.3)
    assert truth.mean() > 0.8  # the hands (reaching 0.44 m out) and the feet are outside
    assert np.array_equal(reading[rows, cols], truth)
    assert not reading[~body].any()  # the floor around it is not
    assert not background.any()  # the empty room's floor is no person
    _, person_bg = tracked_masks(grid, grid, np.array([[0.0, 0.0]]), [True], rays, origin, 0.4, (0.1, 2.3))
    assert np.array_equal(person_bg[rows, cols], truth)  # a background learned from the person is found
    _, not_seen = tracked_masks(grid, grid, np.array([[0.0, 0.0]]), [False], rays, origin, 0.4, (0.1, 2.3))
    assert not not_seen.any()  # only people seen last frame make the model forget


def test_save_and_load_round_trip(tmp_path):
    model = BackgroundModel((480, 640), STRIDE, CFG, fps=30.0)
    wall = np.full((480, 640), 3.0, np.float32)
    model.update(wall, [])
    path = save_models(tmp_path / "background.npz", {"cam0": model})
    back = load_models(path, {"cam0": (480, 640)}, STRIDE, CFG, 30.0)["cam0"]
    assert back.frames == 1 and back.state.known.all()
    assert np.array_equal(back.state.depth, model.state.depth)
    with pytest.raises(DataError, match="camera 'cam1'"):
        load_models(path, {"cam1": (480, 640)}, STRIDE, CFG, 30.0)
    with pytest.raises(DataError, match="stride"):
        load_models(path, {"cam0": (480, 640)}, 2, CFG, 30.0)
    with pytest.raises(DataError, match="image_shape"):
        load_models(path, {"cam0": (240, 320)}, STRIDE, CFG, 30.0)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError, match="not a background file"):
        load_models(tmp_path / "junk.npz", {"cam0": (480, 640)}, STRIDE, CFG, 30.0)


# -- scenes through the tracker -----------------------------------------------------------------

RIG = ring_rig(2, radius=3.0)


def _run(scenes, overrides=None, seed=3, spy=None):
    """Track scenes frame by frame; (tracker, persons per frame, depth frames); ``spy`` may wrap the tracker."""
    cfg = load(RuntimeConfig, None, overrides or {})
    tracker = Tracker(RIG, SilhouetteClassifier(), cfg)
    if spy is not None:
        tracker = spy(tracker)
    rng = np.random.default_rng(seed)
    out, frames = [], []
    for i, scene in enumerate(scenes):
        depth = {c.name: render(scene, c, noise=True, random_state=rng)[0] for c in RIG.cameras}
        out.append(tracker.process(depth, i, i / RIG.fps))
        frames.append(depth)
    return tracker, out, frames


def _pixels_of(scene_with, scene_without, cam):
    a, _ = render(scene_with, cam)
    b, _ = render(scene_without, cam)
    return (np.abs(a - b) > 0.05)[::STRIDE, ::STRIDE]


def test_static_clutter_next_to_a_walking_person_is_never_reported():
    clutter = Box(0.55, 0.45, (0.35, 0.3, 1.55), yaw_deg=20.0)  # person-sized, 25 cm from the path
    path = [(-0.7 + 0.07 * k, 0.0) for k in range(18)]
    scenes = [Scene(people=[Mannequin(x, y, yaw_deg=0.0)], boxes=[clutter]) for x, y in path]
    tracker, persons, frames = _run(scenes)
    for k, (people, (x, y)) in enumerate(zip(persons, path, strict=True)):
        for p in people:
            xy = np.nanmean(p.joints[:, :2], axis=0)
            assert np.linalg.norm(xy - (x, y)) < 0.35, (k, xy)  # every report is the walking person
    assert sum(len(p) for p in persons) >= len(path) - 2
    # the mechanism: after the first frame the clutter never reaches detection
    for cam in RIG.cameras:
        box_px = _pixels_of(scenes[-1], Scene(people=scenes[-1].people), cam)  # the box where it is seen
        model = tracker.background[cam.name]
        assert model.foreground(frames[-1][cam.name])[box_px].mean() < 0.02


def test_person_standing_still_from_the_first_frame_then_walking_away():
    still, walk = 12, 14
    path = [(0.0, 0.0)] * still + [(0.1 * (k + 1), 0.0) for k in range(walk)]  # then 1.4 m away, 0.1 m per frame
    scenes = [Scene(people=[Mannequin(x, y, yaw_deg=0.0)]) for x, y in path]
    tracker, persons, frames = _run(scenes)
    ids = set()
    for k, (people, (x, y)) in enumerate(zip(persons, path, strict=True)):
        if k == 0:
            continue  # reported after birth_hits = 2 frames
        assert len(people) == 1, (k, len(people))  # tracked throughout, and no ghost where they stood
        xy = np.nanmean(people[0].joints[:, :2], axis=0)
        assert np.linalg.norm(xy - (x, y)) < 0.3, (k, xy)
        ids.add(people[0].id)
    assert len(ids) == 1
    # where they stood is background once seen free
    for cam in RIG.cameras:
        stand_px = _pixels_of(Scene(people=[Mannequin(0.0, 0.0)]), Scene(), cam)
        gone_px = stand_px & ~_pixels_of(Scene(people=[Mannequin(*path[-1])]), Scene(), cam)
        assert tracker.background[cam.name].foreground(frames[-1][cam.name])[gone_px].mean() < 0.02


def test_a_chair_moved_mid_recording_stops_being_foreground_in_the_set_time():
    absorb_frames = 6
    before, after = Box(-0.9, 0.5, (0.45, 0.45, 0.9)), Box(-0.4, 0.9, (0.45, 0.45, 0.9), yaw_deg=30.0)
    person = Mannequin(0.8, -0.3, yaw_deg=90.0)
    moved_at, n = 4, 4 + absorb_frames + 3
    scenes = [Scene(people=[person], boxes=[before if k < moved_at else after]) for k in range(n)]
    overrides = {"background.absorb_s": absorb_frames / RIG.fps}
    cfg = load(RuntimeConfig, None, overrides)
    tracker = Tracker(RIG, SilhouetteClassifier(), cfg)
    rng = np.random.default_rng(5)
    chair_px = {c.name: _pixels_of(Scene(boxes=[after]), Scene(), c) for c in RIG.cameras}
    fractions = []
    for i, scene in enumerate(scenes):
        depth = {c.name: render(scene, c, noise=True, random_state=rng)[0] for c in RIG.cameras}
        fg = {c: tracker.background[c].foreground(depth[c]) for c in depth}  # what this frame sends to detection
        fractions.append(min(fg[c][chair_px[c]].mean() for c in depth if chair_px[c].any()))
        tracker.process(depth, i, i / RIG.fps)
    assert all(f > 0.9 for f in fractions[moved_at: moved_at + absorb_frames - 1]), fractions
    assert all(f < 0.05 for f in fractions[moved_at + absorb_frames:]), fractions


def test_no_background_flag_and_a_loaded_background(tmp_path):
    scenes = [Scene(people=[Mannequin(0.0, 0.0)], boxes=[Box(1.0, 0.8, (0.4, 0.4, 1.2))])] * 3
    tracker, _, frames = _run(scenes)
    path = tracker.save_background(tmp_path / "background.npz")
    off = Tracker(RIG, SilhouetteClassifier(), load(RuntimeConfig, None, {"background.enabled": False}))
    assert off.background == {} and off.save_background(tmp_path / "none.npz") is None
    loaded = Tracker(RIG, SilhouetteClassifier(), load(RuntimeConfig, None, {"background.file": str(path)}))
    for cam in RIG.cameras:
        assert np.array_equal(loaded.background[cam.name].state.known, tracker.background[cam.name].state.known)
        assert loaded.background[cam.name].foreground(frames[0][cam.name]).mean() < 0.1  # the person only


def _stand_then_walk_scenes():
    path = [(0.0, 0.0)] * 5 + [(0.12 * (k + 1), 0.05 * k) for k in range(7)]
    return [Scene(people=[Mannequin(x, y, yaw_deg=0.0)], boxes=[Box(-1.0, 1.0, (0.4, 0.4, 1.2))]) for x, y in path]


def _assert_same_run(sequential, tracker, streamed, got, frames):
    assert sorted(got) == list(range(len(frames)))
    assert sum(len(p) for p in sequential) >= len(frames) - 2
    for i, people in enumerate(sequential):
        assert [p.id for p in got[i]] == [p.id for p in people], i
        for a, b in zip(got[i], people, strict=True):
            assert np.array_equal(a.joints, b.joints, equal_nan=True), i
    for cam in RIG.cameras:  # the cameras' state is the tracker's again after the stream
        a, b = streamed.background[cam.name], tracker.background[cam.name]
        assert a.frames == b.frames == len(frames)
        assert np.array_equal(a.state.depth, b.state.depth, equal_nan=True)
        assert np.array_equal(a.state.evidence, b.state.evidence)
    assert len(streamed.times.frames) == len(frames) and all("detect" in f for f in streamed.times.frames)


def test_process_stream_gives_what_process_gives():
    """A frame's camera stages handed over ahead of the last frame's person stages: the same people are told to
    the background, the same persons come out, the same backgrounds are left."""
    from runtime.camera_process import InlineCameraStages

    told = {"process": [], "stream": []}  # the people each frame's camera stages are told of

    def spy(tracker, key):
        inner = tracker.camera_frame

        def camera_frame(depth, time, people=None):
            told[key].append(tracker.tracked_people(time, people))
            return inner(depth, time, people)
        tracker.camera_frame = camera_frame
        return tracker

    scenes = _stand_then_walk_scenes()
    tracker, sequential, frames = _run(scenes, spy=lambda t: spy(t, "process"))
    streamed = spy(Tracker(RIG, SilhouetteClassifier(), load(RuntimeConfig, None)), "stream")
    got = dict(streamed.process_stream(((i, i / RIG.fps, depth) for i, depth in enumerate(frames)),
                                       InlineCameraStages(streamed)))
    assert len(told["stream"]) == len(frames) and sum(len(seen) for _, seen, _ in told["stream"]) >= len(frames) - 3
    for a, b in zip(told["process"], told["stream"], strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    _assert_same_run(sequential, tracker, streamed, got, frames)


def test_camera_stages_in_a_worker_process_give_what_process_gives():
    scenes = _stand_then_walk_scenes()
    tracker, sequential, frames = _run(scenes)
    streamed = Tracker(RIG, SilhouetteClassifier(), load(RuntimeConfig, None))  # camera_process is on by default
    got = dict(streamed.process_stream((i, i / RIG.fps, depth) for i, depth in enumerate(frames)))
    _assert_same_run(sequential, tracker, streamed, got, frames)


def test_camera_stage_worker_reports_bad_frames_and_its_death():
    from runtime.camera_process import CameraStageProcess

    tracker = Tracker(RIG, SilhouetteClassifier(), load(RuntimeConfig, None))
    with CameraStageProcess(tracker) as stages:
        with pytest.raises(DataError, match="camera 'cam0': depth is 320x240; expected 640x480"):
            stages.submit({"cam0": np.zeros((240, 320), np.float32)}, 0.0, PeopleSnapshot.empty())
        stages._process.kill()
        stages._process.join(5.0)
        with pytest.raises(RuntimeError, match="camera-stage worker"):
            stages.submit({}, 0.0, PeopleSnapshot.empty())
            stages.result()
