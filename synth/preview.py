"""``synth preview``: a contact sheet of a dataset's first images.

Each tile shows the depth image as a colour map over a fixed range (so tiles
compare), the part labels in the fixed palette of :mod:`depthskel.parts`,
and the view metadata (yaw, pitch, distance, camera height, pose kind). A
legend strip names the 24 part colours.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from depthskel.dataset import Dataset
from depthskel.errors import DataError, check_shape
from depthskel.io import atomic_write_bytes
from depthskel.parts import N_PARTS, PALETTE, PART_NAMES, colorize

DEPTH_RANGE_M = (0.5, 6.0)
"""metres: depth mapped onto the colour map (near = red, far = blue)."""

PANEL_HEIGHT = 200
"""pixels: height of each depth or label panel on the sheet."""

TEXT_HEIGHT = 34
"""pixels: height of the metadata text band under each tile."""

COLUMNS = 4
"""Tiles per row of the sheet."""

GAP = 6
"""pixels: space between tiles."""

FONT = cv2.FONT_HERSHEY_SIMPLEX
TEXT_COLOUR = (235, 235, 235)
SHEET_BACKGROUND = (40, 40, 40)


def depth_colormap(depth_m: np.ndarray, lo: float = DEPTH_RANGE_M[0], hi: float = DEPTH_RANGE_M[1]) -> np.ndarray:
    """Colour a depth image over a fixed range; no measurement is black.

    Parameters
    ----------
    depth_m : (h, w) float, metres, 0 = no measurement
    lo, hi : float, metres

    Returns
    -------
    rgb : (h, w, 3) uint8
    """
    check_shape("depth_m", depth_m, (None, None))
    t = np.clip((hi - depth_m) / (hi - lo), 0.0, 1.0)
    bgr = cv2.applyColorMap((t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    rgb = bgr[:, :, ::-1].copy()
    rgb[depth_m <= 0] = 0
    return rgb


def _panel(rgb: np.ndarray) -> np.ndarray:
    h, w = rgb.shape[:2]
    width = int(round(w * PANEL_HEIGHT / h))
    return cv2.resize(rgb, (width, PANEL_HEIGHT), interpolation=cv2.INTER_NEAREST)


def _text(img: np.ndarray, text: str, x: int, y: int, scale: float = 0.42) -> None:
    cv2.putText(img, text, (x, y), FONT, scale, TEXT_COLOUR, 1, cv2.LINE_AA)


def tile(depth_m: np.ndarray, labels: np.ndarray, caption: list[str]) -> np.ndarray:
    """One tile: depth panel, label panel and caption lines under them.

    Parameters
    ----------
    depth_m : (h, w) float, metres
    labels : (h, w) uint8
    caption : list of str
        Up to two lines.

    Returns
    -------
    (PANEL_HEIGHT + TEXT_HEIGHT, w', 3) uint8 RGB
    """
    check_shape("labels", labels, np.shape(depth_m))
    panels = np.hstack([_panel(depth_colormap(depth_m)), _panel(colorize(labels))])
    out = np.zeros((PANEL_HEIGHT + TEXT_HEIGHT, panels.shape[1], 3), dtype=np.uint8)
    out[:PANEL_HEIGHT] = panels
    for k, line in enumerate(caption[:2]):
        _text(out, line, 4, PANEL_HEIGHT + 14 + 15 * k)
    return out


def legend(width: int) -> np.ndarray:
    """Strip of the 24 part colours with their ids and names, (h, width, 3) uint8 RGB."""
    per_row = max(1, min(N_PARTS, width // 170))
    rows = int(np.ceil(N_PARTS / per_row))
    cell_w, cell_h = width // per_row, 22
    out = np.full((rows * cell_h + 8, width, 3), SHEET_BACKGROUND, dtype=np.uint8)
    for part in range(1, N_PARTS + 1):
        r, c = divmod(part - 1, per_row)
        x, y = c * cell_w + 4, r * cell_h + 4
        cv2.rectangle(out, (x, y), (x + 16, y + 16), tuple(int(v) for v in PALETTE[part]), thickness=-1)
        _text(out, f"{part} {PART_NAMES[part]}", x + 22, y + 13, 0.45)
    return out


def _caption(arrays: dict, i: int) -> list[str]:
    try:
        meta = json.loads(str(arrays["meta_json"][i]))
    except (json.JSONDecodeError, KeyError):
        meta = {}
    kind = meta.get("pose_kind", "?")
    source = meta.get("pose_source", "")
    if source.startswith("bvh:"):
        kind = f"{kind} (bvh)"
    return [
        f"#{int(arrays['image_index'][i])} yaw {arrays['yaw_deg'][i]:+.0f} pitch {arrays['pitch_deg'][i]:+.0f}",
        f"d {arrays['distance_m'][i]:.1f} m h {arrays['camera_height_m'][i]:.1f} m {kind}",
    ]


def contact_sheet(dataset, n: int = 24) -> np.ndarray:
    """Contact sheet of the first ``n`` images of a dataset.

    Parameters
    ----------
    dataset : path or depthskel.dataset.Dataset
    n : int

    Returns
    -------
    sheet : (H, W, 3) uint8 RGB
    """
    if n < 1:
        raise ValueError(f"n: expected an integer >= 1, got {n}")
    ds = dataset if isinstance(dataset, Dataset) else Dataset(Path(dataset))
    tiles = []
    for _, arrays in ds.iter_shards():
        for i in range(arrays["depth"].shape[0]):
            depth_m = arrays["depth"][i].astype(np.float32) * ds.depth_scale
            tiles.append(tile(depth_m, arrays["labels"][i], _caption(arrays, i)))
            if len(tiles) == n:
                break
        if len(tiles) == n:
            break
    th, tw = tiles[0].shape[:2]
    cols = min(COLUMNS, len(tiles))
    rows = int(np.ceil(len(tiles) / cols))
    width = cols * tw + (cols + 1) * GAP
    grid = np.full((rows * th + (rows + 1) * GAP, width, 3), SHEET_BACKGROUND, dtype=np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        y, x = GAP + r * (th + GAP), GAP + c * (tw + GAP)
        grid[y : y + th, x : x + tw] = t
    return np.vstack([grid, legend(width)])


def main(dataset, out, n: int = 24) -> Path:
    """Write the contact sheet of a dataset as a PNG (atomically); return its path."""
    sheet = contact_sheet(dataset, n)
    ok, buf = cv2.imencode(".png", sheet[:, :, ::-1])
    if not ok:
        raise DataError(f"{out}: PNG encoding failed")
    out = Path(out)
    try:
        return atomic_write_bytes(out, buf.tobytes())
    except OSError as exc:
        raise DataError(f"{out}: cannot write the preview ({exc.strerror or exc})") from None


def demo(out, images: int = 24, seed: int = 0, workers: int = 1) -> tuple[Path, Path]:
    """``synth demo``: a small default dataset in OUT/data and its sheet in OUT/preview.png."""
    from synth import generate

    out = Path(out)
    data = generate.main(None, out / "data", images=images, seed=seed, workers=workers, overwrite=True)
    sheet = main(data, out / "preview.png", n=min(images, 24))
    return data, sheet
