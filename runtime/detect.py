"""Stage 2: depth-only people detection in one camera's world-frame cloud.

Floor removal (the floor is z = 0 once :func:`runtime.cloud.fit_floor`'s
correction is applied), a 2 cm voxel grid, Euclidean clustering of the
voxels (connected components of an occupancy grid whose cell is the
clustering tolerance), height and width limits, head-based sub-clustering
(maxima of the height map on the floor plane within a disc of
``head_separation``, each voxel going to its nearest head so that two
people standing close are two detections) and a
shape test that rejects person-sized objects from their depth alone.

The shape test measures the cluster in horizontal slices, in the frame of its
principal horizontal axes: a person has a head clearly narrower than the
shoulders below it, a torso no thinner than a pole, a width that varies along
the height, and slices that are curved rather than straight (flat faces are
boxes and walls). The thresholds users tune are fields of :class:`DetectConfig`; the
module constants below are the fixed parts of the measures, each with where its value comes from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from depthskel.errors import check_shape
from runtime.cloud import CameraCloud, voxel_downsample
from runtime.config import DetectConfig

PROFILE_STEP = 0.1
"""metres: height of the slices of the width profile (five 2 cm voxels: a 1.7 m person gives 11 slices, enough
for the variation measure; thinner slices of a far person hold too few voxels)."""
PROFILE_LIMITS = (0.3, 0.3)
"""metres: the width profile runs from this high above the floor (above the feet and the floor spill of
Kinect noise) to this far below the top (the head and shoulders are measured on their own slices)."""
EXTENT_PERCENTILES = (2.0, 98.0)
"""Extents are robust: between these percentiles of the coordinates (one stray voxel of a 50-voxel slice,
edge noise or a flying pixel, does not widen it)."""
MIN_SLICE_POINTS = 8
"""Fewest voxels of a slice that is measured at all (a head 16 cm across at 4 m fills 8 voxels of 2 cm)."""
HEAD_SUPPORT_RADIUS = 0.12
"""metres: floor radius of the cylinder under a height-map peak counted as its head (a head is 16-22 cm
across, so a peak on its crown has it all within 12 cm)."""
HEAD_SUPPORT_DEPTH = 0.25
"""metres: depth of that cylinder below the peak (a head is 22-25 cm from crown to chin)."""
ABOVE_TALLEST = 0.3
"""metres: points up to this far above ``max_height`` are kept for clustering (a raised hand above the
tallest person's head still joins its body); higher ones are ceiling lamps and shelf tops."""
MAX_FRAGMENT_FRACTION = 0.5
"""A fragment with more voxels than this fraction of the person it touches is not a cut-off limb (an arm
is about a tenth of a body's voxels) and is not attached."""
MAX_HIDDEN_FRACTION = 0.5
"""A floating cluster whose gap to what carries it is hidden (behind an occluder) on at least this fraction
of the sampled lines of sight is a person behind something, not an object on a stand."""
SUPPORT_RADIUS = 0.25
"""metres: floor radius of the column under a floating cluster searched for what carries it."""
SUPPORT_RANGE_MARGIN = 0.25
"""metres: points in that column no nearer to the camera on the floor plane than the
cluster's median less this carry it (a pot, a stem, a pole); nearer points are an
occluder hiding a person's legs."""
MIN_SUPPORT_POINTS = 5
"""Fewest carrying points for a floating cluster to be an object on a stand."""
STEM_SLICE = 0.06
"""metres: height of the slices searched for a stem or a pole, from ``DetectConfig.feet_height`` up."""
MIN_STEM_POINTS = 3
"""Fewest voxels of a stem slice that is measured (a pole 4 cm across at 3 m gives 3-6)."""
GAP_STEP = 0.03
"""metres: height step of the lines of sight sampled between a floating cluster and what carries it."""
OCCLUDER_RADIUS = 0.04
"""metres: a point within this of a line of sight (at the gap's range) lies on it."""
OCCLUDER_MARGIN = 0.2
"""metres: a point on a line of sight this much nearer than the gap hides it."""
FRAGMENT_REACH = 0.5
"""metres: a floating 'person' (bottom above ``DetectConfig.max_float``, nothing carrying it, the space below it in
view) whose nearest voxel is within this of a person reaching the floor, on the floor plane, is a part of that
person cut off by a gap (an arm held out: oblique recording frame 24, 135 voxels at 1.09-1.52 m, 0.21 m from its
body, that passed the shape tests as head and shoulders and took the other camera's detection of the body)."""
HEAD_LINK_CELL = 0.03
"""metres: floor-plane cell on which the head slice's voxels must connect to the
head's top; raised arms beside the head (a gap of a few cm) are not the head."""


KEPT_BY_TRACK = "kept_by_track"
"""Descriptor key of a detection kept for a sure track although it failed the person test (1.0): the fusion
leaves it out where another camera's detection of the person passed (:func:`runtime.fuse.fuse`)."""


@dataclass
class Detection:
    """One person found in one camera.

    Attributes
    ----------
    camera : str
    cloud : (m, 3) float64, metres, world frame
        Voxelized cloud (one point per occupied leaf of ``DetectConfig.voxel``).
    points_cam : (k, 3) float64, metres, camera frame
        The camera-frame points the detection came from.
    pixels : (k, 2) int64
        Their (row, col) in the camera image (on the cloud's pixel grid).
    points_world : (k, 3) float64, metres, world frame (floor-corrected)
        The same points in the world: the surface the camera saw.
    centroid : (3,) float64, metres, world frame
    height : float, metres
        Top of the cloud above the floor.
    descriptors : dict of str to float
        Shape measures of the object test (see :func:`shape_descriptors`);
        :data:`KEPT_BY_TRACK` 1.0 when the detection failed the tests and was
        kept for a sure track (:func:`detect_people`).
    """

    camera: str
    cloud: np.ndarray
    points_cam: np.ndarray
    pixels: np.ndarray
    centroid: np.ndarray
    height: float
    descriptors: dict = field(default_factory=dict)
    points_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def floor_xy(self) -> np.ndarray:
        """(2,) float64, metres: position on the floor plane."""
        return self.centroid[:2]


def cluster_voxels(voxels: np.ndarray, cell: float) -> np.ndarray:
    """Euclidean clustering: connected components of the occupied cells.

    Parameters
    ----------
    voxels : (m, 3) float, metres
    cell : float, metres
        Clustering tolerance: voxels in the same or touching (26-connected)
        cells of this size are in one cluster.

    Returns
    -------
    labels : (m,) int64, 0..k-1 cluster of each voxel
    """
    check_shape("voxels", voxels, (None, 3))
    if len(voxels) == 0:
        return np.zeros(0, np.int64)
    ijk = np.floor((voxels - voxels.min(axis=0)) / cell).astype(np.int64)
    grid = np.zeros(ijk.max(axis=0) + 1, dtype=bool)
    grid[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    lab, _ = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    return lab[ijk[:, 0], ijk[:, 1], ijk[:, 2]].astype(np.int64) - 1


def find_heads(voxels: np.ndarray, config: DetectConfig) -> np.ndarray:
    """Heads of a cluster: maxima of its height map on the floor plane.

    A cell of the height map (``config.head_cell``) is a head when it is the
    highest within ``config.head_separation``, no more than
    ``config.head_drop`` below the cluster's top, and carried by enough
    voxels just below it (``config.min_head_support``) spreading at least
    ``config.min_head_cap_width`` across (a raised hand is narrower).

    Parameters
    ----------
    voxels : (m, 3) float, metres, world frame, floor at z = 0
    config : DetectConfig

    Returns
    -------
    heads : (k, 3) float64, metres
        Top point of each head, highest first (k >= 1 for a non-empty cluster).
    """
    check_shape("voxels", voxels, (None, 3))
    xy_min = voxels[:, :2].min(axis=0)
    ij = np.floor((voxels[:, :2] - xy_min) / config.head_cell).astype(np.int64)
    shape = ij.max(axis=0) + 1
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    hmap = np.full(shape[0] * shape[1], -np.inf)
    np.maximum.at(hmap, flat, voxels[:, 2])
    hmap = hmap.reshape(shape)
    window = max(1, int(round(config.head_separation / config.head_cell)))
    pi, pj = _disc_peaks(hmap, window, voxels[:, 2].max() - config.head_drop)
    order = np.argsort(-hmap[pi, pj])
    heads: list[np.ndarray] = []
    def head_at(cell: int):
        sel = flat == cell
        top = voxels[sel][np.argmax(voxels[sel, 2])]
        near = np.linalg.norm(voxels[:, :2] - top[:2], axis=1) < HEAD_SUPPORT_RADIUS
        near &= voxels[:, 2] > top[2] - HEAD_SUPPORT_DEPTH
        ok = near.sum() >= config.min_head_support and _horizontal_extent(voxels[near]) >= config.min_head_cap_width
        return top, ok

    for k in order:
        top, ok = head_at(pi[k] * shape[1] + pj[k])
        if ok and not any(np.linalg.norm(top[:2] - h[:2]) < config.head_separation for h in heads):
            heads.append(top)
    if not heads:  # nothing passed the support test: the top is the only head
        heads.append(voxels[np.argmax(voxels[:, 2])])
    return np.array(heads)


def _disc_peaks(hmap: np.ndarray, radius: int, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells of ``hmap`` (h, w) at least ``floor`` that are the highest within a disc of ``radius`` cells.

    A disc, not a square: two heads ``head_separation`` apart along a diagonal
    are 1.4 times that apart on a square's corner, and the taller one's crown
    hid the other's (the freshly rendered close_pair recording). A disc filter
    costs 5-10 times a square one (it is not separable), so the candidates are
    the peaks of the square inscribed in the disc (a superset) and only those
    at least ``floor`` high are checked against their disc.

    Returns
    -------
    (rows, cols) : two (k,) int64 arrays
    """
    inner = max(1, int(radius / np.sqrt(2.0)))
    cand = (hmap == ndimage.maximum_filter(hmap, size=2 * inner + 1, mode="constant", cval=-np.inf))
    ci, cj = np.nonzero(cand & (hmap >= floor))
    if len(ci) == 0:
        return ci, cj
    di, dj = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    disc = di * di + dj * dj <= radius * radius
    padded = np.pad(hmap, radius, mode="constant", constant_values=-np.inf)
    side = 2 * radius + 1
    keep = np.array([hmap[i, j] >= padded[i:i + side, j:j + side][disc].max() for i, j in zip(ci, cj, strict=True)],
                    dtype=bool)
    return ci[keep], cj[keep]


def _horizontal_extent(points: np.ndarray) -> float:
    """Larger robust extent (metres) of (k, 3) points along their two principal horizontal axes."""
    if len(points) < 3:
        return 0.0
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    uw = xy @ vt.T
    lo, hi = np.percentile(uw, EXTENT_PERCENTILES, axis=0)
    return float(np.max(hi - lo))


def _connected_to(xy: np.ndarray, seed: np.ndarray, cell: float) -> np.ndarray:
    """(k,) bool: points of ``xy`` (k, 2) 8-connected on a grid of ``cell`` to the cell of ``seed`` (2,)."""
    lo = np.minimum(xy.min(axis=0), seed)
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    s = np.floor((seed - lo) / cell).astype(np.int64)
    shape = np.maximum(ij.max(axis=0), s) + 1
    grid = np.zeros(shape, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    grid[s[0], s[1]] = True
    lab, _ = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
    return lab[ij[:, 0], ij[:, 1]] == lab[s[0], s[1]]


def _many_slice_extents(measures: list[tuple[np.ndarray, np.ndarray, int, int]]) -> list[np.ndarray]:
    """Robust extent of values within each slice (NaN for sparse slices), for several measures with one sort.

    Each measure's slices are numbered after the previous measure's, so a
    cluster's ten measures cost one call.

    Parameters
    ----------
    measures : list of (values, slice_ids, n_slices, min_points)
        values (m,) float, metres; slice_ids (m,) int64, slice of each value (outside [0, n_slices) is ignored);
        n_slices int; min_points int, fewest values of a slice that is measured

    Returns
    -------
    list of (n_slices,) float64, metres: spread between :data:`EXTENT_PERCENTILES`, one per measure
    """
    n = np.array([m[2] for m in measures], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(n)[:-1]])
    values, slice_ids = [], []
    for (v, ids, n_slices, _), offset in zip(measures, first, strict=True):
        inside = (ids >= 0) & (ids < n_slices)
        values.append(np.asarray(v, dtype=np.float64)[inside])
        slice_ids.append(ids[inside] + offset)
    values, slice_ids = np.concatenate(values), np.concatenate(slice_ids).astype(np.int64)
    total = int(n.sum())
    order = np.lexsort((values, slice_ids))
    values, slice_ids = values[order], slice_ids[order]
    counts = np.bincount(slice_ids, minlength=total)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    out = np.full(total, np.nan)
    ok = counts >= np.repeat([m[3] for m in measures], n)
    lo = starts[ok] + np.floor(EXTENT_PERCENTILES[0] / 100 * (counts[ok] - 1)).astype(np.int64)
    hi = starts[ok] + np.ceil(EXTENT_PERCENTILES[1] / 100 * (counts[ok] - 1)).astype(np.int64)
    out[ok] = values[hi] - values[lo]
    return np.split(out, np.cumsum(n)[:-1])


def _line_rms(xy: np.ndarray, slice_ids: np.ndarray, n_slices: int) -> np.ndarray:
    """RMS distance (metres) of each slice's points from their best-fitting line, all slices at once.

    The square root of the smaller eigenvalue of each slice's 2 x 2 covariance
    (what an SVD of each slice gives, from five sums a slice).

    Parameters
    ----------
    xy : (m, 2) float, metres
    slice_ids : (m,) int64 (outside [0, n_slices) is ignored)
    n_slices : int

    Returns
    -------
    (n_slices,) float64, metres; NaN for an empty slice
    """
    inside = (slice_ids >= 0) & (slice_ids < n_slices)
    ids, pts = slice_ids[inside], xy[inside]
    if len(pts):
        pts = pts - pts.mean(axis=0)  # sums of squares about the middle: no cancellation far from the origin
    n = np.bincount(ids, minlength=n_slices).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my = (np.bincount(ids, weights=pts[:, a], minlength=n_slices) / n for a in (0, 1))
        cxx = np.bincount(ids, weights=pts[:, 0] ** 2, minlength=n_slices) / n - mx**2
        cyy = np.bincount(ids, weights=pts[:, 1] ** 2, minlength=n_slices) / n - my**2
        cxy = np.bincount(ids, weights=pts[:, 0] * pts[:, 1], minlength=n_slices) / n - mx * my
        smaller = 0.5 * (cxx + cyy) - np.sqrt(0.25 * (cxx - cyy) ** 2 + cxy**2)
    return np.sqrt(np.maximum(smaller, 0.0))


def shape_descriptors(voxels: np.ndarray, config: DetectConfig, head: np.ndarray | None = None) -> dict:
    """Measures of a cluster's shape for the person/object test.

    Heights are measured from the head's top (the first of
    :func:`find_heads`), not from the cluster's top, so that raised hands do
    not stand in for the head; the head slice keeps only the voxels
    connected to the head's top on the floor plane (:data:`HEAD_LINK_CELL`),
    so arms raised beside it are not counted as head.

    Parameters
    ----------
    voxels : (m, 3) float, metres, world frame, floor at z = 0
    config : DetectConfig
        The head search settings, the slices (``head_slice``, ``shoulder_slice``,
        ``torso_band``, ``feet_height``, ``stem_top``) and ``flat_tolerance``.
    head : (3,) float, metres, optional
        The first of :func:`find_heads` of these voxels when the caller has it
        (it is not searched again).

    Returns
    -------
    dict
        ``top`` (m, highest voxel), ``head_top`` (m, top of the head),
        ``width`` (m, largest horizontal extent), ``head_width`` and
        ``shoulder_width`` (m, larger horizontal extent of the head and
        shoulder slices; NaN if a slice is too sparse),
        ``torso_min_width`` (m), ``leg_min_width`` (m, narrowest slice from
        ``feet_height`` to ``stem_top`` of the head's height: a
        stem or a pole is narrower than a leg; NaN if none is measured),
        ``width_variation`` (std / mean of the
        extents of the slices of the width profile) and ``flat_fraction``
        (torso slices within ``flat_tolerance`` RMS of a straight line).
    """
    check_shape("voxels", voxels, (None, 3))
    z = voxels[:, 2]
    top = float(z.max())
    head_pt = find_heads(voxels, config)[0] if head is None else np.asarray(head, dtype=np.float64)
    head_top = float(head_pt[2])
    xy = voxels[:, :2] - voxels[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    uw = xy @ vt.T  # coordinates along the main and second horizontal axes
    below = head_top - z
    in_head = np.nonzero((below >= config.head_slice[0]) & (below <= config.head_slice[1]))[0]
    head_ids = np.full(len(z), -1)
    head_ids[in_head[_connected_to(voxels[in_head, :2], head_pt[:2], HEAD_LINK_CELL)]] = 0
    sh_ids = np.where((below >= config.shoulder_slice[0]) & (below < config.shoulder_slice[1]), 0, -1)
    n_prof = max(0, int(np.floor((top - PROFILE_LIMITS[1] - PROFILE_LIMITS[0]) / PROFILE_STEP)))
    prof_ids = np.floor((z - PROFILE_LIMITS[0]) / PROFILE_STEP).astype(np.int64)
    feet = config.feet_height
    n_stem = max(0, int(np.floor((config.stem_top * head_top - feet) / STEM_SLICE)))
    stem_ids = np.floor((z - feet) / STEM_SLICE).astype(np.int64)
    band = config.torso_band
    t0 = band[0] * head_top
    n_torso = max(1, int(np.floor((band[1] - band[0]) * head_top / PROFILE_STEP)))
    tid = np.floor((z - t0) / PROFILE_STEP).astype(np.int64)
    u, w, m = uw[:, 0], uw[:, 1], MIN_SLICE_POINTS
    # head, shoulders, stem and torso: the larger of the two horizontal extents (a side view shows the body's
    # depth; the torso measured along the main axis alone was 0.11 m for a person seen side-on with the arms out,
    # oblique recording frames 4-14, and the camera lost them)
    (whole, head_u, head_w, sh_u, sh_w, profile, stem_u, stem_w, torso_u, torso_w) = _many_slice_extents([
        (np.concatenate([u, w]), np.repeat([0, 1], len(uw)), 2, m), (u, head_ids, 1, m), (w, head_ids, 1, m),
        (u, sh_ids, 1, m), (w, sh_ids, 1, m), (u, prof_ids, n_prof, m), (u, stem_ids, n_stem, MIN_STEM_POINTS),
        (w, stem_ids, n_stem, MIN_STEM_POINTS), (u, tid, n_torso, m), (w, tid, n_torso, m)])
    head, shoulder = np.fmax(head_u, head_w)[0], np.fmax(sh_u, sh_w)[0]
    profile = profile[np.isfinite(profile)]
    variation = float(profile.std() / profile.mean()) if len(profile) >= 3 and profile.mean() > 0 else np.nan
    stem = np.fmax(stem_u, stem_w)
    stem = stem[np.isfinite(stem)]
    torso = np.fmax(torso_u, torso_w)
    measured = np.isfinite(torso)
    rms = _line_rms(voxels[:, :2], tid, n_torso)[measured]
    flat = rms < config.flat_tolerance
    torso = torso[measured]
    return {
        "top": top,
        "head_top": head_top,
        "width": float(np.nanmax(whole)) if np.isfinite(whole).any() else 0.0,
        "head_width": float(head),
        "shoulder_width": float(shoulder),
        "torso_min_width": float(torso.min()) if len(torso) else np.nan,
        "leg_min_width": float(stem.min()) if len(stem) else np.nan,
        "width_variation": variation,
        "flat_fraction": float(np.mean(flat)) if len(flat) else np.nan,
    }


def person_test(desc: dict, config: DetectConfig, tracked: bool = False) -> tuple[bool, str]:
    """Whether shape descriptors are those of a person.

    ``tracked`` (a cluster where a sure track stands, :func:`detect_people`)
    leaves the object tests out (``config.reject_objects`` off for this
    call) and takes the height from ``config.keep_tracked_min_height``: a
    person bending over or raising the arms fails the head and shoulder
    tests, a crouch is lower than ``min_height``, and from one camera a leg
    seen edge-on behind the other is a "stem" (crouch: 4 cm, 13 frames).

    Returns
    -------
    ok : bool
    reason : str
        Empty when ok, else the first failed test (for logs and tests).
    """
    lowest = min(config.min_height, config.keep_tracked_min_height) if tracked else config.min_height
    if not lowest <= desc["top"] <= config.max_height:
        return False, f"height {desc['top']:.2f} m"
    if not config.min_width <= desc["width"] <= config.max_width:
        return False, f"width {desc['width']:.2f} m"
    if tracked or not config.reject_objects:
        return True, ""
    head, shoulder = desc["head_width"], desc["shoulder_width"]
    if not np.isfinite(head) or not config.head_width_range[0] <= head <= config.head_width_range[1]:
        return False, f"head width {head:.2f} m"
    if not np.isfinite(shoulder) or not config.shoulder_width_range[0] <= shoulder <= config.shoulder_width_range[1]:
        return False, f"shoulder width {shoulder:.2f} m"
    if head / shoulder > config.max_head_shoulder_ratio:
        return False, f"head/shoulder ratio {head / shoulder:.2f}"
    if np.isfinite(desc["torso_min_width"]) and desc["torso_min_width"] < config.min_torso_width:
        return False, f"torso width {desc['torso_min_width']:.2f} m"
    if config.min_leg_width > 0 and np.isfinite(desc["leg_min_width"]) and desc["leg_min_width"] < config.min_leg_width:
        return False, f"stem or pole {desc['leg_min_width']:.2f} m"
    if config.min_width_variation > 0 and np.isfinite(desc["width_variation"]) \
            and desc["width_variation"] < config.min_width_variation:
        return False, f"width variation {desc['width_variation']:.2f}"
    if np.isfinite(desc["flat_fraction"]) and desc["flat_fraction"] > config.max_flat_fraction:
        return False, f"flat faces {desc['flat_fraction']:.2f}"
    return True, ""


def _within(points: np.ndarray, xy: np.ndarray, radius: float) -> np.ndarray:
    """(n,) bool: which of ``points`` (n, 2) lie within ``radius`` of the floor position ``xy`` (2,)."""
    return np.linalg.norm(points - xy, axis=1) <= radius


def _candidate_heads(voxels: np.ndarray, config: DetectConfig) -> np.ndarray:
    """:func:`find_heads` without the heads above the tallest person.

    Such a head (a wall's or a shelf's top edge) can never pass the height
    test, and its voxels would only make the part they join too tall: it is
    dropped before the costly shape tests.
    """
    heads = find_heads(voxels, config)
    return heads[heads[:, 2] <= config.max_height]


def _keep_tracked(voxels, people, failed, kept_xy, config) -> list[tuple[np.ndarray, dict]]:
    """The people :func:`detect_people` keeps for sure tracks that no cluster passing every test stands near.

    For each such track, the largest of the ``failed`` clusters within ``keep_tracked_radius`` of it, measured
    whole from its highest head and tested without the object tests (:func:`person_test`, ``tracked``), marked
    :data:`KEPT_BY_TRACK`. Only where nothing near the track passed: an occluder cuts a person into pieces, and
    a piece that fails (legs below a table) must not become a person of its own beside the part that passed.
    Not split: a raised hand's part cannot be added beside the person.
    """
    if not failed:
        return []
    radius = config.keep_tracked_radius
    passed = np.array([voxels[sel, :2].mean(axis=0) for sel, _ in people]).reshape(-1, 2)
    centres = np.array([centre for _, _, centre in failed])
    out, used = [], set()
    for xy in kept_xy:
        if _within(passed, xy, radius).any():
            continue
        near = [k for k in np.nonzero(_within(centres, xy, radius))[0] if k not in used]
        if not near:
            continue
        k = max(near, key=lambda k: len(failed[k][0]))
        used.add(k)
        members, head, _ = failed[k]
        if head is None:
            heads = _candidate_heads(voxels[members], config)
            if not len(heads):
                continue
            head = heads[0]
        desc = shape_descriptors(voxels[members], config, head)
        if person_test(desc, config, tracked=True)[0]:
            out.append((members, dict(desc, **{KEPT_BY_TRACK: 1.0})))
    return out


def split_by_heads(voxels: np.ndarray, heads: np.ndarray) -> np.ndarray:
    """(m,) int64: index of the nearest head (on the floor plane) of each voxel."""
    check_shape("voxels", voxels, (None, 3))
    d = np.linalg.norm(voxels[:, None, :2] - heads[None, :, :2], axis=2)
    return np.argmin(d, axis=1)


def detect_people(cloud: CameraCloud, config: DetectConfig, kept_xy: np.ndarray | None = None) -> list[Detection]:
    """Every person in one camera's floor-corrected cloud.

    Parameters
    ----------
    cloud : CameraCloud
        World points with the floor at z = 0.
    config : DetectConfig
    kept_xy : (k, 2) float, metres, optional
        Floor positions of tracked people sure to be people (the tracker's,
        predicted to this frame). A cluster within ``config.keep_tracked_radius``
        of one that no part of passes :func:`person_test` is tested again whole
        without the tests a pose fails (``tracked``): a person who crouches or
        raises the arms stays detected, while a new track needs every test to
        be born.

    Returns
    -------
    list of Detection
    """
    pts = cloud.points_world
    keep = np.nonzero((pts[:, 2] > config.floor_clearance) & (pts[:, 2] < config.max_height + ABOVE_TALLEST))[0]
    if len(keep) < config.min_cluster_points:
        return []
    above = pts[keep]
    voxels, inverse = voxel_downsample(above, config.voxel)
    labels = cluster_voxels(voxels, config.cluster_cell)
    counts = np.bincount(labels)
    people: list[tuple[np.ndarray, dict]] = []  # voxel indices and descriptors of each person
    # clusters near a sure track that no part of passed: voxel indices, highest head (None: not searched), centre
    failed: list[tuple] = []
    kept_xy = np.zeros((0, 2)) if kept_xy is None or config.keep_tracked_radius <= 0 \
        else np.asarray(kept_xy, dtype=np.float64).reshape(-1, 2)
    for lab in np.nonzero(counts >= config.min_cluster_points)[0]:
        members = np.nonzero(labels == lab)[0]
        vox = voxels[members]
        centre = vox[:, :2].mean(axis=0) if len(kept_xy) else None  # only where a track could keep it
        kept = centre is not None and bool(_within(kept_xy, centre, config.keep_tracked_radius).any())
        if vox[:, 2].max() < config.min_height:
            if kept and vox[:, 2].max() >= config.keep_tracked_min_height:
                failed.append((members, None, centre))  # no part can pass: straight to the rescue
            continue
        heads = _candidate_heads(vox, config)
        if not len(heads):
            continue
        groups, descs = _split_until_people(vox, heads, config)
        if not groups and kept:
            failed.append((members, heads[0], centre))
        people.extend((members[g], d) for g, d in zip(groups, descs, strict=True))
    people.extend(_keep_tracked(voxels, people, failed, kept_xy, config))
    people = _attach_fragments(voxels, labels, people, config.attach_distance)
    origin = cloud.origin if np.all(np.isfinite(cloud.origin)) else np.zeros(3)
    sight = LinesOfSight(above, origin)  # the object tests' occlusion, one direction tree for the frame
    if config.reject_objects and config.merge_floating_parts:
        people = merge_floating_parts(above, cloud.origin, voxels, inverse, people, config.max_float,
                                      config.feet_height, sight)
    out: list[Detection] = []
    for sel_vox, desc in people:
        cl = voxels[sel_vox]
        centroid = cl.mean(axis=0)
        if np.linalg.norm(centroid[:2] - origin[:2]) > config.max_distance:
            continue  # too far for the shape tests to mean anything
        chosen = np.zeros(len(voxels), dtype=bool)
        chosen[sel_vox] = True
        inside = chosen[inverse]
        if config.reject_objects:
            if stands_on_something(above, origin, inside, config.max_float, config.feet_height, sight):
                continue  # floating on a pot, a stem or a pole: an object on a stand
        raw = keep[inside]
        out.append(
            Detection(
                camera=cloud.camera,
                cloud=cl,
                points_cam=cloud.points_cam[raw],
                pixels=cloud.pixels[raw],
                centroid=centroid,
                height=desc["top"],
                descriptors=desc,
                points_world=pts[raw],
            )
        )
    return out


def stands_on_something(points: np.ndarray, origin: np.ndarray, member: np.ndarray, max_float: float,
                        feet_height: float = DetectConfig.feet_height, sight: LinesOfSight | None = None) -> bool:
    """Whether a cluster floats above the floor on something that carries it.

    A person's cluster reaches down to the feet unless something nearer the
    camera hides the legs. A cluster whose bottom is more than ``max_float``
    above the floor stands on something (a plant's crown on its stem and
    pot, a coat on its stand's pole) when there are points in the column
    below it (:data:`SUPPORT_RADIUS`), higher than the feet
    (``feet_height``), that are not part of it and not nearer to the
    camera than it (:data:`SUPPORT_RANGE_MARGIN`, on the floor
    plane), and the gap between them is seen, not hidden behind an occluder
    (fewer than half of the lines of sight to the gap, sampled every
    :data:`GAP_STEP`, pass a point :data:`OCCLUDER_MARGIN` nearer: the feet
    of a person behind a chair are under the person, but the chair hides
    the shins).

    Parameters
    ----------
    points : (n, 3) float, metres, world frame, floor at z = 0
        The camera's points above the floor.
    origin : (3,) float, metres, world frame
        The camera's position.
    member : (n,) bool
        The cluster's points.
    max_float : float, metres
    feet_height : float, metres
        Carrying points must be higher (``DetectConfig.feet_height``).
    sight : LinesOfSight, optional
        Of ``points`` from ``origin``, when the caller has one (made here otherwise).

    Returns
    -------
    bool
    """
    check_shape("points", points, (None, 3))
    check_shape("member", member, (len(points),))
    if not member.any():
        return False
    bottom = points[member, 2].min()
    if bottom <= max_float:
        return False
    ranges = np.linalg.norm(points[:, :2] - origin[:2], axis=1)
    low = member & (points[:, 2] < bottom + PROFILE_STEP)
    centre = points[low, :2].mean(axis=0)
    carry = ~member & (points[:, 2] < bottom - HEAD_LINK_CELL) & (points[:, 2] > feet_height)
    carry &= np.linalg.norm(points[:, :2] - centre, axis=1) < SUPPORT_RADIUS
    carry &= ranges > np.median(ranges[member]) - SUPPORT_RANGE_MARGIN
    if np.count_nonzero(carry) < MIN_SUPPORT_POINTS:
        return False  # nothing below: legs out of view or wholly hidden
    z = np.arange(points[carry, 2].max(), bottom, GAP_STEP)
    if len(z) == 0:
        return True
    sight = LinesOfSight(points, origin) if sight is None else sight
    return sight.hidden_fraction(centre, z) < MAX_HIDDEN_FRACTION


class LinesOfSight:
    """A camera's points seen from the camera, for asking whether a line of sight is hidden.

    The points' distances and the tree of their directions are made on the
    first question and kept: a frame's object tests ask of the same points,
    and most frames ask nothing (made for every frame, they cost detection
    0.7 ms a camera-frame on the bench recording).

    Parameters
    ----------
    points : (n, 3) float, metres, world frame
    origin : (3,) float, metres, world frame: the camera
    """

    def __init__(self, points: np.ndarray, origin: np.ndarray):
        self.origin = np.asarray(origin, dtype=np.float64)
        self._points = points
        self._tree: cKDTree | None = None

    def hidden_fraction(self, centre: np.ndarray, z: np.ndarray) -> float:
        """Share of the lines of sight to the points (centre, z_k) that pass a point :data:`OCCLUDER_MARGIN`
        nearer (within :data:`OCCLUDER_RADIUS` of the line at the gap's range).

        Parameters
        ----------
        centre : (2,) float, metres, floor position of the column; z : (k,) float, metres, k >= 1
        """
        if self._tree is None:
            dirs = np.asarray(self._points, dtype=np.float64) - self.origin
            self._dist = np.linalg.norm(dirs, axis=1)
            self._tree = cKDTree(dirs / self._dist[:, None])
        gap = np.column_stack([np.repeat(np.asarray(centre, dtype=np.float64)[None], len(z), axis=0), z])
        gap_dirs = gap - self.origin
        gap_dist = np.linalg.norm(gap_dirs, axis=1)
        hidden = 0
        for k, near in enumerate(self._tree.query_ball_point(gap_dirs / gap_dist[:, None],
                                                             OCCLUDER_RADIUS / gap_dist)):
            hidden += bool(near) and bool(np.any(self._dist[near] < gap_dist[k] - OCCLUDER_MARGIN))
        return hidden / len(z)


def merge_floating_parts(points: np.ndarray, origin: np.ndarray, voxels: np.ndarray, inverse: np.ndarray,
                         people: list, max_float: float, feet_height: float,
                         sight: LinesOfSight | None = None) -> list:
    """A 'person' that floats in view beside one who reaches the floor joins that one (see :data:`FRAGMENT_REACH`).

    Floating means its lowest voxel is above ``max_float``; in view means fewer
    than :data:`MAX_HIDDEN_FRACTION` of the lines of sight to the column below
    it (down to ``feet_height``, every :data:`GAP_STEP`) pass a nearer point:
    a person whose legs a nearer person or a table hides keeps their own
    detection. A floating part carried by something (:func:`stands_on_something`:
    a plant's crown, a coat on a stand) is an object, left for the object
    tests to reject, not merged.

    Parameters
    ----------
    points : (n, 3) float, metres, world: the camera's points above the floor
    origin : (3,) float, metres, world: the camera
    voxels : (v, 3) float, metres, world: the voxels the people's indices point into
    inverse : (n,) int, the voxel of each point
    people : list of (voxel indices, descriptors)
    max_float, feet_height : float, metres
    sight : LinesOfSight, optional
        Of ``points`` from ``origin``, when the caller has one (made here otherwise).

    Returns
    -------
    list of (voxel indices, descriptors): the floating parts merged (the person's descriptors are kept)
    """
    if len(people) < 2 or not np.all(np.isfinite(origin)):
        return people
    bottoms = np.array([voxels[sel, 2].min() for sel, _ in people])
    grounded, floating = np.flatnonzero(bottoms <= max_float), np.flatnonzero(bottoms > max_float)
    if not (len(grounded) and len(floating)):
        return people  # the usual frame: nothing floats, and no person's tree is wanted
    sight = LinesOfSight(points, origin) if sight is None else sight
    out = [list(p) for p in people]
    trees = {int(g): cKDTree(voxels[people[g][0], :2]) for g in grounded}
    merged = set()
    for k in floating:
        sel = people[k][0]
        reach = {g: float(tree.query(voxels[sel, :2])[0].min()) for g, tree in trees.items()}
        g = min(reach, key=reach.get)
        if reach[g] > FRAGMENT_REACH:
            continue
        member = np.zeros(len(voxels), dtype=bool)
        member[sel] = True
        if stands_on_something(points, origin, member[inverse], max_float, feet_height, sight):
            continue
        low = sel[voxels[sel, 2] < bottoms[k] + PROFILE_STEP]
        z = np.arange(feet_height, bottoms[k], GAP_STEP)
        if len(z) and sight.hidden_fraction(voxels[low, :2].mean(axis=0), z) >= MAX_HIDDEN_FRACTION:
            continue  # legs behind something: a person of their own
        out[g][0] = np.concatenate([out[g][0], sel])
        merged.add(int(k))
    return [tuple(p) for j, p in enumerate(out) if j not in merged]


def _attach_fragments(voxels, labels, people, distance):
    """Give each voxel of a cluster that is no person to the person within ``distance``, if any."""
    if not people or distance <= 0:
        return people
    taken = np.zeros(len(voxels), dtype=bool)
    for sel, _ in people:
        taken[sel] = True
    free = np.nonzero(~taken)[0]
    if len(free) == 0:
        return people
    trees = [cKDTree(voxels[sel]) for sel, _ in people]
    dist = np.stack([t.query(voxels[free], distance_upper_bound=distance)[0] for t in trees], axis=1)
    nearest = np.argmin(dist, axis=1)
    close = np.isfinite(dist[np.arange(len(free)), nearest])
    # a fragment joins whole: its cluster goes to the person most of its close voxels touch
    out = [list(p) for p in people]
    for lab in np.unique(labels[free[close]]):
        in_frag = labels[free] == lab
        votes = np.bincount(nearest[in_frag & close], minlength=len(people))
        k = int(np.argmax(votes))
        if in_frag.sum() > MAX_FRAGMENT_FRACTION * len(out[k][0]):  # too big to be a cut-off limb
            continue
        out[k][0] = np.concatenate([out[k][0], free[in_frag]])
    return [tuple(p) for p in out]


def _split_until_people(vox: np.ndarray, heads: np.ndarray, config: DetectConfig):
    """Split a cluster among its heads, dropping heads whose part is no person.

    Returns the index arrays of the parts that pass :func:`person_test` and
    their descriptors. A dropped head's voxels go to the remaining heads; a
    cluster left with one head is measured from that head.
    """
    while True:
        owner = split_by_heads(vox, heads) if len(heads) > 1 else np.zeros(len(vox), np.int64)
        groups, descs, bad = [], [], []
        for h in range(len(heads)):
            g = np.nonzero(owner == h)[0]
            # one head left: g is every voxel and its head is known. After dropping others it is the one that
            # stays, not the cluster's top one: raised hands together are taken for a head and fail, and the person
            # under them was measured from the hands again (turn_arms frames 48-55)
            head = heads[0] if len(heads) == 1 else None
            desc = shape_descriptors(vox[g], config, head) if len(g) >= config.min_cluster_points else None
            if desc is not None and person_test(desc, config)[0]:
                groups.append(g)
                descs.append(desc)
            else:
                bad.append(h)
        if not bad:
            return groups, descs
        if len(heads) == 1:
            return [], []
        remaining = np.delete(heads, bad, axis=0)
        heads = remaining if len(remaining) else heads[:1]  # try the cluster as one person
