"""``forest make-model``: generate training and held-out data, train, export, evaluate.

Steps, each resumable (a rerun skips finished work):

1. ``synth`` generates ``WORK/train`` (seed ``data.train_seed``, views
   ``data.train_frontal_fraction`` frontal) and ``WORK/heldout`` (seed
   ``data.heldout_seed``, the synth config unchanged) and, when
   ``data.leftout_images`` > 0, ``WORK/leftout``: seed ``data.leftout_seed``,
   only the body family the synth config's ``[shapes]`` keeps out of training
   (``shapes.family = "leftout"``) posed with the left-out motions
   (``data.leftout_pose_set``, e.g. CMU subject 131); synth resumes a
   partly written dataset shard by shard. Different root seeds give
   disjoint per-image SeedSequences, so held-out bodies and poses are new.
   With ``data.extra_images`` > 0, ``WORK/train_extra`` (seed
   ``data.extra_seed``) holds training images posed only from
   ``data.extra_pose_set`` or, without one, only by the sampler's
   ``data.extra_kinds`` (e.g. ``touch``), trained on beside ``WORK/train``
   and ``WORK/train_built``. With ``data.fused_views_images`` > 0,
   ``WORK/train_network`` (seed ``data.fused_views_seed``) holds a
   synthetic camera network's images (``data.fused_views_cameras[1]``
   views of every pose, every yaw), fused as the runtime fuses a person's
   cameras into ``WORK/train_fused`` and trained on beside the others.
2. ``forest train`` writes the model ``OUT`` and ``OUT.report.json``; it is
   skipped when both exist and the report names the same datasets (shard
   hashes) and config.
3. ``forest eval`` on the held-out set writes ``OUT.report.md``,
   ``OUT.eval.json`` and the PNG plots beside the model, on the left-out set
   ``OUT.leftout.report.md`` / ``OUT.leftout.eval.json`` / plots; their key
   figures (frontal accuracy, knees and feet per part) and every step's time
   are added to ``OUT.report.json``.
4. With ``frontback.images`` > 0, ``WORK/frontback`` (every yaw) and the front/back classifier
   ``frontback.onnx`` beside ``OUT``, trained on it, ``WORK/votes_back`` and ``WORK/train``'s back views.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from depthskel import config as dsconfig
from depthskel.errors import ConfigError
from depthskel.io import atomic_write_json, atomic_write_text, check_writable_dir
from depthskel.progress import summary
from depthskel.provenance import peak_memory_mb
from forest import built_views, evaluate, train, votes
from forest.classifier import read_metadata
from forest.config import ForestConfig


def _generate(synth_cfg, folder: Path, images: int, seed: int, workers: int) -> float:
    import synth.generate

    start = time.perf_counter()
    synth.generate.main(synth_cfg, folder, images=images, seed=seed, workers=workers)
    return time.perf_counter() - start


CALLED_OUT_PARTS = ("thigh_left", "knee_left", "shin_left", "foot_left", "thigh_right", "knee_right",
                    "shin_right", "foot_right")
"""Parts whose frontal accuracy the report lists on its own (the legs: where unseen bodies fail most)."""


def eval_summary(result: dict, folder: Path, seed: int, report_name: str) -> dict:
    """The key figures of one evaluation for the training report: overall, by yaw and distance,
    frontal target, and the frontal (|yaw| < 30 deg) accuracy of the leg parts."""
    keys = ("bin", "images", "pixels", "pixel_accuracy", "mean_class_accuracy")
    frontal_parts = result["by_yaw"][0]["per_part"]
    return {
        "dataset": str(folder),
        "seed": seed,
        "images": result["images"],
        "overall": {k: result["overall"][k] for k in ("pixels", "pixel_accuracy", "mean_class_accuracy")},
        "by_yaw": [{k: b[k] for k in keys} for b in result["by_yaw"]],
        "by_distance": [{k: b[k] for k in keys} for b in result["by_distance"]],
        "frontal_target": result["frontal_target"],
        "frontal_legs": {p: frontal_parts.get(p) for p in CALLED_OUT_PARTS},
        "smoothing": result.get("smoothing"),
        "forest_alone_frontal": evaluate.forest_alone(result)["by_yaw"][0]["pixel_accuracy"],
        "report": report_name,
    }


def generalization_markdown(held: dict, left: dict, family: dict) -> str:
    """Markdown section comparing the ordinary held-out set with the left-out one (frontal accuracy,
    leg parts frontal), appended to ``OUT.report.md``.

    Parameters
    ----------
    held, left : dict
        :func:`forest.evaluate.evaluate` results of the two sets.
    family : dict
        What the left-out set leaves out (garments, min_stature_m, pose_set).
    """
    fmt = evaluate._fmt
    rows = [("pixel accuracy, all views", held["overall"]["pixel_accuracy"], left["overall"]["pixel_accuracy"]),
            ("frontal (abs yaw < 30 deg) pixel accuracy", held["by_yaw"][0]["pixel_accuracy"],
             left["by_yaw"][0]["pixel_accuracy"]),
            ("frontal mean class accuracy", held["by_yaw"][0]["mean_class_accuracy"],
             left["by_yaw"][0]["mean_class_accuracy"]),
            ("frontal pixel accuracy, the forest alone (no smoothing)",
             evaluate.forest_alone(held)["by_yaw"][0]["pixel_accuracy"],
             evaluate.forest_alone(left)["by_yaw"][0]["pixel_accuracy"])]
    rows += [(f"frontal {p}", held["by_yaw"][0]["per_part"].get(p), left["by_yaw"][0]["per_part"].get(p))
             for p in CALLED_OUT_PARTS]
    intro = (f"Left out of training entirely: bodies wearing {', '.join(family['garments']) or 'nothing listed'} "
             f"or at least {family['min_stature_m']} m tall, posed with the motions of "
             f"`{family['pose_set'] or 'synth own pose sources'}`; {left['images']} images "
             f"({left['overall']['pixels']:,} pixels), report `{family.get('report', '')}`.")
    lines = ["", "## Generalization: the left-out set", "", intro, "",
             "| figure | ordinary held-out | left-out |", "|---|---|---|"]
    lines += [f"| {name} | {fmt(a)} | {fmt(b)} |" for name, a, b in rows]
    return "\n".join(lines) + "\n"


NOT_TRAINING = ("eval", "votes")
"""Config tables that do not make the trees: a model trained with other values of them is up to date (other
``[votes]`` values relearn the votes only)."""


def _report_of(model: Path, rep: Path) -> dict | None:
    """The JSON report ``rep`` of a model file, None when either is missing or the report is unreadable (the
    step then runs again)."""
    if not (model.is_file() and rep.is_file()):
        return None
    try:
        return json.loads(rep.read_text())
    except json.JSONDecodeError:
        return None


def _trained(out: Path, config: ForestConfig, folders: list[Path]) -> dict | None:
    """The training report of ``out`` when it was trained from these datasets with this config, else None.

    The ``[eval]`` and ``[votes]`` tables do not make the trees, so a changed one re-evaluates the model (and
    relearns its votes) without retraining it.
    """
    report = _report_of(out, train.report_path(out))
    if report is None:
        return None
    from depthskel.dataset import Dataset

    want = [Dataset(f).fingerprint() for f in folders]
    have = [d.get("fingerprint") for d in report.get("datasets", [])]
    old_trees = {k: v for k, v in (report.get("config") or {}).items() if k not in NOT_TRAINING}
    new_trees = {k: v for k, v in dsconfig.to_dict(config).items() if k not in NOT_TRAINING}
    return report if have == want and old_trees == new_trees else None


def _built_views(config: ForestConfig, train_dir: Path, work: Path, times: dict, progress: bool) -> Path | None:
    """The folder of the training set's first ``data.built_views_images`` rebuilt as the runtime's views (None
    without)."""
    dc = config.data
    if not dc.built_views_images:
        return None
    start = time.perf_counter()
    built_dir = work / "train_built"
    built_views.main(train_dir, built_dir, max_images=dc.built_views_images,
                     facing_error_deg=dc.built_views_facing_error_deg, seed=dc.train_seed, workers=dc.workers,
                     progress=progress)
    times["build_views"] = round(time.perf_counter() - start, 1)
    return built_dir


def _votes(config: ForestConfig, out: Path, work: Path, train_dir: Path, built_dir: Path | None, synth_path: Path,
           times: dict, progress: bool, fused_dir: Path | None = None) -> dict:
    """Store the leaves' joint votes in ``out``, learnt from the training images; the votes' report."""
    dc = config.data
    mirror_data = None
    if config.votes.mirror_images:
        back_dir = work / "votes_back"
        times["generate_votes_back"] = round(_generate(_every_yaw(synth_path), back_dir, config.votes.mirror_images,
                                                       config.votes.mirror_seed, dc.workers), 1)
        mirror_data = [back_dir]
    # the joints of votes.built_joints from the rebuilt (or fused) views, the others from the rendered images
    built = config.votes.built_joints
    rebuilt = fused_dir if config.votes.built_source == "fused" else built_dir
    return votes.main(out, [rebuilt if built else train_dir], out,
                      pixels_per_image=config.votes.pixels_per_image, seed=config.votes.seed, progress=progress,
                      max_images=config.votes.images, mirror_data=mirror_data,
                      joint_data=[train_dir] if built else None, data_joints=built)


def _every_yaw(synth_path: Path):
    """The synth config of images of every yaw (``views.frontal_fraction`` 0): the votes' back views, the front/back
    classifier's images."""
    import synth.generate

    return dsconfig.load(synth.generate.SynthConfig, synth_path, {"views.frontal_fraction": 0.0})


def _extra_sets(config: ForestConfig, synth_path: Path, work: Path, times: dict) -> list[Path]:
    """``[WORK/train_extra]``: ``data.extra_images`` training images posed only from ``data.extra_pose_set`` or
    by the sampler's ``data.extra_kinds`` (``[]`` without)."""
    import synth.generate

    dc = config.data
    if not dc.extra_images:
        return []
    if dc.extra_pose_set:
        poses = {"poses.pose_set": dc.extra_pose_set, "poses.pose_set_fraction": 1.0}
    else:
        poses = {"poses.kinds": dc.extra_kinds, "poses.kind_weights": [], "poses.pose_set_fraction": 0.0}
    cfg = dsconfig.load(synth.generate.SynthConfig, synth_path,
                        {"views.frontal_fraction": dc.train_frontal_fraction, **poses})
    folder = work / "train_extra"
    times["generate_extra"] = round(_generate(cfg, folder, dc.extra_images, dc.extra_seed, dc.workers), 1)
    return [folder]


def _fused_sets(config: ForestConfig, synth_path: Path, work: Path, times: dict, progress: bool) -> list[Path]:
    """``[WORK/train_fused]``: ``data.fused_views_images`` images of a synthetic camera network (WORK/train_network:
    ``data.fused_views_cameras[1]`` views of every pose, at every yaw) fused as the runtime fuses a person's
    cameras (``[]`` without)."""
    import synth.generate

    dc = config.data
    if not dc.fused_views_images:
        return []
    cfg = dsconfig.load(synth.generate.SynthConfig, synth_path,
                        {"views.frontal_fraction": 0.0, "bodies.views_per_pose": dc.fused_views_cameras[1]})
    network, fused = work / "train_network", work / "train_fused"
    times["generate_network"] = round(_generate(cfg, network, dc.fused_views_images, dc.fused_views_seed,
                                                dc.workers), 1)
    start = time.perf_counter()
    built_views.main(network, fused, facing_error_deg=dc.built_views_facing_error_deg, seed=dc.fused_views_seed,
                     workers=dc.workers, progress=progress, cameras=tuple(dc.fused_views_cameras),
                     views_per_pose=dc.fused_views_per_pose)
    times["build_fused_views"] = round(time.perf_counter() - start, 1)
    return [fused]


def _frontback(config: ForestConfig, out: Path, work: Path, synth_path: Path, times: dict, progress: bool) -> None:
    """Generate ``WORK/frontback`` and train ``frontback.onnx`` beside ``out`` on it, ``WORK/votes_back`` (when
    the votes made it) and the back views of ``WORK/train``; skipped when the file's report names the same
    datasets and config. Nothing without ``frontback.images``; the seconds taken in ``times["frontback"]``."""
    from depthskel.dataset import Dataset
    from forest import frontback

    if not config.frontback.images:
        return
    start = time.perf_counter()
    dc = config.data
    data = [work / "frontback"]
    _generate(_every_yaw(synth_path), data[0], config.frontback.images, config.frontback.seed, dc.workers)
    if (work / "votes_back").is_dir():
        data.append(work / "votes_back")
    target = out.parent / "frontback.onnx"
    frontal = [work / "train"] if config.frontback.train_front_keep > 0 else []
    old = _report_of(target, target.with_suffix(".report.json"))
    if old is not None:
        if (old.get("datasets") == [Dataset(d).fingerprint() for d in data + frontal]
                and old.get("config") == dsconfig.to_dict(config.frontback)):
            summary(f"forest make-model: {target} is up to date with its datasets; front/back classifier kept")
            times["frontback"] = round(time.perf_counter() - start, 1)
            return
    frontback.main(data, target, config.frontback, progress=progress, frontal_data=frontal)
    times["frontback"] = round(time.perf_counter() - start, 1)


def _check_pose_sets(dc) -> None:
    """Raise ConfigError naming the key when a pose set the data config uses is not a file."""
    for key, pose_set in (("data.extra_pose_set", dc.extra_pose_set if dc.extra_images else ""),
                          ("data.leftout_pose_set", dc.leftout_pose_set if dc.leftout_images else "")):
        if pose_set and not Path(pose_set).is_file():
            raise ConfigError(f"{key}: {pose_set} not found (paths are relative to the working directory)")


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
    if config.votes.built_joints and not dc.built_views_images:
        raise ConfigError("votes.built_joints: needs data.built_views_images > 0 (the rebuilt views they are learnt "
                          "from)")
    _check_pose_sets(dc)
    if dc.leftout_images:
        if synth_cfg.shapes.family != "train":
            raise ConfigError(f"data.leftout_images: {synth_path} has shapes.family = {synth_cfg.shapes.family!r}; "
                              "expected 'train' so the left-out family stays out of training")
        overrides = {"shapes.family": "leftout"}
        if dc.leftout_pose_set:
            overrides.update({"poses.pose_set": dc.leftout_pose_set,
                              "poses.pose_set_fraction": dc.leftout_pose_set_fraction})
        left_cfg = dsconfig.load(synth.generate.SynthConfig, synth_path, overrides)
    t0 = time.perf_counter()
    times = {}
    train_dir, held_dir = work / "train", work / "heldout"
    times["generate_train"] = round(_generate(train_cfg, train_dir, dc.train_images, dc.train_seed, dc.workers), 1)
    times["generate_heldout"] = round(_generate(synth_cfg, held_dir, dc.heldout_images, dc.heldout_seed, dc.workers), 1)
    left_dir = work / "leftout"
    if dc.leftout_images:
        times["generate_leftout"] = round(_generate(left_cfg, left_dir, dc.leftout_images, dc.leftout_seed,
                                                    dc.workers), 1)
    built_dir = _built_views(config, train_dir, work, times, progress)
    train_sets = [train_dir] + ([built_dir] if built_dir else [])
    train_sets += _extra_sets(config, synth_path, work, times)
    fused_sets = _fused_sets(config, synth_path, work, times, progress)
    train_sets += fused_sets
    start = time.perf_counter()
    report = _trained(out, config, train_sets)
    trained_before = report is not None
    if trained_before:
        summary(f"forest make-model: {out} is up to date with {train_dir}; training skipped")
    else:
        report = train.main(config, train_sets, out, backend=backend, scheduler=scheduler, progress=progress)
    times["train"] = round(time.perf_counter() - start, 1)
    start = time.perf_counter()
    resolved = dsconfig.to_dict(config)
    stale = (report.get("config") or {}).get("votes") != resolved["votes"] or "votes" not in read_metadata(out)
    if config.votes.images and stale:
        report["votes"] = _votes(config, out, work, train_dir, built_dir, synth_path, times, progress,
                                 fused_sets[0] if fused_sets else None)
    # the report names the config its votes and figures were made with
    report["config"] = dict(report.get("config") or {}, votes=resolved["votes"], eval=resolved["eval"])
    times["votes"] = round(time.perf_counter() - start, 1)
    _frontback(config, out, work, synth_path, times, progress)  # after the votes' back views; timed on its own
    start = time.perf_counter()
    prefix = out.stem + "."
    result = evaluate.main(config, out, [held_dir], out.parent, prefix=prefix, progress=progress)
    report["heldout_eval"] = eval_summary(result, held_dir, dc.heldout_seed, f"{prefix}report.md")
    left = None
    if dc.leftout_images:
        left = evaluate.main(config, out, [left_dir], out.parent, prefix=f"{prefix}leftout.", progress=progress)
        report["leftout_eval"] = eval_summary(left, left_dir, dc.leftout_seed, f"{prefix}leftout.report.md")
        report["leftout_eval"]["family"] = {"garments": synth_cfg.shapes.leftout_garments,
                                            "min_stature_m": synth_cfg.shapes.leftout_min_stature_m,
                                            "pose_set": dc.leftout_pose_set}
        md = out.parent / f"{prefix}report.md"
        family = dict(report["leftout_eval"]["family"], report=f"{prefix}leftout.report.md")
        atomic_write_text(md, md.read_text() + generalization_markdown(result, left, family))
    times["evaluate"] = round(time.perf_counter() - start, 1)
    times["total"] = round(time.perf_counter() - t0, 1)
    # a rerun that found the model trained keeps the times of the run that made it
    report["rerun_time_s" if trained_before and "make_model_time_s" in report else "make_model_time_s"] = times
    report["rerun_peak_memory_mb" if trained_before and "peak_memory_mb" in report else "peak_memory_mb"] = \
        peak_memory_mb()
    atomic_write_json(train.report_path(out), report)
    data_s = (times["generate_train"] + times["generate_heldout"] + times.get("generate_leftout", 0.0)
              + times.get("generate_extra", 0.0) + times.get("generate_network", 0.0))
    left_txt = "" if left is None else (
        f", left-out {evaluate._fmt(left['frontal_target']['frontal_pixel_accuracy'])}")
    summary(
        f"forest make-model: {out} in {times['total'] / 60:.1f} min (data {data_s / 60:.1f}, "
        f"train {times['train'] / 60:.1f}, eval {times['evaluate'] / 60:.1f}); frontal accuracy held-out "
        f"{evaluate._fmt(result['frontal_target']['frontal_pixel_accuracy'])}{left_txt}"
    )
    return report
