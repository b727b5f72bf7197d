"""Labelled depth-image datasets: the contract between ``synth`` and ``forest``.

A dataset is a folder::

    manifest.json          format, config, seed, counts, label table, shards
    config.toml            the resolved generator config
    shard-00000.npz        SHARD_ARRAYS below, one leading axis of images
    shard-00001.npz
    ...

Every shard holds ``n`` images of the same size. Depth is uint16 in units of
``manifest["depth_scale"]`` (0.001: millimetres), 0 where nothing was measured
or no person is (backgrounds are empty in training data); labels are uint8
part ids (0 background, 1..24 parts, 255 ignore).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel import validate
from depthskel.errors import DataError

FORMAT = "depthskel-dataset/1"
MANIFEST = "manifest.json"

SHARD_ARRAYS: dict[str, str] = {
    "depth": "(n, h, w) uint16, depth / depth_scale, 0 = no measurement",
    "labels": "(n, h, w) uint8, part ids of PART_NAMES, 0 = background",
    "intrinsics": "(n, 4) float64, fx fy cx cy in pixels",
    "world_from_camera": "(n, 4, 4) float64, camera pose in the world frame",
    "joints_world": "(n, 15, 3) float32, metres, ground-truth joint centres, world frame",
    "yaw_deg": "(n,) float32, person's yaw relative to the camera, 0 = facing it, (-180, 180]",
    "pitch_deg": "(n,) float32, camera pitch below horizontal, degrees (positive looks down)",
    "distance_m": "(n,) float32, horizontal distance camera to person, metres",
    "camera_height_m": "(n,) float32, camera height above the floor, metres",
    "image_index": "(n,) int64, index of the image in the dataset (seed derivation)",
    "meta_json": "(n,) str, per-image JSON: body shape, pose kind, noise model",
}
"""Arrays of every shard and what they hold."""


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def manifest(image_shape, depth_scale: float, seed: int, images: int, shards: list[dict], config: dict,
             **extra) -> dict:
    """The contents of ``manifest.json``: the keys every dataset carries, then ``extra``.

    Parameters
    ----------
    image_shape : (h, w) int
    depth_scale : float, metres per depth unit
    seed : int
        Root seed of the generator.
    images : int
        Images the dataset is meant to hold (it is complete when its shards hold them all).
    shards : list of dict
        One ``{"name", "images", "sha256", ...}`` entry per finished shard.
    config : dict
        The resolved generator configuration.
    """
    from depthskel import __version__
    from depthskel.parts import PART_NAMES

    shards = sorted(shards, key=lambda e: e["name"])
    return {
        "format": FORMAT,
        "image_shape": [int(v) for v in image_shape],
        "depth_scale": float(depth_scale),
        "seed": int(seed),
        "images": int(images),
        "shards": shards,
        "complete": sum(e["images"] for e in shards) == images,
        "config": config,
        "software_version": __version__,
        "label_table": list(PART_NAMES),
        "arrays": dict(SHARD_ARRAYS),
        **extra,
    }


def validate_shard(arrays: dict, where: str) -> int:
    """Check a shard's arrays against :data:`SHARD_ARRAYS`; return its image count."""
    missing = [k for k in SHARD_ARRAYS if k not in arrays]
    if missing:
        raise DataError(f"{where}: shard lacks array(s) {', '.join(missing)}")
    depth, labels = arrays["depth"], arrays["labels"]
    if depth.ndim != 3 or depth.dtype != np.uint16:
        raise DataError(f"{where}: 'depth' expected (n, h, w) uint16, got {depth.shape} {depth.dtype}")
    if labels.shape != depth.shape or labels.dtype != np.uint8:
        raise DataError(
            f"{where}: 'labels' expected {depth.shape} uint8 like 'depth', got {labels.shape} {labels.dtype}"
        )
    n = depth.shape[0]
    for key in SHARD_ARRAYS:
        if arrays[key].shape[0] != n:
            raise DataError(f"{where}: '{key}' has {arrays[key].shape[0]} rows; expected {n} like 'depth'")
    return n


def read_shard(path: str | os.PathLike, image_shape: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """Load every array of one shard into memory; with ``image_shape`` (h, w), check its images' size."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise DataError(f"{path}: not a readable shard ({exc})") from None
    validate_shard(arrays, str(path))
    if image_shape is not None and arrays["depth"].shape[1:] != tuple(image_shape):
        raise DataError(
            f"{path}: images are {arrays['depth'].shape[2]}x{arrays['depth'].shape[1]}, "
            f"the manifest says {image_shape[1]}x{image_shape[0]}; a dataset's shards must share one image size"
        )
    return arrays


@dataclass
class Dataset:
    """A dataset folder opened for reading.

    Parameters
    ----------
    folder : path

    Attributes
    ----------
    manifest : dict
    shards : list of Path
        Finished shards, in order.
    image_shape : (h, w)
    depth_scale : float, metres per unit
    """

    folder: Path

    def __post_init__(self):
        self.folder = Path(self.folder)
        path = self.folder / MANIFEST
        if not path.is_file():
            raise DataError(f"{self.folder}: not a dataset (no {MANIFEST}; make one with 'synth generate')")
        where = validate.JsonSource(str(path), text := validate.read_text(path, MANIFEST))
        self.manifest = validate.table(validate.parse_json(text, str(path)), where, "a manifest object")
        fmt = self.manifest.get("format")
        if fmt != FORMAT:
            raise DataError(f"{path}: key 'format' is {fmt!r}; expected '{FORMAT}'")
        entries = validate.items(self.manifest, "shards", where, default=[], what="a list of shard entries")
        shards = where.child("shards")
        for k, e in enumerate(entries):
            validate.table(e, shards.child(k), "a shard entry object")
            validate.check_name(validate.string(e, "name", shards.child(k)), shards.child(k))
            validate.integer(e, "images", shards.child(k), ge=0)
        present = [e for e in entries if (self.folder / e["name"]).is_file()]
        self.shards = [self.folder / e["name"] for e in present]
        if not self.shards:
            raise DataError(f"{self.folder}: dataset is empty (no finished shards)")
        shape = validate.items(self.manifest, "image_shape", where, length=2, what="[height, width] in pixels")
        self.image_shape = tuple(validate.check_integer(v, where, f"image_shape[{k}]", ge=1)
                                 for k, v in enumerate(shape))
        self.depth_scale = validate.number(self.manifest, "depth_scale", where, default=0.001, gt=0.0)
        self.n_images = int(sum(e["images"] for e in present))

    def iter_shards(self) -> Iterator[tuple[Path, dict[str, np.ndarray]]]:
        """Yield (path, arrays) shard by shard; memory stays one shard."""
        for path in self.shards:
            yield path, read_shard(path, self.image_shape)

    def fingerprint(self) -> str:
        """sha256 over the names and sha256 of the dataset's shards.

        It names the data, not the manifest file, so it stays the same when
        a resumed generator rewrites the manifest's timestamps.
        """
        shards = [(e["name"], e.get("sha256")) for e in self.manifest.get("shards", [])]
        return hashlib.sha256(json.dumps(shards).encode()).hexdigest()
