"""Stage 1b: the background model of a fixed depth camera.

A camera bolted to a wall sees the same room in every frame: walls, floor,
furniture, a coat stand. This module learns, per pixel of the cloud's pixel
grid (every ``cloud.pixel_stride``-th pixel, scaled by the focal length:
:func:`runtime.cloud.camera_stride`), the depth of that static room, so that
only what is in front of it (the foreground) is clustered and tested for
people. The rules, per pixel, on each frame:

- A pixel is learned (*known*) once it has been seen with no detected person
  on it in ``learn_frames`` frames (with ``first_frame``, at once in the
  model's first frame), its background being the depth it read then.
  Pixels under a person found by the geometric test (plus
  ``person_margin_px``) are not learned, and each such frame takes
  ``person_penalty`` frames of evidence back, so a person standing still
  from the first frame is never learned: their pixels stay unknown, unknown
  pixels are foreground, and the person test keeps finding them until the
  place has been seen free.
- The background is the farthest reliable depth: a pixel reading farther
  than its background by more than the tolerance for ``far_confirm_frames``
  frames in a row takes the farther depth (what was in front has gone); a
  reading within the tolerance refines it (running mean).
- A reading nearer than the background is foreground; when it stays at one
  depth (within the tolerance) with no person on it for ``absorb_s``
  seconds of evidence, it becomes the background (a chair pushed into a new
  place).
- The tolerance is the sensor's depth noise, ``noise_sigmas`` x
  sigma(z) = a + b (z - z0)^2 (Kinect v1 figures by default) plus
  ``min_tolerance``; at depth edges (the known backgrounds of a pixel's 3x3
  neighbourhood differ by more than the tolerance) a pixel is foreground
  only when nearer than every one of them (depth edges of furniture jitter
  by a pixel; an unknown pixel, a hole when the room was
  learned, is compared with its known neighbours only), and only with
  ``min_neighbours`` foreground neighbours (isolated noise).

The heart is two pure functions, :func:`foreground_mask` and
:func:`update_state`, over the arrays of a :class:`BackgroundState` (their
pixel loops compiled by numba in :mod:`runtime._background_kernel`);
:class:`BackgroundModel` holds one camera's state, and :func:`save_models` /
:func:`load_models` write and read the models of a rig (``background.npz``).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from depthskel.camera import Intrinsics, depth_noise_sigma
from depthskel.errors import DataError, bad_value, check_shape
from depthskel.io import atomic_write_bytes
from runtime.config import BackgroundConfig

FORMAT = "depthskel-background/1"
"""Format tag of a saved background file."""

MEAN_WINDOW = 16
"""Frames of the running mean that refines a background depth (noise averages out as 1/sqrt(16) = a quarter
sigma; a slow drift of the room is still followed within a second at 15 fps)."""


def depth_tolerance(depth: np.ndarray, config: BackgroundConfig) -> np.ndarray:
    """Largest difference from the background that is still noise.

    Parameters
    ----------
    depth : (...) float, metres
    config : BackgroundConfig

    Returns
    -------
    (...) float32, metres: ``noise_sigmas * (a + b (z - z0)^2) + min_tolerance``
    """
    z = np.asarray(depth, dtype=np.float32)
    sigma = depth_noise_sigma(z, config.sigma_a, config.sigma_b, config.sigma_z0)
    return (config.noise_sigmas * sigma + config.min_tolerance).astype(np.float32)


@dataclass
class BackgroundState:
    """Per-pixel state of one camera's background model (all arrays (h, w) of the pixel grid).

    Attributes
    ----------
    depth : float32, metres
        The background depth (NaN where nothing was seen free yet).
    known : bool
        Learned: readings within the tolerance of ``depth`` are background.
    evidence : int32
        Frames seen free at ``depth`` (less the person penalty).
    far_streak : int32
        Consecutive frames read farther than ``depth``.
    candidate : float32, metres
        Depth of a static surface seen in front of the background (NaN: none).
    candidate_evidence : int32
        Frames ``candidate`` was seen with no person on it (less the penalty).
    """

    depth: np.ndarray
    known: np.ndarray
    evidence: np.ndarray
    far_streak: np.ndarray
    candidate: np.ndarray
    candidate_evidence: np.ndarray

    @classmethod
    def empty(cls, shape: tuple[int, int]) -> BackgroundState:
        return cls(
            depth=np.full(shape, np.nan, np.float32),
            known=np.zeros(shape, bool),
            evidence=np.zeros(shape, np.int32),
            far_streak=np.zeros(shape, np.int32),
            candidate=np.full(shape, np.nan, np.float32),
            candidate_evidence=np.zeros(shape, np.int32),
        )

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape


def foreground_mask(depth: np.ndarray, state: BackgroundState, config: BackgroundConfig) -> np.ndarray:
    """Pixels that are in front of the background (or not learned yet).

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = no measurement
        The frame on the model's pixel grid.
    state : BackgroundState
    config : BackgroundConfig

    Returns
    -------
    (h, w) bool
        Valid pixels nearer than their background by more than the
        tolerance (at depth edges: than the background of every known pixel
        of their 3x3 neighbourhood; unknown pixels: than their known
        neighbours', all of them when none is known), with at least
        ``min_neighbours`` such neighbours.
    """
    check_shape("depth", depth, state.shape)
    from runtime._background_kernel import foreground_pixels

    depth = np.asarray(depth, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        return foreground_pixels(depth, depth_tolerance(depth, config), state.depth,
                                 depth_tolerance(state.depth, config), state.known, int(config.min_neighbours))


def warm_up(config: BackgroundConfig) -> None:
    """Compile (or load from numba's cache) the background kernels on a tiny grid, so that a process's first
    frame does not pay for it (:class:`runtime.tracker.Tracker` does this when it is made)."""
    from runtime._background_kernel import cylinder_hits

    state = BackgroundState.empty((3, 3))
    depth = np.full((3, 3), 2.0, np.float32)
    update_state(state, depth, np.zeros((3, 3), bool), config, 1, hold=np.zeros((3, 3), bool))
    update_state(state, depth, np.zeros((3, 3), bool), config, 1)
    foreground_mask(depth, state, config)
    # the argument types of tracked_masks' call
    cylinder_hits(depth, 0, 3, 0, 3, np.zeros((3, 3, 3), np.float32), np.zeros(3, np.float32), 0.0, 0.0, 1.0,
                  np.float32(0.0), np.float32(1.0), np.zeros((3, 3), bool))


def _window3(a: np.ndarray, op, fill) -> np.ndarray:
    """``op`` (np.minimum, np.add) reduced over each pixel's 3x3 window, ``fill`` outside the image.

    Nine shifted views: on the 160 x 214 grid about ten times faster than
    ``scipy.ndimage``'s generic filters, whose per-call overhead dominates there.
    """
    p = np.pad(a, 1, mode="constant", constant_values=fill)
    h, w = a.shape
    out = p[1:h + 1, 1:w + 1].copy()
    for dr in range(3):
        for dc in range(3):
            if dr != 1 or dc != 1:
                op(out, p[dr:dr + h, dc:dc + w], out=out)
    return out


def update_state(state: BackgroundState, depth: np.ndarray, person: np.ndarray, config: BackgroundConfig,
                 absorb_frames: int, first: bool = False, hold: np.ndarray | None = None) -> None:
    """Learn one frame into the model, in place (the rules are in the module docstring).

    Parameters
    ----------
    state : BackgroundState
    depth : (h, w) float, metres, 0 = no measurement
        The frame on the model's pixel grid.
    person : (h, w) bool
        Pixels on (or next to) a detected person: not learned, and they take
        evidence back.
    config : BackgroundConfig
    absorb_frames : int
        Frames of evidence after which a static surface in front of the
        background becomes background.
    first : bool
        The model's first frame with ``config.first_frame``: every free pixel is learned at once.
    hold : (h, w) bool, optional
        Pixels on a tracked person that was not detected here: not learned,
        but no evidence is taken back (a static object the person walks past
        keeps what it has).
    """
    check_shape("depth", depth, state.shape)
    check_shape("person", person, state.shape)
    if hold is not None:
        check_shape("hold", hold, state.shape)
    from runtime._background_kernel import update_pixels

    s = state
    depth, person = np.asarray(depth, dtype=np.float32), np.asarray(person, dtype=bool)
    blocked = np.zeros(s.shape, bool) if hold is None else np.asarray(hold, dtype=bool) & ~person
    with np.errstate(invalid="ignore"):
        tolerance = depth_tolerance(depth, config)
    update_pixels(depth, tolerance, person, blocked, s.depth, s.known, s.evidence, s.far_streak, s.candidate,
                  s.candidate_evidence, int(config.person_penalty), int(config.far_confirm_frames),
                  int(config.learn_frames), int(absorb_frames), MEAN_WINDOW, bool(first))


def person_grid(pixels: list[np.ndarray], stride: int, shape: tuple[int, int], margin: int) -> np.ndarray:
    """Cells of the pixel grid covered by detected people.

    Parameters
    ----------
    pixels : list of (k, 2) int, (row, col) in the full-resolution image
        The pixels of each detection (multiples of ``stride``).
    stride : int
    shape : (h, w) of the pixel grid
    margin : int
        Cells of dilation around them.

    Returns
    -------
    (h, w) bool
    """
    out = np.zeros(shape, bool)
    for px in pixels:
        px = np.asarray(px)
        check_shape("pixels", px, (None, 2))
        if len(px):
            out[px[:, 0] // stride, px[:, 1] // stride] = True
    for _ in range(margin if out.any() else 0):
        out = _window3(out, np.logical_or, False)
    return out


def world_rays(intr: Intrinsics, world_from_camera: np.ndarray, stride: int) -> np.ndarray:
    """World-frame direction of every pixel of the grid, scaled to unit camera depth.

    Returns
    -------
    (h, w, 3) float32: a pixel of depth z is the point ``origin + z * rays[r, c]``
    """
    rows = np.arange(0, intr.height, stride, dtype=np.float64)
    cols = np.arange(0, intr.width, stride, dtype=np.float64)
    cc, rr = np.meshgrid(cols, rows)
    cam = np.stack([(cc - intr.cx) / intr.fx, (rr - intr.cy) / intr.fy, np.ones_like(cc)], axis=-1)
    return (cam @ np.asarray(world_from_camera, dtype=np.float64)[:3, :3].T).astype(np.float32)


def tracked_masks(depth: np.ndarray, background: np.ndarray, positions: np.ndarray, seen: np.ndarray,
                  rays: np.ndarray, origin: np.ndarray, radius: float, z_range: tuple[float, float]):
    """Pixels on tracked people: where the reading, and where the background, lies in a person's cylinder.

    Parameters
    ----------
    depth, background : (h, w) float, metres (0 or NaN: none), on the pixel grid
        This frame and the model's background depth.
    positions : (k, 2) float, metres, world floor positions of the tracked people
    seen : (k,) bool, those seen in the last frame (only their cylinders count for ``background_inside``)
    rays : (h, w, 3) float, :func:`world_rays` of the camera
    origin : (3,) float, metres, the camera's position in the world
    radius : float, metres, radius of each person's upright cylinder
    z_range : (low, high) float, metres above the floor, the cylinder's extent

    Returns
    -------
    reading_inside : (h, w) bool
        The pixel's reading is a point inside a cylinder (keep it from learning).
    background_inside : (h, w) bool
        The pixel's background is a point inside the cylinder of a person
        seen last frame: it was learned from that person (a camera that
        missed them in its first frame), to be forgotten.
    """
    check_shape("depth", depth, background.shape)
    check_shape("rays", rays, (*depth.shape, 3))
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    seen = np.asarray(seen, dtype=bool).reshape(-1)
    check_shape("seen", seen, (len(positions),))
    reading_inside, background_inside = np.zeros(depth.shape, bool), np.zeros(depth.shape, bool)
    if not len(positions):
        return reading_inside, background_inside
    from runtime._background_kernel import cylinder_hits

    origin = np.asarray(origin, dtype=np.float32)
    rays = np.ascontiguousarray(rays, dtype=np.float32)
    # the kernel's float32 images, made once for every person
    depth32, background32 = (np.ascontiguousarray(a, dtype=np.float32) for a in (depth, background))
    z_low, z_high = np.float32(z_range[0]), np.float32(z_range[1])
    for k in range(len(positions)):
        block = _cylinder_block(rays, origin, positions[k], radius, z_range)
        if block is None:
            continue
        (r0, r1), (c0, c1) = block
        for img, out, use in ((depth32, reading_inside, True), (background32, background_inside, bool(seen[k]))):
            if use:
                cylinder_hits(img, r0, r1, c0, c1, rays, origin, float(positions[k, 0]), float(positions[k, 1]),
                              float(radius * radius), z_low, z_high, out)
    return reading_inside, background_inside


def _cylinder_block(rays, origin, xy, radius, z_range):
    """((r0, r1), (c0, c1)) of the grid that can see an upright cylinder, or None.

    Columns: those whose rays in the top, middle or bottom row pass within
    ``radius`` of the cylinder's axis on the floor plane (for a camera with
    little roll a column's rays lie near one vertical plane). Rows: those
    whose ray in the block's middle column is between the cylinder's bottom
    and top somewhere within the radius of the axis. Both get a cell of
    margin; the block only limits where :func:`tracked_masks` tests points.
    """
    h, w = rays.shape[:2]
    rel = (np.asarray(xy, dtype=np.float32) - origin[:2]).astype(np.float32)

    def near_axis(r):  # (n, 3) rays: passes within the radius of the axis (floor plane), in front of the camera
        d = r[:, :2]
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
        t = (d @ rel) / dd
        miss = rel[None] - t[:, None] * d
        return (t > 0) & (np.einsum("ij,ij->i", miss, miss) < radius * radius)

    # every column whose rays (in any row) pass near the axis: test the top, middle and bottom rows
    col_ok = near_axis(rays[0]) | near_axis(rays[h // 2]) | near_axis(rays[h - 1])
    if not col_ok.any():
        return None
    c = np.nonzero(col_ok)[0]
    c0, c1 = int(c[0]), int(c[-1]) + 1
    # rows: those whose rays, at the distance of the axis, are between the cylinder's bottom and top
    mid = rays[:, (c0 + c1) // 2]
    dist = np.hypot(rel[0], rel[1])
    horiz = np.maximum(np.hypot(mid[:, 0], mid[:, 1]), 1e-6)
    z_near = origin[2] + mid[:, 2] * np.maximum(dist - radius, 0.05) / horiz
    z_far = origin[2] + mid[:, 2] * (dist + radius) / horiz
    lo, hi = np.minimum(z_near, z_far), np.maximum(z_near, z_far)
    row_ok = (hi > z_range[0]) & (lo < z_range[1])
    if not row_ok.any():
        return None
    r = np.nonzero(row_ok)[0]
    return (max(0, int(r[0]) - 1), min(h, int(r[-1]) + 2)), (max(0, c0 - 1), min(w, c1 + 1))


def forget(state: BackgroundState, mask: np.ndarray) -> None:
    """Make pixels unknown again (their background was learned from a person), in place."""
    check_shape("mask", mask, state.shape)
    state.depth[mask] = np.nan
    state.known[mask] = False
    state.evidence[mask] = 0
    state.far_streak[mask] = 0
    state.candidate[mask] = np.nan
    state.candidate_evidence[mask] = 0


def grid_shape(image_shape: tuple[int, int], stride: int) -> tuple[int, int]:
    """(h, w) of the pixel grid of every ``stride``-th pixel of an image of ``image_shape``."""
    return (-(-image_shape[0] // stride), -(-image_shape[1] // stride))


class BackgroundModel:
    """One fixed camera's background.

    Parameters
    ----------
    image_shape : (height, width) of the camera's depth images
    stride : int
        The cloud's pixel stride: the model works on every ``stride``-th pixel.
    config : BackgroundConfig
    fps : float, frames per second
        Turns ``absorb_s`` into frames.
    state : BackgroundState, optional
        A learned state to start from.

    Attributes
    ----------
    frames : int
        Frames learned so far (including those of a loaded state).
    """

    def __init__(self, image_shape: tuple[int, int], stride: int, config: BackgroundConfig, fps: float,
                 state: BackgroundState | None = None, frames: int = 0):
        self.image_shape = tuple(int(v) for v in image_shape)
        self.stride = int(stride)
        self.config = config
        self.absorb_frames = max(1, round(config.absorb_s * fps))
        shape = grid_shape(self.image_shape, self.stride)
        if state is not None and state.shape != shape:
            raise DataError(f"background state is {state.shape[1]}x{state.shape[0]}; expected {shape[1]}x{shape[0]} "
                            f"for {self.image_shape[1]}x{self.image_shape[0]} images at pixel stride {self.stride}")
        self.state = state if state is not None else BackgroundState.empty(shape)
        self.frames = int(frames)
        self._tracked: np.ndarray | None = None
        self._rays: tuple | None = None

    def grid(self, depth: np.ndarray) -> np.ndarray:
        """(h, w) view of a full-resolution depth image on the model's pixel grid."""
        check_shape("depth", depth, self.image_shape)
        return depth[:: self.stride, :: self.stride]

    def track_people(self, depth: np.ndarray, positions: np.ndarray, seen: np.ndarray, intr: Intrinsics,
                     world_from_camera: np.ndarray) -> None:
        """Take this frame's tracked people into account before :meth:`foreground` and :meth:`update`.

        Pixels whose reading lies in a tracked person's cylinder
        (``track_radius``, from ``track_bottom`` up to ``track_top``) are kept
        from learning in :meth:`update`; pixels whose background lies in the
        cylinder of a person seen in the last frame (``seen``) and was learned
        from at most ``forget_evidence`` frames are forgotten (a camera that
        missed the person in its first frame learned them; furniture the
        person walks past has more evidence and is kept).

        Parameters
        ----------
        depth : (H, W) float32, metres, the full-resolution frame
        positions : (k, 2) float, metres, floor positions of the tracked people
        seen : (k,) bool, those seen in the last frame
        intr : Intrinsics
        world_from_camera : (4, 4) float64, the camera's floor-corrected pose
        """
        c = self.config
        key = np.asarray(world_from_camera, dtype=np.float64).tobytes()
        if self._rays is None or self._rays[0] != key:  # the pose changes only when the floor is refitted
            self._rays = (key, world_rays(intr, world_from_camera, self.stride))
        origin = np.asarray(world_from_camera, dtype=np.float64)[:3, 3]
        reading, learned_from_person = tracked_masks(self.grid(depth), self.state.depth, positions, seen,
                                                     self._rays[1], origin, c.track_radius,
                                                     (c.track_bottom, c.track_top))
        forget(self.state, learned_from_person & self.state.known & (self.state.evidence <= c.forget_evidence))
        self._tracked = reading

    def foreground(self, depth: np.ndarray) -> np.ndarray:
        """(h, w) bool on the pixel grid: see :func:`foreground_mask`; ``depth`` is full resolution."""
        return foreground_mask(self.grid(depth), self.state, self.config)

    def update(self, depth: np.ndarray, person_pixels: list[np.ndarray]) -> None:
        """Learn a full-resolution frame, with the pixels of the people detected in it."""
        person = person_grid(person_pixels, self.stride, self.state.shape, self.config.person_margin_px)
        hold, self._tracked = self._tracked, None
        first = self.config.first_frame and self.frames == 0
        update_state(self.state, self.grid(depth), person, self.config, self.absorb_frames, first, hold)
        self.frames += 1

    @property
    def known_fraction(self) -> float:
        """Fraction of the pixel grid learned."""
        return float(self.state.known.mean())


_ARRAYS = [f.name for f in fields(BackgroundState)]


def save_models(path: str | Path, models: dict[str, BackgroundModel]) -> Path:
    """Write the background models of a rig's cameras to one ``.npz`` file, atomically.

    Parameters
    ----------
    path : path of the file
    models : dict of camera name to BackgroundModel
    """
    meta = {"format": FORMAT, "cameras": {n: {"image_shape": list(m.image_shape), "stride": m.stride,
                                                "frames": m.frames} for n, m in models.items()}}
    arrays = {"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)}
    for name, m in models.items():
        for key in _ARRAYS:
            arrays[f"{name}/{key}"] = getattr(m.state, key)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def load_models(path: str | Path, cameras: dict[str, tuple[int, int]], stride: int | dict[str, int],
                config: BackgroundConfig, fps: float) -> dict[str, BackgroundModel]:
    """Read the background models saved by :func:`save_models`.

    Parameters
    ----------
    path : path of the file
    cameras : dict of camera name to (height, width) of its images
        Every one must be in the file, with the same image size.
    stride : int, or dict of camera name to int: the cloud's pixel stride of every camera, or of each
        (:func:`runtime.cloud.camera_stride`; must be the file's)
    config : BackgroundConfig
    fps : float

    Returns
    -------
    dict of camera name to BackgroundModel

    Raises
    ------
    DataError
        The file is missing or not a background file, or does not fit the rig or the stride.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: background file not found")
    if not zipfile.is_zipfile(path):
        raise DataError(f"{path}: not a background file ({FORMAT}, an .npz archive written by runtime track)")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(bytes(data["meta"]).decode())
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not a background file ({FORMAT}): {exc}") from None
    if meta.get("format") != FORMAT:
        raise DataError(bad_value(str(path), "format", meta.get("format"), f"'{FORMAT}'"))
    out = {}
    for name, shape in cameras.items():
        info = meta["cameras"].get(name)
        if info is None:
            raise DataError(
                bad_value(str(path), "cameras", sorted(meta["cameras"]), f"a background for camera '{name}'")
            )
        if tuple(info["image_shape"]) != tuple(shape):
            raise DataError(bad_value(str(path), f"cameras.{name}.image_shape", info["image_shape"],
                                      f"{list(shape)} as the rig says"))
        want = int(stride[name] if isinstance(stride, dict) else stride)
        if int(info["stride"]) != want:
            raise DataError(bad_value(str(path), f"cameras.{name}.stride", info["stride"],
                                      f"{want} (the cloud's pixel stride of this camera in this run: "
                                      "cloud.pixel_stride, stride_focal_px)"))
        try:
            state = BackgroundState(**{k: data[f"{name}/{k}"] for k in _ARRAYS})
        except KeyError as exc:
            raise DataError(f"{path}: camera '{name}' has no array {exc}") from None
        out[name] = BackgroundModel(shape, want, config, fps, state, info.get("frames", 0))
    return out
