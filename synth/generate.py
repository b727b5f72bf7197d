"""``synth generate``: labelled synthetic depth datasets in shards.

The dataset layout is :mod:`depthskel.dataset`'s. Work is split into shards
of ``output.shard_size`` images; one joblib task renders one shard. Every
random choice is drawn from a generator seeded by
``SeedSequence(seed, spawn_key=(stream, shard, body, ...))``, so a shard's
bytes depend only on (config, seed, shard index): the same with 1 or 2
workers, with any backend, and after a resume.

Resuming: a shard is finished when its file exists under its final name and
its size and sha256 match the manifest entry; everything else is (re)made.
Shards and the manifest are written through a temporary name and a rename,
and the manifest is rewritten after every finished shard, so an interrupted
run leaves only complete files behind.

Inside a shard, a few bodies are built (``sample_shape``) and each is posed
several times (``sample_pose`` and, with ``--bvh``, random frames of BVH
motions) and seen from ``views_per_pose`` sampled viewpoints, which spreads
the ~1 s cost of building a body over ``images_per_body`` images.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from depthskel import config as cfglib
from depthskel.camera import Intrinsics
from depthskel.config import option
from depthskel.dataset import FORMAT, MANIFEST, SHARD_ARRAYS, file_sha256, shard_name
from depthskel.dataset import manifest as dataset_manifest
from depthskel.errors import ConfigError, DataError, bad_value
from depthskel.io import atomic_write_bytes, atomic_write_json, check_writable_dir, npz_bytes
from depthskel.joints import N_JOINTS
from depthskel.progress import bar, stopwatch, summary
from depthskel.seeds import TRAINING_SEED_LIMIT
from synth.noise import NoiseConfig, apply_noise
from synth.views import ViewsConfig, sample_view

BACKENDS = ("loky", "threading", "dask")
"""joblib backends ``synth generate`` can run on."""

STREAM_BODY, STREAM_POSE, STREAM_VIEW, STREAM_NOISE = 0, 1, 2, 3
"""First element of the spawn key of each independent random stream."""

MIN_PERSON_PIXELS = 50
"""A view whose image holds fewer person pixels than this is resampled."""

VIEW_ATTEMPTS = 4
"""How many viewpoints are tried before an almost empty image is kept."""

MAX_DEPTH_UNITS = np.iinfo(np.uint16).max



# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------


@dataclass
class CameraConfig:
    """Intrinsics of the rendered depth camera (OpenCV pinhole)."""

    width: int = option(640, "image width, pixels", lo=16, hi=4096)
    height: int = option(480, "image height, pixels", lo=16, hi=4096)
    fx: float = option(525.0, "focal length along x, pixels", lo=10.0, hi=10000.0)
    fy: float = option(525.0, "focal length along y, pixels", lo=10.0, hi=10000.0)
    cx: float = option(319.5, "principal point column, pixels (pixel centres at integers)", lo=-10000.0, hi=10000.0)
    cy: float = option(239.5, "principal point row, pixels", lo=-10000.0, hi=10000.0)
    depth_scale: float = option(0.001, "metres per stored depth unit", lo=1e-5, hi=0.1)
    znear_m: float = option(0.05, "near clipping distance of the renderer, metres", lo=0.001, hi=5.0)
    zfar_m: float = option(30.0, "far clipping distance of the renderer, metres", lo=1.0, hi=1000.0)

    def intrinsics(self) -> Intrinsics:
        return Intrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.depth_scale)


@dataclass
class BodiesConfig:
    """How many images each procedural body is used for."""

    images_per_body: int = option(
        16, "images rendered from one built body (building costs ~0.3-1 s, posing a few ms)", lo=1, hi=100000
    )
    views_per_pose: int = option(1, "viewpoints rendered of each pose of a body", lo=1, hi=100)


@dataclass
class PosesConfig:
    """Where poses come from."""

    kinds: list[str] = option([], "pose kinds to sample (synth.pose.POSE_KINDS); empty = the sampler's default mix")
    kind_weights: list[float] = option([], "relative weight of each entry of kinds; empty = equal", lo=0.0)
    bvh_fraction: float = option(0.5, "share of poses taken from BVH motion frames when --bvh is given", lo=0.0, hi=1.0)
    pose_set: str = option("synth/data/cmu_poses.npz",
                           "pose-set .npz of motion-capture poses (synth derive-poses; relative to the working "
                           "directory); empty = none")
    pose_set_fraction: float = option(0.5, "share of the poses not taken from --bvh motions that come from "
                                      "pose_set (the rest: the sampler)",
                                      lo=0.0, hi=1.0)


SHAPE_FAMILIES = ("all", "train", "leftout")
"""Which bodies synth draws: every shape, all but the left-out family, or only the left-out family."""


@dataclass
class ShapesConfig:
    """Which body shapes are drawn: a left-out family kept away from training to measure generalization."""

    family: str = option("train", "all shapes, 'train' = the left-out family excluded, 'leftout' = only that family",
                         choices=SHAPE_FAMILIES)
    leftout_garments: list[str] = option([], "lower garments (synth.shape.LOWER_GARMENTS) that make a body "
                                         "left-out (none: dresses are trained on, FOREST.md)")
    leftout_min_stature_m: float = option(1.85, "bodies at least this tall are left-out, metres (0 = no stature "
                                          "band)", lo=0.0, hi=3.0)


@dataclass
class OutputConfig:
    """Shard layout."""

    shard_size: int = option(
        128, "images per shard (bounds a worker's memory: ~0.9 MB per 640x480 image)", lo=1, hi=100000
    )
    compress_level: int = option(1, "zlib level of the shard files, 0 = stored, 9 = smallest", lo=0, hi=9)


@dataclass
class SynthConfig:
    """Configuration of ``synth generate``."""

    camera: CameraConfig = option(CameraConfig(), "depth camera")
    views: ViewsConfig = option(ViewsConfig(), "camera viewpoints")
    noise: NoiseConfig = option(NoiseConfig(), "sensor noise")
    bodies: BodiesConfig = option(BodiesConfig(), "body reuse")
    poses: PosesConfig = option(PosesConfig(), "pose sources")
    shapes: ShapesConfig = option(ShapesConfig(), "body shape family")
    output: OutputConfig = option(OutputConfig(), "shards")

    def validate(self, where: str) -> None:
        if self.poses.kind_weights and len(self.poses.kind_weights) != len(self.poses.kinds):
            raise ConfigError(
                bad_value(
                    where,
                    "poses.kind_weights",
                    self.poses.kind_weights,
                    f"{len(self.poses.kinds)} weights, one per entry of poses.kinds",
                )
            )
        if self.poses.kind_weights and sum(self.poses.kind_weights) <= 0:
            raise ConfigError(
                bad_value(where, "poses.kind_weights", self.poses.kind_weights, "weights with a positive sum")
            )
        from synth.pose import POSE_KINDS

        unknown = [k for k in self.poses.kinds if k not in POSE_KINDS]
        if unknown:
            raise ConfigError(
                bad_value(where, "poses.kinds", self.poses.kinds, "pose kinds among " + ", ".join(POSE_KINDS))
            )
        from synth.shape import LOWER_GARMENTS

        bad_garments = [g for g in self.shapes.leftout_garments if g not in LOWER_GARMENTS]
        if bad_garments:
            raise ConfigError(bad_value(where, "shapes.leftout_garments", self.shapes.leftout_garments,
                                        "garments among " + ", ".join(LOWER_GARMENTS)))
        if self.shapes.family != "all" and not (self.shapes.leftout_garments or self.shapes.leftout_min_stature_m):
            raise ConfigError(bad_value(where, "shapes.family", self.shapes.family,
                                        "'all' unless shapes.leftout_garments or shapes.leftout_min_stature_m "
                                        "defines the left-out family"))
        if self.poses.pose_set:
            from synth.poseset import load_pose_set

            try:
                load_pose_set(self.poses.pose_set)
            except DataError as exc:
                raise ConfigError(bad_value(where, "poses.pose_set", self.poses.pose_set,
                                            f"a readable pose set ({exc})")) from None
        if self.camera.znear_m >= self.camera.zfar_m:
            raise ConfigError(
                bad_value(
                    where, "camera.znear_m", self.camera.znear_m, f"less than camera.zfar_m ({self.camera.zfar_m})"
                )
            )


def resolve_config(config) -> SynthConfig:
    """A SynthConfig from an instance, a TOML path, a dict or None (defaults)."""
    if isinstance(config, SynthConfig):
        return config
    if config is None or isinstance(config, (str, os.PathLike)):
        return cfglib.load(SynthConfig, config)
    if isinstance(config, dict):
        return cfglib.from_dict(SynthConfig, config)
    raise ConfigError(f"config: expected a SynthConfig, a TOML path or a dict, got {type(config).__name__}")


# ---------------------------------------------------------------------------
# Seeds and deterministic shard bytes
# ---------------------------------------------------------------------------


def stream_rng(seed: int, *key: int) -> np.random.Generator:
    """Generator of one random stream, keyed by (stream, indices...)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=tuple(int(k) for k in key)))


# ---------------------------------------------------------------------------
# Per-process state of workers
# ---------------------------------------------------------------------------

_LOCAL = threading.local()


def _renderer_for(camera: CameraConfig):
    """This thread's DepthRenderer for ``camera``, created once and reused."""
    key = dataclasses.astuple(camera)
    cached = getattr(_LOCAL, "renderer", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    if cached is not None:
        cached[1].close()
    from synth.render import DepthRenderer

    renderer = DepthRenderer(camera.intrinsics(), znear=camera.znear_m, zfar=camera.zfar_m)
    _LOCAL.renderer = (key, renderer)
    return renderer


def _motions_for(bvh_dir: str | None):
    if bvh_dir is None:
        return []
    cached = getattr(_LOCAL, "motions", None)
    if cached is not None and cached[0] == bvh_dir:
        return cached[1]
    from synth.bvh import load_bvh_dir

    motions = load_bvh_dir(bvh_dir)
    _LOCAL.motions = (bvh_dir, motions)
    return motions


# ---------------------------------------------------------------------------
# Rendering one shard
# ---------------------------------------------------------------------------


SHAPE_TRIES = 1000
"""Shape draws before giving up on finding one in the requested family (the left-out
family of the default config is ~10 % of the shapes, so 1000 draws never all miss)."""

POSE_SET_TRIES = 8
"""Pose-set draws before falling back to the sampler when arms land in the trunk."""


def in_leftout_family(shape, shapes: ShapesConfig) -> bool:
    """Whether a body shape belongs to the left-out family of ``shapes``."""
    return shape.lower_garment in shapes.leftout_garments or (
        shapes.leftout_min_stature_m > 0 and shape.stature_m >= shapes.leftout_min_stature_m)


def _sample_shape(cfg: SynthConfig, rng: np.random.Generator):
    """A body shape of the configured family (rejection sampling of ``sample_shape``)."""
    from synth.shape import sample_shape

    for _ in range(SHAPE_TRIES):
        shape = sample_shape(rng)
        if cfg.shapes.family == "all" or in_leftout_family(shape, cfg.shapes) == (cfg.shapes.family == "leftout"):
            return shape
    raise ConfigError(f"shapes.family: no {cfg.shapes.family!r} shape in {SHAPE_TRIES} draws; widen the family")


def _sample_pose(cfg: SynthConfig, motions: list, rng: np.random.Generator):
    """One pose: a random frame of the --bvh motions (share poses.bvh_fraction), else one of the
    pose set (share poses.pose_set_fraction), else the sampler's; (pose, source text)."""
    from synth.pose import arms_clear_of_body, sample_pose

    if motions and rng.random() < cfg.poses.bvh_fraction:
        lengths = np.array([max(m.n_frames, 0) for m in motions], dtype=np.float64)
        if lengths.sum() > 0:
            m = int(rng.choice(len(motions), p=lengths / lengths.sum()))
            frame = int(rng.integers(0, motions[m].n_frames))
            pose = motions[m].pose(frame)
            # Views are placed relative to the body, so only the motion's
            # articulation matters; keep the person near the origin.
            pose = dataclasses.replace(pose, position_xy=(0.0, 0.0))
            name = getattr(motions[m], "name", None) or getattr(motions[m], "path", None) or f"motion{m}"
            return pose, f"bvh:{Path(str(name)).name}#{frame}"
    if cfg.poses.pose_set and rng.random() < cfg.poses.pose_set_fraction:
        from synth.poseset import load_pose_set

        poses = load_pose_set(cfg.poses.pose_set)
        for _ in range(POSE_SET_TRIES):
            k = int(rng.integers(len(poses)))
            # heading uniform like the sampler's (views are placed relative to the body)
            pose = dataclasses.replace(poses.pose(k), heading_rad=float(rng.uniform(-np.pi, np.pi)))
            if arms_clear_of_body(pose):
                return pose, poses.label(k)

    weights = None
    if cfg.poses.kinds:
        w = cfg.poses.kind_weights or [1.0] * len(cfg.poses.kinds)
        weights = dict(zip(cfg.poses.kinds, w, strict=True))
    return sample_pose(rng, kinds_weights=weights), "sampler"


def _jsonable(value):
    if dataclasses.is_dataclass(value):
        return {k: _jsonable(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer, int, bool)):
        return value if isinstance(value, bool) else int(value)
    return value if isinstance(value, (str, type(None))) else str(value)


def render_shard(
    cfg: SynthConfig, seed: int, shard: int, start: int, count: int, bvh_dir: str | None = None
) -> dict[str, np.ndarray]:
    """Render the images of one shard.

    Parameters
    ----------
    cfg : SynthConfig
    seed : int
        Dataset seed.
    shard : int
        Shard index (seeds every random stream of the shard).
    start, count : int
        Dataset index of the shard's first image, and its number of images.
    bvh_dir : str, optional
        Folder of BVH motions mixed into the poses.

    Returns
    -------
    arrays : dict
        The shard's arrays, keys and layout of :data:`depthskel.dataset.SHARD_ARRAYS`.
    """
    from synth.body import BodyModel

    intr = cfg.camera.intrinsics()
    renderer = _renderer_for(cfg.camera)
    motions = _motions_for(bvh_dir)
    h, w = intr.height, intr.width
    depth_out = np.zeros((count, h, w), dtype=np.uint16)
    labels_out = np.zeros((count, h, w), dtype=np.uint8)
    world_from_camera = np.zeros((count, 4, 4), dtype=np.float64)
    joints_world = np.zeros((count, N_JOINTS, 3), dtype=np.float32)
    meta = {k: np.zeros(count, dtype=np.float32) for k in ("yaw_deg", "pitch_deg", "distance_m", "camera_height_m")}
    meta_json: list[str] = []
    ipb, vpp = cfg.bodies.images_per_body, cfg.bodies.views_per_pose
    i = 0
    body_index = 0
    while i < count:
        shape = _sample_shape(cfg, stream_rng(seed, STREAM_BODY, shard, body_index))
        body = BodyModel(shape)
        pose_rng = stream_rng(seed, STREAM_POSE, shard, body_index)
        n_body = min(ipb, count - i)
        posed, source = None, ""
        for j in range(n_body):
            if j % vpp == 0:
                pose, source = _sample_pose(cfg, motions, pose_rng)
                posed = body.pose(pose)
            image = start + i
            view_rng = stream_rng(seed, STREAM_VIEW, image)
            for _ in range(VIEW_ATTEMPTS):
                view = sample_view(posed.joints, posed.heading_rad, cfg.views, view_rng)
                depth, labels = renderer.render(posed, view.world_from_camera)
                if np.count_nonzero(labels) >= MIN_PERSON_PIXELS:
                    break
            depth, labels = apply_noise(depth, labels, intr, cfg.noise, stream_rng(seed, STREAM_NOISE, image))
            depth_out[i] = np.clip(np.rint(depth / intr.depth_scale), 0, MAX_DEPTH_UNITS).astype(np.uint16)
            labels_out[i] = labels
            labels_out[i][depth_out[i] == 0] = 0
            world_from_camera[i] = view.world_from_camera
            joints_world[i] = posed.joints
            meta["yaw_deg"][i] = view.yaw_deg
            meta["pitch_deg"][i] = view.pitch_deg
            meta["distance_m"][i] = view.distance_m
            meta["camera_height_m"][i] = view.camera_height_m
            meta_json.append(
                json.dumps(
                    {
                        "body": body_index,
                        "shape": _jsonable(shape),
                        "pose_kind": getattr(posed, "pose_kind", getattr(pose, "kind", "")),
                        "pose_source": source,
                        "noise": cfg.noise.model,
                    },
                    sort_keys=True,
                )
            )
            i += 1
        body_index += 1
    intrinsics = np.tile(np.array([intr.fx, intr.fy, intr.cx, intr.cy], dtype=np.float64), (count, 1))
    arrays = {
        "depth": depth_out,
        "labels": labels_out,
        "intrinsics": intrinsics,
        "world_from_camera": world_from_camera,
        "joints_world": joints_world,
        **meta,
        "image_index": np.arange(start, start + count, dtype=np.int64),
        "meta_json": np.array(meta_json, dtype=str),
    }
    assert list(arrays) == list(SHARD_ARRAYS), "shard arrays out of step with depthskel.dataset.SHARD_ARRAYS"
    return arrays


def _shard_task(
    cfg: SynthConfig, seed: int, shard: int, start: int, count: int, bvh_dir: str | None
) -> tuple[int, bytes, int, float]:
    """joblib task: render one shard and return its file bytes."""
    t0 = time.perf_counter()
    arrays = render_shard(cfg, seed, shard, start, count, bvh_dir)
    data = npz_bytes(arrays, cfg.output.compress_level)
    return shard, data, count, time.perf_counter() - t0


# ---------------------------------------------------------------------------
# Dataset folder, manifest and resume
# ---------------------------------------------------------------------------


def _first_difference(old: dict, new: dict) -> tuple[str, object, object] | None:
    a, b = cfglib.flatten(old), cfglib.flatten(new)
    for key in sorted(set(a) | set(b)):
        if a.get(key, "<missing>") != b.get(key, "<missing>"):
            return key, a.get(key, "<missing>"), b.get(key, "<missing>")
    return None


def _plan(images: int, shard_size: int) -> list[tuple[int, int, int]]:
    """(shard, start, count) of every shard; the last one takes what is left.

    >>> _plan(10, 4)
    [(0, 0, 4), (1, 4, 4), (2, 8, 2)]
    >>> _plan(8, 4)
    [(0, 0, 4), (1, 4, 4)]
    """
    n = math.ceil(images / shard_size)
    return [(k, k * shard_size, min(shard_size, images - k * shard_size)) for k in range(n)]


def _bvh_identity(bvh: str | None) -> dict | None:
    if bvh is None:
        return None
    from synth.bvh import BVH_SUFFIXES

    # The same files load_bvh_dir reads: the folder's own *.bvh, sorted.
    folder = Path(bvh)
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in BVH_SUFFIXES)
    return {"folder": str(folder.resolve()), "files": {p.name: file_sha256(p) for p in files}}


def _manifest(cfg: SynthConfig, seed: int, images: int, entries: list[dict], bvh_id: dict | None, created: str) -> dict:
    intr = cfg.camera.intrinsics()
    return dataset_manifest(
        (intr.height, intr.width), intr.depth_scale, seed, images, entries, cfglib.to_dict(cfg),
        shard_size=cfg.output.shard_size,
        bvh=bvh_id,
        created=created,
        updated=datetime.now(timezone.utc).isoformat(timespec="seconds"),
    )


def _clean_temporaries(out: Path) -> None:
    """Remove temporary files an interrupted run left (never final names)."""
    for tmp in out.glob(".*.tmp"):
        name = tmp.name[1:]
        if name.startswith("shard-") or name.startswith(MANIFEST) or name.startswith("config.toml"):
            tmp.unlink(missing_ok=True)


def _finished(out: Path, old: dict | None, plan: list[tuple[int, int, int]]) -> list[dict]:
    """Manifest entries of shards that are complete and match the plan."""
    if not old:
        return []
    expected = {shard_name(k): count for k, _, count in plan}
    done = []
    for entry in old.get("shards", []):
        path = out / str(entry.get("name", ""))
        if entry.get("name") not in expected or entry.get("images") != expected[entry["name"]]:
            continue
        if not path.is_file() or path.stat().st_size != entry.get("bytes", -1):
            continue
        if file_sha256(path) != entry.get("sha256"):
            continue
        done.append(entry)
    return done


def _check_resume(out: Path, old: dict, cfg: SynthConfig, seed: int, bvh_id: dict | None) -> None:
    where = str(out / MANIFEST)
    if old.get("format") != FORMAT:
        raise DataError(
            f"{where}: key 'format' is {old.get('format')!r}; expected '{FORMAT}' (use --overwrite to start afresh)"
        )
    if old.get("seed") != seed:
        raise ConfigError(
            f"{out}: folder was generated with seed {old.get('seed')!r}, not {seed}; "
            "use another --out, the same --seed, or --overwrite"
        )
    diff = _first_difference(old.get("config", {}), cfglib.to_dict(cfg))
    if diff is not None:
        key, was, now = diff
        raise ConfigError(
            f"{out}: folder was generated with a different config: key '{key}' was {was!r}, now {now!r}; "
            "use another --out, the same config, or --overwrite"
        )
    if (old.get("bvh") or None) != bvh_id:
        raise ConfigError(
            f"{out}: folder was generated with different BVH motions (key 'bvh'); "
            "use another --out, the same --bvh, or --overwrite"
        )


def _parallel_results(tasks, workers: int, backend: str, scheduler: str | None):
    """Yield task results as they complete, on the chosen backend."""
    import joblib

    if not tasks:
        return
    if workers == 1 and backend != "dask":
        # No pool for one worker: same code path, no pickling, same bytes.
        for t in tasks:
            yield _shard_task(*t)
        return
    if backend == "dask":
        # The cluster's futures directly: joblib's dask backend runs tasks in
        # this (client) process when the cluster has a single worker thread.
        from dask.distributed import Client, as_completed

        client = Client(scheduler) if scheduler else Client(n_workers=workers, threads_per_worker=1, processes=True)
        try:
            futures = [client.submit(_shard_task, *t, pure=False) for t in tasks]
            for future in as_completed(futures):
                yield future.result()
                future.release()
        finally:
            client.close()
        return
    yield from joblib.Parallel(n_jobs=workers, backend=backend, return_as="generator_unordered")(
        joblib.delayed(_shard_task)(*t) for t in tasks
    )


def main(
    config,
    out,
    images: int,
    seed: int,
    workers: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    bvh=None,
    overwrite: bool = False,
) -> Path:
    """Generate (or resume) a labelled synthetic depth dataset.

    Parameters
    ----------
    config : SynthConfig, path of a TOML file, dict, or None for the defaults
    out : path
        Dataset folder (created if needed).
    images : int
        Number of images of the dataset.
    seed : int
        Root seed; with the config it fixes every shard's bytes.
    workers : int
        Parallel tasks (processes for loky, threads for threading, dask
        workers started locally when ``backend="dask"`` and no scheduler;
        with a scheduler, the cluster's own workers run the shards).
    backend : {"loky", "threading", "dask"}
    scheduler : str, optional
        Address of a dask.distributed scheduler (``backend="dask"``).
    bvh : path, optional
        Folder of ``.bvh`` motions; ``poses.bvh_fraction`` of the poses come
        from random frames of them.
    overwrite : bool
        Start afresh in a folder made with another config or seed.

    Returns
    -------
    pathlib.Path
        The dataset folder.

    Raises
    ------
    ConfigError, DataError
        Bad config or arguments, unwritable folder, unreadable BVH, or a
        folder made with another config/seed; nothing is written then.
    """
    cfg = resolve_config(config)
    images, seed, workers = _check_arguments(images, seed, workers, backend, scheduler)
    bvh_dir, bvh_id = _bvh_folder(bvh)
    out = Path(out)
    old = _prepare_folder(out, cfg, seed, bvh_id, overwrite)
    _run(cfg, out, old, images, seed, workers, backend, scheduler, bvh_dir, bvh_id)
    return out


def _check_arguments(images, seed, workers, backend: str, scheduler: str | None) -> tuple[int, int, int]:
    """The command-line arguments of :func:`main`, checked: (images, seed, workers) as int."""
    for name, value, lo in (("images", images, 1), ("seed", seed, 0), ("workers", workers, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
            raise ConfigError(bad_value("arguments", name, value, f"an integer >= {lo}"))
    images, seed, workers = int(images), int(seed), int(workers)
    if seed >= TRAINING_SEED_LIMIT:
        raise ConfigError(
            bad_value(
                "arguments",
                "seed",
                seed,
                f"an integer in [0, {TRAINING_SEED_LIMIT - 1}] (larger seeds are kept for test recordings)",
            )
        )
    if backend not in BACKENDS:
        raise ConfigError(bad_value("arguments", "backend", backend, "one of " + ", ".join(BACKENDS)))
    if scheduler is not None and backend != "dask":
        raise ConfigError(bad_value("arguments", "scheduler", scheduler, "only with backend 'dask'"))
    return images, seed, workers


def _bvh_folder(bvh) -> tuple[str | None, str | None]:
    """(resolved folder, identity) of the BVH motions, parsed now so a bad file fails before anything is written."""
    if bvh is None:
        return None, None
    bvh_path = Path(bvh)
    if not bvh_path.is_dir():
        raise DataError(f"{bvh_path}: BVH folder not found")
    _motions_for(str(bvh_path.resolve()))
    bvh_dir = str(bvh_path.resolve())
    return bvh_dir, _bvh_identity(bvh_dir)


def _prepare_folder(out: Path, cfg: SynthConfig, seed: int, bvh_id: str | None, overwrite: bool) -> dict | None:
    """Check that ``out`` may be written (and resumed); clear it on ``overwrite``; return the old manifest."""
    old = None
    manifest_path = out / MANIFEST
    if manifest_path.is_file() and not overwrite:
        try:
            old = json.loads(manifest_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DataError(f"{manifest_path}: not valid JSON ({exc}); use --overwrite to start afresh") from None
        _check_resume(out, old, cfg, seed, bvh_id)
    check_writable_dir(out, "dataset output folder")
    if overwrite:
        for p in list(out.glob("shard-*.npz")) + [manifest_path]:
            p.unlink(missing_ok=True)
    _clean_temporaries(out)
    return old


def _run(cfg: SynthConfig, out: Path, old: dict | None, images: int, seed: int, workers: int, backend: str,
         scheduler: str | None, bvh_dir: str | None, bvh_id: str | None) -> None:
    """Render the shards not finished yet, updating the manifest after each; a one-line summary at the end."""
    manifest_path = out / MANIFEST
    plan = _plan(images, cfg.output.shard_size)
    entries = _finished(out, old, plan)
    done_names = {e["name"] for e in entries}
    wanted = {shard_name(k) for k, _, _ in plan}
    for stale in out.glob("shard-*.npz"):
        if stale.name not in wanted:  # an earlier, larger run of this folder
            stale.unlink()
    created = (old or {}).get("created") or datetime.now(timezone.utc).isoformat(timespec="seconds")
    cfglib.save(cfg, out / "config.toml")
    atomic_write_json(manifest_path, _manifest(cfg, seed, images, entries, bvh_id, created))

    tasks = [(cfg, seed, k, start, count, bvh_dir) for k, start, count in plan if shard_name(k) not in done_names]
    n_done = sum(e["images"] for e in entries)
    with stopwatch() as elapsed:
        progress = bar(images, "synth generate", unit="img")
        progress.update(n_done)
        try:
            for shard, data, count, _seconds in _parallel_results(tasks, workers, backend, scheduler):
                path = atomic_write_bytes(out / shard_name(shard), data)
                entries.append({"name": path.name, "images": count, "bytes": len(data),
                                "sha256": hashlib.sha256(data).hexdigest()})
                atomic_write_json(manifest_path, _manifest(cfg, seed, images, entries, bvh_id, created))
                progress.update(count)
        finally:
            progress.close()
    seconds = elapsed()
    made = sum(t[4] for t in tasks)
    rate = made / seconds if seconds > 0 else float("inf")
    summary(
        f"synth generate: {images} images in {len(plan)} shards ({made} rendered now, {n_done} reused) "
        f"in {seconds:.1f} s, {rate:.1f} images/s -> {out}"
    )
