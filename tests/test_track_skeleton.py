"""A skeleton per track (runtime.skeleton): held bone lengths, left/right kept, implausible frames refused."""

from __future__ import annotations

import numpy as np
import pytest

from depthskel.joints import BONES, JOINT_IDS, MIRROR
from runtime.skeleton import (
    ANKLE_HEIGHT_FRACTION,
    TrackSkeleton,
    ankles_under_knees,
    bone_lengths,
    feet_above_floor,
    hips_below_stature,
    legs_apart,
    level_hips,
    limb_proportions,
    plausible,
    swap_limbs,
    views_legs_below_stature,
)
from support.mannequin import Mannequin

FPS = 30.0


def _walk(frames: int, rng, noise: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """True joints of a mannequin walking along +x at 1.2 m/s, and noisy measurements of them."""
    truth = np.array([Mannequin(x=1.2 * f / FPS, y=0.0, yaw_deg=0.0).joints() for f in range(frames)])
    return truth, truth + noise * rng.standard_normal(truth.shape)


def test_bone_lengths_are_held_within_1_cm_over_a_60_frame_walk():
    rng = np.random.default_rng(0)
    truth, measured = _walk(60, rng)
    skel = TrackSkeleton(hold_after_s=1.0)
    true_lengths = bone_lengths(truth[0])
    fitted = []
    for f in range(60):
        out = skel.step(measured[f], np.full(15, 0.8), np.full((15, 3), np.nan), 1.0 / FPS)
        assert out is not None
        fitted.append(bone_lengths(out[0]))
    held = np.array(fitted[31:])  # after the first second the lengths are held
    assert np.ptp(held, axis=0).max() < 0.01
    # medians of 30 frames of 2 cm noise per joint: within 2.5 cm of the truth (about 3 standard errors)
    assert np.abs(held - true_lengths).max() < 0.025
    # the measured (noisy) lengths vary far more than that
    assert np.ptp(np.array([bone_lengths(m) for m in measured]), axis=0).max() > 0.05


def test_legs_swapped_for_one_frame_come_out_unswapped():
    rng = np.random.default_rng(1)
    truth, measured = _walk(20, rng, noise=0.01)
    skel = TrackSkeleton(hold_after_s=0.3)
    swapped = measured[10][MIRROR]  # the forest called every left part right for one frame
    legs = [JOINT_IDS[n] for n in ("hip_left", "knee_left", "ankle_left", "hip_right", "knee_right", "ankle_right")]
    for f in range(20):
        frame = swapped if f == 10 else measured[f]
        # the track's prediction: last frame's truth moved on (what the alpha-beta filters give)
        predicted = truth[f] + 0.02 * rng.standard_normal((15, 3))
        joints, _ = skel.step(frame, np.full(15, 0.8), predicted, 1.0 / FPS)
        err = np.linalg.norm(joints[legs] - truth[f][legs], axis=1)
        assert err.max() < 0.05, (f, err)
    assert skel.swaps >= 2  # arms and legs of frame 10


def test_far_leg_voted_onto_the_near_one_for_a_few_frames_comes_out_apart():
    """The hidden right leg's knee and ankle measured on the left leg for frames 8-11 of a walk: the skeleton keeps
    both legs, the right one where the track predicts it, and the left one as measured."""
    rng = np.random.default_rng(2)
    truth, measured = _walk(16, rng, noise=0.01)
    knees = (JOINT_IDS["knee_left"], JOINT_IDS["knee_right"])
    ankles = (JOINT_IDS["ankle_left"], JOINT_IDS["ankle_right"])
    skel = TrackSkeleton(hold_after_s=0.2)
    for f in range(16):
        frame = measured[f].copy()
        if 8 <= f <= 11:
            frame[knees[1]] = frame[knees[0]] + [0.02, 0.03, 0.0]
            frame[ankles[1]] = frame[ankles[0]] + [-0.02, 0.02, 0.01]
        predicted = truth[f] + 0.02 * rng.standard_normal((15, 3))
        out = skel.step(frame, np.full(15, 0.8), predicted, 1.0 / FPS, apart=True)
        assert out is not None
        joints = out[0]
        for left, right in (knees, ankles):
            # within the prediction's noise and the length fit's pull (the legs are 0.2-0.3 m apart)
            assert np.linalg.norm(joints[right] - truth[f][right]) < 0.08, f
            assert np.linalg.norm(joints[left] - truth[f][left]) < 0.08, f
    apart = [np.linalg.norm(truth[f][right] - truth[f][left]) for f in range(8, 12) for left, right in (knees, ankles)]
    assert min(apart) > 0.15
    # without a prediction the collapsed pair stays as measured
    frame = measured[9].copy()
    frame[knees[1]] = frame[knees[0]] + [0.02, 0.03, 0.0]
    kept, _ = legs_apart(frame, np.full(15, 0.8), np.full((15, 3), np.nan))
    np.testing.assert_allclose(kept, frame)


def test_knees_together_where_the_track_has_them_together_are_left_alone():
    j = Mannequin().joints()
    knees = [JOINT_IDS["knee_left"], JOINT_IDS["knee_right"]]
    j[knees] = j[knees].mean(axis=0) + np.array([[0.0, 0.05, 0.0], [0.0, -0.05, 0.0]])  # 0.1 m apart
    out, conf = legs_apart(j, np.ones(15), j + 0.01)  # the prediction has them together too
    np.testing.assert_allclose(out, j)
    np.testing.assert_allclose(conf, 1.0)


def test_near_symmetric_limbs_are_not_swapped_on_noise():
    j = Mannequin().joints()
    out, _, swaps = swap_limbs(j + 0.01, np.ones(15), j)
    assert swaps == 0
    np.testing.assert_allclose(out, j + 0.01)


def test_an_upside_down_or_folded_skeleton_is_refused():
    j = Mannequin().joints()
    assert plausible(j, 0.55)
    flipped = j.copy()
    flipped[:, 2] = 2.0 - flipped[:, 2]
    assert not plausible(flipped, 0.55)
    folded = j.copy()
    folded[JOINT_IDS["neck"]] = folded[[JOINT_IDS["hip_left"], JOINT_IDS["hip_right"]]].mean(axis=0) + [0.1, 0, 0.1]
    assert not plausible(folded, 0.55)
    skel = TrackSkeleton()
    assert skel.step(flipped, np.ones(15), np.full((15, 3), np.nan), 1.0 / FPS) is None
    assert skel.refused == 1


def test_shins_learnt_short_while_the_feet_were_hidden_are_fitted_to_the_anthropometric_length():
    """cameras_3 of the suite: the first second without feet taught 20 cm shins and lifted every later ankle."""
    rng = np.random.default_rng(2)
    truth, measured = _walk(60, rng, noise=0.01)
    knees = [JOINT_IDS["knee_left"], JOINT_IDS["knee_right"]]
    ankles = [JOINT_IDS["ankle_left"], JOINT_IDS["ankle_right"]]
    hidden = measured.copy()
    # frames 0-29: the ankle estimates sit halfway up the shin (the shin's far end of a cut-off leg)
    hidden[:30, ankles] = 0.5 * (measured[:30, ankles] + measured[:30, knees])
    stature = 1.75  # the mannequin's standing height, as the tracker measures it on the cloud
    true_shin = np.linalg.norm(truth[0, ankles] - truth[0, knees], axis=1)
    errors = {}
    for prior in (False, True):
        skel = TrackSkeleton(hold_after_s=1.0)
        for f in range(60):
            joints, _ = skel.step(hidden[f], np.full(15, 0.8), np.full((15, 3), np.nan), 1.0 / FPS,
                                  stature=stature if prior else float("nan"))
        shin = np.linalg.norm(joints[ankles] - joints[knees], axis=1)
        errors[prior] = np.abs(shin - true_shin).max() / true_shin.max()
        if prior:  # held no shorter than LIMB_BOUNDS allows of Winter's 0.246 x stature
            assert np.all(shin >= 0.85 * 0.246 * stature - 1e-6), shin
    assert errors[False] > 0.4  # held at about half its length
    assert errors[True] < 0.15


def test_limb_prior_is_winters_fractions_of_stature():
    from runtime.skeleton import limb_prior

    prior = limb_prior(2.0)
    names = {(a, b): prior[k] for k, (a, b) in enumerate(BONES)}
    assert names[(JOINT_IDS["knee_left"], JOINT_IDS["ankle_left"])] == 2.0 * 0.246
    assert names[(JOINT_IDS["shoulder_right"], JOINT_IDS["elbow_right"])] == 2.0 * 0.186
    assert np.isnan(names[(JOINT_IDS["neck"], JOINT_IDS["head"])])


def test_limb_proportions_split_the_learnt_limb_in_winters_proportions():
    lengths = np.full(len(BONES), np.nan)
    bone = {(a, b): k for k, (a, b) in enumerate(BONES)}
    thigh = bone[(JOINT_IDS["hip_left"], JOINT_IDS["knee_left"])]
    shin = bone[(JOINT_IDS["knee_left"], JOINT_IDS["ankle_left"])]
    upper = bone[(JOINT_IDS["shoulder_right"], JOINT_IDS["elbow_right"])]
    fore = bone[(JOINT_IDS["elbow_right"], JOINT_IDS["wrist_right"])]
    neck = bone[(JOINT_IDS["neck"], JOINT_IDS["head"])]
    lengths[[thigh, shin, upper, fore, neck]] = [0.45, 0.39, 0.28, 0.31, 0.2]
    out = limb_proportions(lengths)
    # 0.84 m of leg in 0.245 : 0.246, 0.59 m of arm in 0.186 : 0.146 (Winter); the neck is not a limb
    assert out[thigh] == pytest.approx(0.84 * 0.245 / 0.491) and out[shin] == pytest.approx(0.84 * 0.246 / 0.491)
    assert out[upper] == pytest.approx(0.59 * 0.186 / 0.332) and out[fore] == pytest.approx(0.59 * 0.146 / 0.332)
    assert out[neck] == 0.2
    # a limb with one bone not learnt is left as it is
    assert np.isnan(out[bone[(JOINT_IDS["hip_right"], JOINT_IDS["knee_right"])]])
    with pytest.raises(ValueError, match="lengths"):
        limb_proportions(lengths[:5])


def test_knees_voted_low_along_the_leg_are_put_back_with_limb_proportions():
    # a walk whose knees are measured 4 cm low every frame: the thighs are learnt 4 cm long, the shins 4 cm short
    rng = np.random.default_rng(3)
    truth, measured = _walk(60, rng, noise=0.005)
    knees = [JOINT_IDS["knee_left"], JOINT_IDS["knee_right"]]
    measured[:, knees, 2] -= 0.04
    error = {}
    for proportions in (False, True):
        skel = TrackSkeleton(hold_after_s=1.0)
        fitted = [skel.step(measured[f], np.full(15, 0.8), np.full((15, 3), np.nan), 1.0 / FPS,
                            proportions=proportions)[0] for f in range(60)]
        error[proportions] = np.abs(np.array(fitted)[31:, knees, 2] - truth[31:, knees, 2]).mean()
    assert error[False] > 0.035  # the learnt lengths keep the knees low
    # right lengths: the fit shares the knee's 4 cm with the hip and the ankle (equal confidences), and the
    # mannequin's legs split 0.5 : 0.5 where Winter's split 0.499 : 0.501: the knees within a centimetre
    assert error[True] < 0.01


def test_an_ankle_through_the_floor_is_put_back_on_it():
    # a 1.70 m person facing +x: the fit left both ankles 0.2 m below the floor (votes learnt standing point down)
    stature, shin = 1.70, 0.246 * 1.70
    floor_z = ANKLE_HEIGHT_FRACTION * stature
    j = Mannequin(x=0.0, y=0.0, yaw_deg=0.0).joints()
    kl, al, kr, ar = (JOINT_IDS[n] for n in ("knee_left", "ankle_left", "knee_right", "ankle_right"))
    j[kl] = [0.0, 0.1, 0.19]  # kneeling: the left knee on the floor
    j[al] = [0.02, 0.1, 0.19 - shin]
    j[kr] = [0.0, -0.1, 0.35]  # standing, the leg fitted too long for this frame
    j[ar] = [0.03, -0.1, 0.35 - shin]
    out = feet_above_floor(j, np.array([shin, shin]), stature, backward=np.array([-1.0, 0.0]))
    # the kneeling shin lies back along the floor at its length, behind the person, the ankle level with the knee
    assert out[al][2] == pytest.approx(0.19)
    assert np.linalg.norm(out[al] - out[kl]) == pytest.approx(shin, abs=1e-6)
    assert out[al][0] < -0.3 and out[al][1] == pytest.approx(0.1)
    # the standing one is raised straight up
    np.testing.assert_allclose(out[ar], [0.03, -0.1, floor_z])
    # every other joint as it was; a standing ankle above the floor and a shin already on it are left alone
    others = [k for k in range(15) if k not in (al, ar)]
    np.testing.assert_array_equal(out[others], j[others])
    np.testing.assert_allclose(feet_above_floor(out, np.array([shin, shin]), stature), out, atol=1e-12)


def test_a_kneeling_ankle_voted_in_front_is_laid_behind_the_knee_level_with_it():
    # kneeling (knee 0.2 m up, facing +x) with the ankle voted forward and down, as from a standing shin: the shin
    # is put on the floor behind the person, at its length; without a facing, in the votes' horizontal direction
    stature, shin = 1.70, 0.246 * 1.70
    j = np.full((15, 3), np.nan)
    kl, al = JOINT_IDS["knee_left"], JOINT_IDS["ankle_left"]
    j[kl], j[al] = [0.0, 0.0, 0.2], [0.3, 0.0, 0.1]
    out = feet_above_floor(j, np.array([shin, np.nan]), stature, backward=np.array([-1.0, 0.0]))
    np.testing.assert_allclose(out[al], [-shin, 0.0, 0.2], atol=1e-9)
    out = feet_above_floor(j, np.array([shin, np.nan]), stature)
    np.testing.assert_allclose(out[al], [shin, 0.0, 0.2], atol=1e-9)


def test_a_hip_far_above_the_other_is_moved_beside_it():
    # the left hip voted 25 cm up (a hand's votes): moved where the prediction has it beside the right one
    truth = Mannequin(x=0.0, y=0.0, yaw_deg=0.0).joints()
    hl, hr = JOINT_IDS["hip_left"], JOINT_IDS["hip_right"]
    measured, conf = truth.copy(), np.full(15, 0.8)
    measured[hl] += [0.05, -0.1, 0.25]
    measured[hr] += [0.02, 0.0, 0.0]
    out, c = level_hips(measured, conf, truth)
    np.testing.assert_allclose(out[hl], measured[hr] + (truth[hl] - truth[hr]))
    np.testing.assert_array_equal(out[hr], measured[hr])
    assert c[hl] == pytest.approx(0.4) and c[hr] == pytest.approx(0.8)
    # without a prediction neither can be trusted; level hips are left alone
    out, c = level_hips(measured, conf, np.full((15, 3), np.nan))
    assert np.isnan(out[[hl, hr]]).all() and (c[[hl, hr]] == 0).all()
    out, c = level_hips(truth, conf, np.full((15, 3), np.nan))
    np.testing.assert_array_equal(out, truth)


def test_an_ankle_above_its_knee_takes_its_prediction():
    # the right ankle voted at hip height (a hand's pixels): the prediction stands in; without one it is dropped
    truth = Mannequin(x=0.0, y=0.0, yaw_deg=0.0).joints()
    kr, ar = JOINT_IDS["knee_right"], JOINT_IDS["ankle_right"]
    measured = truth.copy()
    measured[ar] = truth[kr] + [0.05, -0.1, 0.4]
    out, c = ankles_under_knees(measured, np.full(15, 0.8), truth)
    np.testing.assert_array_equal(out[ar], truth[ar])
    assert c[ar] == pytest.approx(0.4)
    others = [k for k in range(15) if k != ar]
    np.testing.assert_array_equal(out[others], measured[others])
    out, c = ankles_under_knees(measured, np.full(15, 0.8), np.full((15, 3), np.nan))
    assert np.isnan(out[ar]).all() and c[ar] == 0
    out, _ = ankles_under_knees(truth, np.full(15, 0.8), np.full((15, 3), np.nan))  # feet below the knees: kept
    np.testing.assert_array_equal(out, truth)
    under_a_dress = truth.copy()
    under_a_dress[ar] = truth[kr] + [0.0, 0.02, 0.03]  # voted just above the knee: no margin for it any more
    out, _ = ankles_under_knees(under_a_dress, np.full(15, 0.8), truth)
    np.testing.assert_array_equal(out[ar], truth[ar])


def test_two_ankles_on_one_foot_take_the_other_foot_a_view_saw():
    # a 1.70 m person facing +x with the right foot trailing 0.45 m behind: the fused view and the second camera
    # see the left foot only and put both ankles on it, the first camera sees the right foot and puts both there
    from runtime.skeleton import fuse_joint_estimates, separate_feet

    truth = Mannequin(x=0.0, y=0.0, yaw_deg=0.0).joints()
    kl, al, kr, ar = (JOINT_IDS[n] for n in ("knee_left", "ankle_left", "knee_right", "ankle_right"))
    truth[kr] = truth[kr] + [-0.12, 0.0, 0.0]
    truth[ar] = truth[kr] + [-0.35, 0.0, -0.3]
    views = np.repeat(truth[None], 3, axis=0)
    views[[0, 2], ar] = truth[al]
    views[1, al] = truth[ar]
    conf = np.array([[0.7] * 15, [0.45] * 15, [0.4] * 15])
    fused, fused_conf = fuse_joint_estimates(views, conf)
    assert np.linalg.norm(fused[ar] - truth[al]) < 1e-9  # the weighted median: two views against one
    out, out_conf = separate_feet(fused, fused_conf, views, conf)
    np.testing.assert_allclose(out[[al, ar]], truth[[al, ar]], atol=1e-9)
    assert out_conf[ar] == pytest.approx(0.45)
    others = [k for k in range(15) if k not in (al, ar)]
    np.testing.assert_array_equal(out[others], fused[others])


def test_feet_together_with_no_view_of_another_foot_stay_together():
    from runtime.skeleton import separate_feet

    truth = Mannequin(x=0.0, y=0.0, yaw_deg=0.0).joints()
    al, ar = JOINT_IDS["ankle_left"], JOINT_IDS["ankle_right"]
    truth[ar] = truth[al] + [0.0, -0.05, 0.0]  # feet together, 5 cm apart
    views = np.repeat(truth[None], 2, axis=0) + np.random.default_rng(0).normal(0.0, 0.01, (2, 15, 3))
    conf = np.full((2, 15), 0.6)
    out, _ = separate_feet(truth, conf[0], views, conf)
    np.testing.assert_array_equal(out, truth)
    # a far-off estimate that no knee could reach is not taken for a foot either, nor one up at the knee
    for stray in ([1.5, 0.0, 0.0], [0.0, 0.0, 0.45]):
        views[1, ar] = truth[ar] + stray
        out, _ = separate_feet(truth, conf[0], views, conf)
        np.testing.assert_array_equal(out, truth)


def test_scattered_candidates_for_the_other_foot_give_the_surest_of_them():
    # both ankles on the left foot, the right one trailing 0.3 m behind; three views saw a second foot at three
    # places 0.3 m apart (their per-coordinate median lies 0.3 m from each): the surest one is the other foot
    from runtime.skeleton import separate_feet

    truth = Mannequin(x=0.0, y=0.0, yaw_deg=0.0).joints()
    al, ar = JOINT_IDS["ankle_left"], JOINT_IDS["ankle_right"]
    truth[ar] = truth[ar] + [-0.3, 0.0, 0.1]
    fused = truth.copy()
    fused[ar] = truth[al]
    views = np.repeat(fused[None], 4, axis=0)
    views[1, ar] = truth[ar]
    views[2, ar] = truth[ar] + [-0.3, -0.3, 0.0]
    views[3, ar] = truth[ar] + [0.3, -0.3, 0.0]
    conf = np.full((4, 15), 0.5)
    conf[1:, ar] = [0.6, 0.35, 0.35]
    out, out_conf = separate_feet(fused, conf[0], views, conf, outlier_m=0.15)
    np.testing.assert_allclose(out[ar], truth[ar], atol=1e-9)
    assert out_conf[ar] == pytest.approx(0.6)


def _leg_pose(thigh_deg: float, knee_flexion_deg: float, forward=(1.0, 0.0)) -> np.ndarray:
    """A 1.70 m mannequin's joints with the left leg posed in its sagittal plane: the thigh swung forward by
    ``thigh_deg`` from straight down, the knee bent back (flexion) by ``knee_flexion_deg``."""
    j = Mannequin(x=0.0, y=0.0, yaw_deg=float(np.degrees(np.arctan2(forward[1], forward[0])))).joints()
    hip, knee, ankle = (JOINT_IDS[n] for n in ("hip_left", "knee_left", "ankle_left"))
    f = np.array([forward[0], forward[1], 0.0])
    down = np.array([0.0, 0.0, -1.0])

    def along(deg):
        return np.cos(np.radians(deg)) * down + np.sin(np.radians(deg)) * f

    j[knee] = j[hip] + 0.42 * along(thigh_deg)
    j[ankle] = j[knee] + 0.42 * along(thigh_deg - knee_flexion_deg)
    return j


@pytest.mark.parametrize("thigh, flexion", [(0, 0), (25, 5), (-20, 40), (10, 60), (0, 95), (80, 90), (70, 0)])
def test_knees_bent_as_knees_bend_are_left_alone(thigh, flexion):
    # standing, heel strike, push-off, swing, kneeling, sitting, a straight-legged kick: none bends a knee forward
    from runtime.skeleton import knees_within_limit

    for forward in ((1.0, 0.0), (0.0, -1.0), (np.sqrt(0.5), np.sqrt(0.5))):
        j = _leg_pose(thigh, flexion, forward)
        out, c = knees_within_limit(j, np.ones(15), np.full((15, 3), np.nan), np.array(forward))
        np.testing.assert_array_equal(out, j)


def test_a_view_that_takes_the_trailing_foot_for_the_leading_one_is_left_out():
    # walking along -y: the left leg trails (thigh 15 degrees back, knee bent 45); two views see its foot, one puts
    # it forward of the knee (the leading foot's depth, the knee bent 60 degrees the wrong way)
    from runtime.skeleton import fuse_joint_estimates, views_within_knee_limit

    forward = np.array([0.0, -1.0])
    truth = _leg_pose(-15, 45, forward)
    wrong = _leg_pose(-15, -60, forward)
    ankle = JOINT_IDS["ankle_left"]
    views = np.repeat(truth[None], 3, axis=0)
    views[0, ankle] = wrong[ankle]
    conf = np.array([[0.6] * 15, [0.4] * 15, [0.2] * 15])
    fused, _ = fuse_joint_estimates(views, conf)
    kept = views_within_knee_limit(views, conf, fused, forward)
    assert kept[0, ankle] == 0.0 and (kept[1:, ankle] > 0).all()
    assert (np.delete(kept, ankle, axis=1) == np.delete(conf, ankle, axis=1)).all()
    again, _ = fuse_joint_estimates(views, kept)
    np.testing.assert_allclose(again[ankle], truth[ankle], atol=1e-9)


def test_an_ankle_bent_the_wrong_way_takes_its_prediction():
    from runtime.skeleton import knees_within_limit

    forward = np.array([1.0, 0.0])
    truth, wrong = _leg_pose(-15, 45, forward), _leg_pose(-15, -60, forward)
    ankle = JOINT_IDS["ankle_left"]
    frame = truth.copy()
    frame[ankle] = wrong[ankle]
    out, c = knees_within_limit(frame, np.ones(15), truth, forward)
    np.testing.assert_allclose(out[ankle], truth[ankle])
    assert c[ankle] == 0.5
    # a prediction bent the wrong way too is no better: the ankle is dropped
    out, c = knees_within_limit(frame, np.ones(15), wrong, forward)
    assert np.isnan(out[ankle]).all() and c[ankle] == 0.0


def test_hips_above_a_standing_persons_are_put_down_and_lower_ones_are_left():
    m = Mannequin(height=1.8)
    j = m.joints()
    left, right, neck, torso = (JOINT_IDS[n] for n in ("hip_left", "hip_right", "neck", "torso"))
    conf = np.ones(15)
    # the A-pose's belly labelled hip: both hips 0.3 m up, right on the floor plane
    high = j.copy()
    high[[left, right], 2] += 0.3
    got, c = hips_below_stature(high, conf, 1.8)
    assert np.allclose(got[[left, right], 2], 0.53 * 1.8)
    assert np.allclose(got[[left, right], :2], high[[left, right], :2]) and np.allclose(c[[left, right]], 0.5)
    assert np.allclose(got[torso], 0.5 * (got[neck] + got[[left, right]].mean(axis=0)))
    # a crouch lowers the hips: nothing to do; nor without a stature
    low = j.copy()
    low[[left, right], 2] = 0.5
    for joints, stature in ((j, 1.8), (low, 1.8), (high, float("nan"))):
        got, c = hips_below_stature(joints, conf, stature)
        assert np.array_equal(got, joints) and np.array_equal(c, conf)


def test_a_view_that_votes_the_knees_at_chest_height_is_left_out_of_the_combination():
    """Oblique frames 27-33: one view of three put the hips at 1.48 m and a knee at 1.2 m; the other two saw them."""
    from runtime.skeleton import fuse_joint_estimates

    truth = Mannequin().joints()  # 1.75 m tall, standing
    views = np.repeat(truth[None], 3, axis=0) + 0.01 * np.random.default_rng(3).standard_normal((3, 15, 3))
    wrong = [JOINT_IDS[n] for n in ("hip_left", "hip_right", "knee_left", "knee_right")]
    views[0, wrong, 2] += 0.5
    views[1, JOINT_IDS["knee_right"], 2] += 0.7  # a second view wrong on one knee: the median goes with the two
    conf = np.full((3, 15), 0.5)
    conf[0] = 0.9
    stature = truth[JOINT_IDS["head"], 2] + 0.1
    kept = views_legs_below_stature(views, conf, stature)
    assert (kept[0, wrong] == 0).all() and kept[1, JOINT_IDS["knee_right"]] == 0
    assert kept[0, JOINT_IDS["torso"]] == 0  # the midpoint of the neck and those hips
    others = wrong + [JOINT_IDS["torso"]]
    np.testing.assert_array_equal(np.delete(kept[0], others), np.delete(conf[0], others))
    fused, _ = fuse_joint_estimates(views, kept)
    assert np.linalg.norm(fused[wrong] - truth[wrong], axis=1).max() < 0.03
    unguarded, _ = fuse_joint_estimates(views, conf)
    assert np.linalg.norm(unguarded[wrong] - truth[wrong], axis=1).max() > 0.3


def test_fit_lengths_kernel_is_the_projection_bone_after_bone():
    """The numba kernel does what the Python loop it replaced did: each bone in turn, round after round, the
    correction shared by the inverse confidences (the shoulders' scaled by SHOULDER_GIVE); unknown joints and
    lengths are left alone."""
    from runtime.skeleton import BONES, MIN_CONFIDENCE, SHOULDER_GIVE, fit_lengths

    def reference(joints, conf, lengths, rounds):
        x = joints.copy()
        give = 1.0 / np.maximum(conf, MIN_CONFIDENCE)
        give[[JOINT_IDS["shoulder_left"], JOINT_IDS["shoulder_right"]]] *= SHOULDER_GIVE
        for _ in range(rounds):
            for (a, b), length in zip(BONES, lengths, strict=True):
                d = x[b] - x[a]
                cur = float(np.linalg.norm(d))
                if not np.isfinite(length) or not np.isfinite(cur) or cur < 1e-9:
                    continue
                corr = (cur - length) / cur * d
                x[a] += corr * give[a] / (give[a] + give[b])
                x[b] -= corr * give[b] / (give[a] + give[b])
        return x

    rng = np.random.default_rng(7)
    for _ in range(50):
        joints = rng.normal(0.0, 0.3, (15, 3)) + [2.0, 1.0, 1.0]
        joints[rng.uniform(size=15) < 0.1] = np.nan
        conf = rng.uniform(0.0, 1.0, 15)
        lengths = rng.uniform(0.1, 0.5, len(BONES))
        lengths[rng.uniform(size=len(BONES)) < 0.2] = np.nan
        got, want = fit_lengths(joints, conf, lengths, rounds=10), reference(joints, conf, lengths, 10)
        assert np.array_equal(np.isnan(got), np.isnan(want))
        assert np.allclose(got, want, atol=1e-12, equal_nan=True)
    with pytest.raises(ValueError, match="lengths"):
        fit_lengths(joints, conf, lengths[:-1])


def test_an_upper_arm_fitted_longer_moves_the_elbow_more_than_the_shoulder():
    from runtime.skeleton import BONES, SHOULDER_GIVE, fit_lengths

    joints = np.full((15, 3), np.nan)
    shoulder, elbow = JOINT_IDS["shoulder_left"], JOINT_IDS["elbow_left"]
    joints[shoulder], joints[elbow] = [0.0, 0.2, 1.4], [0.0, 0.2, 1.1]  # 0.30 m, hanging
    lengths = np.full(len(BONES), np.nan)
    lengths[BONES.index((shoulder, elbow))] = 0.35
    out = fit_lengths(joints, np.full(15, 0.8), lengths, rounds=1)
    # equal confidences: the shoulder takes 0.25 / 1.25 of the 5 cm, the elbow the rest
    assert SHOULDER_GIVE == 0.25
    assert out[shoulder][2] == pytest.approx(1.41) and out[elbow][2] == pytest.approx(1.06)


def test_a_view_wrong_as_a_whole_stands_for_less_in_the_second_combination():
    """``fuse.view_agreement_m``: three views, one shifted 10 cm at every joint (inside the 15 cm outlier
    distance, so the per-joint test keeps it): once combined it pulls every joint 3.3 cm its way; weighted by
    its agreement with that first combination (the two right views 3.3 cm from it, standing 1 / (1 + (3.3 / 5)^2)
    = 0.69; the shifted one 6.7 cm, 0.36) it pulls 2.1 cm."""
    from runtime.skeleton import fuse_joint_estimates, view_agreement

    truth = Mannequin(2.0, 1.0, 30.0).joints()
    views = np.stack([truth, truth, truth + [0.1, 0.0, 0.0]])
    conf = np.full((3, 15), 0.8)
    once, _ = fuse_joint_estimates(views, conf, 0.15)
    assert np.allclose(once - truth, [0.1 / 3, 0.0, 0.0])
    standing = view_agreement(views, once, 0.05)
    right, shifted = 1 / (1 + (0.1 / 3 / 0.05) ** 2), 1 / (1 + (0.2 / 3 / 0.05) ** 2)
    assert np.allclose(standing, [right, right, shifted])
    twice, _ = fuse_joint_estimates(views, conf, 0.15, weights=standing)
    assert np.allclose(twice - truth, [0.1 * shifted / (2 * right + shifted), 0.0, 0.0])  # 2.1 cm
    assert view_agreement(np.full((1, 15, 3), np.nan), once, 0.05).tolist() == [1.0]
    with pytest.raises(ValueError, match="scale_m"):
        view_agreement(views, once, 0.0)


def test_fuse_joint_estimates_kernel_is_the_loop_over_joints():
    """The numba kernel of the combination gives exactly what the loop over the joints it replaced gave: per
    joint the weighted median, the estimates within the outlier distance of it averaged by weight, the surest
    of the first most weighted estimate when all are dropped; ties, NaN joints and low confidences included."""
    from runtime.skeleton import DISPUTED_CONFIDENCE, fuse_joint_estimates, weighted_median

    def reference(joints, confidence, outlier_m, min_confidence, standing):
        fused, fused_conf = np.full((15, 3), np.nan), np.zeros(15)
        usable = np.isfinite(joints).all(axis=2) & np.isfinite(confidence) & (confidence > min_confidence)
        for j in range(15):
            idx = np.flatnonzero(usable[:, j])
            if len(idx) == 0:
                continue
            p, c = joints[idx, j], confidence[idx, j]
            w = c * standing[idx]
            keep = np.linalg.norm(p - weighted_median(p, w), axis=1) <= outlier_m
            if not keep.any():
                best = int(np.argmax(w))
                fused[j], fused_conf[j] = p[best], c[best] * DISPUTED_CONFIDENCE
                continue
            fused[j] = (w[keep, None] * p[keep]).sum(axis=0) / w[keep].sum()
            fused_conf[j] = float(np.clip(c[keep].max(), 0.0, 1.0))
        return fused, fused_conf

    rng = np.random.default_rng(11)
    for trial in range(400):
        k = int(rng.integers(1, 7))
        joints = rng.normal(0.0, 0.1, (k, 15, 3)) + [2.0, 1.0, 1.0]
        if trial % 3 == 0:  # views that mostly agree
            joints[1:] = joints[:1] + rng.normal(0.0, 0.02, (k - 1, 15, 3))
        conf = rng.uniform(0.0, 1.0, (k, 15))
        if trial % 5 == 0:
            conf[:] = 0.5  # equal weights: the median's ties
        conf[rng.uniform(size=(k, 15)) < 0.1] = 0.01
        joints[rng.uniform(size=(k, 15)) < 0.1] = np.nan
        standing = rng.uniform(0.2, 2.0, k) if trial % 2 else np.ones(k)
        got = fuse_joint_estimates(joints, conf, 0.15, 0.05, standing)
        want = reference(joints, conf, 0.15, 0.05, standing)
        assert np.array_equal(got[0], want[0], equal_nan=True) and np.array_equal(got[1], want[1])
