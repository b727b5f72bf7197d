"""``forest train``: sample pixels, fit the forest, export ONE ONNX model and its report.

Writes ``NAME.onnx``, ``NAME.report.json`` (config, dataset manifests and
fingerprints, samples per part, times, peak memory, held-out accuracy) and
``NAME.config.toml`` (the resolved config) side by side.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from depthskel import config as dsconfig
from depthskel.errors import ConfigError, DataError, bad_value
from depthskel.io import atomic_write_bytes, atomic_write_json, check_writable_dir
from depthskel.parts import N_PARTS, PART_NAMES
from depthskel.progress import stopwatch, summary
from depthskel.provenance import git_commit, machine, peak_memory_mb
from forest import features, onnx_export, sampling
from forest.config import ForestConfig
from forest.model import PartForest

BACKENDS = ("loky", "threading", "dask")
"""joblib backends for tree building (``loky``/``threading``: this machine)."""

MAX_MODEL_BYTES = 40 * 1024 * 1024
"""Largest model file accepted (the repository ships models/forest.onnx)."""


def report_path(model_path: Path) -> Path:
    """``models/NAME.onnx`` -> ``models/NAME.report.json``."""
    return model_path.with_name(model_path.stem + ".report.json")


def accuracy_figures(y_true: np.ndarray, y_pred: np.ndarray) -> dict:
    """Pixel accuracy, mean per-class accuracy and per-part accuracy (None if absent).

    Parameters
    ----------
    y_true, y_pred : (n,) int, part ids 1..24
    """
    from forest.evaluate import confusion_figures, confusion_matrix

    return confusion_figures(confusion_matrix(y_true, y_pred))


@contextlib.contextmanager
def joblib_backend(backend: str, scheduler: str | None):
    """Activate the joblib backend tree building runs on."""
    import joblib

    if backend not in BACKENDS:
        raise ConfigError(bad_value("arguments", "backend", backend, "one of " + ", ".join(BACKENDS)))
    if scheduler is not None and backend != "dask":
        raise ConfigError(bad_value("arguments", "scheduler", scheduler, "only with backend 'dask'"))
    if backend == "dask":
        try:
            from dask.distributed import Client
        except ImportError:
            raise ConfigError("backend 'dask' needs dask.distributed (pip install 'dask[distributed]')") from None
        client = Client(scheduler) if scheduler else Client(processes=False)
        try:
            with joblib.parallel_backend("dask"):
                yield
        finally:
            client.close()
    elif backend == "threading":
        with joblib.parallel_backend("threading"):
            yield
    else:
        # scikit-learn's forests ask joblib for threads (the splitter releases
        # the GIL), which shares X instead of copying it into processes.
        yield


def training_view(views: dict, image_shape: tuple[int, int]) -> dict:
    """Median camera placement and intrinsics of the training images."""
    def med(key):
        return float(np.median(views[key])) if len(views.get(key, [])) else None

    return {
        "distance_m": med("distance_m"),
        "camera_height_m": med("camera_height_m"),
        "pitch_deg": med("pitch_deg"),
        "intrinsics": {
            "fx": med("fx"),
            "fy": med("fy"),
            "cx": med("cx"),
            "cy": med("cy"),
            "width": int(image_shape[1]),
            "height": int(image_shape[0]),
        },
    }


def main(
    config: ForestConfig,
    data: list[str | Path],
    out: str | Path,
    backend: str = "loky",
    scheduler: str | None = None,
    progress: bool = True,
) -> dict:
    """Train a forest on datasets and write the model, its report and config.

    Parameters
    ----------
    config : ForestConfig
    data : list of dataset folders
    out : path of the ``.onnx`` model to write
    backend : {"loky", "threading", "dask"}
    scheduler : str, optional
        dask.distributed scheduler address (``backend="dask"``); without it a
        local in-process cluster is started.
    progress : bool

    Returns
    -------
    dict : the report written to ``NAME.report.json``
    """
    out = Path(out)
    if out.suffix != ".onnx":
        raise ConfigError(bad_value("arguments", "out", str(out), "a path ending in .onnx"))
    check_writable_dir(out.parent, "model folder")
    if backend not in BACKENDS:
        raise ConfigError(bad_value("arguments", "backend", backend, "one of " + ", ".join(BACKENDS)))
    datasets = sampling.open_datasets(list(data))
    fcfg, scfg, lcfg = config.features, config.sampling, config.learner
    offsets = features.draw_offsets(
        fcfg.pool_size, fcfg.max_offset, fcfg.unary_fraction, np.random.default_rng(fcfg.seed)
    )
    started = time.perf_counter()
    with stopwatch() as t_sample:
        samples = sampling.collect(
            datasets, offsets, scfg.pixels_per_image, scfg.balance, scfg.holdout_fraction,
            scfg.max_samples, scfg.seed, max_abs_yaw_deg=scfg.max_abs_yaw_deg, progress=progress,
        )
    if progress:
        print(
            f"training {lcfg.n_trees} {lcfg.kind} trees (depth {lcfg.max_depth}) on "
            f"{len(samples.y):,} pixels x {len(offsets)} features "
            f"({samples.X.nbytes / 2**30:.2f} GiB), backend {backend}",
            file=sys.stderr, flush=True,
        )
    forest = PartForest(
        offsets=offsets,
        learner=lcfg.kind,
        n_trees=lcfg.n_trees,
        max_depth=lcfg.max_depth,
        max_features=min(lcfg.max_features, len(offsets)),
        min_samples_leaf=lcfg.min_samples_leaf,
        bootstrap=lcfg.bootstrap,
        leaf_dtype=lcfg.leaf_dtype,
        n_jobs=-1,
        random_state=lcfg.seed,
        verbose=1 if progress else 0,
    )
    with stopwatch() as t_fit:
        with joblib_backend(backend, scheduler):
            forest.fit(samples.X, samples.y)
    if not forest.part_layout_:  # the exported graph has the fixed 24-part layout
        raise DataError(f"training labels {forest.classes_!r}: expected part ids 1..{N_PARTS}")
    held = (
        accuracy_figures(samples.y_held, forest.predict(samples.X_held))
        if len(samples.y_held)
        else None
    )
    every = max(1, len(samples.y) // 200_000)  # a sample of the training pixels is enough
    train_acc = accuracy_figures(samples.y[::every], forest.predict(samples.X[::every]))
    view = training_view(samples.views, datasets[0].image_shape)
    tables = forest.tables_
    report = {
        "format": "depthskel-forest-report/1",
        "model": out.name,
        "config": dsconfig.to_dict(config),
        "datasets": [
            {
                "folder": str(d.folder),
                "fingerprint": d.fingerprint(),
                "images": d.n_images,
                "manifest": d.manifest,
            }
            for d in datasets
        ],
        "images": {"train": samples.images, "heldout": samples.images_held, "skipped_yaw": samples.skipped},
        "samples_per_part": {
            "parts": list(PART_NAMES[1:]),
            **samples.counts(),
        },
        "forest": {
            "trees": tables.n_trees,
            "depth": tables.depth,
            "nodes": tables.n_nodes,
            "leaves": tables.n_leaves,
        },
        "time_s": {"sampling": round(t_sample(), 2), "fit": round(t_fit(), 2)},
        "backend": backend,
        "heldout_accuracy": held,
        "train_accuracy": train_acc,
        "training_view": view,
        "machine": machine(),
        "git_commit": git_commit(short=True),
    }
    key = {
        "heldout_pixel_accuracy": held["pixel_accuracy"] if held else None,
        "heldout_mean_class_accuracy": held["mean_class_accuracy"] if held else None,
        "train_pixels": int(len(samples.y)),
        "train_images": samples.images,
        "fit_s": round(t_fit(), 2),
        "datasets": [d.fingerprint()[:16] for d in datasets],
    }
    with stopwatch() as t_export:
        model = onnx_export.build_model(
            tables,
            offsets,
            {
                "training_view": json.dumps(view),
                "report": json.dumps(key),
                "learner": lcfg.kind,
                "pool_size": str(len(offsets)),
            },
        )
        blob = model.SerializeToString()
        if len(blob) > MAX_MODEL_BYTES:
            raise DataError(
                f"{out}: the model is {len(blob) / 2**20:.1f} MB, over the {MAX_MODEL_BYTES / 2**20:.0f} MB "
                "limit; raise learner.min_samples_leaf or lower learner.max_depth"
            )
        atomic_write_bytes(out, blob)
    report["time_s"]["export"] = round(t_export(), 2)
    report["time_s"]["total"] = round(time.perf_counter() - started, 2)
    report["model_bytes"] = len(blob)
    report["peak_memory_mb"] = peak_memory_mb()
    atomic_write_json(report_path(out), report)
    dsconfig.save(config, out.with_name(out.stem + ".config.toml"))
    if held:
        acc = f"held-out pixel accuracy {held['pixel_accuracy']:.3f}, mean class {held['mean_class_accuracy']:.3f}"
    else:
        acc = "no held-out bodies"
    summary(
        f"forest train: {out} ({len(blob) / 2**20:.1f} MB, {tables.n_nodes:,} nodes) from "
        f"{len(samples.y):,} pixels of {samples.images} images in {report['time_s']['total']:.0f} s "
        f"(fit {t_fit():.0f} s); {acc}; peak memory {report['peak_memory_mb']['self']:.0f} MB"
    )
    return report
