"""``runtime eval`` and ``runtime eval-suite``: every method on recordings with ground truth.

:func:`main` runs the methods of :data:`METHOD_NAMES` on one ``depth-rig/1``
recording (each frame's PNGs are read once and fed to every method; a
method's fps is frames / wall seconds of its own processing, reading
excluded), scores each against ``gt.jsonl`` with :func:`runtime.evaluation.scoring.score`
and writes the report with :func:`runtime.evaluation.report.write_report`; with
``pred`` it scores an existing ``skeletons/1`` file instead, so any other
system's output is scored the same way.

:func:`suite_main` renders the suite's recordings (``synth.record``, resumable,
into a git-ignored work folder), evaluates each and writes the summary with
:func:`runtime.evaluation.report.write_summary`, stating the commit, the model (path and
sha256) and whether each target of :class:`SuiteTargets` is met, computed
from the figures.

Methods:

- ``single-raw``: the forest on the reference camera's whole depth image, no
  people detection (``runtime.evaluation.methods.single_raw``);
- ``single-detect``: the single-view chain with detection on the reference
  camera (``runtime.evaluation.methods.single_detect``);
- ``multi-skeleton``: single-view skeletons of every camera fused at the
  skeleton level (:mod:`runtime.evaluation.skeleton_fusion`);
- ``multi-fused``: the paper's method (``runtime.evaluation.methods.multi_fused``);
- ``multi-no-frontalize``, ``multi-icp``: its ablations.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel import config as dconfig
from depthskel.config import option
from depthskel.dataset import file_sha256
from depthskel.errors import ConfigError, DataError, Interrupted, bad_value
from depthskel.interrupt import StopRequest
from depthskel.outputs import OutputFolder, check_out_folder
from depthskel.progress import bar, stopwatch, summary
from depthskel.provenance import git_commit
from depthskel.resources import shipped
from depthskel.rig import Recording, read_rig
from depthskel.skeletons import Frame, read_skeletons, write_skeletons
from runtime.classify import DEFAULT_MODEL, PartClassifierLike, load_classifier
from runtime.config import RuntimeConfig
from runtime.evaluation import methods
from runtime.evaluation.report import REPORT_JSON, REPORT_MD, SUMMARY_JSON, SUMMARY_MD, write_report, write_summary
from runtime.evaluation.scoring import ScoreConfig, score, score_files, yaw_rig
from runtime.evaluation.skeleton_fusion import SkeletonFusionConfig, SkeletonFusionTracker, describe
from runtime.reader import FrameReader

METHOD_NAMES = ("single-raw", "single-detect", "multi-skeleton", "multi-fused", "multi-no-frontalize", "multi-icp")
"""Methods ``runtime eval`` knows, in report order: those of
:data:`runtime.evaluation.methods.METHODS` (the same spelling as ``runtime track
--method``) and ``multi-skeleton`` (:mod:`runtime.evaluation.skeleton_fusion`)."""

SKELETONS_DIR = "skeletons"
"""Folder of each method's ``<method>.jsonl`` output beside the report."""

CONFIG_FILE = "config.toml"
DEFAULT_PRED_NAME = "prediction"
DEFAULT_SUITE = shipped("configs/eval/suite.toml")
"""The suite ``runtime eval-suite`` (and ``make eval``) runs when no config is named."""

WORK_HASH_DIGITS = 8
"""Hex digits of the record config's hash in a suite recording's folder name."""

FPS_NOTE = "frames / wall seconds of the method's own processing; PNG reading (shared by all methods) excluded"


@dataclass
class EvalConfig:
    """``runtime eval``: one recording, several methods (or one prediction file), one report."""

    recording: str = option("", "the depth-rig/1 recording folder (with gt.jsonl)")
    out: str = option("", "report folder (report.md, report.json, PNG plots, skeletons/<method>.jsonl)")
    methods: list[str] = option(list(METHOD_NAMES), "methods to run, in report order", choices=METHOD_NAMES)
    model: str = option("", "forest ONNX model; empty: models/forest.onnx of the repository")
    pred: str = option("", "score this skeletons/1 file instead of running methods (empty: run the methods)")
    name: str = option("", f"name of the prediction's row in the report (empty: '{DEFAULT_PRED_NAME}')")
    max_frames: int = option(0, "evaluate only the first this many frames (0: all)", lo=0)
    write_skeletons: bool = option(True, "write each method's skeletons/1 output to skeletons/<method>.jsonl")
    runtime: RuntimeConfig = option(RuntimeConfig(), "settings of every method's pipeline")
    skeleton_fusion: SkeletonFusionConfig = option(SkeletonFusionConfig(), "the multi-skeleton baseline")
    score: ScoreConfig = option(ScoreConfig(), "the scorer")

    def validate(self, where: str = "<config>"):
        check_methods(self.methods, where, "methods")
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(bad_value(where, "methods", self.methods, "each method at most once"))


def check_methods(names, where: str, key: str = "methods") -> None:
    """Raise ConfigError naming ``where`` and ``key`` unless ``names`` are known, non-empty methods."""
    if not names:
        raise ConfigError(bad_value(where, key, list(names), "at least one of " + ", ".join(METHOD_NAMES)))
    for n in names:
        if n not in METHOD_NAMES:
            raise ConfigError(bad_value(where, key, n, "one of " + ", ".join(METHOD_NAMES)))


RAW_GATE_METHODS = ("single-raw",)
"""Methods whose skeleton comes from the whole image: matched with ``score.raw_gate_m``."""


def score_config(method: str, config: ScoreConfig) -> ScoreConfig:
    """The scorer settings of one method (the raw-image methods' room-sized gate)."""
    return dataclasses.replace(config, gate_m=config.raw_gate_m) if method in RAW_GATE_METHODS else config


def make_method(name: str, rig, classifier: PartClassifierLike, config: EvalConfig):
    """A tracker (``process(depth_by_camera, frame, time) -> persons``) of one of :data:`METHOD_NAMES`."""
    check_methods([name], "method")
    if name == "multi-skeleton":
        return SkeletonFusionTracker(rig, classifier, config.runtime, config.skeleton_fusion)
    return methods.make(name, rig, classifier, config.runtime)


def model_identity(model: str, classifier: PartClassifierLike | None) -> dict:
    """``model`` (path or the stand-in's class) and ``model_sha256`` of what the methods ran with."""
    if classifier is not None and not hasattr(classifier, "path"):
        return {"model": f"{type(classifier).__module__}.{type(classifier).__name__} (not a model file)",
                "model_sha256": "none"}
    path = Path(getattr(classifier, "path", None) or model or DEFAULT_MODEL)
    return {"model": str(path), "model_sha256": file_sha256(path) if path.is_file() else "missing"}


def run_methods(rec: Recording, trackers: dict, n_frames: int, desc: str = "eval",
                progress: bool = True, stop: StopRequest | None = None
                ) -> tuple[dict[str, list[Frame]], dict[str, np.ndarray], float]:
    """Feed every frame of a recording, read once, to every method.

    Parameters
    ----------
    rec : Recording
    trackers : dict of method name to tracker
    n_frames : int
    desc : str, progress bar label
    progress : bool
    stop : StopRequest, optional
        Stop after the current frame when it is requested (SIGINT / SIGTERM).

    Returns
    -------
    frames : dict of method name to list of Frame (one per frame done)
    seconds : dict of method name to (frames done,) float64, wall seconds of each frame's processing
    read_s : float, wall seconds spent waiting for decoded frames (shared, not in any method's time)
    """
    cameras = sorted({c for t in trackers.values() for c in t.cameras})
    frames = {m: [] for m in trackers}
    seconds = {m: np.zeros(n_frames) for m in trackers}
    read_s = 0.0
    done = 0
    with bar(n_frames, desc, unit="frame", disable=not progress) as pbar, FrameReader(rec, cameras, n_frames) as reader:
        frames_in = iter(reader)
        for i in range(n_frames):
            if stop is not None and stop.requested:
                break
            start = time.perf_counter()
            _, depth = next(frames_in)  # decoded ahead by the reader pool
            read_s += time.perf_counter() - start
            t = i / rec.rig.fps
            for m, tracker in trackers.items():
                start = time.perf_counter()
                persons = tracker.process(depth, i, t)
                seconds[m][i] = time.perf_counter() - start
                frames[m].append(Frame(frame=i, time=t, persons=persons))
            done += 1
            pbar.update(1)
    return frames, {m: v[:done] for m, v in seconds.items()}, read_s


def _mm(v) -> str:
    return "n/a" if v is None else f"{v:.1f} mm"


@dataclass
class EvalInputs:
    """What :func:`check_inputs` found valid, ready for :func:`run`."""

    folder: Path
    """The recording folder."""
    gt: list[Frame]
    """Its ground truth."""
    recording: Recording | None = None
    """The opened recording (None when scoring a prediction file)."""
    frames: int = 0
    """Frames to evaluate."""
    trackers: dict | None = None
    """Method name -> tracker (None when scoring a prediction file)."""
    classifier: PartClassifierLike | None = None


def _read_gt(folder: Path) -> list[Frame]:
    path = folder / "gt.jsonl"
    if not path.is_file():
        raise DataError(f"{folder}: recording has no gt.jsonl; runtime eval needs ground truth to score against")
    return read_skeletons(path)


def check_inputs(config: EvalConfig, classifier: PartClassifierLike | None = None) -> EvalInputs:
    """Check everything an evaluation needs, writing nothing.

    The arguments, the recording (``rig.json``, frame listing, every frame's
    PNG header), ``gt.jsonl`` (every line typed, not empty, frames inside the
    recording), the methods and the model; with ``pred``, the prediction file.

    Raises
    ------
    ConfigError, DataError
        Naming the file (and line), the key or value and what was expected.
    """
    if not config.recording:
        raise ConfigError("recording: no recording folder given")
    if not config.out:
        raise ConfigError("out: no output folder given")
    check_out_folder(config.out, config.recording)
    folder = Path(config.recording)
    if config.pred:  # scoring needs the rig and the ground truth, not the frames
        read_rig(folder)
        gt = _read_gt(folder)
        read_skeletons(config.pred)
        return EvalInputs(folder=folder, gt=gt)
    check_methods(config.methods, "methods")
    rec = Recording(folder, max_gap=config.runtime.max_frame_gap, frames=config.max_frames or None)
    gt = _read_gt(folder)
    n = rec.n_frames if not config.max_frames else min(rec.n_frames, config.max_frames)
    if not any(f.frame < n for f in gt):
        raise DataError(f"{rec.gt_path}: no ground-truth frame among the recording's frames 0..{n - 1} "
                        f"(its frames are {gt[0].frame}..{gt[-1].frame})")
    if classifier is None:
        classifier = load_classifier(config.model or None, config.runtime.classify.threads,
                                     config.runtime.classify.backend)
    trackers = {m: make_method(m, rec.rig, classifier, config) for m in config.methods}
    return EvalInputs(folder=folder, gt=gt, recording=rec, frames=n, trackers=trackers, classifier=classifier)


COMMAND = "runtime eval"
OUTPUTS = (REPORT_MD, REPORT_JSON, "joint_error.png", "error_vs_yaw.png", "error_over_time.png",
           SKELETONS_DIR, CONFIG_FILE)
"""Everything ``runtime eval`` writes in its report folder (a re-run replaces it all)."""


def _score_prediction(config: EvalConfig, out: OutputFolder) -> dict:
    name = config.name or DEFAULT_PRED_NAME
    result = score_files(config.pred, config.recording, config=config.score)
    meta = {"recording": str(Path(config.recording)), "prediction": str(Path(config.pred)),
            "command": f"runtime eval --pred {config.pred}", "frames": result["frames"]}
    write_report({name: result}, out.stage, meta)
    dconfig.save(config, out.path(CONFIG_FILE))
    out.commit()
    report = out.folder / REPORT_MD
    summary(f"runtime eval: {name}: {result['frames']} frames, overall error "
            f"{_mm(result['overall_error_mm'])} -> {report}")
    return {"report": report, "scores": {name: result}, "out": out.folder, "meta": meta}


def _score_methods(config: EvalConfig, inputs: EvalInputs, frames: dict, seconds: dict, done: int) -> dict:
    """Each method's score dict (with wall seconds and median ms per frame) over the frames done."""
    rec = inputs.recording
    gt = [f for f in inputs.gt if f.frame < done]
    rig_for_yaw = yaw_rig(rec.folder, rec.rig)
    scores = {}
    for m in config.methods:
        wall = float(seconds[m].sum())
        s = score(frames[m], gt, rig_for_yaw, fps=done / wall if wall > 0 else None,
                  config=score_config(m, config.score))
        s["wall_s"] = wall
        s["ms_per_frame_median"] = float(np.median(seconds[m]) * 1e3)
        scores[m] = s
    return scores


def _report_meta(config: EvalConfig, inputs: EvalInputs, done: int, read_s: float, extra_meta, identity) -> dict:
    rec = inputs.recording
    meta = {
        "recording": str(rec.folder),
        "frames": done,
        "cameras": ", ".join(rec.rig.names),
        "reference camera": rec.rig.reference,
        **(identity if identity is not None else model_identity(config.model, inputs.classifier)),
        "git_commit": git_commit(),
        "fps": FPS_NOTE,
        "PNG reading": f"{read_s / done * 1e3:.1f} ms per frame (all cameras)",
        "frame files": rec.frame_report(done),
        **(extra_meta or {}),
    }
    if "multi-skeleton" in config.methods:
        meta["multi-skeleton"] = describe(config.skeleton_fusion)
    for m in (m for m in config.methods if m in RAW_GATE_METHODS):
        meta[m] = (f"matched to ground truth within {config.score.raw_gate_m:g} m on the floor plane "
                   f"(the other methods: {config.score.gate_m:g} m), as its skeleton is built from the "
                   "whole image")
    return meta


def run(config: EvalConfig, inputs: EvalInputs, stop: StopRequest, progress: bool = True,
        extra_meta: dict | None = None, identity: dict | None = None) -> dict:
    """Evaluate the checked inputs into ``config.out``; see :func:`main`."""
    out = OutputFolder(config.out, COMMAND, OUTPUTS)
    try:
        if config.pred:
            return _score_prediction(config, out)
        rec, n = inputs.recording, inputs.frames
        frames, seconds, read_s = run_methods(rec, inputs.trackers, n, f"eval {rec.folder.name}", progress, stop)
        done = len(next(iter(frames.values())))
        if done == 0:
            raise stop.interrupted("stopped before the first frame; nothing written (earlier outputs kept)")
        scores = _score_methods(config, inputs, frames, seconds, done)
        if config.write_skeletons:
            for m in config.methods:
                write_skeletons(out.path(SKELETONS_DIR) / f"{m}.jsonl", frames[m])
        meta = _report_meta(config, inputs, done, read_s, extra_meta, identity)
        if done < n:
            meta["interrupted"] = f"{stop.interrupted('').signal_name} after {done} of {n} frames: scores of those"
        write_report(scores, out.stage, meta)
        dconfig.save(config if done == n else dataclasses.replace(config, max_frames=done), out.path(CONFIG_FILE))
        out.commit()
    except BaseException:
        out.abort()
        raise
    report = out.folder / REPORT_MD
    result = {"report": report, "scores": scores, "out": out.folder, "meta": meta}
    if done < n:
        raise stop.interrupted(f"stopped after frame {done - 1}: {report} scores the {done} of {n} frames done "
                               f"(complete report, skeletons and config of those)", result)
    summary(f"runtime eval: {rec.folder.name}: {n} frames; overall error (fps): "
            + ", ".join(f"{m} {_mm(s['overall_error_mm'])} ({s['fps'] or 0:.1f})" for m, s in scores.items())
            + f"; {rec.frame_report(n)} -> {report}")
    return result


def main(config: EvalConfig, classifier: PartClassifierLike | None = None, progress: bool = True,
         extra_meta: dict | None = None, identity: dict | None = None) -> dict:
    """Evaluate methods (or a prediction file) on one recording with ground truth.

    :func:`check_inputs` (recording, ground truth, methods, model, every
    frame's PNG header) before anything is written, then :func:`run`, whose
    outputs replace the command's earlier ones in ``config.out`` whole.

    Parameters
    ----------
    config : EvalConfig
    classifier : PartClassifierLike, optional
        Use this instead of loading ``config.model`` (tests: the stand-in).
    progress : bool
        Show the progress bar.
    extra_meta : dict, optional
        Added to the report's header (the suite names the recording's config).
    identity : dict, optional
        :func:`model_identity` of the classifier, when the caller has it (the
        suite: the model is hashed once, not once per recording).

    Returns
    -------
    dict with ``report`` (path of report.md), ``scores`` (method -> score dict),
    ``out`` (folder) and ``meta``

    Raises
    ------
    Interrupted
        SIGINT or SIGTERM: the report scores the frames done (its ``result``).
    """
    with StopRequest() as stop:
        inputs = check_inputs(config, classifier)
        return run(config, inputs, stop, progress, extra_meta, identity)


# ---------------------------------------------------------------------------
# The suite
# ---------------------------------------------------------------------------

SUITE_RECORDINGS = ("frontal", "oblique", "two_person", "cameras_1", "cameras_2", "cameras_3", "cameras_4",
                    "calibration")
"""Recording configs (``<record_configs>/<name>.toml``) of the suite."""


@dataclass
class SuiteTargets:
    """What the suite checks (reported, met or not, with the margin)."""

    recording: str = option("oblique", "recording of the two multi-fused targets")
    fused_vs_skeleton: float = option(0.30, "multi-fused must have at least this fraction lower overall error "
                                      "than multi-skeleton on that recording", lo=0.0, hi=1.0)
    fused_vs_detect: float = option(0.30, "multi-fused must have at least this fraction lower overall error "
                                    "than single-detect on that recording", lo=0.0, hi=1.0)
    detect_vs_raw: float = option(0.50, "single-detect must have at least this fraction lower overall error "
                                  "than single-raw (mean over all recordings)", lo=0.0, hi=1.0)


@dataclass
class SuiteConfig:
    """``runtime eval-suite``: render the suite's recordings, evaluate each, summarise."""

    out: str = option("reports/eval", "report folder: <recording>/report.md ... and summary.md")
    work: str = option(
        "data/eval", "folder of the rendered recordings, <name>-<config hash>/ (git-ignored; reused when complete)"
    )
    record_configs: str = option("configs/record", "folder of the recordings' synth record configs")
    recordings: list[str] = option(list(SUITE_RECORDINGS), "recording configs of the suite (file names without .toml)")
    frames: int = option(0, "frames of every recording (0: as in each record config)", lo=0, hi=100_000)
    methods: list[str] = option(list(METHOD_NAMES), "methods to run", choices=METHOD_NAMES)
    model: str = option("", "forest ONNX model; empty: models/forest.onnx of the repository")
    write_skeletons: bool = option(True, "write each method's skeletons/1 output beside its report")
    runtime: RuntimeConfig = option(RuntimeConfig(), "settings of every method's pipeline")
    skeleton_fusion: SkeletonFusionConfig = option(SkeletonFusionConfig(), "the multi-skeleton baseline")
    score: ScoreConfig = option(ScoreConfig(), "the scorer")
    targets: SuiteTargets = option(SuiteTargets(), "the targets the summary checks")

    def validate(self, where: str = "<config>"):
        check_methods(self.methods, where, "methods")
        if not self.recordings:
            raise ConfigError(bad_value(where, "recordings", self.recordings, "at least one recording config name"))
        if len(set(self.recordings)) != len(self.recordings):
            raise ConfigError(bad_value(where, "recordings", self.recordings, "each name at most once"))


def target_result(scores_better: dict | None, scores_worse: dict | None, min_reduction: float) -> dict:
    """Whether one method's overall error is at least ``min_reduction`` lower than another's.

    Parameters
    ----------
    scores_better, scores_worse : dict or None
        Score dicts (with ``overall_error_mm``) of the method expected to be
        better and of the one it is compared with; None if not run.
    min_reduction : float, fraction in [0, 1]

    Returns
    -------
    dict with ``met`` (bool, or None when not measurable), ``reduction``
    (1 - better / worse, fraction; negative when worse), ``better_mm``,
    ``worse_mm``, ``required``
    """
    b = None if scores_better is None else scores_better.get("overall_error_mm")
    w = None if scores_worse is None else scores_worse.get("overall_error_mm")
    out = {"better_mm": b, "worse_mm": w, "required": min_reduction, "reduction": None, "met": None}
    if b is not None and w is not None and w > 0:
        out["reduction"] = 1.0 - b / w
        out["met"] = bool(out["reduction"] >= min_reduction)
    return out


def target_sentence(result: dict) -> str:
    """``met: 41.2% lower (123.4 mm vs 210.0 mm; target >= 30% lower)`` or the not-met / not-measured wording."""
    need = f"target >= {100 * result['required']:.0f}% lower"
    if result["met"] is None:
        return f"not measured (errors {_mm(result['better_mm'])} vs {_mm(result['worse_mm'])}; {need})"
    r = result["reduction"]
    what = f"{100 * r:.1f}% lower" if r >= 0 else f"{-100 * r:.1f}% higher"
    verdict = "met" if result["met"] else f"NOT met (short by {100 * (result['required'] - r):.1f} points)"
    return f"{verdict}: {what} ({result['better_mm']:.1f} mm vs {result['worse_mm']:.1f} mm; {need})"


def _mean_scores(reports: dict[str, dict], better: str, worse: str) -> tuple[dict | None, dict | None]:
    """Each method's overall error averaged over the recordings where both methods have one."""
    pairs = [(r[better]["overall_error_mm"], r[worse]["overall_error_mm"]) for r in reports.values()
             if r.get(better, {}).get("overall_error_mm") is not None
             and r.get(worse, {}).get("overall_error_mm") is not None]
    if not pairs:
        return None, None
    b, w = np.mean(pairs, axis=0)
    return {"overall_error_mm": float(b)}, {"overall_error_mm": float(w)}


def check_targets(reports: dict[str, dict], targets: SuiteTargets) -> list[dict]:
    """Every target of the suite, computed from the recordings' scores.

    Parameters
    ----------
    reports : dict of recording name to (method name to score dict)
    targets : SuiteTargets

    Returns
    -------
    list of dict: ``name``, ``scope`` and the fields of :func:`target_result`
    """
    on = reports.get(targets.recording, {})
    rows = [
        ("multi-fused vs multi-skeleton", targets.recording, on.get("multi-fused"), on.get("multi-skeleton"),
         targets.fused_vs_skeleton),
        ("multi-fused vs single-detect", targets.recording, on.get("multi-fused"), on.get("single-detect"),
         targets.fused_vs_detect),
        ("single-detect vs single-raw", "mean over all recordings",
         *_mean_scores(reports, "single-detect", "single-raw"), targets.detect_vs_raw),
    ]
    return [{"name": name, "scope": scope, **target_result(b, w, need)} for name, scope, b, w, need in rows]


def _record_config(suite: SuiteConfig, name: str):
    from synth.record import RecordConfig  # the suite renders; plain `runtime eval` needs no renderer

    path = Path(suite.record_configs) / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(bad_value("eval-suite", "recordings", name,
                                    f"the name of a config in {suite.record_configs}/ ({path} not found)"))
    return dconfig.load(RecordConfig, path, {"frames": suite.frames or None}), path


def _complete(folder: Path, cfg) -> bool:
    """Whether ``folder`` already holds the whole recording of ``cfg`` (then it is reused as is)."""
    from synth.record import CONFIG_FILE as RECORD_CONFIG
    from synth.record import RecordConfig

    if not ((folder / "gt.jsonl").is_file() and (folder / RECORD_CONFIG).is_file()):
        return False
    try:
        same = dconfig.to_dict(dconfig.load(RecordConfig, folder / RECORD_CONFIG)) == dconfig.to_dict(cfg)
        return same and Recording(folder).n_frames == cfg.frames
    except (ConfigError, DataError):
        return False


def recording_folder(suite: SuiteConfig, name: str, record_config) -> Path:
    """``<work>/<name>-<first 8 hex digits of the sha256 of the resolved record config>``.

    The hash keeps a recording of an edited config (or another ``frames``)
    from colliding with an older one, so changing the suite never needs a
    manual clean-up of the work folder.
    """
    digest = hashlib.sha256(dconfig.dumps(record_config, with_docs=False).encode()).hexdigest()
    return Path(suite.work) / f"{name}-{digest[:WORK_HASH_DIGITS]}"


def ensure_recording(suite: SuiteConfig, name: str, progress: bool = True) -> tuple[Path, str]:
    """Render (or reuse) one recording of the suite.

    Returns
    -------
    folder : Path of the recording
    how : "reused" or "rendered"
    """
    from synth import record

    cfg, path = _record_config(suite, name)
    folder = recording_folder(suite, name, cfg)
    if _complete(folder, cfg):
        return folder, "reused"
    record.main(cfg, folder, progress=progress)  # resumable: frames already on disk are kept
    return folder, "rendered"


SUITE_COMMAND = "runtime eval-suite"
SUITE_OUTPUTS = (SUMMARY_MD, SUMMARY_JSON, "summary.png", CONFIG_FILE)
"""What ``runtime eval-suite`` writes at the top of its folder, beside one ``runtime eval`` folder per recording."""


def suite_main(config: SuiteConfig, classifier: PartClassifierLike | None = None, progress: bool = True) -> dict:
    """Render the suite's recordings, evaluate every method on each, write the summary.

    Parameters
    ----------
    config : SuiteConfig
    classifier : PartClassifierLike, optional
        Use this instead of loading ``config.model``.
    progress : bool

    Returns
    -------
    dict with ``summary`` (path of summary.md), ``reports`` (recording ->
    method -> score dict), ``targets`` (list, see :func:`check_targets`) and ``seconds``
    """
    check_methods(config.methods, "methods")
    for name in config.recordings:  # every config must load before hours of work start
        _record_config(config, name)
    if classifier is None:
        classifier = load_classifier(config.model or None, config.runtime.classify.threads,
                                     config.runtime.classify.backend)
    out = OutputFolder(config.out, SUITE_COMMAND, SUITE_OUTPUTS)
    identity = model_identity(config.model, classifier)
    reports, how = {}, {}
    try:
        with stopwatch() as elapsed:
            with bar(len(config.recordings), "eval-suite", unit="recording", disable=not progress) as pbar:
                for name in config.recordings:
                    folder, how[name] = ensure_recording(config, name, progress)
                    ecfg = EvalConfig(recording=str(folder), out=str(out.folder / name), methods=list(config.methods),
                                      model=config.model, write_skeletons=config.write_skeletons,
                                      runtime=config.runtime, skeleton_fusion=config.skeleton_fusion,
                                      score=config.score)
                    try:
                        result = main(ecfg, classifier, progress, {"suite recording": name}, identity)
                    except Interrupted as exc:
                        raise Interrupted(f"{exc}; eval-suite stopped at recording '{name}' (the reports of the "
                                          "recordings before it are complete; no summary written)",
                                          exc.signal_name, exc.exit_code, exc.result) from None
                    reports[name] = result["scores"]
                    pbar.update(1)
            targets = check_targets(reports, config.targets)
            meta = {**identity, "git_commit": git_commit(),
                    "frames per recording": config.frames or "as in each config",
                    "recordings": ", ".join(f"{n} ({how[n]})" for n in config.recordings), "fps": FPS_NOTE}
            for t in targets:
                meta[f"target: {t['name']} ({t['scope']})"] = target_sentence(t)
            meta["targets"] = targets
            write_summary(reports, out.stage, meta)
            dconfig.save(config, out.path(CONFIG_FILE))
            out.commit(keep=config.recordings)
            path = out.folder / SUMMARY_MD
    except BaseException:
        out.abort()
        raise
    seconds = elapsed()
    met = sum(1 for t in targets if t["met"])
    summary(f"runtime eval-suite: {len(reports)} recordings in {seconds / 60:.1f} min; "
            f"targets met: {met}/{len(targets)} "
            + "; ".join(f"{t['name']}: {target_sentence(t).split(':')[0]}" for t in targets) + f" -> {path}")
    return {"summary": path, "reports": reports, "targets": targets, "seconds": seconds}


def load_eval_config(path: str | os.PathLike | None, overrides: dict) -> EvalConfig:
    """:class:`EvalConfig` from an optional TOML file and command-line overrides."""
    return dconfig.load(EvalConfig, path, overrides)


def load_suite_config(path: str | os.PathLike | None, overrides: dict) -> SuiteConfig:
    """:class:`SuiteConfig` from TOML (default :data:`DEFAULT_SUITE`) and command-line overrides."""
    return dconfig.load(SuiteConfig, path if path is not None else DEFAULT_SUITE, overrides)

