"""The ``--video`` output: every camera's depth with the skeletons, tiled, beside the virtual views.

Written as H.264 (yuv420p, ``avc1`` in MP4, the moov atom first) through
PyAV's bundled libx264, so that browsers play it; opencv's pip wheel has no
H.264 encoder.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from depthskel.camera import invert_rigid, project, transform_points
from depthskel.errors import DataError
from depthskel.joints import BONES
from depthskel.parts import colorize
from depthskel.rig import CameraSpec, Rig
from depthskel.skeletons import Person

MAX_DISPLAY_DEPTH = 6.0
"""metres: depth mapped to the end of the colour map."""
PANEL_WIDTH = 240
"""pixels: width of the panel of virtual views (per person at most)."""
MAX_GRID_WIDTH = 1280
"""pixels: widest grid of camera tiles (cameras are scaled down to fit)."""
H264_CRF = 23
"""libx264 constant rate factor: its default quality (lower is better and bigger)."""
ID_COLOURS = np.array([(0, 255, 255), (255, 0, 255), (0, 255, 0), (255, 128, 0), (0, 128, 255), (255, 255, 255)])
"""BGR colour of each track id (cycled)."""


def depth_colormap(depth: np.ndarray) -> np.ndarray:
    """(h, w, 3) uint8 BGR picture of a depth image in metres (black: no measurement)."""
    import cv2

    scaled = np.clip(depth / MAX_DISPLAY_DEPTH * 255, 0, 255).astype(np.uint8)
    img = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    img[depth <= 0] = 0
    return img


def draw_skeletons(image: np.ndarray, persons: list[Person], camera: CameraSpec) -> np.ndarray:
    """Draw projected joints, bones and ids on a BGR image of ``camera`` (in place, returned)."""
    import cv2

    camera_from_world = invert_rigid(np.asarray(camera.world_from_camera))
    for p in persons:
        colour = tuple(int(c) for c in ID_COLOURS[p.id % len(ID_COLOURS)])
        ok = np.isfinite(p.joints).all(axis=1)
        uv = np.full((len(p.joints), 2), np.nan)
        if ok.any():
            uv[ok] = project(transform_points(camera_from_world, p.joints[ok]), camera.intrinsics)
        good = np.isfinite(uv).all(axis=1)
        for a, b in BONES:
            if good[a] and good[b]:
                cv2.line(image, tuple(np.rint(uv[a]).astype(int)), tuple(np.rint(uv[b]).astype(int)), colour, 2)
        for k in np.nonzero(good)[0]:
            cv2.circle(image, tuple(np.rint(uv[k]).astype(int)), 3, colour, -1)
        if good.any():
            top = uv[good][np.argmin(uv[good][:, 1])]
            cv2.putText(image, f"id {p.id}", (int(top[0]) - 15, int(top[1]) - 12),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 2)
    return image


def views_panel(views: list, height: int) -> np.ndarray:
    """(height, PANEL_WIDTH, 3) uint8 BGR: the part labels of each virtual view, stacked."""
    import cv2

    panel = np.zeros((height, PANEL_WIDTH, 3), np.uint8)
    if not views:
        return panel
    cell = height // len(views)
    for k, v in enumerate(views):
        r0, r1, c0, c1 = v.view.box
        if r1 <= r0 or c1 <= c0:
            continue
        labels = v.labels[r0:r1, c0:c1]
        # the classified pixels lie on a stride grid: grow each to its cell for display
        grown = cv2.dilate(labels, np.ones((3, 3), np.uint8))
        rgb = colorize(np.where(labels > 0, labels, grown))
        f = min(cell / rgb.shape[0], PANEL_WIDTH / rgb.shape[1])
        small = cv2.resize(rgb[:, :, ::-1], (max(1, int(rgb.shape[1] * f)), max(1, int(rgb.shape[0] * f))),
                           interpolation=cv2.INTER_NEAREST)
        y, x = k * cell, (PANEL_WIDTH - small.shape[1]) // 2
        panel[y:y + small.shape[0], x:x + small.shape[1]] = small
        cv2.putText(panel, f"id {v.track_id}", (5, y + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
    return panel


class VideoWriter:
    """H.264 MP4 written under a temporary name and renamed on close.

    Parameters
    ----------
    path : path
    fps : float, frames per second
    size : (width, height), pixels; both even (yuv420p halves the chroma)
    """

    def __init__(self, path: str | os.PathLike, fps: float, size: tuple[int, int]):
        try:
            import av
        except ImportError:
            raise DataError(f"{path}: writing H.264 video needs PyAV ('pip install av')") from None
        from fractions import Fraction

        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self.size = (int(size[0]), int(size[1]))
        if self.size[0] % 2 or self.size[1] % 2:
            raise ValueError(f"size: H.264 in yuv420p needs an even width and height, got {self.size}")
        self._container = av.open(str(self._tmp), "w", format="mp4", options={"movflags": "+faststart"})
        self._stream = self._container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        self._stream.width, self._stream.height = self.size
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(H264_CRF), "preset": "veryfast"}
        self._av = av

    def write(self, frame: np.ndarray) -> None:
        """Append one (height, width, 3) uint8 BGR frame."""
        if frame.shape != (self.size[1], self.size[0], 3):
            raise ValueError(f"frame: expected shape {(self.size[1], self.size[0], 3)}, got {frame.shape}")
        picture = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="bgr24")
        for packet in self._stream.encode(picture):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        try:
            self._container.close()
        finally:
            self._tmp.unlink(missing_ok=True)


def grid_shape(n: int) -> tuple[int, int]:
    """(rows, columns) of the tiles of ``n`` cameras: as square as possible, wider than tall."""
    cols = int(np.ceil(np.sqrt(n)))
    return int(np.ceil(n / cols)), cols


def tile_size(rig: Rig) -> tuple[int, int]:
    """(width, height) of one camera's tile: the reference camera's size, scaled to fit the grid, even."""
    ref = rig.reference_camera.intrinsics
    _, cols = grid_shape(len(rig.cameras))
    f = min(1.0, MAX_GRID_WIDTH / (cols * ref.width))
    return 2 * int(ref.width * f / 2), 2 * int(ref.height * f / 2)


def frame_size(rig: Rig) -> tuple[int, int]:
    """(width, height) of the video of a rig: the camera grid and the views panel."""
    rows, cols = grid_shape(len(rig.cameras))
    w, h = tile_size(rig)
    return cols * w + PANEL_WIDTH, rows * h


def camera_tile(depth: np.ndarray | None, camera: CameraSpec, persons: list[Person], size: tuple[int, int]):
    """(h, w, 3) uint8 BGR tile: one camera's depth with the skeletons, fitted into ``size`` (letterboxed)."""
    import cv2

    intr = camera.intrinsics
    img = depth_colormap(depth) if depth is not None else np.zeros((intr.height, intr.width, 3), np.uint8)
    draw_skeletons(img, persons, camera)
    f = min(size[0] / intr.width, size[1] / intr.height)
    small = cv2.resize(img, (max(1, int(intr.width * f)), max(1, int(intr.height * f))), interpolation=cv2.INTER_AREA)
    tile = np.zeros((size[1], size[0], 3), np.uint8)
    y, x = (size[1] - small.shape[0]) // 2, (size[0] - small.shape[1]) // 2
    tile[y:y + small.shape[0], x:x + small.shape[1]] = small
    label = camera.name + ("" if depth is not None else " (dropped)")
    cv2.putText(tile, label, (6, size[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
    return tile


def compose(depth_by_camera: dict[str, np.ndarray], rig: Rig, persons: list[Person], views: list,
            frame_index: int) -> np.ndarray:
    """One video frame: every camera of ``rig`` tiled with the skeletons, the frame number, the views panel.

    Parameters
    ----------
    depth_by_camera : dict of camera name to (h, w) float32, metres (dropped cameras absent)
    rig : Rig
    persons : list of Person, this frame's skeletons (ids drawn at their heads)
    views : list of ViewResult, this frame's virtual views
    frame_index : int

    Returns
    -------
    (height, width, 3) uint8 BGR, ``(width, height) == frame_size(rig)``
    """
    import cv2

    rows, cols = grid_shape(len(rig.cameras))
    tw, th = tile_size(rig)
    grid = np.zeros((rows * th, cols * tw, 3), np.uint8)
    for k, cam in enumerate(rig.cameras):
        r, c = divmod(k, cols)
        grid[r * th:(r + 1) * th, c * tw:(c + 1) * tw] = camera_tile(depth_by_camera.get(cam.name), cam, persons,
                                                                     (tw, th))
    ids = ", ".join(str(p.id) for p in persons) or "-"
    cv2.putText(grid, f"frame {frame_index}  ids {ids}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
    return np.concatenate([grid, views_panel(views, rows * th)], axis=1)
