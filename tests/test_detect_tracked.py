"""A tracked person stays detected through poses the object tests reject; new tracks still need every test."""

import dataclasses

import numpy as np
import pytest

from depthskel.config import load
from runtime.cloud import camera_cloud
from runtime.config import RuntimeConfig
from runtime.detect import KEPT_BY_TRACK, detect_people, person_test, shape_descriptors
from runtime.fuse import fuse
from runtime.tracker import PeopleSnapshot, Tracker
from support.mannequin import Box, Mannequin, Scene, SilhouetteClassifier, render, ring_rig

RIG = ring_rig(1, radius=3.0)


@pytest.fixture
def cfg():
    return load(RuntimeConfig, None)


def _cloud(scene, cfg):
    cam = RIG.cameras[0]
    depth, _ = render(scene, cam)
    return camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera, cfg.cloud)


def _heads_too_narrow(cfg):
    """A detect config whose head test every mannequin fails (as a person bending over fails the real one)."""
    return dataclasses.replace(cfg.detect, head_width_range=(0.02, 0.05))


def test_a_cluster_failing_the_object_tests_is_kept_only_near_a_sure_track(cfg):
    cloud = _cloud(Scene(people=[Mannequin(0.2, -0.1, 0.0)]), cfg)
    strict = _heads_too_narrow(cfg)
    assert len(detect_people(cloud, cfg.detect)) == 1
    assert detect_people(cloud, strict) == []
    assert detect_people(cloud, strict, np.zeros((0, 2))) == []
    assert detect_people(cloud, strict, np.array([[0.2 + 0.8, -0.1]])) == []  # beyond keep_tracked_radius (0.5)
    (det,) = detect_people(cloud, strict, np.array([[0.2 + 0.3, -0.1]]))
    # the whole cluster: the same points as the detection the full tests make with a head they accept
    (full,) = detect_people(cloud, cfg.detect)
    assert len(det.points_world) == len(full.points_world)
    assert det.floor_xy == pytest.approx(full.floor_xy)
    assert detect_people(cloud, dataclasses.replace(strict, keep_tracked_radius=0.0), np.array([[0.2, -0.1]])) == []


def test_the_kept_cluster_still_needs_the_tests_a_pose_does_not_fail(cfg):
    strict = _heads_too_narrow(cfg)
    low = _cloud(Scene(boxes=[Box(0.0, 0.0, (0.4, 0.4, 0.5))]), cfg)  # 0.5 m: lower than a kneeling person
    assert detect_people(low, strict, np.zeros((1, 2))) == []
    (det,) = detect_people(_cloud(Scene(people=[Mannequin(0.0, 0.0, 0.0)]), cfg), cfg.detect)
    desc = shape_descriptors(det.cloud, strict)
    assert not person_test(desc, strict)[0]
    assert person_test(desc, strict, tracked=True) == (True, "")
    wide = dataclasses.replace(strict, max_width=desc["width"] - 0.05)
    assert person_test(desc, wide, tracked=True)[1].startswith("width")
    crouching = dict(desc, top=0.8)
    assert person_test(crouching, strict, tracked=True)[0] and not person_test(crouching, strict)[0]
    # ... all the object tests are left out for a tracked cluster, as reject_objects off does
    thin = dataclasses.replace(strict, min_torso_width=desc["torso_min_width"] + 0.1)
    assert not person_test(desc, thin)[0] and person_test(desc, thin, tracked=True)[0]
    (kept,) = detect_people(_cloud(Scene(people=[Mannequin(0.0, 0.0, 0.0)]), cfg), thin, np.zeros((1, 2)))
    assert kept.descriptors[KEPT_BY_TRACK] == 1.0 and KEPT_BY_TRACK not in det.descriptors


def test_the_fusion_leaves_a_kept_detection_out_where_another_camera_passed(cfg):
    """Two cameras see a person; one of them kept its detection only for the track: the person is the other
    camera's view alone. A kept detection with no passing one beside it is fused as it is."""
    rig = ring_rig(2, radius=3.0)
    scene = Scene(people=[Mannequin(0.1, 0.0, 0.0)])
    dets = {}
    for cam in rig.cameras:
        depth, _ = render(scene, cam)
        cloud = camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera, cfg.cloud)
        dets[cam.name] = detect_people(cloud, cfg.detect)
    a, b = (c.name for c in rig.cameras)
    dets[b][0].descriptors[KEPT_BY_TRACK] = 1.0
    (person,) = fuse(dets, [a, b], cfg.fuse)
    assert [d.camera for d in person.detections] == [a]
    (alone,) = fuse({b: dets[b]}, [b], cfg.fuse)
    assert [d.camera for d in alone.detections] == [b]


def test_a_sure_track_is_kept_while_its_pose_fails_and_no_new_track_is_born(cfg):
    """Frames 0-5 pass every test; from frame 6 the head test fails for everybody (the detect config is swapped,
    standing in for a pose it rejects): the tracked person goes on being reported, a person who walks in then is
    not born until the tests pass again."""
    tracker = Tracker(RIG, SilhouetteClassifier(), cfg)
    full_tests, rng, ids = cfg.detect, np.random.default_rng(0), []
    for i in range(14):
        people = [Mannequin(0.0, 0.0, 0.0)] + ([Mannequin(-0.9, 1.2, 0.0)] if i >= 8 else [])
        if i == 6:
            tracker.config.detect = _heads_too_narrow(cfg)
        if i == 12:
            tracker.config.detect = full_tests
        depth = {c.name: render(Scene(people=people), c, noise=True, random_state=rng)[0] for c in RIG.cameras}
        ids.append(sorted(p.id for p in tracker.process(depth, i, i / RIG.fps)))
    first = ids[0][0]
    assert all(first in frame for frame in ids), ids
    assert all(frame == [first] for frame in ids[:12]), ids  # the newcomer of frames 8-11 is not born
    assert len(ids[13]) == 2, ids  # ... and is once the tests pass again
    assert tracker.tracks.tracks[0].sure


def test_the_snapshot_carries_which_tracks_are_sure():
    tracker = Tracker(RIG, SilhouetteClassifier(), load(RuntimeConfig, None))
    depth = {c.name: render(Scene(people=[Mannequin()]), c)[0] for c in RIG.cameras}
    for i in range(4):
        tracker.process(depth, i, i / RIG.fps)
    xy, seen, sure = tracker.tracked_people(4 / RIG.fps)
    assert xy.shape == (1, 2) and seen.tolist() == [True] and sure.tolist() == [True]
    assert PeopleSnapshot.empty().at(0.0)[2].shape == (0,)
