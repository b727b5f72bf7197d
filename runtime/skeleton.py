"""A skeleton per track: bone lengths held, left and right kept, implausible frames refused.

The joints of one frame come from one virtual view and carry its errors: a
forearm 10 cm too long, the legs' labels swapped for a frame, a torso
folded in two by a wrong blob. A person's bones do not change length, so
each track keeps a :class:`TrackSkeleton`:

1. **Bone lengths** (:data:`depthskel.joints.BONES`) are the median of the
   lengths measured over the track's first ``hold_after_s`` seconds (only
   bones whose two joints were both estimated with confidence), then held.
2. **Left and right** of each limb (arm: shoulder, elbow, wrist; leg: hip,
   knee, ankle) are swapped when the swapped assignment lies clearly nearer
   the track's prediction (:func:`swap_limbs`): the forest's left/right
   confusions last a frame or two, the track's memory longer.
3. **The fit** (:func:`fit_lengths`): a few rounds of moving both ends of
   every bone along it until it has its held length, each end in inverse
   proportion to its confidence (a confident joint stays, a doubtful one
   moves); a small weighted least squares solved by projection, warm-started
   at the frame's joints.
4. **Plausibility** (:func:`plausible`): a skeleton upside down (head below
   the hips) or with its torso folded (neck to hips far shorter than held)
   is not emitted; the track's filters coast on their prediction instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from depthskel.errors import check_shape
from depthskel.joints import BONES, JOINT_IDS, JOINT_NAMES, N_JOINTS, TABLE1_GROUPS
from runtime.joints import set_torso

LIMBS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("shoulder_left", "elbow_left", "wrist_left"), ("shoulder_right", "elbow_right", "wrist_right")),
    (("hip_left", "knee_left", "ankle_left"), ("hip_right", "knee_right", "ankle_right")),
)
"""The left and right chains whose assignment :func:`swap_limbs` may exchange."""

LIMB_FRACTION_OF_STATURE: dict[tuple[str, str], float] = {
    ("shoulder", "elbow"): 0.186, ("elbow", "wrist"): 0.146, ("hip", "knee"): 0.245, ("knee", "ankle"): 0.246,
}
"""Segment lengths of the limbs as fractions of stature (Winter, Biomechanics and Motor Control of Human
Movement, 4th ed., 2009, fig. 4.1: upper arm 0.186, forearm 0.146, thigh 0.245, leg 0.246); the suite's
bodies measure 0.174-0.181, 0.145-0.151, 0.224-0.244 and 0.235-0.256."""

LIMB_BOUNDS = (0.85, 1.15)
"""A limb's held length stays within these multiples of its anthropometric length (:data:`LIMB_FRACTION_OF_STATURE`
times the track's standing height). Lengths learnt while the legs were out of view or hidden (cameras_3: the
feet unseen for the first second, the shins learnt at 20 cm) otherwise pulled every later ankle 12-15 cm up."""


_BONE_FRACTIONS = np.array([LIMB_FRACTION_OF_STATURE.get((JOINT_NAMES[a].split("_")[0], JOINT_NAMES[b].split("_")[0]),
                                                          np.nan) for a, b in BONES])
"""(n_bones,) :data:`LIMB_FRACTION_OF_STATURE` of each bone of :data:`depthskel.joints.BONES`, NaN for the others."""


def limb_prior(stature: float) -> np.ndarray:
    """(n_bones,) float64, metres: the anthropometric length of each limb bone, NaN for the others."""
    return _BONE_FRACTIONS * stature


_LIMB_BONE_PAIRS = np.array([(BONES.index((JOINT_IDS[a], JOINT_IDS[b])), BONES.index((JOINT_IDS[b], JOINT_IDS[c])))
                             for pair in LIMBS for a, b, c in pair])
"""(4, 2) int: (upper bone, lower bone) indices into :data:`depthskel.joints.BONES` of the four limbs (arms, then
legs)."""

_UPPER_SHARE = _BONE_FRACTIONS[_LIMB_BONE_PAIRS[:, 0]] / _BONE_FRACTIONS[_LIMB_BONE_PAIRS].sum(axis=1)
"""(4,) float64: the upper bone's share of each limb of :data:`_LIMB_BONE_PAIRS` in Winter's proportions."""


def limb_proportions(lengths: np.ndarray) -> np.ndarray:
    """Each limb's two bones given the sum of their lengths in :data:`LIMB_FRACTION_OF_STATURE`'s proportions.

    The forest's votes place the elbows and the knees along their limbs with
    a bias that the two bones' learnt lengths keep: with four cameras the
    suite's thighs were learnt 4 cm too long and the shins 3-4 cm too short
    (knees 3 cm low), the forearms 5 cm too long. The whole limb's length,
    shoulder to wrist or hip to ankle, is learnt well, and the split of a
    limb between its two bones varies little between adults (Winter: thigh
    0.245 and leg 0.246 of stature; the suite's cameras_4 and frontal bodies
    0.489 of the leg for the thigh, 0.545 of the arm for the upper arm), so
    the bones share the learnt sum in those proportions.

    Parameters
    ----------
    lengths : (n_bones,) float64, metres, one per bone of :data:`depthskel.joints.BONES` (NaN: not learnt)

    Returns
    -------
    lengths : (n_bones,) float64, metres; a limb with a bone not learnt is left as it is

    Examples
    --------
    >>> from depthskel.joints import BONES, JOINT_IDS
    >>> thigh = BONES.index((JOINT_IDS["hip_left"], JOINT_IDS["knee_left"]))
    >>> shin = BONES.index((JOINT_IDS["knee_left"], JOINT_IDS["ankle_left"]))
    >>> lengths = np.full(len(BONES), np.nan)
    >>> lengths[thigh], lengths[shin] = 0.45, 0.39
    >>> out = limb_proportions(lengths)
    >>> round(float(out[thigh]), 4), round(float(out[shin]), 4)
    (0.4191, 0.4209)
    """
    check_shape("lengths", lengths, (len(BONES),))
    out = np.array(lengths, dtype=np.float64)
    total = out[_LIMB_BONE_PAIRS].sum(axis=1)
    learnt = np.isfinite(total)
    out[_LIMB_BONE_PAIRS[learnt, 0]] = _UPPER_SHARE[learnt] * total[learnt]
    out[_LIMB_BONE_PAIRS[learnt, 1]] = (1.0 - _UPPER_SHARE[learnt]) * total[learnt]
    return out


ANKLE_HEIGHT_FRACTION = 0.039
"""Height of the ankle joint above the floor, standing, as a fraction of stature (Winter 2009, fig. 4.1)."""

KNEELING_FRACTION = 0.6
"""A knee lower than this fraction of its shin's length above the ankle's floor height is kneeling: the shin
lies back along the floor (the suite's kneeling frames: knees 0.18-0.20 m up, shins 0.40-0.43 m long)."""

_LEG_CHAINS = tuple(tuple(JOINT_IDS[n] for n in chain) for chain in LIMBS[1])
"""(hip, knee, ankle) joint indices of the left and the right leg."""
_HIPS, _KNEES, ANKLES = zip(*_LEG_CHAINS, strict=True)  # each (left, right)
_LEGS = tuple(zip(_KNEES, ANKLES, strict=True))
_SHINS = _LIMB_BONE_PAIRS[2:, 1]  # the legs' lower bones, left then right


def feet_above_floor(joints: np.ndarray, shin_lengths: np.ndarray, stature: float,
                     backward: np.ndarray | None = None) -> np.ndarray:
    """Ankles that the fit put below the floor put back on it; the shins of kneeling knees laid on the floor.

    Offset votes learnt mostly from standing people point down from a shin,
    and the held shin length then pushes the ankle of a kneeling person
    through the floor. An ankle below its standing height
    (:data:`ANKLE_HEIGHT_FRACTION` of stature) under a high knee is raised to
    it, straight up (the leg is too long for this frame). Under a
    kneeling-low knee (:data:`KNEELING_FRACTION`) the shin lies on the floor,
    so the ankle is level with the knee (the suite's kneeling frames: knees
    0.18-0.25 m up, ankles 0.20-0.26), at the shin's length behind the person
    (in the votes' horizontal direction when the facing is not known), not
    where the votes put it (they point down, as from a standing shin).
    Measured on the 11 suite recordings (multi-fused, 60 frames): 61.3 mm
    with the earlier rule (only ankles through the floor, laid at the standing
    ankle height in the votes' direction), 60.2 level with the knee, 59.6
    level and behind; ankles 113, 105, 100.

    Parameters
    ----------
    joints : (15, 3) float, metres, world frame, floor at z = 0; NaN where unknown
    shin_lengths : (2,) float, metres, left and right (NaN: the frame's own)
    stature : float, metres
    backward : (2,) float, optional, unit floor direction behind the person

    Returns
    -------
    (15, 3) float64, metres

    Examples
    --------
    >>> j = np.full((15, 3), np.nan)
    >>> j[JOINT_IDS["knee_left"]], j[JOINT_IDS["ankle_left"]] = [0.0, 0.0, 0.2], [0.0, 0.0, -0.2]
    >>> out = feet_above_floor(j, np.array([0.4, np.nan]), 1.7, np.array([-1.0, 0.0]))
    >>> np.round(out[JOINT_IDS["ankle_left"]], 2).tolist()
    [-0.4, 0.0, 0.2]
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    out = np.asarray(joints, dtype=np.float64).copy()
    floor_z = ANKLE_HEIGHT_FRACTION * stature
    for (knee, ankle), length in zip(_LEGS, shin_lengths, strict=True):
        k, a = out[knee], out[ankle]
        if not (np.isfinite(k).all() and np.isfinite(a).all()):
            continue
        shin = float(length) if np.isfinite(length) else float(np.linalg.norm(a - k))
        kneeling = shin > 0 and k[2] - floor_z < KNEELING_FRACTION * shin
        if not kneeling:
            if a[2] < floor_z:
                out[ankle, 2] = floor_z
            continue
        flat = np.asarray(backward, dtype=np.float64) if backward is not None else a[:2] - k[:2]
        if np.linalg.norm(flat) < 1e-9:
            out[ankle, 2] = max(a[2], floor_z)
            continue
        # the shin lies on the floor: the ankle level with the knee (not below the standing ankle height)
        z = max(k[2], floor_z)
        reach = np.sqrt(max(shin**2 - (z - k[2]) ** 2, 0.0))
        out[ankle, :2] = k[:2] + reach * flat / np.linalg.norm(flat)
        out[ankle, 2] = z
    return out


AGE_TOLERANCE_S = 1e-3
"""seconds: a track's age within this of ``hold_after_s`` still learns lengths. Frame times on a Unix-time
base (the camera network's) carry ~1e-7 s of rounding, and a sum of frame periods landing just either side
of the limit made the network hold its lengths a frame apart from the offline track."""

SWAP_RATIO = 0.5
"""A limb pair is swapped when the swapped assignment's squared distance to the prediction is below this
fraction of the unswapped one's (clearly better, not a coin toss between two near-symmetric legs)."""

MIN_SWAP_GAIN_M = 0.05
"""metres: and only when the swap brings the limbs at least this much nearer the prediction on average
(two legs side by side are near-symmetric: noise alone must not swap them)."""

FIT_ROUNDS = 10
"""Rounds of length projection (each bone is visited once per round): on a noisy skeleton the worst bone is
within 2 cm of its length after 6 rounds, 7 mm after 10, 0.5 mm after 20."""

MIN_CONFIDENCE = 0.05
"""Joints below this confidence count as unknown for the bone statistics and move freely in the fit."""

SHOULDER_GIVE = 0.25
"""Factor on the shoulders' share of the fit's corrections: a shoulder sits on the trunk, which the votes place
well, and an arm fitted to a longer upper arm (:func:`limb_proportions`) otherwise lifts it off the trunk
(11 suite recordings, multi-fused, shoulders 35.4 -> 31.2 mm with limb_proportions; all joints 39.75 -> 39.45;
0.1: 39.44)."""

_SHOULDERS = list(TABLE1_GROUPS["shoulder"])

FOLDED_FRACTION = 0.6
"""A torso (neck to mid-hip) shorter than this fraction of its held length is folded: not a person's."""


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """(n_bones,) float64, metres: the length of every bone of :data:`depthskel.joints.BONES` (NaN if unknown).

    Examples
    --------
    >>> j = np.zeros((15, 3)); j[:, 2] = np.arange(15) * 0.1
    >>> bone_lengths(j).round(2)[:3].tolist()
    [0.1, 0.1, 0.2]
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    a, b = np.array(BONES).T
    return np.linalg.norm(joints[a] - joints[b], axis=1)


def swap_limbs(joints: np.ndarray, conf: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Exchange left and right of each limb whose swapped assignment is clearly nearer the prediction.

    Parameters
    ----------
    joints : (15, 3) float, metres, NaN where unknown
    conf : (15,) float
    predicted : (15, 3) float, metres, NaN where the track has no prediction

    Returns
    -------
    joints, conf : the (possibly swapped) copies
    swaps : int, how many limb pairs were swapped
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    check_shape("predicted", predicted, (N_JOINTS, 3))
    out, c = joints.copy(), np.asarray(conf, dtype=np.float64).copy()
    swaps = 0
    for left, right in LIMBS:
        li = [JOINT_IDS[n] for n in left]
        ri = [JOINT_IDS[n] for n in right]
        both = np.isfinite(out[li + ri]).all(axis=1) & np.isfinite(predicted[li + ri]).all(axis=1)
        usable = both[: len(li)] & both[len(li):]
        if not usable.any():
            continue
        lk, rk = np.array(li)[usable], np.array(ri)[usable]
        keep = ((out[lk] - predicted[lk]) ** 2).sum() + ((out[rk] - predicted[rk]) ** 2).sum()
        swap = ((out[rk] - predicted[lk]) ** 2).sum() + ((out[lk] - predicted[rk]) ** 2).sum()
        gain = (np.sqrt(keep / (2 * len(lk))) - np.sqrt(swap / (2 * len(lk))))
        if swap < SWAP_RATIO * keep and gain >= MIN_SWAP_GAIN_M:
            out[li + ri] = out[ri + li]
            c[li + ri] = c[ri + li]
            swaps += 1
    return out, c, swaps


HIPS_LEVEL_M = 0.12
"""metres: the two hip joints of a person differ in height by less than this (a pelvis 0.2 m wide tilted 20
degrees: 7 cm); the suite's wrong hips (a hand's votes) stood 15-30 cm above the other."""

HIP_OF_STATURE = 0.530
"""Height of the hip joint (greater trochanter) of an adult standing upright, as a fraction of stature (Winter,
Biomechanics and Motor Control of Human Movement, 4th ed., 2009, fig. 4.1)."""

HIP_MAX_OF_STATURE = 0.6
"""No hip stands higher than this fraction of stature (upright, :data:`HIP_OF_STATURE`, plus some 12 cm of tiptoe
and noise for a 1.75 m person); bending, sitting and crouching only lower the hips."""


def hips_below_stature(joints: np.ndarray, conf: np.ndarray, stature: float) -> tuple[np.ndarray, np.ndarray]:
    """Hips above :data:`HIP_MAX_OF_STATURE` of ``stature`` put down to :data:`HIP_OF_STATURE` of it.

    On the freshly rendered oblique recording, whose motion starts in an A- and T-pose, the forest labelled the
    belly hip and both hips came out 0.2-0.4 m high (0.66-0.77 of stature), right on the floor plane: the height
    alone is wrong, so only the height is replaced (confidence halved) and the torso, the midpoint of neck and
    hips, follows.

    Parameters
    ----------
    joints : (15, 3) float, metres, world, floor at z = 0; conf : (15,) float
    stature : float, metres (NaN or <= 0: nothing is done)

    Returns
    -------
    joints, conf : copies
    """
    out, c = np.array(joints, dtype=np.float64), np.array(conf, dtype=np.float64)
    if not (np.isfinite(stature) and stature > 0):
        return out, c
    hips = np.asarray(_HIPS)
    with np.errstate(invalid="ignore"):
        high = hips[out[hips, 2] > HIP_MAX_OF_STATURE * stature]
    if len(high):
        out[high, 2] = HIP_OF_STATURE * stature
        c[high] *= 0.5
        if np.isfinite(out[[JOINT_IDS["neck"], JOINT_IDS["torso"]]]).all():
            set_torso(out, c.copy())  # the spec's torso moves with the hips; its confidence stays
    return out, c


VIEW_KNEE_MAX_OF_STATURE = 0.45
"""A view's knee estimate above this fraction of stature is left out of the combination: upright the knee is at
0.285 (Winter, fig. 4.1), so 0.79 m for a 1.75 m person, a knee raised towards hip height. 0.5 / 0.45 / 0.4
(ankles 0.3 / 0.25 / 0.2) gave 46.7 / 46.3 / 46.1 mm on the suite; the tighter bounds begin to refuse honest
knee raises and are not worth the 0.15 mm."""

VIEW_ANKLE_MAX_OF_STATURE = 0.25
"""A view's ankle estimate above this fraction of stature is left out of the combination: upright the ankle is at
0.039, 0.07 m, and a walking or running swing foot lifts it some 0.2-0.3 m (0.44 m for 1.75 m)."""


def views_legs_below_stature(joints: np.ndarray, confidence: np.ndarray, stature: float) -> np.ndarray:
    """Each view's hips, knees and ankles higher than a standing person's can be left out of the combination.

    Before the views are combined (:func:`fuse_joint_estimates`): a hip above
    :data:`HIP_MAX_OF_STATURE`, a knee above :data:`VIEW_KNEE_MAX_OF_STATURE`,
    an ankle above :data:`VIEW_ANKLE_MAX_OF_STATURE` of ``stature`` is a wrong
    vote rather than a pose (bar a kick or a knee raised to hip height, whose
    estimates are then left to the other views and the track's prediction).
    The torso of a view whose hip is left out goes with it (the spec's torso
    is the midpoint of the neck and the hips).
    On the oblique recording, frames 27-33, the fused view's forest called the
    chest the hips and the hips the knees (its hips voted at 1.33-1.49 m, a
    knee and an ankle at 1.1-1.2 m, for a person of 1.75 m), and two views of
    three with such estimates carried the weighted median with them.

    Parameters
    ----------
    joints : (k, 15, 3) float, metres, world, floor at z = 0; confidence : (k, 15) float
    stature : float, metres (NaN or <= 0: nothing is left out)

    Returns
    -------
    confidence : (k, 15) float64, a copy, 0 for the estimates left out

    Examples
    --------
    >>> views = np.zeros((2, 15, 3)); views[:, list(_KNEES), 2] = [[0.5, 0.5], [1.1, 0.5]]
    >>> views_legs_below_stature(views, np.ones((2, 15)), 1.75)[:, list(_KNEES)].tolist()
    [[1.0, 1.0], [0.0, 1.0]]
    """
    check_shape("joints", joints, (None, N_JOINTS, 3))
    check_shape("confidence", confidence, joints.shape[:2])
    out = np.array(confidence, dtype=np.float64)
    if not (np.isfinite(stature) and stature > 0):
        return out
    bounds = np.zeros(N_JOINTS)
    bounds[list(_HIPS)], bounds[list(_KNEES)] = HIP_MAX_OF_STATURE, VIEW_KNEE_MAX_OF_STATURE
    bounds[list(ANKLES)] = VIEW_ANKLE_MAX_OF_STATURE
    legs = np.asarray(_HIPS + _KNEES + ANKLES)
    with np.errstate(invalid="ignore"):
        high = joints[:, legs, 2] > bounds[legs] * stature
    out[:, legs] = np.where(high, 0.0, out[:, legs])
    # the torso is the midpoint of the neck and the hips: it goes with them
    out[high[:, :len(_HIPS)].any(axis=1), JOINT_IDS["torso"]] = 0.0
    return out


def level_hips(joints: np.ndarray, conf: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A hip far above or below the other (:data:`HIPS_LEVEL_M`) moved beside it.

    The wrong one is the farther from its prediction; it is put where the prediction has it relative to the
    other hip, with half the lesser of their confidences; without a prediction it is dropped (NaN).

    Parameters
    ----------
    joints : (15, 3) float, metres, world; conf : (15,) float
    predicted : (15, 3) float, metres, the track's prediction (NaN where none)

    Returns
    -------
    joints, conf : copies, the hips levelled
    """
    out, c = np.array(joints, dtype=np.float64), np.array(conf, dtype=np.float64)
    left, right = _HIPS
    if not (np.isfinite(out[[left, right]]).all() and abs(out[left, 2] - out[right, 2]) > HIPS_LEVEL_M):
        return out, c
    pred = np.asarray(predicted, dtype=np.float64)
    known = np.isfinite(pred[[left, right]]).all()
    if known:
        off = np.linalg.norm(out[[left, right]] - pred[[left, right]], axis=1)
        bad, good = (left, right) if off[0] >= off[1] else (right, left)
        out[bad] = out[good] + (pred[bad] - pred[good])
        c[bad] = 0.5 * min(c[bad], c[good])
    else:
        out[[left, right]], c[[left, right]] = np.nan, 0.0
    return out, c


ANKLE_OVER_KNEE_M = 0.0
"""metres: an ankle this far above its own knee is taken for a wrong vote (the suite's: an ankle at 0.96-1.02 m over
a knee at 0.6, on a hand's pixels; ankles at 0.65-0.73 m beside knees at 0.57-0.59 under a floor-length dress). A
foot is above its knee only in a kick, a leg raised past level or a hurdler's stretch, whose ankle then follows the
track's prediction. Ninth round, multi-fused: 0.1 -> 0.05 -> 0.0 gave 52.1 -> 51.8 -> 50.9 mm on the suite (crouch
66.6 -> 54.4, no recording worse by more than 0.1) and 58.8 -> 57.1 on the old renders (cameras_2 / 3 / 4 -4 mm
each, none worse); single-detect 85.9 -> 85.4 and 89.9 -> 88.9."""


def _take_prediction(out: np.ndarray, c: np.ndarray, pred: np.ndarray, joint: int, acceptable: bool) -> None:
    """In place: a rejected joint takes its prediction at half its confidence when there is one and it is
    ``acceptable`` to the rule that rejected the joint, else it is dropped (NaN, confidence 0)."""
    if acceptable and np.isfinite(pred[joint]).all():
        out[joint], c[joint] = pred[joint], 0.5 * c[joint]
    else:
        out[joint], c[joint] = np.nan, 0.0


def ankles_under_knees(joints: np.ndarray, conf: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An ankle far above its knee (:data:`ANKLE_OVER_KNEE_M`) replaced by its prediction (half its confidence),
    or dropped (NaN) without one.

    Parameters
    ----------
    joints : (15, 3) float, metres, world; conf : (15,) float
    predicted : (15, 3) float, metres, the track's prediction (NaN where none)

    Returns
    -------
    joints, conf : copies
    """
    out, c = np.array(joints, dtype=np.float64), np.array(conf, dtype=np.float64)
    pred = np.asarray(predicted, dtype=np.float64)
    for knee, ankle in _LEGS:
        if np.isfinite(out[[knee, ankle], 2]).all() and out[ankle, 2] > out[knee, 2] + ANKLE_OVER_KNEE_M:
            _take_prediction(out, c, pred, ankle, bool(pred[ankle, 2] <= out[knee, 2] + ANKLE_OVER_KNEE_M))
    return out, c


LEGS_APART_M = 0.12
"""metres: a track's knees (ankles) measured closer than this are one leg taken for both (knees and ankles are
some 0.1 m wide); the one farther from its prediction takes the prediction."""


def legs_apart(joints: np.ndarray, conf: np.ndarray, predicted: np.ndarray,
               gap: float = LEGS_APART_M) -> tuple[np.ndarray, np.ndarray]:
    """Knees (then ankles) measured at one place: the one farther from its prediction takes the prediction.

    The far leg hidden behind the near one is often voted onto it (both
    knees, or both ankles, on one leg). The joint whose measurement is the
    farther from the track's prediction for it is replaced by that
    prediction at half its confidence, when the prediction lies at least
    ``gap`` from the kept joint; else the pair stays as measured.

    Parameters
    ----------
    joints : (15, 3) float, metres, world; conf : (15,) float
    predicted : (15, 3) float, metres, the track's prediction (NaN where none)
    gap : float, metres

    Returns
    -------
    joints, conf : copies

    Examples
    --------
    >>> j = np.zeros((15, 3)); j[JOINT_IDS["knee_left"]] = [0.1, 0.0, 0.5]; j[JOINT_IDS["knee_right"]] = [0.12, 0, 0.5]
    >>> pred = j.copy(); pred[JOINT_IDS["knee_right"]] = [-0.1, 0.0, 0.5]
    >>> out, c = legs_apart(j, np.ones(15), pred)
    >>> out[JOINT_IDS["knee_right"]].tolist(), float(c[JOINT_IDS["knee_right"]])
    ([-0.1, 0.0, 0.5], 0.5)
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    out, c = np.array(joints, dtype=np.float64), np.array(conf, dtype=np.float64)
    pred = np.asarray(predicted, dtype=np.float64)
    for pair in (_KNEES, ANKLES):
        left, right = pair
        if not np.isfinite(out[[left, right]]).all() or np.linalg.norm(out[left] - out[right]) >= gap:
            continue
        if not np.isfinite(pred[[left, right]]).all():
            continue
        off = np.linalg.norm(out[[left, right]] - pred[[left, right]], axis=1)
        moved, kept = (left, right) if off[0] > off[1] else (right, left)
        if np.linalg.norm(pred[moved] - out[kept]) >= gap:
            _take_prediction(out, c, pred, moved, True)
    return out, c


KNEE_LIMIT_DEG = 20.0
"""degrees: how far a shin may swing forward of its thigh's line (the knee bending the wrong way) before the
ankle is taken for a wrong one. A knee hyperextends by 5-10 degrees at most; the rest is the estimates' noise
(7 cm on a 0.4 m thigh is 10 degrees). 11 suite recordings, multi-fused: 59.5 mm without the limit; 57.3, 57.0,
57.0, 57.0, 57.5 and 58.0 at 5, 10, 15, 20, 35 and 50 degrees (the views' ankles only)."""


def sagittal_angle(v: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Angle of vectors in the person's sagittal plane, from straight down, positive forward.

    Parameters
    ----------
    v : (..., 3) float, metres, world frame (z up)
    forward : (2,) float, unit floor direction the person faces

    Returns
    -------
    (...) float64, radians in (-pi, pi]
    """
    v = np.asarray(v, dtype=np.float64)
    return np.arctan2(v[..., 0] * forward[0] + v[..., 1] * forward[1], -v[..., 2])


def knee_bent_forward(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """How far the shin swings forward of the thigh's line, radians (negative: the knee bends as knees do).

    Parameters
    ----------
    hip, knee : (3,) float, metres, world; ankle : (..., 3) float, metres, world
    forward : (2,) float, unit floor direction the person faces

    Returns
    -------
    (...) float64, radians (NaN where the ankle is NaN)
    """
    return sagittal_angle(np.asarray(ankle) - knee, forward) - sagittal_angle(np.asarray(knee) - hip, forward)


def _unit(forward: np.ndarray) -> np.ndarray:
    f = np.asarray(forward, dtype=np.float64)[:2]
    return f / max(float(np.linalg.norm(f)), 1e-12)


def views_within_knee_limit(joints: np.ndarray, confidence: np.ndarray, fused: np.ndarray, forward: np.ndarray,
                            limit_deg: float = KNEE_LIMIT_DEG) -> np.ndarray:
    """The views' ankle estimates that would bend the combined knee forward past ``limit_deg``, confidence 0.

    A view that takes the trailing foot for the leading one (cameras_2 frames
    42-50: the left ankle 0.3-0.8 m off, at the right foot's depth) bends the
    knee the wrong way; dropped, the views that saw the foot decide.

    Parameters
    ----------
    joints : (k, 15, 3) float, metres, world: the views' estimates; confidence : (k, 15) float
    fused : (15, 3) float, metres, world: their combination (its hips and knees are used)
    forward : (2,) float, floor direction the person faces
    limit_deg : float, degrees

    Returns
    -------
    (k, 15) float64, the confidences (a copy)
    """
    check_shape("joints", joints, (None, N_JOINTS, 3))
    check_shape("confidence", confidence, (joints.shape[0], N_JOINTS))
    check_shape("fused", fused, (N_JOINTS, 3))
    out = np.array(confidence, dtype=np.float64)
    f = _unit(forward)
    for hip, knee, ankle in _LEG_CHAINS:
        if np.isfinite(fused[[hip, knee]]).all():
            bent = knee_bent_forward(fused[hip], fused[knee], joints[:, ankle], f)
            out[np.isfinite(bent) & (bent > np.radians(limit_deg)), ankle] = 0.0
    return out


def knees_within_limit(joints: np.ndarray, conf: np.ndarray, predicted: np.ndarray, forward: np.ndarray,
                       limit_deg: float = KNEE_LIMIT_DEG) -> tuple[np.ndarray, np.ndarray]:
    """An ankle that bends its knee forward past ``limit_deg`` replaced by its prediction (half its confidence)
    when that bends it less, else dropped (NaN).

    Parameters
    ----------
    joints : (15, 3) float, metres, world; conf : (15,) float
    predicted : (15, 3) float, metres, the track's prediction (NaN where none)
    forward : (2,) float, floor direction the person faces
    limit_deg : float, degrees

    Returns
    -------
    joints, conf : copies

    Examples
    --------
    >>> j = np.full((15, 3), np.nan)
    >>> j[JOINT_IDS["hip_left"]], j[JOINT_IDS["knee_left"]] = [0.0, 0.1, 0.9], [0.0, 0.1, 0.5]
    >>> j[JOINT_IDS["ankle_left"]] = [0.3, 0.1, 0.2]  # 45 degrees forward of a vertical thigh
    >>> out, _ = knees_within_limit(j, np.ones(15), np.full((15, 3), np.nan), np.array([1.0, 0.0]))
    >>> out[JOINT_IDS["ankle_left"]].tolist()
    [nan, nan, nan]
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    out, c = np.array(joints, dtype=np.float64), np.array(conf, dtype=np.float64)
    pred = np.asarray(predicted, dtype=np.float64)
    f, limit = _unit(forward), np.radians(limit_deg)
    for hip, knee, ankle in _LEG_CHAINS:
        if not np.isfinite(out[[hip, knee, ankle]]).all():
            continue
        if knee_bent_forward(out[hip], out[knee], out[ankle], f) > limit:
            _take_prediction(out, c, pred, ankle, bool(knee_bent_forward(out[hip], out[knee], pred[ankle], f) <= limit))
    return out, c


_BONE_FIRST, _BONE_SECOND = (np.ascontiguousarray(a, dtype=np.int64) for a in np.array(BONES).T)
"""Parent and child joint index of each bone of :data:`BONES` (the kernel's arrays)."""


def fit_lengths(joints: np.ndarray, conf: np.ndarray, lengths: np.ndarray, rounds: int = FIT_ROUNDS) -> np.ndarray:
    """Move joints so that every bone has its length, confident joints and the shoulders the least.

    Parameters
    ----------
    joints : (15, 3) float, metres, NaN where unknown (left NaN)
    conf : (15,) float, in [0, 1]
    lengths : (n_bones,) float, metres, NaN where not known (that bone is left as it is)
    rounds : int

    Returns
    -------
    (15, 3) float64, metres

    Examples
    --------
    >>> j = np.random.default_rng(0).normal(0.0, 0.3, (15, 3))
    >>> fitted = fit_lengths(j, np.ones(15), np.full(14, 0.3), rounds=20)
    >>> bool(np.allclose(bone_lengths(fitted), 0.3, atol=2e-3))
    True
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    from runtime import _skeleton_kernel

    x = np.array(joints, dtype=np.float64)  # a C-contiguous copy
    lengths = np.asarray(lengths, dtype=np.float64)
    check_shape("lengths", lengths, (len(BONES),))
    # inverse weight of each joint: how much of a correction it takes (unknown-ish joints take it all)
    give = 1.0 / np.maximum(np.asarray(conf, dtype=np.float64), MIN_CONFIDENCE)
    give[_SHOULDERS] *= SHOULDER_GIVE
    return _skeleton_kernel.project_lengths(x, np.ascontiguousarray(give), _BONE_FIRST, _BONE_SECOND, lengths,
                                            int(rounds))


def plausible(joints: np.ndarray, torso_length: float) -> bool:
    """Whether a skeleton can be a person's: head above the hips and a torso not folded.

    Parameters
    ----------
    joints : (15, 3) float, metres, world frame (z up)
    torso_length : float, metres: held neck to mid-hip length (NaN: not known yet)
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    head, neck = joints[JOINT_IDS["head"]], joints[JOINT_IDS["neck"]]
    hips = joints[[JOINT_IDS["hip_left"], JOINT_IDS["hip_right"]]]
    hips = hips[np.isfinite(hips).all(axis=1)]
    if not len(hips):
        return True
    mid = hips.mean(axis=0)
    top = head if np.isfinite(head).all() else neck
    if np.isfinite(top).all() and top[2] < mid[2]:
        return False
    if np.isfinite(neck).all() and np.isfinite(torso_length):
        if np.linalg.norm(neck - mid) < FOLDED_FRACTION * torso_length:
            return False
    return True


def nanmedian_columns(values: np.ndarray) -> np.ndarray:
    """Median of each column over its finite values, NaN for a column without any (``np.nanmedian(values,
    axis=0)`` without its warning, and a tenth of its time on a track's few dozen samples).

    Parameters
    ----------
    values : (n, m) float64

    Returns
    -------
    (m,) float64

    Examples
    --------
    >>> nanmedian_columns(np.array([[1.0, np.nan, np.nan], [3.0, 2.0, np.nan], [10.0, np.nan, np.nan]])).tolist()
    [3.0, 2.0, nan]
    """
    values = np.asarray(values, dtype=np.float64)
    check_shape("values", values, (None, None))
    ordered = np.sort(values, axis=0)  # NaN last
    n = np.isfinite(values).sum(axis=0)
    out = np.full(values.shape[1], np.nan)
    some = n > 0
    cols = np.flatnonzero(some)
    low, high = ordered[(n[some] - 1) // 2, cols], ordered[n[some] // 2, cols]
    out[some] = 0.5 * (low + high)
    return out


@dataclass
class TrackSkeleton:
    """Bone lengths of one track, and the per-frame fit (see the module docstring).

    Parameters
    ----------
    hold_after_s : float, seconds: lengths are measured until then, then held
    min_samples : int, measurements of a bone before its length is used
    """

    hold_after_s: float = 2.0
    min_samples: int = 5
    age_s: float = 0.0
    samples: list = field(default_factory=list)
    lengths: np.ndarray = field(default_factory=lambda: np.full(len(BONES), np.nan))
    torso_length: float = float("nan")
    swaps: int = 0
    refused: int = 0

    def _learn(self, joints: np.ndarray, conf: np.ndarray) -> None:
        a, b = np.array(BONES).T
        sure = (conf[a] >= MIN_CONFIDENCE) & (conf[b] >= MIN_CONFIDENCE)
        lengths = np.where(sure, bone_lengths(joints), np.nan)
        self.samples.append(lengths)
        stack = np.array(self.samples)
        n = np.isfinite(stack).sum(axis=0)
        self.lengths = np.where(n >= self.min_samples, nanmedian_columns(stack), np.nan)
        neck = JOINT_IDS["neck"]
        hips = [JOINT_IDS["hip_left"], JOINT_IDS["hip_right"]]
        if (conf[hips] >= MIN_CONFIDENCE).all() and conf[neck] >= MIN_CONFIDENCE:
            torso = float(np.linalg.norm(joints[neck] - joints[hips].mean(axis=0)))
            self._torsos = getattr(self, "_torsos", []) + [torso]
            if len(self._torsos) >= self.min_samples:
                self.torso_length = float(np.median(self._torsos))

    def step(self, joints: np.ndarray, conf: np.ndarray, predicted: np.ndarray, dt: float, swaps: bool = True,
             stature: float = float("nan"), backward: np.ndarray | None = None, floor: bool = False,
             level: bool = False, under: bool = False, knee_limit_deg: float = 0.0, hips_cap: bool = False,
             apart: bool = False, proportions: bool = False):
        """One frame: swap limbs, learn or hold lengths, fit; None when the frame's skeleton is implausible.

        Parameters
        ----------
        joints : (15, 3) float, metres, world; conf : (15,) float
        predicted : (15, 3) float, metres, the track's prediction for this frame (NaN where none)
        dt : float, seconds
        swaps : bool
            Let :func:`swap_limbs` exchange left and right (the tracker allows it for people seen by several
            cameras only: on the one-camera suite recording, whose camera sees the person's back, swapping
            against the prediction made the skeleton 61 mm worse, 284 -> 345 mm; on five multi-camera
            recordings it changed nothing measurable)
        stature : float, metres, optional
            The person's standing height: limbs are fitted to lengths within :data:`LIMB_BOUNDS` of their
            anthropometric length (the prior stands in until a length is learnt)
        backward : (2,) float, optional, unit floor direction behind the person
        floor : bool
            Ankles fitted below the floor are put back on it (:func:`feet_above_floor`; needs ``stature``)
        level : bool
            A hip far above or below the other is moved beside it (:func:`level_hips`)
        hips_cap : bool
            Hips higher than a standing person's are put down (:func:`hips_below_stature`; needs ``stature``)
        under : bool
            An ankle far above its knee is replaced by its prediction (:func:`ankles_under_knees`)
        knee_limit_deg : float, degrees
            An ankle whose knee would bend forward by more than this is replaced by its prediction
            (:func:`knees_within_limit`; 0: not checked; needs ``backward``)
        apart : bool
            Knees (ankles) measured at one place: one takes its prediction (:func:`legs_apart`)
        proportions : bool
            Each limb's two bones share their summed length in Winter's proportions (:func:`limb_proportions`)

        Returns
        -------
        (joints, conf) fitted, or None (emit the prediction instead)
        """
        check_shape("joints", joints, (N_JOINTS, 3))
        if swaps:
            joints, conf, n = swap_limbs(joints, conf, predicted)
            self.swaps += n
        if apart:
            joints, conf = legs_apart(joints, conf, predicted)
        if hips_cap:
            joints, conf = hips_below_stature(joints, conf, stature)
        if level:
            joints, conf = level_hips(joints, conf, predicted)
        if under:
            joints, conf = ankles_under_knees(joints, conf, predicted)
        if knee_limit_deg > 0 and backward is not None:
            joints, conf = knees_within_limit(joints, conf, predicted, -np.asarray(backward), knee_limit_deg)
        if not plausible(joints, self.torso_length):
            self.refused += 1
            return None
        self.age_s += dt
        if self.age_s <= self.hold_after_s + AGE_TOLERANCE_S:
            self._learn(joints, conf)
        lengths = self.lengths
        if np.isfinite(stature) and stature > 0:
            prior = limb_prior(stature)
            limb = np.isfinite(prior)
            lengths = lengths.copy()
            lengths[limb] = np.clip(np.where(np.isfinite(lengths[limb]), lengths[limb], prior[limb]),
                                    LIMB_BOUNDS[0] * prior[limb], LIMB_BOUNDS[1] * prior[limb])
        if proportions:
            lengths = limb_proportions(lengths)
        known = np.isfinite(joints).all(axis=1)
        fitted = fit_lengths(np.where(known[:, None], joints, np.nan), conf, lengths)
        if floor and np.isfinite(stature) and stature > 0:
            fitted = feet_above_floor(fitted, lengths[_SHINS], stature, backward)
        return np.where(known[:, None], fitted, np.nan), conf


# -- combining several estimates of one skeleton (multi-skeleton, and the fused view with the cameras' own)
OUTLIER_M = 0.15
"""metres: a camera's joint farther than this from the weighted median of the
cameras' estimates is an outlier (a left/right swap moves a shoulder ~0.35 m,
a wrong blob usually more; honest disagreement of two views is a few cm)."""

MIN_ESTIMATE_CONFIDENCE = 0.05
"""Estimates with a confidence at or below this are ignored by :func:`fuse_joint_estimates`."""

DISPUTED_CONFIDENCE = 0.5
"""Factor on the confidence of a joint whose estimates all disagree (the most
confident one is kept)."""

TIE_RTOL = 1e-9
"""Relative tolerance on the cumulative weight for a tie at the weighted median."""


def weighted_median(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-column weighted median.

    The median of a column is the value at which the cumulative weight of the
    sorted values first reaches half the total; when it reaches exactly half,
    the midpoint of that value and the next one (so two equal weights give
    their mean).

    Parameters
    ----------
    values : (k, d) float64
    weights : (k,) float64, > 0

    Returns
    -------
    (d,) float64
    """
    values = np.asarray(values, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    check_shape("values", values, (None, None))
    check_shape("weights", weights, (values.shape[0],))
    if len(values) == 0:
        return np.full(values.shape[1], np.nan)
    from runtime import _skeleton_kernel

    weights = np.ascontiguousarray(weights)
    column = _skeleton_kernel.weighted_median_column
    return np.array([column(np.ascontiguousarray(values[:, c]), weights, TIE_RTOL) for c in range(values.shape[1])])


def fuse_joint_estimates(
    joints: np.ndarray, confidence: np.ndarray, outlier_m: float = OUTLIER_M,
    min_confidence: float = MIN_ESTIMATE_CONFIDENCE, weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Combine several cameras' skeletons of one person, joint by joint.

    For each joint, the estimates with a finite position and a confidence
    above ``min_confidence`` are kept; those farther than ``outlier_m`` from
    their confidence-weighted (per-coordinate) median are dropped and the rest
    averaged with their confidences as weights. The fused confidence is the
    largest confidence among the estimates kept (agreeing cameras make a joint
    no less sure than the surest of them). If every estimate is dropped (two
    cameras that disagree with equal confidence), the first most confident
    estimate is kept with its confidence times :data:`DISPUTED_CONFIDENCE`.

    Parameters
    ----------
    joints : (k, 15, 3) float64, metres, world frame
        One skeleton per camera; NaN rows are joints that camera did not estimate.
    confidence : (k, 15) float64 in [0, 1]
    outlier_m : float, metres
    min_confidence : float
    weights : (k,) float64, optional
        Each skeleton's standing in the median and the mean, times its
        confidences (default 1 each); the fused confidence is still the
        largest unweighted confidence kept.

    Returns
    -------
    fused : (15, 3) float64, metres, world frame; NaN where no camera estimated the joint
    fused_confidence : (15,) float64 in [0, 1]; 0 where NaN
    """
    joints = np.asarray(joints, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    check_shape("joints", joints, (None, N_JOINTS, 3))
    check_shape("confidence", confidence, (joints.shape[0], N_JOINTS))
    standing = np.ones(joints.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    check_shape("weights", standing, (joints.shape[0],))
    from runtime import _skeleton_kernel

    return _skeleton_kernel.fuse_estimates(np.ascontiguousarray(joints), np.ascontiguousarray(confidence),
                                           np.ascontiguousarray(standing), float(outlier_m), float(min_confidence),
                                           TIE_RTOL, DISPUTED_CONFIDENCE)


def view_agreement(estimates: np.ndarray, combined: np.ndarray, scale_m: float) -> np.ndarray:
    """Each view's standing by how well its skeleton agrees with the combination of all of them.

    A view whose joints lie, at the median, ``d`` from the combined ones gets ``1 / (1 + (d / scale_m)^2)``: a
    view wrong as a whole (a camera that sees the person side-on and guesses the far limbs, a view turned the
    wrong way) is wrong by less than the per-joint outlier distance at many joints, where the outlier test of
    :func:`fuse_joint_estimates` keeps it.

    Parameters
    ----------
    estimates : (k, 15, 3) float64, metres, world; NaN where a view has no estimate
    combined : (15, 3) float64, metres, world (:func:`fuse_joint_estimates` of them)
    scale_m : float, metres, > 0

    Returns
    -------
    (k,) float64 in (0, 1]; 1 for a view that shares no joint with the combination

    Examples
    --------
    >>> combined = np.zeros((15, 3))
    >>> views = np.stack([combined, combined + [0.05, 0, 0], combined + [0.1, 0, 0]])
    >>> view_agreement(views, combined, 0.05).round(2).tolist()
    [1.0, 0.5, 0.2]
    """
    estimates = np.asarray(estimates, dtype=np.float64)
    check_shape("estimates", estimates, (None, N_JOINTS, 3))
    check_shape("combined", combined, (N_JOINTS, 3))
    if not scale_m > 0:
        raise ValueError(f"view_agreement: scale_m must be > 0, got {scale_m}")
    distance = np.linalg.norm(estimates - np.asarray(combined, dtype=np.float64)[None], axis=2)  # NaN: unshared
    out = np.ones(len(estimates))
    shared = np.isfinite(distance).any(axis=1)
    if shared.any():
        median = nanmedian_columns(distance[shared].T)
        out[shared] = 1.0 / (1.0 + (median / scale_m) ** 2)
    return out


FEET_TOGETHER_M = 0.08
"""metres: combined ankles closer than this are one foot taken for both (each view sees one foot well and
calls both ankles there: cameras_2, frames 26-56, one ankle 0.3-0.64 m off); standing with the feet together
leaves the ankle centres some 0.1 m apart."""

OTHER_FOOT_M = 0.2
"""metres: a view's ankle estimate at least this far from a foot taken twice is a candidate for the other."""

OTHER_FOOT_SLACK_M = 0.15
"""metres: the other foot is taken only when its distance from its knee and the kept foot's from its own differ
by at most this (11 suite recordings: 59.5 mm two-sided, 59.6 with only the farther side bounded)."""


def separate_feet(fused: np.ndarray, fused_conf: np.ndarray, joints: np.ndarray, confidence: np.ndarray,
                  outlier_m: float = OUTLIER_M,
                  min_confidence: float = MIN_ESTIMATE_CONFIDENCE) -> tuple[np.ndarray, np.ndarray]:
    """Two ankles combined onto one foot: the other foot, where some view saw it, goes to the ankle it fits.

    When the combined left and right ankles lie within :data:`FEET_TOGETHER_M`
    of each other, the views' ankle estimates (of either side) at least
    :data:`OTHER_FOOT_M` from that foot are the other foot's candidates; their
    confidence-weighted median, averaged over the candidates within
    ``outlier_m`` of it (the surest candidate when none is), is the other
    foot. The two feet are given to the ankles by the knees (the assignment
    with the shorter sum of knee-to-ankle distances), unless the two
    knee-to-ankle distances differ by more than :data:`OTHER_FOOT_SLACK_M`
    (the shins are of a length: a stray estimate across the room, or a hand
    at knee height, is not a foot).

    Parameters
    ----------
    fused : (15, 3) float64, metres, world; fused_conf : (15,) float64, as :func:`fuse_joint_estimates` returns
    joints : (k, 15, 3) float64, metres, world: the estimates it combined; confidence : (k, 15) float64
    outlier_m : float, metres
    min_confidence : float

    Returns
    -------
    fused : (15, 3) float64; fused_conf : (15,) float64 (copies)

    Examples
    --------
    >>> views = np.full((2, 15, 3), np.nan)
    >>> views[:, JOINT_IDS["knee_left"]], views[:, JOINT_IDS["knee_right"]] = [0.0, 0.1, 0.5], [0.0, -0.1, 0.5]
    >>> views[0, JOINT_IDS["ankle_left"]] = views[0, JOINT_IDS["ankle_right"]] = [0.0, 0.1, 0.1]
    >>> views[1, JOINT_IDS["ankle_left"]] = views[1, JOINT_IDS["ankle_right"]] = [0.0, -0.1, 0.1]
    >>> conf = np.full((2, 15), 0.5); conf[0, JOINT_IDS["ankle_right"]] = 0.9
    >>> fused = views[0].copy(); fused[JOINT_IDS["knee_right"]] = [0.0, -0.1, 0.5]
    >>> out, _ = separate_feet(fused, conf[0], views, conf)
    >>> np.round(out[JOINT_IDS["ankle_right"]], 2).tolist()
    [0.0, -0.1, 0.1]
    """
    check_shape("fused", fused, (N_JOINTS, 3))
    check_shape("joints", joints, (None, N_JOINTS, 3))
    check_shape("confidence", confidence, (joints.shape[0], N_JOINTS))
    out, out_conf = np.array(fused, dtype=np.float64), np.array(fused_conf, dtype=np.float64)
    ankles, knees = out[list(ANKLES)], out[list(_KNEES)]
    if not (np.isfinite(ankles).all() and np.isfinite(knees).all()):
        return out, out_conf
    if np.linalg.norm(ankles[0] - ankles[1]) >= FEET_TOGETHER_M:
        return out, out_conf
    foot = ankles.mean(axis=0)
    p = joints[:, list(ANKLES)].reshape(-1, 3)
    w = confidence[:, list(ANKLES)].reshape(-1)
    cand = np.isfinite(p).all(axis=1) & np.isfinite(w) & (w > min_confidence)
    cand[cand] = np.linalg.norm(p[cand] - foot, axis=1) >= OTHER_FOOT_M
    if not cand.any():
        return out, out_conf
    p, w = p[cand], w[cand]
    near = np.linalg.norm(p - weighted_median(p, w), axis=1) <= outlier_m
    if not near.any():  # candidates scattered about their per-coordinate median: the surest of them
        near = np.arange(len(w)) == int(np.argmax(w))
    other = (w[near, None] * p[near]).sum(axis=0) / w[near].sum()
    # reach[option, side]: knee-to-ankle distance of each side when the foot goes to the left ankle and the
    # other to the right (option 0), or the reverse (1); the shorter pair of shins wins
    reach = np.linalg.norm(np.array([[foot, other], [other, foot]]) - knees[None], axis=2)
    option = int(reach[1].sum() < reach[0].sum())
    kept_side, moved_side = option, 1 - option
    if abs(reach[option, moved_side] - reach[option, kept_side]) > OTHER_FOOT_SLACK_M:
        return out, out_conf
    out[ANKLES[kept_side]], out[ANKLES[moved_side]] = foot, other
    out_conf[ANKLES[moved_side]] = float(np.clip(w[near].max(), 0.0, 1.0))
    out_conf[ANKLES[kept_side]] = float(out_conf[list(ANKLES)].max())
    return out, out_conf

