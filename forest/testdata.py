"""Hand-made labelled depth datasets for tests and benchmarks (no renderer needed).

:func:`toy_image` draws a simple "person" (head disc, a torso cylinder split
left/right, two legs) at a given distance on an empty background;
:func:`write_dataset` writes images as shards + manifest exactly as
:mod:`depthskel.dataset` specifies, so ``forest`` reads them like synth's.

Left and right are decidable from depth alone: the torso is a cylinder
turned by ``TORSO_TURN_DEG`` about the vertical axis (its left side is
nearer the camera) and only the left leg is bent towards the camera.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from depthskel.camera import Intrinsics
from depthskel.dataset import MANIFEST, SHARD_ARRAYS, file_sha256, shard_name
from depthskel.dataset import manifest as dataset_manifest
from depthskel.io import atomic_savez, atomic_write_json
from depthskel.joints import N_JOINTS
from depthskel.parts import PART_IDS

TINY = Intrinsics(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5)
"""Kinect v1 at a quarter of the resolution: fast test images."""

TORSO_TURN_DEG = 25.0
"""Turn of the toy torso: its left side (image right) is nearer than its right."""


def toy_image(
    intr: Intrinsics, distance: float, centre_col: float, rng: np.random.Generator, hole_fraction: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """One toy person seen from the front.

    Parameters
    ----------
    intr : Intrinsics
    distance : float, metres, depth of the torso axis
    centre_col : float, pixels, image column of the body axis
    rng : numpy Generator (size jitter and missing-depth pixels)
    hole_fraction : float, fraction of body pixels with no depth

    Returns
    -------
    depth : (h, w) float32, metres, 0 = background / no measurement
    labels : (h, w) uint8, part ids
    """
    h, w = intr.height, intr.width
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    scale = intr.fy / distance  # pixels per metre at the body
    x = (cols - centre_col) / scale  # metres, camera right (= the person's left when facing us)
    y = (rows - intr.cy) / scale  # metres, down
    size = 1.0 + 0.05 * rng.standard_normal()
    depth = np.zeros((h, w))
    labels = np.zeros((h, w), dtype=np.uint8)
    turn = np.deg2rad(TORSO_TURN_DEG)
    # torso: cylinder radius 0.17 m, from y = -0.45 to 0.15, turned: depth falls with x
    r = 0.17 * size
    torso = (np.abs(x) < r) & (y > -0.45 * size) & (y < 0.15 * size)
    bulge = np.sqrt(np.clip(r**2 - x**2, 0, None))
    depth[torso] = (distance - bulge - np.tan(turn) * x)[torso]
    labels[torso & (x < 0)] = PART_IDS["chest_right"]
    labels[torso & (x >= 0)] = PART_IDS["chest_left"]
    # head: disc of radius 0.11 m above the torso
    head = (x**2 + (y + 0.58 * size) ** 2) < (0.11 * size) ** 2
    depth[head] = (distance - np.sqrt(np.clip((0.11 * size) ** 2 - x**2 - (y + 0.58 * size) ** 2, 0, None)))[head]
    labels[head] = PART_IDS["head"]
    # legs: 0.07 m wide bars, the left one (x > 0) nearer by 0.15 m
    for side, cx, dz in (("right", -0.09, 0.0), ("left", 0.09, -0.15)):
        leg = (np.abs(x - cx * size) < 0.07 * size) & (y >= 0.15 * size) & (y < 0.95 * size)
        depth[leg] = distance + dz + 0.02 * np.cos((x[leg] - cx) * 20)
        labels[leg] = PART_IDS[f"thigh_{side}"]
    holes = (labels > 0) & (rng.random((h, w)) < hole_fraction)
    depth[holes] = 0.0
    labels[holes] = 0
    return depth.astype(np.float32), labels


def toy_arrays(intr: Intrinsics, n: int, seed: int, start: int = 0) -> dict[str, np.ndarray]:
    """``n`` toy images as the arrays of one shard (:data:`depthskel.dataset.SHARD_ARRAYS`)."""
    rng = np.random.default_rng(seed)
    h, w = intr.height, intr.width
    depth_u = np.zeros((n, h, w), dtype=np.uint16)
    labels = np.zeros((n, h, w), dtype=np.uint8)
    distance = rng.uniform(1.5, 4.0, n).astype(np.float32)
    for i in range(n):
        col = rng.uniform(0.1 * w, 0.9 * w)  # some bodies are cut by the image border
        d, lab = toy_image(intr, float(distance[i]), col, rng)
        depth_u[i] = np.round(d / intr.depth_scale).astype(np.uint16)
        labels[i] = lab
    meta = [json.dumps({"body": int(start + i), "pose_kind": "toy", "noise": "none"}) for i in range(n)]
    return {
        "depth": depth_u,
        "labels": labels,
        "intrinsics": np.tile(np.array([intr.fx, intr.fy, intr.cx, intr.cy]), (n, 1)),
        "world_from_camera": np.tile(np.eye(4), (n, 1, 1)),
        "joints_world": np.zeros((n, N_JOINTS, 3), dtype=np.float32),
        "yaw_deg": rng.uniform(-40, 40, n).astype(np.float32),
        "pitch_deg": np.full(n, 10.0, dtype=np.float32),
        "distance_m": distance,
        "camera_height_m": np.full(n, 1.2, dtype=np.float32),
        "image_index": np.arange(start, start + n, dtype=np.int64),
        "meta_json": np.array(meta, dtype=str),
    }


def write_dataset(folder: str | Path, shards: list[dict[str, np.ndarray]], depth_scale: float = 0.001,
                  seed: int = 0) -> Path:
    """Write shards (dicts of SHARD_ARRAYS) and the manifest of a dataset folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for k, arrays in enumerate(shards):
        missing = [key for key in SHARD_ARRAYS if key not in arrays]
        if missing:
            raise ValueError(f"shard {k}: missing arrays {missing}")
        path = atomic_savez(folder / shard_name(k), **arrays)
        entries.append({"name": path.name, "images": int(len(arrays["depth"])), "sha256": file_sha256(path),
                        "bytes": path.stat().st_size})
    shape = shards[0]["depth"].shape[1:] if shards else (0, 0)
    manifest = dataset_manifest(shape, depth_scale, seed, sum(e["images"] for e in entries), entries,
                                {"generator": "forest.testdata"})
    atomic_write_json(folder / MANIFEST, manifest)
    return folder


def toy_dataset(folder: str | Path, images: int, seed: int, shard_size: int = 8,
                intr: Intrinsics = TINY, mirror: bool = False) -> Path:
    """Write a toy dataset of ``images`` images; ``mirror`` swaps left/right labels."""
    from depthskel.parts import MIRROR

    shards = []
    for k, start in enumerate(range(0, images, shard_size)):
        arrays = toy_arrays(intr, min(shard_size, images - start), seed * 1000 + k, start)
        if mirror:
            arrays["labels"] = MIRROR[arrays["labels"]]
        shards.append(arrays)
    return write_dataset(folder, shards, intr.depth_scale, seed)


TOY_VIEW = {"distance_m": 2.5, "camera_height_m": 1.2, "pitch_deg": 10.0,
            "intrinsics": {"fx": TINY.fx, "fy": TINY.fy, "cx": TINY.cx, "cy": TINY.cy, "width": TINY.width,
                           "height": TINY.height}}
"""The training view stored in :func:`toy_forest`'s models."""


def toy_forest(images: int, n_trees: int, max_depth: int, seed: int = 4):
    """A tiny forest fitted on :func:`toy_image` views, and its ONNX model (``training_view``: :data:`TOY_VIEW`).

    Parameters
    ----------
    images : int, toy images drawn (distance 1.5-4 m, any turn)
    n_trees, max_depth : int, of the ``PartForest``
    seed : int, of the images and the feature offsets

    Returns
    -------
    forest : forest.model.PartForest (fitted); model : onnx.ModelProto
    """
    from forest import features, model, onnx_export

    rng = np.random.default_rng(seed)
    off = features.draw_offsets(40, 129.0, 0.25, rng)
    X, y = [], []
    for _ in range(images):
        d, lab = toy_image(TINY, rng.uniform(1.5, 4.0), rng.uniform(10, 150), rng)
        pix = np.argwhere(lab > 0)
        X.append(features.depth_features(d, pix, off))
        y.append(lab[pix[:, 0], pix[:, 1]])
    f = model.PartForest(offsets=off, n_trees=n_trees, max_depth=max_depth, max_features=10, min_samples_leaf=2,
                         random_state=0).fit(np.concatenate(X), np.concatenate(y))
    return f, onnx_export.build_model(f.tables_, off, {"training_view": json.dumps(TOY_VIEW)})
