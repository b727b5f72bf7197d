"""The front/back policy (runtime.frontalize.decide_facing): a wrong facing does not persist."""

from __future__ import annotations

import dataclasses

import numpy as np

from depthskel.config import load
from runtime.cloud import camera_cloud
from runtime.config import RuntimeConfig
from runtime.detect import detect_people
from runtime.frontalize import UPRIGHT_FRACTION, decide_facing
from support.mannequin import Mannequin, Scene, render, ring_rig

FPS = 30.0


def _cloud(person, cameras=1):
    cfg = load(RuntimeConfig, None)
    rig = ring_rig(cameras)
    clouds = []
    for cam in rig.cameras:
        depth, _ = render(Scene(people=[person]), cam)
        (det,) = detect_people(camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera, cfg.cloud),
                               cfg.detect)
        clouds.append(det.cloud)
    return np.concatenate(clouds), cfg.frontalize, rig


def _stand_still(cloud, rig, fcfg, heading, scores=None, frames=60, seen_by=None, front_probability=None):
    """A one-camera track carrying ``heading`` for ``frames`` frames of the same cloud, the forest (``scores``)
    asked every ``recheck_s`` (``seen_by``, ``front_probability`` as decide_facing's): the headings, frame by
    frame."""
    headings, against, since = [], 0.0, 0.0
    for f in range(frames):
        since += 1.0 / FPS
        recheck = scores is not None and since >= fcfg.recheck_s
        if recheck:
            since = 0.0
        d = decide_facing(cloud, 1, np.zeros(2), rig.cameras[0].world_from_camera[:2, 3], heading, against,
                          np.zeros(2), 30 + f, 1.75, 1.0 / FPS, fcfg, scores, recheck, seen_by=seen_by,
                          front_probability=front_probability)
        heading, against = d.facing, d.against_s
        headings.append(heading)
    return np.array(headings)


def _facing_one_camera():
    """A person facing the one camera of the rig (yaw -90: towards cam0 on the -y side): cloud, frontalize config,
    rig, the true facing, the camera's floor position."""
    cloud, fcfg, rig = _cloud(Mannequin(0.0, 0.0, -90.0))
    return cloud, fcfg, rig, np.array([0.0, -1.0]), rig.cameras[0].world_from_camera[:2, 3]


def _forest_surer_of(side, asked):
    """A stand-in for the forest's two views that is surer of the candidate along ``side``; calls go to ``asked``."""
    def scores(cands):
        asked.append(len(cands))
        return [0.6 if c @ side > 0 else 0.4 for c in cands]

    return scores


def _turned_within_a_second(headings, truth):
    right = np.flatnonzero(headings @ truth > 0)
    return len(right) > 0 and right[0] / FPS <= 1.0 and headings[-1] @ truth > 0.9  # and it stays right


def test_a_wrong_heading_of_someone_standing_still_is_turned_round_within_a_second():
    # one camera, a person facing it (yaw -90: towards cam0 on the -y side), the track born facing away;
    # the forest's two views say, at each recheck, that the side towards the camera is the front (as they can
    # where the two views differ); the feet are kept out so that only the rechecks can turn it
    cloud, fcfg, rig = _cloud(Mannequin(0.0, 0.0, -90.0))
    fcfg = dataclasses.replace(fcfg, feet_min_cameras=2)
    truth = np.array([0.0, -1.0])

    def scores(cands):
        return [0.6 if c @ truth > 0 else 0.4 for c in cands]

    assert _turned_within_a_second(_stand_still(cloud, rig, fcfg, -truth, scores), truth)
    # without rechecks (and without the feet) nothing turns it
    assert (_stand_still(cloud, rig, fcfg, -truth) @ truth < -0.9).all()


def test_with_feet_min_cameras_1_the_feet_of_one_camera_turn_a_wrong_heading_round():
    # one camera, the person facing it and standing still, the track born facing away, no forest at all: the
    # default keeps one camera's feet out (they point the true way in 29-100 % of the suite's frames)
    cloud, fcfg, rig = _cloud(Mannequin(0.0, 0.0, -90.0))
    truth = np.array([0.0, -1.0])
    assert (_stand_still(cloud, rig, fcfg, -truth) @ truth < -0.9).all()
    one = dataclasses.replace(fcfg, feet_min_cameras=1)
    assert _turned_within_a_second(_stand_still(cloud, rig, one, -truth), truth)


def test_mirror_image_views_neither_choose_at_birth_nor_vote_at_a_recheck_but_still_confirm():
    # one camera with the mirrored back view: the two candidate views are one view and its mirror image. A forest
    # "surer" of the wrong side is not asked at birth (the feet choose) nor at a recheck; a flip the evidence
    # calls for is still put to it
    cloud, fcfg, rig, truth, camera_xy = _facing_one_camera()
    asked = []
    wrong = _forest_surer_of(-truth, asked)

    forest = dataclasses.replace(fcfg, birth_facing="forest")
    birth = decide_facing(cloud, 1, np.zeros(2), camera_xy, None, 0.0, np.zeros(2), 0, 1.75, 1.0 / FPS, forest,
                          wrong, seen_by=camera_xy[None])
    assert birth.facing @ truth > 0.9 and birth.forest_choice is None and asked == []
    again = decide_facing(cloud, 1, np.zeros(2), camera_xy, birth.facing, 0.0, np.zeros(2), 30, 1.75, 1.0 / FPS,
                          fcfg, wrong, True, seen_by=camera_xy[None])
    assert again.facing @ truth > 0.9 and again.against_s == 0.0 and asked == []
    # without the cameras' positions (mirrored back view off) the same forest decides both
    assert decide_facing(cloud, 1, np.zeros(2), camera_xy, None, 0.0, np.zeros(2), 0, 1.75, 1.0 / FPS, forest,
                         wrong).facing @ truth < -0.9
    # the feet (one camera's, let in) call for a flip of a wrong heading: the rechecks say nothing, the flip is put
    # to the forest and, surer of the wrong heading, it keeps it
    one = dataclasses.replace(fcfg, feet_min_cameras=1)
    headings = _stand_still(cloud, rig, one, -truth, wrong, frames=30, seen_by=camera_xy[None])
    assert asked and headings[-1] @ truth < -0.9


def test_the_feet_vote_only_while_upright():
    # two cameras, facing +x; the track's tallest height says the person now stands well below it (crouching),
    # so the feet, which point the right way here, must not vote: the wrong heading is kept
    cloud, fcfg, rig = _cloud(Mannequin(0.0, 0.0, 0.0), cameras=2)
    truth = np.array([1.0, 0.0])
    top = float(cloud[:, 2].max())
    for standing, expect_flip in ((top, True), (top / (UPRIGHT_FRACTION - 0.1), False)):
        heading, against = -truth, 0.0
        for f in range(30):
            d = decide_facing(cloud, 2, np.zeros(2), rig.cameras[0].world_from_camera[:2, 3], heading, against,
                              np.zeros(2), 30 + f, standing, 1.0 / FPS, fcfg, None, False)
            heading, against = d.facing, d.against_s
        assert (heading @ truth > 0) == expect_flip


def test_the_forest_confirms_a_flip_the_feet_call_for():
    # two cameras, the feet pointing +x, the track carrying -x: the feet vote against it for flip_s; the flip is
    # made when the forest's two views agree with the feet or say nothing, and not when they prefer the carried side
    cloud, fcfg, rig = _cloud(Mannequin(0.0, 0.0, 0.0), cameras=2)
    feet_side = np.array([1.0, 0.0])
    for preferred, expect_flip in ((feet_side, True), (None, True), (-feet_side, False)):
        def scores(cands, preferred=preferred):
            return [0.5 if preferred is None else 0.6 if c @ preferred > 0 else 0.4 for c in cands]

        heading, against = -feet_side, 0.0
        for f in range(30):
            d = decide_facing(cloud, 2, np.zeros(2), rig.cameras[0].world_from_camera[:2, 3], heading, against,
                              np.zeros(2), 30 + f, float(cloud[:, 2].max()), 1.0 / FPS, fcfg, scores, False)
            heading, against = d.facing, d.against_s
        assert (heading @ feet_side > 0) == expect_flip, preferred


def test_the_front_back_classifier_turns_a_mirror_image_track_round_within_a_second():
    # one camera, mirrored back view on: the forest's two views are mirror images and say nothing; the classifier
    # of the camera's crop (forest/frontback.py) does: a track carrying the wrong heading is turned round within
    # a second, the forest (surer of the wrong side) never asked
    cloud, fcfg, rig, truth, camera_xy = _facing_one_camera()
    asked = []
    wrong_forest = _forest_surer_of(-truth, asked)

    def classifier(p_true):
        return lambda cands: np.array([p_true if c @ truth > 0 else 1.0 - p_true for c in cands])

    # not asked at birth (one frame of it is wrong too often): the feet choose, as without it
    birth = decide_facing(cloud, 1, np.zeros(2), camera_xy, None, 0.0, np.zeros(2), 0, 1.75, 1.0 / FPS,
                          dataclasses.replace(fcfg, birth_facing="forest"), wrong_forest, seen_by=camera_xy[None],
                          front_probability=classifier(0.1))
    assert birth.facing @ truth > 0.9 and asked == []
    headings = _stand_still(cloud, rig, fcfg, -truth, wrong_forest, seen_by=camera_xy[None],
                            front_probability=classifier(0.9))
    assert _turned_within_a_second(headings, truth) and asked == []
    # a classifier within frontback_margin of a coin flip does not vote: the wrong heading stays, and the
    # forest of mirror images is not asked in its place
    unsure = _stand_still(cloud, rig, fcfg, -truth, wrong_forest, seen_by=camera_xy[None],
                          front_probability=classifier(0.5 + 0.9 * fcfg.frontback_margin))
    assert (unsure @ truth < -0.9).all() and asked == []
    # no crop to classify (None): the policy without the classifier (here nothing turns it)
    assert (_stand_still(cloud, rig, fcfg, -truth, None, seen_by=camera_xy[None],
                         front_probability=lambda cands: None) @ truth < -0.9).all()
