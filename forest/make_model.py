"""``forest make-model``: generate training and held-out data, train, export, evaluate.

Steps, each resumable (a rerun skips finished work):

1. ``synth`` generates ``WORK/train`` (seed ``data.train_seed``, views
   ``data.train_frontal_fraction`` frontal) and ``WORK/heldout`` (seed
   ``data.heldout_seed``, the synth config unchanged); synth resumes a
   partly written dataset shard by shard. Different root seeds give
   disjoint per-image SeedSequences, so held-out bodies and poses are new.
2. ``forest train`` writes the model ``OUT`` and ``OUT.report.json``; it is
   skipped when both exist and the report names the same datasets (shard
   hashes) and config.
3. ``forest eval`` on the held-out set writes ``OUT.report.md``,
   ``OUT.eval.json`` and the PNG plots beside the model; its key figures and
   every step's time are added to ``OUT.report.json``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from depthskel import config as dsconfig
from depthskel.errors import ConfigError
from depthskel.io import atomic_write_json, check_writable_dir
from depthskel.progress import summary
from depthskel.provenance import peak_memory_mb
from forest import evaluate, train
from forest.config import ForestConfig


def _generate(synth_cfg, folder: Path, images: int, seed: int, workers: int) -> float:
    import synth.generate

    start = time.perf_counter()
    synth.generate.main(synth_cfg, folder, images=images, seed=seed, workers=workers)
    return time.perf_counter() - start


def _trained(out: Path, config: ForestConfig, folders: list[Path]) -> dict | None:
    """The training report of ``out`` when it was trained from these datasets with this config, else None."""
    rep = train.report_path(out)
    if not (out.is_file() and rep.is_file()):
        return None
    try:
        report = json.loads(rep.read_text())
    except json.JSONDecodeError:
        return None
    from depthskel.dataset import Dataset

    want = [Dataset(f).fingerprint() for f in folders]
    have = [d.get("fingerprint") for d in report.get("datasets", [])]
    return report if have == want and report.get("config") == dsconfig.to_dict(config) else None


def main(config: ForestConfig, work: str | Path, out: str | Path, backend: str = "loky",
         scheduler: str | None = None, progress: bool = True) -> dict:
    """Build the shipped model from scratch (or resume); return the final report."""
    try:
        import synth.generate
    except ImportError as exc:
        raise ConfigError(f"make-model needs the synth package to generate data ({exc})") from None
    work, out = Path(work), Path(out)
    check_writable_dir(work, "work folder")
    synth_path = Path(config.data.synth_config)
    if not synth_path.is_file():
        raise ConfigError(f"data.synth_config: {synth_path} not found (paths are relative to the working directory)")
    synth_cfg = dsconfig.load(synth.generate.SynthConfig, synth_path)
    train_cfg = dsconfig.load(synth.generate.SynthConfig, synth_path,
                              {"views.frontal_fraction": config.data.train_frontal_fraction})
    dc = config.data
    t0 = time.perf_counter()
    times = {}
    train_dir, held_dir = work / "train", work / "heldout"
    times["generate_train"] = round(_generate(train_cfg, train_dir, dc.train_images, dc.train_seed, dc.workers), 1)
    times["generate_heldout"] = round(_generate(synth_cfg, held_dir, dc.heldout_images, dc.heldout_seed, dc.workers), 1)
    start = time.perf_counter()
    report = _trained(out, config, [train_dir])
    if report is not None:
        summary(f"forest make-model: {out} is up to date with {train_dir}; training skipped")
    else:
        report = train.main(config, [train_dir], out, backend=backend, scheduler=scheduler, progress=progress)
    times["train"] = round(time.perf_counter() - start, 1)
    start = time.perf_counter()
    prefix = out.stem + "."
    result = evaluate.main(config, out, [held_dir], out.parent, prefix=prefix, progress=progress)
    times["evaluate"] = round(time.perf_counter() - start, 1)
    times["total"] = round(time.perf_counter() - t0, 1)
    report["heldout_eval"] = {
        "dataset": str(held_dir),
        "seed": dc.heldout_seed,
        "images": result["images"],
        "overall": {k: result["overall"][k] for k in ("pixels", "pixel_accuracy", "mean_class_accuracy")},
        "by_yaw": [{k: b[k] for k in ("bin", "images", "pixels", "pixel_accuracy", "mean_class_accuracy")}
                   for b in result["by_yaw"]],
        "by_distance": [{k: b[k] for k in ("bin", "images", "pixels", "pixel_accuracy", "mean_class_accuracy")}
                        for b in result["by_distance"]],
        "frontal_target": result["frontal_target"],
        "report": f"{prefix}report.md",
    }
    report["make_model_time_s"] = times
    report["peak_memory_mb"] = peak_memory_mb()
    atomic_write_json(train.report_path(out), report)
    summary(
        f"forest make-model: {out} in {times['total'] / 60:.1f} min "
        f"(data {(times['generate_train'] + times['generate_heldout']) / 60:.1f}, "
        f"train {times['train'] / 60:.1f}, eval {times['evaluate'] / 60:.1f}); held-out frontal accuracy "
        f"{evaluate._fmt(result['frontal_target']['frontal_pixel_accuracy'])}"
    )
    return report
