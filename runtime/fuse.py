"""Stage 3: associate detections of one person across cameras and fuse their clouds.

Detections are matched on the floor plane, camera after camera (the reference
camera first), by :func:`runtime.assignment.gated_assignment` on the
distance between a group's mean floor position and each new detection, with
a gate. A group's clouds, already in the world frame, are united (equation 2
of the paper) and voxelized again. Optional ICP (:func:`icp_point_to_point`)
refines each camera's cloud against the reference camera's first, accepting
only a small correction. Finally :func:`drop_floor_spill` removes the floor
points that sensor noise lifted above the floor clearance and that hang on
to the feet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from depthskel.camera import Intrinsics, project, transform_points
from depthskel.errors import check_shape
from depthskel.joints import N_JOINTS
from runtime.assignment import gated_assignment
from runtime.cloud import voxel_downsample
from runtime.config import FuseConfig
from runtime.detect import KEPT_BY_TRACK, Detection

SPILL_HEIGHT = 0.12
"""metres: points lower than this are feet or floor (ankles are 8-13 cm high)."""
SHIN_BAND = (0.12, 0.4)
"""metres: heights of the shins that the feet hang from."""
FOOT_REACH = 0.25
"""metres: farthest a foot point lies from the nearest shin point on the floor plane
(the toes reach ~0.2 m ahead of the ankle)."""
CUT_ABOVE_FLOOR = 0.15
"""metres: a person whose pixels on a camera's bottom image row are higher than this runs off the image above
the feet (the ankles are 8-13 cm high); lower, the camera sees the feet at its image's edge."""
MIN_SHIN_POINTS = 5
"""Fewer shin points than this (legs hidden) and the low points are all kept."""


def drop_floor_spill(cloud: np.ndarray, shins_of: np.ndarray | None = None) -> np.ndarray:
    """(m,) bool: the points of a person's cloud to keep.

    Floor points within the noise of the floor clearance (a Kinect v1 at
    4 m has 2.6 cm of depth noise) join a person's cluster through the feet
    and reach a metre or more from them; joint extraction then takes a patch
    of floor for a foot. Points below :data:`SPILL_HEIGHT` farther than
    :data:`FOOT_REACH` from every shin point (on the floor plane) are dropped.

    Parameters
    ----------
    cloud : (m, 3) float, metres, world frame, floor at z = 0
    shins_of : (p, 3) float, metres, world frame, optional
        Cloud whose shin points count (default ``cloud``): one camera's
        points are tested against the whole fused person's shins.
    """
    check_shape("cloud", cloud, (None, 3))
    ref = cloud if shins_of is None else shins_of
    check_shape("shins_of", ref, (None, 3))
    keep = np.ones(len(cloud), dtype=bool)
    low = cloud[:, 2] < SPILL_HEIGHT
    shins = ref[(ref[:, 2] >= SHIN_BAND[0]) & (ref[:, 2] < SHIN_BAND[1]), :2]
    if not low.any() or len(shins) < MIN_SHIN_POINTS:
        return keep
    dist, _ = cKDTree(shins).query(cloud[low, :2], k=1, distance_upper_bound=FOOT_REACH)
    keep[np.nonzero(low)[0][~np.isfinite(dist)]] = False
    return keep


def joints_at_image_edge(joints: np.ndarray, camera_from_world: np.ndarray, intrinsics: Intrinsics,
                         pixels: np.ndarray, heights: np.ndarray, stride: int, edge_m: float) -> np.ndarray:
    """Which joint estimates lie where a camera's image cuts the person off.

    A person near a camera runs off its image (the legs at the bottom of a
    camera 1.5 m away, 2.4 m up). The joints of that camera's own view that
    lie beyond the cut are voted from the pixels at the cut: the ankles of
    the suite's frontal recording at knee height, 0.5 m above the floor. An
    estimate is at the edge when it projects within ``edge_m`` (measured at its
    own depth) of, or beyond, an image border that the person's pixels reach,
    or lies behind the camera. The bottom border counts only where the
    person's pixels on it are higher than :data:`CUT_ABOVE_FLOOR`: a camera
    that sees the feet down to the floor's edge of its image sees the ankles.

    Parameters
    ----------
    joints : (k, 15, 3) float, metres, world frame; NaN where unknown
    camera_from_world : (4, 4) float, the camera's pose inverted (OpenCV camera frame)
    intrinsics : Intrinsics, the camera's
    pixels : (n, 2) int, (row, col) of the person's pixels in the camera image
    heights : (n,) float, metres, those pixels' heights above the floor
    stride : int, pixels, the grid ``pixels`` were taken on (a border is reached within one step of it)
    edge_m : float, metres (0: no estimate is at the edge)

    Returns
    -------
    (k, 15) bool

    Examples
    --------
    A camera 1.5 m from a person, 2.4 m up, looking 30 degrees down: the
    person's pixels reach the image's bottom row, and the ankle (0.1 m up)
    projects below the image while the head (1.6 m) projects inside.

    >>> from depthskel.camera import world_from_camera_look_at
    >>> pose = world_from_camera_look_at(np.array([1.5, 0.0, 2.4]), np.array([0.0, 0.0, 1.53]))
    >>> intr = Intrinsics()
    >>> j = np.zeros((1, 15, 3)); j[0, :, 2] = 0.1; j[0, 0, 2] = 1.6
    >>> px = np.array([[100, 320], [479, 320]])
    >>> out = joints_at_image_edge(j, np.linalg.inv(pose), intr, px, np.array([1.4, 0.6]), 2, 0.15)
    >>> bool(out[0, 0]), bool(out[0, 13])
    (False, True)
    """
    check_shape("joints", joints, (None, N_JOINTS, 3))
    check_shape("camera_from_world", camera_from_world, (4, 4))
    check_shape("pixels", pixels, (None, 2))
    check_shape("heights", heights, (len(pixels),))
    out = np.zeros(joints.shape[:2], dtype=bool)
    if edge_m <= 0 or len(pixels) == 0:
        return out
    h, w = intrinsics.height, intrinsics.width
    reach = stride + 1  # pixels within one grid step of a border reach it
    on_bottom = pixels[:, 0] > h - 1 - reach
    top = pixels[:, 0].min() < reach
    bottom = bool(on_bottom.any()) and float(np.median(heights[on_bottom])) > CUT_ABOVE_FLOOR
    left, right = pixels[:, 1].min() < reach, pixels[:, 1].max() > w - 1 - reach
    if not (top or bottom or left or right):
        return out
    flat = joints.reshape(-1, 3)
    known = np.isfinite(flat).all(axis=1)
    cam = transform_points(camera_from_world, np.where(known[:, None], flat, 0.0))
    uv = project(cam, intrinsics)
    behind = ~np.isfinite(uv).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        band_u, band_v = intrinsics.fx * edge_m / cam[:, 2], intrinsics.fy * edge_m / cam[:, 2]
        edge = ((top & (uv[:, 1] < band_v)) | (bottom & (uv[:, 1] > h - 1 - band_v))
                | (left & (uv[:, 0] < band_u)) | (right & (uv[:, 0] > w - 1 - band_u)))
    return ((edge | behind) & known).reshape(out.shape)


def union_cloud(clouds: list[np.ndarray], voxel: float) -> np.ndarray:
    """One person's clouds (world frame) united, voxelized and without floor spill.

    Parameters
    ----------
    clouds : list of (m_i, 3) float, metres, world frame (ICP corrections applied)
    voxel : float, metres, leaf of the voxel grid

    Returns
    -------
    (m, 3) float64, metres, world frame
    """
    cloud, _ = voxel_downsample(np.concatenate(clouds), voxel)
    return cloud[drop_floor_spill(cloud)]


@dataclass
class FusedPerson:
    """One person seen by one or more cameras in one frame.

    Attributes
    ----------
    cloud : (m, 3) float64, metres, world frame
        Union of the detections' clouds, voxelized.
    detections : list of Detection
        One per camera that saw the person.
    corrections : dict of str to (4, 4) float64
        ICP correction applied to each camera's cloud (identity without ICP).
    """

    cloud: np.ndarray
    detections: list[Detection]
    corrections: dict = field(default_factory=dict)
    patches: list | None = None
    """The cameras' surface meshes (:class:`runtime.virtual.SurfacePatch`), made once per frame when needed."""

    @property
    def floor_xy(self) -> np.ndarray:
        """(2,) float64, metres: mean floor position of the cloud."""
        return self.cloud[:, :2].mean(axis=0)

    @property
    def height(self) -> float:
        return float(self.cloud[:, 2].max())

    @property
    def head_top(self) -> float:
        """metres: the highest head top of the detections (:func:`runtime.detect.shape_descriptors`), which raised
        hands do not lift as they lift :attr:`height`; :attr:`height` where no detection measured one."""
        tops = [d.descriptors.get("head_top", np.nan) for d in self.detections]
        tops = [t for t in tops if np.isfinite(t)]
        return float(max(tops)) if tops else self.height

    @property
    def cameras(self) -> list[str]:
        return [d.camera for d in self.detections]


def associate(detections: dict[str, list[Detection]], order: list[str], gate: float) -> list[list[Detection]]:
    """Group detections of the same person from different cameras.

    Parameters
    ----------
    detections : dict of camera name to list of Detection
    order : list of str
        Cameras in the order they are matched (reference first).
    gate : float, metres
        Farthest floor distance of a match.

    Returns
    -------
    list of groups, each a list of Detection with at most one per camera
    """
    groups: list[list[Detection]] = []
    for cam in order:
        dets = detections.get(cam, [])
        if not dets:
            continue
        if not groups:
            groups = [[d] for d in dets]
            continue
        centres = np.array([np.mean([d.floor_xy for d in g], axis=0) for g in groups])
        cost = np.linalg.norm(centres[:, None, :] - np.array([d.floor_xy for d in dets])[None], axis=2)
        matched = set()
        for r, c in gated_assignment(cost, gate):
            groups[r].append(dets[c])
            matched.add(c)
        groups.extend([d] for k, d in enumerate(dets) if k not in matched)
    return groups


def icp_point_to_point(
    source: np.ndarray, target: np.ndarray, iterations: int, max_distance: float, min_pairs: int = 3
) -> np.ndarray:
    """Rigid transform that moves ``source`` onto ``target`` (point-to-point ICP).

    Each iteration pairs every source point with its nearest target point
    (cKDTree), drops pairs farther than ``max_distance`` and solves the
    best rotation and translation in closed form (SVD of the covariance).

    Parameters
    ----------
    source, target : (n, 3), (m, 3) float, metres, same frame
    iterations : int
    max_distance : float, metres
    min_pairs : int
        Stop when fewer pairs remain.

    Returns
    -------
    target_from_source : (4, 4) float64
    """
    check_shape("source", source, (None, 3))
    check_shape("target", target, (None, 3))
    total = np.eye(4)
    if len(source) < min_pairs or len(target) < min_pairs:
        return total
    tree = cKDTree(target)
    moved = source.copy()
    for _ in range(iterations):
        dist, idx = tree.query(moved, distance_upper_bound=max_distance)
        ok = np.isfinite(dist)
        if ok.sum() < min_pairs:
            break
        p, q = moved[ok], target[idx[ok]]
        pc, qc = p.mean(axis=0), q.mean(axis=0)
        u, _, vt = np.linalg.svd((p - pc).T @ (q - qc))
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        step = np.eye(4)
        step[:3, :3] = rot
        step[:3, 3] = qc - rot @ pc
        moved = transform_points(step, moved)
        total = step @ total
    return total


def small_enough(transform: np.ndarray, max_rotation_deg: float, max_translation: float) -> bool:
    """Whether a rigid correction is within the accepted rotation and translation."""
    angle = np.degrees(np.arccos(np.clip((np.trace(transform[:3, :3]) - 1) / 2, -1.0, 1.0)))
    return bool(angle <= max_rotation_deg and np.linalg.norm(transform[:3, 3]) <= max_translation)


def fuse_group(group: list[Detection], config: FuseConfig, reference: str | None = None) -> FusedPerson:
    """Unite the clouds of one person's detections in the world frame (equation 2).

    Parameters
    ----------
    group : list of Detection
    config : FuseConfig
        ``voxel`` and the ICP settings.
    reference : str, optional
        Camera whose cloud the others are aligned to with ICP (default: the
        group's first detection).
    """
    ref = next((d for d in group if d.camera == reference), group[0])
    clouds, corrections = [], {}
    for det in group:
        corr = np.eye(4)
        if config.icp and det is not ref:
            corr = icp_point_to_point(det.cloud, ref.cloud, config.icp_iterations,
                                      config.icp_max_distance, config.icp_min_pairs)
            if not small_enough(corr, config.icp_max_rotation_deg, config.icp_max_translation):
                corr = np.eye(4)  # a large "correction" means ICP slid off: keep the calibration
        corrections[det.camera] = corr
        clouds.append(transform_points(corr, det.cloud) if det is not ref else det.cloud)
    return FusedPerson(cloud=union_cloud(clouds, config.voxel), detections=list(group), corrections=corrections)


def fuse(detections: dict[str, list[Detection]], order: list[str], config: FuseConfig) -> list[FusedPerson]:
    """Associate and fuse every person of one frame (stage 3).

    A detection a camera kept only for a sure track (:data:`runtime.detect.KEPT_BY_TRACK`: it failed the person
    test) is left out of a person another camera's passing detection shows: it is kept so that a person no
    camera measures well is not lost, and is the poorer view where one does (a sliver behind an occluder turned
    a two-camera person's facing rule to one camera's view for 90 frames, standing_back_2).
    """
    groups = associate(detections, order, config.gate)
    return [fuse_group(passed_first(g), config, order[0] if order else None) for g in groups]


def passed_first(group: list[Detection]) -> list[Detection]:
    """The group's detections without those kept for a track (:data:`runtime.detect.KEPT_BY_TRACK`), unless
    those are all it has."""
    passed = [d for d in group if not d.descriptors.get(KEPT_BY_TRACK)]
    return passed or group
