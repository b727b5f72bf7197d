"""``runtime calibrate-floor REC``: fit the floor and rewrite ``world_from_camera`` so z is up and the floor z = 0.

For each camera: the per-pixel median depth of its first frames (people
moving through the room do not survive the median; zeros are no
measurement), back-projected on a pixel stride; planes found one after the
other by RANSAC, each refitted by least squares on its inliers; among the
large ones (at least ``min_plane_fraction`` of the points) that face the
camera's *up* direction within ``max_tilt_deg`` (up: the world z of the
current pose, or the image's up, -y, when the pose is the identity, i.e.
uncalibrated), the *lowest* is the floor. The correction is the smallest
rotation that turns that floor's normal onto +z, about the point of the floor
below the camera, and the shift that puts it at z = 0: the camera's position
on the floor and its heading stay as they were.

Reported: each camera's floor residual (RMS distance of its inliers from the
fitted plane) and, for each pair of cameras whose floors overlap, how far the
current calibration puts their floors apart there (height and angle) before
the rewrite. ``rig.json`` is rewritten atomically after the previous one is
saved as ``rig.before-calibrate-floor.json``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel.camera import transform_points
from depthskel.config import option, save
from depthskel.errors import ConfigError, DataError, bad_value, check_shape
from depthskel.io import atomic_write_json
from depthskel.progress import bar, summary
from depthskel.rig import CameraSpec, Recording, Rig, write_rig
from runtime.cloud import points_from_depth_strided

OVERLAP_RADIUS = 0.1
"""metres: floor points of two cameras this close on the floor plane are where they overlap."""
BACKUP = "rig.before-calibrate-floor.json"
REPORT = "calibrate-floor.json"


@dataclass
class FloorCalibrationConfig:
    """``runtime calibrate-floor``: which frames, and the plane search."""

    recording: str = option("", "the depth-rig/1 recording whose rig.json is rewritten")
    cameras: list[str] = option([], "cameras to recalibrate (empty: all)")
    frames: int = option(10, "first frames of each camera whose per-pixel median depth is fitted", lo=1, hi=1000)
    stride: int = option(4, "use every n-th pixel of each row and column", lo=1, hi=32)
    max_depth: float = option(8.0, "metres: farther measurements are left out", lo=0.5, hi=50.0)
    inlier_distance: float = option(0.02, "metres: RANSAC inlier distance from a plane", lo=0.001, hi=0.5)
    iterations: int = option(400, "RANSAC samples per plane", lo=10, hi=100000)
    max_planes: int = option(4, "planes searched per camera (the floor is the lowest large one)", lo=1, hi=20)
    min_plane_fraction: float = option(0.08, "fewest points of a large plane, as a fraction of the camera's points",
                                       lo=0.001, hi=1.0)
    max_tilt_deg: float = option(45.0, "degrees: largest angle between a floor's normal and the camera's up guess",
                                 lo=1.0, hi=89.0)
    seed: int = option(0, "seed of the RANSAC samples", lo=0)


@dataclass
class Plane:
    """A plane n . p + d = 0 (unit n) fitted to points, with its inliers."""

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    rms: float


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares plane of points: (unit normal, offset d, RMS distance), n . p + d = 0.

    Parameters
    ----------
    points : (n, 3) float64, metres, n >= 3
    """
    check_shape("points", points, (None, 3))
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2]
    offset = -float(normal @ centre)
    rms = float(np.sqrt(np.mean((points @ normal + offset) ** 2)))
    return normal, offset, rms


def ransac_planes(points: np.ndarray, config: FloorCalibrationConfig, rng: np.random.Generator) -> list[Plane]:
    """Large planes of a cloud, found one after the other (each one's inliers removed).

    Parameters
    ----------
    points : (n, 3) float64, metres
    config : FloorCalibrationConfig
    rng : numpy Generator

    Returns
    -------
    list of Plane, largest first; ``inliers`` index ``points``
    """
    check_shape("points", points, (None, 3))
    left = np.arange(len(points))
    need = max(3, int(config.min_plane_fraction * len(points)))
    planes = []
    while len(planes) < config.max_planes and len(left) >= need:
        pts = points[left]
        best, best_count = None, 0
        for _ in range(config.iterations):
            a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
            n = np.cross(b - a, c - a)
            norm = np.linalg.norm(n)
            if norm < 1e-9:
                continue
            n /= norm
            count = int(np.count_nonzero(np.abs((pts - a) @ n) < config.inlier_distance))
            if count > best_count:
                best, best_count = (n, a), count
        if best is None or best_count < need:
            break
        n, a = best
        inl = np.abs((pts - a) @ n) < config.inlier_distance
        for _ in range(2):  # refit on the inliers, then take the inliers of the refit
            normal, offset, _ = fit_plane(pts[inl])
            inl = np.abs(pts @ normal + offset) < config.inlier_distance
        normal, offset, rms = fit_plane(pts[inl])
        planes.append(Plane(normal, offset, left[inl], rms))
        left = left[~inl]
    return planes


def choose_floor(planes: list[Plane], up: np.ndarray, max_tilt_deg: float) -> Plane | None:
    """The lowest plane facing ``up`` (camera frame) within ``max_tilt_deg``, normal turned to point up.

    With the camera at the origin and the normal pointing up, ``offset`` is
    the camera's height above the plane: the floor has the largest.
    """
    best = None
    for p in planes:
        n, d = (p.normal, p.offset) if p.normal @ up >= 0 else (-p.normal, -p.offset)
        if np.degrees(np.arccos(np.clip(n @ up, -1.0, 1.0))) > max_tilt_deg or d <= 0:
            continue
        if best is None or d > best.offset:
            best = Plane(n, d, p.inliers, p.rms)
    return best


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) float64: the smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return 2.0 * np.outer(perp, perp) - np.eye(3)  # half turn about a perpendicular axis
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def floor_correction(world_from_camera: np.ndarray, normal_cam: np.ndarray, height: float) -> np.ndarray:
    """(4, 4) ``new_world_from_old_world`` putting a camera's floor at z = 0 with its normal on +z.

    Parameters
    ----------
    world_from_camera : (4, 4) float64, the current pose
    normal_cam : (3,) float64, unit, the floor's upward normal in the camera frame
    height : float, metres, the camera's distance above the floor

    The rotation pivots about the floor point below the camera, which keeps
    its x, y; the camera ends at z = ``height``.
    """
    check_shape("world_from_camera", world_from_camera, (4, 4))
    rot, centre = world_from_camera[:3, :3], world_from_camera[:3, 3]
    normal_w = rot @ normal_cam
    foot = centre - height * normal_w
    r = rotation_between(normal_w, np.array([0.0, 0.0, 1.0]))
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = np.array([foot[0], foot[1], 0.0]) - r @ foot
    return out


def median_depth(rec: Recording, camera: str, frames: int) -> np.ndarray:
    """(h, w) float32, metres: per-pixel median of the first ``frames`` frames (0 where never measured)."""
    stack = []
    for i in range(min(frames, rec.n_frames)):
        d = rec.depth(camera, i)
        if d is not None:
            stack.append(np.where(d > 0, d, np.nan))
    if not stack:
        raise DataError(f"{rec.folder}: camera '{camera}' has none of its first {frames} frames")
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels: no measurement
            med = np.nanmedian(np.stack(stack), axis=0)
    return np.nan_to_num(med, nan=0.0).astype(np.float32)


def up_guess(world_from_camera: np.ndarray) -> np.ndarray:
    """(3,) the up direction in the camera frame: world z, or image up (-y) for an uncalibrated (identity) pose."""
    if np.allclose(world_from_camera, np.eye(4)):
        return np.array([0.0, -1.0, 0.0])
    return world_from_camera[:3, :3].T @ np.array([0.0, 0.0, 1.0])


def overlap_disagreement(floor_a: np.ndarray, plane_a: tuple, floor_b: np.ndarray, plane_b: tuple) -> dict | None:
    """How far two cameras' floors (current world frame) are apart where they overlap.

    Parameters
    ----------
    floor_a, floor_b : (n, 3) float64, metres, world frame: each camera's floor inliers
    plane_a, plane_b : (normal (3,), offset) of each floor, world frame, normals up

    Returns
    -------
    dict(points, height_m, angle_deg) or None without overlap: ``height_m`` is
    the mean distance of b's overlapping floor points above a's plane.
    """
    from scipy.spatial import cKDTree

    near = cKDTree(floor_a[:, :2]).query(floor_b[:, :2], distance_upper_bound=OVERLAP_RADIUS)[0] < np.inf
    if near.sum() < 20:
        return None
    height = float(np.mean(floor_b[near] @ plane_a[0] + plane_a[1]))
    angle = float(np.degrees(np.arccos(np.clip(plane_a[0] @ plane_b[0], -1.0, 1.0))))
    return {"points": int(near.sum()), "height_m": height, "angle_deg": angle}


def main(config: FloorCalibrationConfig, progress: bool = True) -> dict:
    """Fit each camera's floor and rewrite the recording's ``rig.json`` (see the module doc).

    Returns
    -------
    dict with ``rig`` (the new Rig), ``cameras`` (per camera: residual_m,
    height_m, tilt_deg, inliers) and ``pairs`` (overlap disagreement per pair)
    """
    if not config.recording:
        raise ConfigError("recording: no recording folder given")
    rec = Recording(config.recording)
    names = list(config.cameras) or rec.rig.names
    for n in names:
        if n not in rec.rig.names:
            raise ConfigError(bad_value("command line", "cameras", n, "one of " + ", ".join(rec.rig.names)))
    rng = np.random.default_rng(config.seed)
    found = {}
    with bar(len(names), "calibrate-floor", unit="camera", disable=not progress) as pbar:
        for name in names:
            cam = rec.rig.camera(name)
            depth = median_depth(rec, name, config.frames)
            pts, _ = points_from_depth_strided(depth, cam.intrinsics, config.stride, 0.0, config.max_depth)
            if len(pts) < 100:
                raise DataError(f"{rec.folder}: camera '{name}' has {len(pts)} measured points; too few to fit a floor")
            up = up_guess(cam.world_from_camera)
            floor = choose_floor(ransac_planes(pts, config, rng), up, config.max_tilt_deg)
            if floor is None:
                raise DataError(
                    f"{rec.folder}: camera '{name}': no floor found (no plane of at least "
                    f"{config.min_plane_fraction:.0%} of the points within {config.max_tilt_deg:g} deg of the "
                    "camera's up direction and below it); is the floor in view?")
            found[name] = (cam, pts[floor.inliers], floor)
            pbar.update(1)
    pairs = {}
    world_floor = {}
    for name, (cam, inl, floor) in found.items():
        rot, t = cam.world_from_camera[:3, :3], cam.world_from_camera[:3, 3]
        normal_w = rot @ floor.normal
        world_floor[name] = (transform_points(cam.world_from_camera, inl), (normal_w, floor.offset - normal_w @ t))
    done = list(world_floor)
    for i, a in enumerate(done):
        for b in done[i + 1:]:
            d = overlap_disagreement(*world_floor[a], *world_floor[b])
            pairs[f"{a}-{b}"] = d
    new_cams, per_camera = [], {}
    for cam in rec.rig.cameras:
        if cam.name not in found:
            new_cams.append(cam)
            continue
        _, inl, floor = found[cam.name]
        corr = floor_correction(cam.world_from_camera, floor.normal, floor.offset)
        pose = corr @ cam.world_from_camera
        pose[:3, :3] = _orthonormal(pose[:3, :3])
        new_cams.append(CameraSpec(cam.name, cam.intrinsics, pose))
        z = transform_points(pose, inl)[:, 2]
        tilt = float(np.degrees(np.arccos(np.clip(corr[2, 2], -1.0, 1.0))))
        per_camera[cam.name] = {"residual_m": float(np.sqrt(np.mean(z ** 2))), "height_m": float(pose[2, 3]),
                                "correction_tilt_deg": tilt, "correction_shift_m": float(np.linalg.norm(corr[:3, 3])),
                                "inliers": len(inl)}
    rig = Rig(cameras=tuple(new_cams), fps=rec.rig.fps, reference=rec.rig.reference)
    folder = Path(rec.folder)
    write_rig_to = folder / BACKUP
    atomic_write_json(write_rig_to, rec.rig.to_json())
    write_rig(folder, rig)
    atomic_write_json(folder / REPORT, {"cameras": per_camera, "pairs": pairs})
    save(config, folder / "calibrate-floor.toml")
    cams = ", ".join(f"{n} height {c['height_m']:.3f} m, residual {c['residual_m'] * 1000:.1f} mm, "
                     f"tilted {c['correction_tilt_deg']:.2f} deg" for n, c in per_camera.items())
    pair_text = "; ".join(f"{k}: " + (f"floors {v['height_m'] * 1000:+.0f} mm / {v['angle_deg']:.2f} deg apart "
                                      f"where they overlap ({v['points']} points)" if v else "no overlap")
                          for k, v in pairs.items()) or "one camera"
    summary(f"runtime calibrate-floor: {cams}; before: {pair_text} -> {folder / 'rig.json'} "
            f"(previous in {BACKUP})")
    return {"rig": rig, "cameras": per_camera, "pairs": pairs}


def _orthonormal(rot: np.ndarray) -> np.ndarray:
    """The nearest rotation matrix (removes the rounding of composed transforms)."""
    u, _, vt = np.linalg.svd(rot)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r
