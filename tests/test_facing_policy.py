"""The front/back policy (runtime.frontalize.decide_facing): a wrong facing does not persist."""

from __future__ import annotations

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


def test_a_wrong_heading_of_someone_standing_still_is_turned_round_within_a_second():
    # one camera, a person facing it (yaw -90: towards cam0 on the -y side), the track born facing away;
    # the forest's two views say, at each recheck, that the side towards the camera is the front
    cloud, fcfg, rig = _cloud(Mannequin(0.0, 0.0, -90.0))
    truth = np.array([0.0, -1.0])
    heading, against = -truth, 0.0

    def scores(cands):
        return [0.6 if c @ truth > 0 else 0.4 for c in cands]

    flipped_at = None
    since = 0.0
    for f in range(60):
        since += 1.0 / FPS
        recheck = since >= fcfg.recheck_s
        if recheck:
            since = 0.0
        d = decide_facing(cloud, 1, np.zeros(2), rig.cameras[0].world_from_camera[:2, 3], heading, against,
                          np.zeros(2), 30 + f, 1.75, 1.0 / FPS, fcfg, scores, recheck)
        heading, against = d.facing, d.against_s
        if flipped_at is None and heading @ truth > 0:
            flipped_at = f
    assert flipped_at is not None and flipped_at / FPS <= 1.0, flipped_at
    assert heading @ truth > 0.9  # and it stays right


def test_without_rechecks_nothing_turns_a_standing_person_round():
    cloud, fcfg, rig = _cloud(Mannequin(0.0, 0.0, -90.0))
    truth = np.array([0.0, -1.0])
    heading = -truth
    for f in range(60):
        d = decide_facing(cloud, 1, np.zeros(2), rig.cameras[0].world_from_camera[:2, 3], heading, 0.0,
                          np.zeros(2), 30 + f, 1.75, 1.0 / FPS, fcfg, None, False)
        heading = d.facing
    assert heading @ truth < -0.9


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
