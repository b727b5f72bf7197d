"""The ``--video`` output: reference camera depth with skeletons, beside the virtual views."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from depthskel.camera import invert_rigid, project, transform_points
from depthskel.errors import DataError
from depthskel.joints import BONES
from depthskel.parts import colorize
from depthskel.rig import CameraSpec
from depthskel.skeletons import Person

MAX_DISPLAY_DEPTH = 6.0
"""metres: depth mapped to the end of the colour map."""
PANEL_WIDTH = 240
"""pixels: width of the panel of virtual views (per person at most)."""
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
    """MP4 (mp4v) written under a temporary name and renamed on close."""

    def __init__(self, path: str | os.PathLike, fps: float, size: tuple[int, int]):
        import cv2

        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
        if not self._writer.isOpened():
            raise DataError(f"{self.path}: cannot open an mp4v video writer")
        self.size = size

    def write(self, frame: np.ndarray) -> None:
        self._writer.write(np.ascontiguousarray(frame))

    def close(self) -> None:
        self._writer.release()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        self._writer.release()
        self._tmp.unlink(missing_ok=True)


def compose(depth: np.ndarray | None, camera: CameraSpec, persons: list[Person], views: list) -> np.ndarray:
    """One video frame: coloured depth with skeletons, then the views panel on the right."""
    h, w = camera.intrinsics.height, camera.intrinsics.width
    img = depth_colormap(depth) if depth is not None else np.zeros((h, w, 3), np.uint8)
    draw_skeletons(img, persons, camera)
    return np.concatenate([img, views_panel(views, h)], axis=1)
