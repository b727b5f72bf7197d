"""Benchmark of the runtime pipeline end to end: per-stage ms and frames per second for 1, 2 and 4 cameras.

Two scenes:

- **furnished room** (the first line, what users see): the room of ``make demo``
  (``configs/record/demo.toml``: walls, table, chair, plant, boxes, the coat
  stand; one person walking, turning, moving the arms), rendered by
  ``synth record`` with four cameras (the 1- and 2-camera runs use the first
  cameras of the same scene) into ``data/bench/`` (kept: a later run reuses it);
- **open scene** (second line): a mannequin turning and walking in a ring of
  four cameras with a floor and nothing else (``support.mannequin``).

Each camera count runs over the recording as ``runtime track`` does: a fresh
tracker (the background model learns the room from the first frame), the PNG
frames decoded ahead by the reader pool (:mod:`runtime.reader`), ``read`` being
the time the pipeline waited for a decoded frame. ``--warmup`` passes go first,
then ``--repeats`` timed passes; stage figures are medians over frames, fps is
frames over the wall time of a whole pass (median of the passes), and
``detect/cam`` is the median per-camera detection time (``Tracker.camera_times``:
wall, and CPU of the camera's thread) over the frames after the first
``--learned-after``; "CPU of all threads" is the process's CPU time per frame
(on a host shared with other jobs wall times grow, CPU times much less). The classifier is
``models/forest.onnx`` when it exists, else the stand-in
``support.mannequin.SilhouetteClassifier`` (printed in the header).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_runtime.py
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from depthskel.config import load
from depthskel.provenance import machine_line
from depthskel.rig import Recording
from runtime.camera_process import CameraStageProcess, InlineCameraStages
from runtime.classify import DEFAULT_MODEL
from runtime.config import RuntimeConfig
from runtime.reader import FrameReader
from runtime.timing import StageTimes
from runtime.tracker import Tracker

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from support.mannequin import (
    Mannequin,
    Scene,
    bench_classifier,
    ring_rig,
    write_recording,
)

REPO = Path(__file__).resolve().parents[1]
FURNISHED = REPO / "configs" / "record" / "demo.toml"


def furnished_recording(folder: Path, frames: int) -> Path:
    """The demo's furnished room seen by four cameras (rendered once, then reused)."""
    from depthskel.config import load as load_config
    from synth import record

    cfg = load_config(record.RecordConfig, FURNISHED, {"cameras.count": 4, "frames": frames})
    return record.main(cfg, folder, progress=False)


def open_recording(folder: Path, frames: int) -> Path:
    """The open scene: 4 cameras, one mannequin turning while walking, a floor and nothing else."""
    rig = ring_rig(4, radius=3.2)
    scenes = [Scene(people=[Mannequin(-0.5 + 1.0 * k / frames, 0.2 * np.sin(k / 5), -90 + 9.0 * k)])
              for k in range(frames)]
    return write_recording(folder, rig, scenes, noise=True, random_state=7)


def one_pass(rec: Recording, classifier, cfg: RuntimeConfig) -> tuple[Tracker, float]:
    """A fresh tracker over the whole recording with the reader pool, as ``runtime track`` runs it
    (:meth:`Tracker.process_stream`); (tracker, wall seconds)."""
    tracker = Tracker(rec.rig, classifier, cfg)
    # the camera-stage worker is started before the clock (a live rig starts it once)
    stages = CameraStageProcess(tracker) if cfg.camera_process else InlineCameraStages(tracker)
    try:
        start, cpu = time.perf_counter(), time.process_time()
        worker_cpu = stages.cpu_seconds()
        with FrameReader(rec, tracker.cameras, None, cfg.reader_threads) as reader:
            def source(frames):
                for i in range(rec.n_frames):
                    with tracker.times("read"):
                        _, depth = next(frames)
                    yield i, i / rec.rig.fps, depth

            for _ in tracker.process_stream(source(iter(reader)), stages):
                pass
        wall = time.perf_counter() - start
        tracker.cpu_s = time.process_time() - cpu + stages.cpu_seconds() - worker_cpu
    finally:
        stages.close()
    return tracker, wall


def run(rec: Recording, classifier, cameras: list[str], warmup: int, repeats: int, learned_after: int,
        background: bool = True, settings: dict | None = None) -> dict:
    """Stage medians, per-camera detection and end-to-end fps of ``cameras`` over ``rec``
    (``settings``: RuntimeConfig overrides, dotted keys)."""
    cfg = load(RuntimeConfig, None, {**(settings or {}), "cameras": cameras, "background.enabled": background})
    for _ in range(warmup):
        one_pass(rec, classifier, cfg)
    timed, walls, cpus, detect, detect_cpu = StageTimes(), [], [], [], []
    for _ in range(repeats):
        tracker, wall = one_pass(rec, classifier, cfg)
        timed.frames.extend(tracker.times.frames)
        walls.append(wall)
        cpus.append(tracker.cpu_s)
        per_frame = len(tracker.cameras)
        later = [t for k, t in enumerate(tracker.camera_times) if k // per_frame >= learned_after]
        detect.extend(t[2] for t in later)
        detect_cpu.extend(t[3] for t in later)
    return {"times": timed, "fps": rec.n_frames / float(np.median(walls)),
            "cpu_ms": float(np.median(cpus)) / rec.n_frames * 1e3,
            "detect_per_camera": float(np.median(detect)) if detect else float("nan"),
            "detect_cpu_per_camera": float(np.median(detect_cpu)) if detect_cpu else float("nan")}


def parse_settings(items: list[str]) -> dict:
    """``KEY=VALUE`` strings (TOML values) as RuntimeConfig overrides; SystemExit naming a malformed one."""
    from depthskel.config import tomllib  # tomli on Python 3.10

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key:
                raise ValueError
            out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except (ValueError, tomllib.TOMLDecodeError):
            raise SystemExit(f"bench_runtime: --set {item!r}: expected KEY=VALUE with a TOML value, "
                             "e.g. fuse.fit_views=false") from None
    return out


def line(name: str, n: int, result: dict) -> str:
    times = result["times"]
    med = times.median_ms()
    total = float(np.median(times.total_ms()))
    stages = "  ".join(f"{k} {v:.1f}" for k, v in med.items())
    return (
        f"{name}, {n} camera(s): {stages}  | frame {total:.1f} ms (median); "
        f"detect/cam {result['detect_per_camera']:.1f}"
        f" ms (CPU {result['detect_cpu_per_camera']:.1f}); end to end {result['fps']:.1f} fps; CPU of all threads "
        f"{result['cpu_ms']:.1f} ms/frame"
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=45, help="frames of each recording (the demo has 45)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed passes first")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes")
    ap.add_argument("--learned-after", type=int, default=5, help="frames before detect/cam is measured")
    ap.add_argument("--cameras", default="1,2,4", help="camera counts to run")
    ap.add_argument("--work", default=str(REPO / "data" / "bench"), help="folder of the furnished recording")
    ap.add_argument("--no-open", action="store_true", help="skip the open scene")
    ap.add_argument("--no-background", action="store_true", help="also run the furnished room without the background")
    ap.add_argument("--model", default=str(DEFAULT_MODEL))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a runtime setting for every run, TOML value (e.g. fuse.fit_views=false); repeatable")
    args = ap.parse_args(argv)
    settings = parse_settings(args.set)
    counts = [int(c) for c in args.cameras.split(",") if c]
    classifier, kind = bench_classifier(args.model)
    print(machine_line() + f", OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    print(f"classifier: {kind}; {args.warmup} warm-up + {args.repeats} timed passes; PNG decoding included "
          f"(reader pool of {load(RuntimeConfig, None).reader_threads} threads)"
          + (f"; settings {settings}" if settings else ""))
    rec = Recording(furnished_recording(Path(args.work) / f"furnished-{args.frames}", args.frames))
    print(f"furnished room: {FURNISHED.relative_to(REPO)} with 4 cameras, {rec.n_frames} frames, "
          f"640x480 Kinect v1 noise, in {rec.folder}")
    for n in counts:
        print(line("furnished", n, run(rec, classifier, rec.rig.names[:n], args.warmup, args.repeats,
                                        args.learned_after, settings=settings)), flush=True)
        if args.no_background:
            print(line("furnished --no-background", n, run(rec, classifier, rec.rig.names[:n], args.warmup,
                                                           args.repeats, args.learned_after, False)), flush=True)
    if not args.no_open:
        with tempfile.TemporaryDirectory() as tmp:
            rec = Recording(open_recording(Path(tmp) / "rec", args.frames))
            for n in counts:
                print(line("open scene", n, run(rec, classifier, rec.rig.names[:n], args.warmup, args.repeats,
                                                 args.learned_after, settings=settings)), flush=True)


if __name__ == "__main__":
    main()
