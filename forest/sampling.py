"""Training pixels: a balanced sample per image, features streamed shard by shard.

The dataset on disk can be far larger than memory: :func:`collect` reads one
shard at a time (:meth:`depthskel.dataset.Dataset.iter_shards`), draws
``pixels_per_image`` foreground pixels of each image, computes their pool
features and keeps only those rows, written straight into a preallocated
Fortran-ordered float32 matrix (the layout scikit-learn's splitter reads
column by column, so it is not copied).

Part balance: a pixel of part ``p`` is drawn with weight ``count_p ** -a``
(``count_p`` = pixels of that part in the image), without replacement
(Efraimidis-Spirakis keys). ``a = 0`` is uniform over the body, where torso
and thighs dominate; ``a = 1`` gives each visible part the same share, so
hands, elbows, feet and the neck are not starved.

Held-out split: whole bodies (a synth body is shared by a few consecutive
images of a shard) go to the held-out set by a seeded hash, so held-out
accuracy is measured on bodies and poses the trees never saw.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depthskel.dataset import Dataset
from depthskel.errors import DataError, check_shape
from depthskel.parts import N_PARTS
from depthskel.progress import bar
from depthskel.rig import metres_from_units
from forest import features

PARALLEL_MIN_IMAGES = 256
"""Below this many images the shards are featurised in this process: starting
joblib worker processes costs more than it saves."""

VIEW_KEYS = ("distance_m", "camera_height_m", "pitch_deg")
"""Per-image view figures whose training medians go into the model metadata."""


def depth_metres(units: np.ndarray, depth_scale: float) -> np.ndarray:
    """Disk units to metres exactly as the runtime sees them: (h, w) float32."""
    return metres_from_units(units, depth_scale)


def foreground(labels: np.ndarray, depth_units: np.ndarray) -> np.ndarray:
    """(h, w) bool: pixels of a part 1..24 with a depth measurement."""
    return (labels >= 1) & (labels <= N_PARTS) & (depth_units > 0)


def sample_pixels(
    labels: np.ndarray, depth_units: np.ndarray, n: int, balance: float, rng: np.random.Generator
) -> np.ndarray:
    """Draw up to ``n`` foreground pixels of one image, balanced across parts.

    Parameters
    ----------
    labels : (h, w) uint8, part ids
    depth_units : (h, w) uint16 (or float), 0 = no measurement
    n : int
    balance : float in [0, 1]
        Weight exponent: a pixel of part p has weight count_p ** -balance.
    rng : numpy Generator

    Returns
    -------
    pixels : (k, 2) int64, (row, col), k = min(n, foreground pixels), row-major order
    """
    check_shape("depth_units", depth_units, labels.shape)
    fg = foreground(labels, depth_units)
    flat = np.flatnonzero(fg)
    if len(flat) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if len(flat) > n:
        lab = labels.reshape(-1)[flat]
        counts = np.bincount(lab, minlength=N_PARTS + 1).astype(np.float64)
        weight = counts[lab] ** -balance
        keys = np.log(rng.random(len(flat))) / weight  # Efraimidis-Spirakis: largest keys win
        flat = np.sort(flat[np.argpartition(keys, len(flat) - n)[len(flat) - n :]])
    return np.stack(np.unravel_index(flat, labels.shape), axis=1).astype(np.int64)


def body_keys(arrays: dict, shard: str) -> list[str]:
    """One key per image naming its body: ``<shard>/<body>`` (or the image index)."""
    keys = []
    for meta, index in zip(arrays["meta_json"], arrays["image_index"], strict=True):
        try:
            body = json.loads(str(meta)).get("body")
        except (json.JSONDecodeError, AttributeError):
            body = None
        keys.append(f"{shard}/{body}" if body is not None else f"image/{int(index)}")
    return keys


def held_out(key: str, fraction: float, seed: int) -> bool:
    """Deterministic held-out draw of one body key."""
    h = zlib.crc32(f"{seed}:{key}".encode()) / 2**32
    return h < fraction


@dataclass
class Samples:
    """Sampled training (and held-out) rows.

    Attributes
    ----------
    X : (n, F) float32, Fortran order, metres — pool features of training pixels
    y : (n,) uint8, part ids 1..24
    X_held, y_held : held-out rows, same layout (may be empty)
    images, images_held : int
    skipped : int, images outside the training yaw range
    views : dict of str -> (m,) float — per training image VIEW_KEYS and intrinsics
    """

    X: np.ndarray
    y: np.ndarray
    X_held: np.ndarray
    y_held: np.ndarray
    images: int = 0
    images_held: int = 0
    skipped: int = 0
    views: dict = field(default_factory=dict)

    def counts(self) -> dict[str, list[int]]:
        """Samples per part (index k = part k + 1), training and held out."""
        return {
            "train": np.bincount(self.y, minlength=N_PARTS + 1)[1:].tolist(),
            "heldout": np.bincount(self.y_held, minlength=N_PARTS + 1)[1:].tolist(),
        }


def open_datasets(folders: list[str | Path]) -> list[Dataset]:
    """Open dataset folders, checking they share one image size."""
    if not folders:
        raise DataError("no dataset given (use --data DIR)")
    sets = [Dataset(Path(f)) for f in folders]
    shapes = {tuple(d.image_shape) for d in sets}
    if len(shapes) > 1:
        raise DataError(
            "datasets have different image sizes: "
            + ", ".join(f"{d.folder} {d.image_shape[1]}x{d.image_shape[0]}" for d in sets)
            + "; one forest needs one image size"
        )
    return sets


def shard_samples(
    path: Path,
    depth_scale: float,
    image_shape: tuple[int, int],
    key_prefix: str,
    offsets: np.ndarray,
    per_image: int,
    balance: float,
    holdout_fraction: float,
    max_abs_yaw_deg: float,
    seed: int,
    rng_key: tuple[int, int],
) -> dict:
    """Sample and featurise the images of one shard (one joblib task).

    Returns a dict with ``X``/``y`` (training rows), ``X_held``/``y_held``,
    image counts and the training images' view figures.
    """
    from depthskel.dataset import read_shard

    arrays = read_shard(path, image_shape)
    rng = np.random.default_rng([seed, *rng_key])
    keys = body_keys(arrays, f"{key_prefix}:{path.name}")
    out = {"X": [], "y": [], "X_held": [], "y_held": [], "images": 0, "images_held": 0, "skipped": 0,
           "views": {k: [] for k in VIEW_KEYS + ("fx", "fy", "cx", "cy")}}
    for i in range(len(arrays["depth"])):
        if abs(float(arrays["yaw_deg"][i])) > max_abs_yaw_deg:
            out["skipped"] += 1
            continue
        units, labels = arrays["depth"][i], arrays["labels"][i]
        pix = sample_pixels(labels, units, per_image, balance, rng)
        if len(pix) == 0:
            continue
        feats = features.depth_features(depth_metres(units, depth_scale), pix, offsets)
        lab = labels[pix[:, 0], pix[:, 1]]
        if held_out(keys[i], holdout_fraction, seed):
            out["X_held"].append(feats)
            out["y_held"].append(lab)
            out["images_held"] += 1
            continue
        out["X"].append(feats)
        out["y"].append(lab)
        out["images"] += 1
        for key in VIEW_KEYS:
            out["views"][key].append(float(arrays[key][i]))
        for j, key in enumerate(("fx", "fy", "cx", "cy")):
            out["views"][key].append(float(arrays["intrinsics"][i, j]))
    return out


def collect(
    datasets: list[Dataset],
    offsets: np.ndarray,
    pixels_per_image: int,
    balance: float,
    holdout_fraction: float,
    max_samples: int,
    seed: int,
    max_abs_yaw_deg: float = 180.0,
    workers: int = -1,
    progress: bool = True,
) -> Samples:
    """Stream the datasets, sample pixels, compute their pool features.

    Shards are featurised in parallel joblib processes (``workers``; -1 =
    all cores) and their rows copied into the training matrix as they
    arrive, in shard order, so memory is the matrix plus a few shards.

    Parameters
    ----------
    datasets : list of Dataset
    offsets : (F, 4) float32, pixel-metres
    pixels_per_image, balance, holdout_fraction, max_samples, seed, max_abs_yaw_deg
        See :class:`forest.config.SamplingConfig`.
    workers : int

    Returns
    -------
    Samples
    """
    import joblib

    n_images = sum(d.n_images for d in datasets)
    per_image = max(1, min(pixels_per_image, max_samples // max(n_images, 1)))
    capacity = n_images * per_image
    X = np.empty((capacity, len(offsets)), dtype=np.float32, order="F")
    y = np.empty(capacity, dtype=np.uint8)
    held_X, held_y = [], []
    views: dict[str, list] = {k: [] for k in VIEW_KEYS + ("fx", "fy", "cx", "cy")}
    filled = images = images_held = skipped = 0
    tasks = [
        joblib.delayed(shard_samples)(
            path, ds.depth_scale, ds.image_shape, str(ds_index), offsets, per_image, balance,
            holdout_fraction, max_abs_yaw_deg, seed, (ds_index, k),
        )
        for ds_index, ds in enumerate(datasets)
        for k, path in enumerate(ds.shards)
    ]
    counts = [e["images"] for ds in datasets for e in ds.manifest["shards"] if (ds.folder / e["name"]).is_file()]
    with bar(n_images, "sampling pixels", unit="img", disable=not progress) as pbar:
        if len(tasks) > 1 and n_images >= PARALLEL_MIN_IMAGES and workers != 1:
            results = joblib.Parallel(n_jobs=workers, return_as="generator")(tasks)
        else:
            results = (t[0](*t[1], **t[2]) for t in tasks)
        for count, part in zip(counts, results, strict=True):
            pbar.update(count)
            for feats, lab in zip(part["X"], part["y"], strict=True):
                k = len(lab)
                X[filled : filled + k] = feats
                y[filled : filled + k] = lab
                filled += k
            held_X += part["X_held"]
            held_y += part["y_held"]
            images += part["images"]
            images_held += part["images_held"]
            skipped += part["skipped"]
            for key, values in part["views"].items():
                views[key] += values
    if filled == 0:
        raise DataError(
            "no training pixels: the dataset(s) "
            + ", ".join(str(d.folder) for d in datasets)
            + " hold no foreground (labels 1..24 with depth > 0) outside the held-out bodies"
            + (f" within |yaw| <= {max_abs_yaw_deg} deg" if max_abs_yaw_deg < 180 else "")
        )
    # A leading-rows view of a Fortran array keeps its column layout: no copy.
    X_held = np.concatenate(held_X) if held_X else np.zeros((0, len(offsets)), np.float32)
    y_held = np.concatenate(held_y) if held_y else np.zeros(0, np.uint8)
    return Samples(
        X=X[:filled],
        y=y[:filled],
        X_held=X_held,
        y_held=y_held,
        images=images,
        images_held=images_held,
        skipped=skipped,
        views={k: np.asarray(v) for k, v in views.items()},
    )
