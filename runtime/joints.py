"""Stage 7: the 15 joints from the labelled points of the virtual view (section 3.6).

Labelled pixels of the virtual image are back-projected to 3D and grouped
per part into blobs (connected components on a grid of ``blob_cell``). A
tree of parts rooted at the neck, with the expected distance between the
centroids of neighbouring parts (scaled by the person's height), chooses
among competing blobs of a part: the blob scored best by size, mean
probability and agreement of its distance to the chosen neighbour with the
expected one. Joints then follow the paper's rules:

- head, elbows, knees: the centroid of their blob;
- neck: the lower half of the neck blob (the joint is at its base);
- shoulders: the shoulder blob, else the top of the chest blob within
  ``shoulder_band`` (the paper's rule, whose part set has no shoulder part);
- hips: the slice of the hip blob within ``hip_band`` of its median height
  (our hip part is the torso below the navel, whose middle is level with
  the femoral heads; the paper's "lower part" rule puts them 10 cm low);
- elbows without an elbow blob: the upper-arm point farthest from the shoulder;
- wrists / ankles: the end of the hand / foot blob nearest the forearm / shin
  (else the far end of the forearm / shin);
- torso: the midpoint of the neck and the centre of the hips (the spec).

Surface points are then pushed along the virtual view ray by a per-joint
depth offset (about half the limb's thickness), since joint centres are
inside the body. Everything is in the world frame; parts are the person's
own left and right, so nothing is mirrored here. Joints that cannot be
estimated are NaN with confidence 0.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from depthskel.errors import check_shape
from depthskel.joints import JOINT_IDS, N_JOINTS
from depthskel.parts import N_PARTS, PART_IDS
from runtime.cloud import cell_components
from runtime.config import JointsConfig

REFERENCE_HEIGHT = 1.75
"""metres: body height the lengths below are given for."""

PART_TREE: tuple[tuple[str, str, float], ...] = (
    ("neck", "head", 0.16),
    ("neck", "shoulder_left", 0.20),
    ("neck", "shoulder_right", 0.20),
    ("neck", "chest_left", 0.25),
    ("neck", "chest_right", 0.25),
    ("chest_left", "hip_left", 0.30),
    ("chest_right", "hip_right", 0.30),
    ("shoulder_left", "upperarm_left", 0.16),
    ("shoulder_right", "upperarm_right", 0.16),
    ("upperarm_left", "elbow_left", 0.14),
    ("upperarm_right", "elbow_right", 0.14),
    ("elbow_left", "forearm_left", 0.14),
    ("elbow_right", "forearm_right", 0.14),
    ("forearm_left", "hand_left", 0.18),
    ("forearm_right", "hand_right", 0.18),
    ("hip_left", "thigh_left", 0.27),
    ("hip_right", "thigh_right", 0.27),
    ("thigh_left", "knee_left", 0.20),
    ("thigh_right", "knee_right", 0.20),
    ("knee_left", "shin_left", 0.20),
    ("knee_right", "shin_right", 0.20),
    ("shin_left", "foot_left", 0.25),
    ("shin_right", "foot_right", 0.25),
)
"""(part, neighbour, expected distance of their blob centroids in metres at
:data:`REFERENCE_HEIGHT`): the tree of parts the blobs are chosen along."""

ROOT_PARTS: tuple[str, ...] = ("neck", "head", "chest_left", "chest_right", "hip_left", "hip_right")
"""Root of the tree: the first of these that has a blob."""

LENGTH_SPREAD = 0.35
"""Relative spread of a neighbour's distance around its expected length (score weight)."""

PART_HEIGHT_FRACTION: dict[int, float] = {
    PART_IDS[f"{name}_{side}"]: frac
    for name, frac in (("hip", 0.54), ("thigh", 0.41), ("knee", 0.29), ("shin", 0.175), ("foot", 0.035))
    for side in ("left", "right")
}
"""Height of each leg part's centroid above the floor as a fraction of the top of the
person (median over 600 held-out synthetic images of every pose kind: hip 0.54, thigh 0.41,
knee 0.29, shin 0.175, foot 0.035, 10-90 % within +-0.05; anthropometric tables give
hip joint 0.53, knee 0.285, ankle 0.04 of stature)."""

HEIGHT_SPREAD = 0.1
"""Spread of a leg part's height around its expected fraction, as a fraction of the person's height."""

HEIGHT_REJECT = 3.0
"""Leg-part blobs farther than this many spreads from their expected height are rejected
(a knee at the chest, a foot at the hips: labels the forest got wrong)."""

JOINT_DEPTH_OFFSET: dict[str, float] = {
    "head": 0.0,
    "neck": 0.04,
    "shoulder": 0.04,
    "elbow": 0.015,
    "wrist": 0.01,
    "hip": 0.07,
    "knee": 0.05,
    "ankle": 0.0,
}
"""metres at :data:`REFERENCE_HEIGHT`: how far a joint centre lies behind the
estimate from the visible surface along the view ray. Set from the mean depth
error of each joint with ground-truth labels (``runtime.evaluation.oracle``, four
recordings): less than half a limb's thickness, because fused clouds show
the sides of limbs too. The head is placed by a sphere fit instead (0)."""

HEAD_RADIUS = 0.095
"""metres at :data:`REFERENCE_HEIGHT`: radius of the sphere fitted to the head blob."""

SPHERE_ITERATIONS = 5
"""Gauss-Newton steps of the head's sphere fit."""

BLOB_GAP_CELLS = 1
"""Empty grid cells a part's blob may bridge (with the 4 cm cell: gaps up to 8 cm)."""

FALLBACK_CONFIDENCE = 0.5
"""Factor on the confidence of a joint estimated by a fallback rule."""


@dataclass
class Blob:
    """One connected group of points labelled with one part.

    Attributes
    ----------
    part : int, part id
    index : (k,) int64, the points of the blob
    centroid : (3,) float64, metres, world frame
    mean_prob : float
    """

    part: int
    index: np.ndarray
    centroid: np.ndarray
    mean_prob: float

    @property
    def size(self) -> int:
        return len(self.index)


def part_blobs(
    points: np.ndarray, labels: np.ndarray, prob: np.ndarray, cell: float, min_points: int
) -> dict[int, list[Blob]]:
    """Connected components of the points of each part.

    Parameters
    ----------
    points : (n, 3) float, metres
    labels : (n,) uint8, part ids
    prob : (n,) float, probability of each point's label
    cell : float, metres
        Grid cell; points in cells at most ``2 * BLOB_GAP_CELLS + 1`` cells
        apart along every axis are connected (touching cells bridged by one
        empty cell).
    min_points : int
        Smaller blobs are dropped.

    Returns
    -------
    dict of part id to list of Blob, largest first
    """
    check_shape("points", points, (None, 3))
    check_shape("labels", labels, (len(points),))
    out: dict[int, list[Blob]] = {}
    counts = np.bincount(labels, minlength=N_PARTS + 1)
    keep = np.nonzero((counts[labels] >= min_points) & (labels >= 1) & (labels <= N_PARTS))[0]
    if len(keep) == 0:
        return out
    # Cells of each part, aligned on the part's own lowest corner, the parts
    # set far apart along the first axis so that they never connect. Two
    # cells connect when the cubes grown around them by BLOB_GAP_CELLS touch
    # (26-connected): pieces of one part split by a narrow gap (a shin broken
    # by a skirt hem, a self-occlusion shadow) stay one blob. Sparse
    # components (cell_components) rather than labelling dense grown grids:
    # the same blobs, and the cost does not grow with a part's extent (a raw
    # camera image labels the whole room).
    lab = labels[keep].astype(np.int64)
    by_part = np.argsort(lab, kind="stable")
    firsts = np.flatnonzero(np.r_[True, np.diff(lab[by_part]) != 0])
    corner = np.zeros((N_PARTS + 1, 3))
    corner[lab[by_part[firsts]]] = np.minimum.reduceat(points[keep][by_part], firsts, axis=0)
    ijk = np.floor((points[keep] - corner[lab]) / cell).astype(np.int64)
    reach = 2 * BLOB_GAP_CELLS + 1
    ijk[:, 0] += lab * (int(ijk[:, 0].max()) + 2 * reach)
    comp = cell_components(ijk, reach)
    size = np.bincount(comp)
    big = size[comp] >= min_points
    comp, members = comp[big], keep[big]
    if len(members) == 0:
        return out
    order = np.argsort(comp, kind="stable")
    comp, members = comp[order], members[order]
    starts = np.flatnonzero(np.r_[True, np.diff(comp) != 0])
    n = np.diff(np.r_[starts, len(comp)])
    centroids = np.add.reduceat(points[members], starts, axis=0) / n[:, None]
    mean_prob = np.add.reduceat(np.asarray(prob, dtype=np.float64)[members], starts) / n
    for k, sel in enumerate(np.split(members, starts[1:])):
        part = int(labels[sel[0]])
        out.setdefault(part, []).append(Blob(part, np.sort(sel), centroids[k], float(mean_prob[k])))
    for part in out:
        out[part].sort(key=lambda b: -b.size)
    return out


def _tree() -> dict[int, list[tuple[int, float]]]:
    adj: dict[int, list[tuple[int, float]]] = {p: [] for p in range(1, N_PARTS + 1)}
    for a, b, length in PART_TREE:
        adj[PART_IDS[a]].append((PART_IDS[b], length))
        adj[PART_IDS[b]].append((PART_IDS[a], length))
    return adj


_ADJ = _tree()


def height_factor(part: int, z: float, height: float) -> float:
    """Plausibility in [0, 1] of a blob of ``part`` centred ``z`` metres above the floor.

    Leg parts of a person ``height`` metres tall sit at known fractions of
    it (:data:`PART_HEIGHT_FRACTION`); a blob :data:`HEIGHT_SPREAD` x height
    off scores ``exp(-1/2)``, one beyond :data:`HEIGHT_REJECT` spreads is
    rejected (0). Other parts (head, arms, torso) have no prior: arms go
    anywhere, and the tree of lengths places the rest.
    """
    frac = PART_HEIGHT_FRACTION.get(part)
    if frac is None or height <= 0:
        return 1.0
    off = abs(z - frac * height) / (HEIGHT_SPREAD * height)
    return 0.0 if off > HEIGHT_REJECT else float(np.exp(-0.5 * off * off))


def _best_blob(cands: list[Blob], anchor: np.ndarray, expected: float, hops: int, tolerance: float,
               height: float = 0.0) -> Blob | None:
    """The candidate scored best by size x mean prob x agreement of its distance to ``anchor`` with
    ``expected`` x :func:`height_factor` (``height`` 0: no height prior)."""
    best, best_score = None, -np.inf
    for b in cands:
        d = float(np.linalg.norm(b.centroid - anchor))
        if d > expected * (1 + tolerance):
            continue
        h = height_factor(b.part, float(b.centroid[2]), height)
        if h <= 0.0:
            continue
        # one hop: the distance should match; more hops: a bent chain is shorter than the sum
        miss = abs(d - expected) if hops == 1 else max(0.0, d - expected)
        score = b.size * b.mean_prob * h * np.exp(-0.5 * (miss / (LENGTH_SPREAD * expected)) ** 2)
        if score > best_score:
            best, best_score = b, score
    return best


def choose_blobs(blobs: dict[int, list[Blob]], scale: float, tolerance: float, height: float = 0.0) -> dict[int, Blob]:
    """One blob per part, chosen along the part tree.

    The root (:data:`ROOT_PARTS`) takes its best-scored blob; every other part,
    visited outward from it, takes the blob whose distance to the nearest
    already-chosen part of the tree agrees best with the expected length
    (the sum of the tree's lengths between them when parts in between are
    missing); blobs beyond (1 + tolerance) times that length are rejected.
    When every blob of a part is rejected against its nearest chosen part,
    the next chosen part up the tree is tried (with the summed length), so
    one wrongly chosen blob does not cut off the rest of its limb.

    Parameters
    ----------
    blobs : dict of part id to list of Blob
    scale : float
        Person's height / :data:`REFERENCE_HEIGHT`.
    tolerance : float
        Relative slack on the expected length.
    height : float, metres
        The person's height for the leg parts' height prior (:func:`height_factor`); 0: none.
    """
    root = next((PART_IDS[p] for p in ROOT_PARTS if PART_IDS[p] in blobs), None)
    if root is None:
        return {}
    chosen = {root: max(blobs[root], key=lambda b: b.size * b.mean_prob)}
    parent: dict[int, tuple[int, float]] = {root: (-1, 0.0)}
    queue = deque([root])
    while queue:  # breadth-first over the whole tree, present parts or not
        part = queue.popleft()
        for nb, length in _ADJ[part]:
            if nb in parent:
                continue
            parent[nb] = (part, length)
            queue.append(nb)
            if nb not in blobs:
                continue
            anchor, expected, hops = part, length, 1
            best = None
            while best is None and anchor != -1:
                while anchor != -1 and anchor not in chosen:
                    up, up_len = parent[anchor]
                    anchor, expected, hops = up, expected + up_len, hops + 1
                if anchor == -1:
                    break
                best = _best_blob(blobs[nb], chosen[anchor].centroid, expected * scale, hops, tolerance, height)
                # none fits the nearest chosen part (itself a wrong blob, e.g. the
                # surface of a skirt labelled shin): try the next one up the tree
                up, up_len = parent[anchor]
                anchor, expected, hops = up, expected + up_len, hops + 1
            if best is not None:
                chosen[nb] = best
    return chosen


def fit_sphere_centre(points: np.ndarray, radius: float, view_origin: np.ndarray) -> np.ndarray:
    """Centre of the sphere of known radius that best fits surface points.

    The head blob of a fused cloud is the face plus the top of the skull seen
    by high cameras, so neither its centroid nor the centroid pushed along the
    ray is the head's centre; a sphere fit is, whatever part of it is seen.

    Parameters
    ----------
    points : (k, 3) float, metres
    radius : float, metres
    view_origin : (3,) float, metres: the fit starts behind the centroid, away from it

    Returns
    -------
    centre : (3,) float64, metres
    """
    check_shape("points", points, (None, 3))
    c = points.mean(axis=0)
    ray = c - np.asarray(view_origin, dtype=np.float64)
    c = c + 0.5 * radius * ray / max(np.linalg.norm(ray), 1e-9)
    for _ in range(SPHERE_ITERATIONS):
        d = points - c
        r = np.linalg.norm(d, axis=1)
        r = np.maximum(r, 1e-9)
        jac = -d / r[:, None]  # d|p - c| / dc
        res = r - radius
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        c = c + step
    return c


def _conf(blob: Blob, full: int) -> float:
    return float(np.clip(blob.mean_prob * min(1.0, blob.size / full), 0.0, 1.0))


@dataclass
class _Frame:
    """What the per-joint rules read: the labelled points, the chosen blobs, and the joints set so far."""

    points: np.ndarray
    chosen: dict[int, Blob]
    config: JointsConfig
    scale: float
    view_origin: np.ndarray
    joints: np.ndarray
    conf: np.ndarray

    def blob(self, part: str) -> Blob | None:
        return self.chosen.get(PART_IDS[part])

    def pts(self, blob: Blob) -> np.ndarray:
        return self.points[blob.index]

    def joint(self, name: str) -> np.ndarray:
        return self.joints[JOINT_IDS[name]]

    def confidence(self, blob: Blob, fallback: bool = False) -> float:
        c = _conf(blob, self.config.full_confidence_points)
        return FALLBACK_CONFIDENCE * c if fallback else c

    def end(self, blob: Blob, target: np.ndarray, far: bool = False) -> np.ndarray:
        """Mean of the ``end_fraction`` of the blob's points nearest (or farthest from) ``target``."""
        p = self.pts(blob)
        d = np.linalg.norm(p - target, axis=1)
        k = max(1, int(np.ceil(self.config.end_fraction * len(p))))
        return p[np.argsort(-d if far else d)[:k]].mean(axis=0)


Estimate = tuple[np.ndarray, float] | None
"""A rule's answer: (position (3,) metres world, confidence), or None."""


def head_rule(f: _Frame, side: str = "") -> Estimate:
    """Centre of a sphere of the head's radius fitted to the head blob."""
    b = f.blob("head")
    return None if b is None else (fit_sphere_centre(f.pts(b), HEAD_RADIUS * f.scale, f.view_origin), f.confidence(b))


def neck_rule(f: _Frame, side: str = "") -> Estimate:
    """Mean of the lower half of the neck blob (the joint is at the neck's base)."""
    b = f.blob("neck")
    if b is None:
        return None
    p = f.pts(b)
    return p[p[:, 2] <= np.median(p[:, 2])].mean(axis=0), f.confidence(b)


def shoulder_rule(f: _Frame, side: str) -> Estimate:
    """The shoulder blob's centroid; else the top ``shoulder_band`` of the chest blob (the paper's rule)."""
    if (b := f.blob(f"shoulder_{side}")) is not None:
        return b.centroid, f.confidence(b)
    if (b := f.blob(f"chest_{side}")) is not None:
        p = f.pts(b)
        return p[p[:, 2] >= p[:, 2].max() - f.config.shoulder_band * f.scale].mean(axis=0), f.confidence(b, True)
    return None


def hip_rule(f: _Frame, side: str) -> Estimate:
    """The slice of the hip blob within ``hip_band`` of its median height.

    The femoral heads lie level with the middle of our hip part (the torso
    from the navel down), not its bottom as in the paper's part set:
    measured with runtime.evaluation.oracle, the lowest-8-cm rule put them
    10 cm low. A slice about the median height keeps a skirt or a hand
    labelled hip from pulling the joint up or down.
    """
    b = f.blob(f"hip_{side}")
    if b is None:
        return None
    p = f.pts(b)
    off = np.abs(p[:, 2] - np.median(p[:, 2]))
    # of an even count of sparse points the median may fall in a gap wider than the band: then the nearest one(s)
    band = off <= max(f.config.hip_band * f.scale, float(off.min()))
    return p[band].mean(axis=0), f.confidence(b)


def _middle_rule(f: _Frame, side: str, middle: str, upper: str, anchor: str) -> Estimate:
    """Elbow / knee: the blob's centroid; else the point of the upper limb (upper arm / thigh) farthest from
    the joint above it (shoulder / hip)."""
    if (b := f.blob(f"{middle}_{side}")) is not None:
        return b.centroid, f.confidence(b)
    above = f.joint(f"{anchor}_{side}")
    if (b := f.blob(f"{upper}_{side}")) is not None and np.all(np.isfinite(above)):
        if middle == "elbow":
            p = f.pts(b)
            return p[np.argmax(np.linalg.norm(p - above, axis=1))], f.confidence(b, True)
        return f.end(b, above, far=True), f.confidence(b, True)
    return None


def elbow_rule(f: _Frame, side: str) -> Estimate:
    """The elbow blob's centroid; else the upper-arm point farthest from the shoulder."""
    return _middle_rule(f, side, "elbow", "upperarm", "shoulder")


def knee_rule(f: _Frame, side: str) -> Estimate:
    """The knee blob's centroid; else the far end of the thigh blob from the hip."""
    return _middle_rule(f, side, "knee", "thigh", "hip")


def _end_rule(f: _Frame, side: str, middle: str, end: str, anchor: str) -> Estimate:
    """Wrist / ankle: the end of the hand / foot blob nearest the forearm / shin (or the elbow / knee);
    without it, the far end of the forearm / shin from the elbow / knee."""
    mid_b, end_b = f.blob(f"{middle}_{side}"), f.blob(f"{end}_{side}")
    above = f.joint(f"{anchor}_{side}")
    if end_b is not None and (mid_b is not None or np.all(np.isfinite(above))):
        return f.end(end_b, mid_b.centroid if mid_b is not None else above), f.confidence(end_b)
    if mid_b is not None and np.all(np.isfinite(above)):
        return f.end(mid_b, above, far=True), f.confidence(mid_b, True)
    return None


def wrist_rule(f: _Frame, side: str) -> Estimate:
    """The end of the hand blob nearest the forearm; else the forearm's far end from the elbow."""
    return _end_rule(f, side, "forearm", "hand", "elbow")


def ankle_rule(f: _Frame, side: str) -> Estimate:
    """The end of the foot blob nearest the shin; else the shin's far end from the knee."""
    return _end_rule(f, side, "shin", "foot", "knee")


JOINT_RULES: tuple[tuple[str, object], ...] = (
    ("head", head_rule),
    ("neck", neck_rule),
    ("shoulder", shoulder_rule),
    ("hip", hip_rule),
    ("elbow", elbow_rule),
    ("wrist", wrist_rule),
    ("knee", knee_rule),
    ("ankle", ankle_rule),
)
"""The paper's rules, one function per joint, in the order they run (a rule may read the joints of the rules
before it: the elbow's fallback the shoulder, the ankle's the knee). ``torso`` is the midpoint of the neck and
the hips (the spec), set after them."""


def extract_joints(
    points: np.ndarray,
    labels: np.ndarray,
    probs: np.ndarray,
    view_origin: np.ndarray,
    config: JointsConfig,
    scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The 15 joints of one person from labelled points.

    Parameters
    ----------
    points : (n, 3) float, metres, world frame (floor at z = 0)
        Back-projected classified pixels of the virtual image.
    labels : (n,) uint8, part ids 1..24
    probs : (n, 24) or (n,) float
        Part probabilities, or the probability of each point's label.
    view_origin : (3,) float, metres, world frame
        Position of the camera the points were seen from (the pushes inside
        the body go along its rays).
    config : JointsConfig
    scale : float
        Person's height / :data:`REFERENCE_HEIGHT` (limb lengths and offsets).

    Returns
    -------
    joints : (15, 3) float64, metres, world frame; NaN rows are not estimated
    confidence : (15,) float64 in [0, 1]; 0 where NaN
    """
    check_shape("points", points, (None, 3))
    labels = np.asarray(labels, dtype=np.uint8)
    check_shape("labels", labels, (len(points),))
    probs = np.asarray(probs, dtype=np.float64)
    if probs.ndim == 2:
        check_shape("probs", probs, (len(points), N_PARTS))
        valid = (labels >= 1) & (labels <= N_PARTS)
        prob = np.zeros(len(points))
        prob[valid] = probs[np.nonzero(valid)[0], labels[valid].astype(np.int64) - 1]
    else:
        check_shape("probs", probs, (len(points),))
        prob = probs
    joints = np.full((N_JOINTS, 3), np.nan)
    conf = np.zeros(N_JOINTS)
    blobs = part_blobs(points, labels, prob, config.blob_cell, config.min_blob_points)
    chosen = choose_blobs(blobs, scale, config.limb_tolerance, scale * REFERENCE_HEIGHT if config.height_prior else 0.0)
    frame = _Frame(points, chosen, config, scale, np.asarray(view_origin, dtype=np.float64), joints, conf)
    for name, rule in JOINT_RULES:
        for side in ("",) if name in ("head", "neck") else ("left", "right"):
            joint = f"{name}_{side}" if side else name
            estimate = rule(frame, side)
            if estimate is not None and np.all(np.isfinite(estimate[0])):
                joints[JOINT_IDS[joint]], conf[JOINT_IDS[joint]] = estimate

    if config.push_inside:
        origin = np.asarray(view_origin, dtype=np.float64)
        for name, k in JOINT_IDS.items():
            if name == "torso" or not np.all(np.isfinite(joints[k])):
                continue
            ray = joints[k] - origin
            joints[k] += JOINT_DEPTH_OFFSET[name.split("_")[0]] * scale * ray / np.linalg.norm(ray)

    set_torso(joints, conf)
    conf[~np.isfinite(joints).all(axis=1)] = 0.0
    return joints, conf


def set_torso(joints: np.ndarray, conf: np.ndarray) -> None:
    """Set ``torso`` (in place) to the midpoint of the neck and the centre of the hips, as the spec defines it.

    Parameters
    ----------
    joints : (15, 3) float64, metres, NaN where unknown
    conf : (15,) float64; the torso's is the smallest of the joints it is made of (less with one hip only)
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    neck = joints[JOINT_IDS["neck"]]
    hips = joints[[JOINT_IDS["hip_left"], JOINT_IDS["hip_right"]]]
    have = np.isfinite(hips).all(axis=1)
    if np.all(np.isfinite(neck)) and have.any():
        c = min(conf[JOINT_IDS["neck"]], *conf[[JOINT_IDS["hip_left"], JOINT_IDS["hip_right"]]][have])
        joints[JOINT_IDS["torso"]] = 0.5 * (neck + hips[have].mean(axis=0))
        conf[JOINT_IDS["torso"]] = c * (1.0 if have.all() else FALLBACK_CONFIDENCE)

