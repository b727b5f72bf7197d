"""Benchmark of the runtime pipeline: per-stage ms and frames per second for 1, 2 and 4 cameras.

A fixed recording is made from code (one mannequin turning and walking in a
ring of four Kinect v1 cameras, 640x480, 2.5 m high, Kinect depth noise),
written as ``depth-rig/1`` and read back. The classifier is
``models/forest.onnx`` when it exists, else the stand-in
``support.mannequin.SilhouetteClassifier`` (printed in the header: its cost is
not the forest's). Each camera count runs ``--warmup`` frames, then
``--repeats`` passes over the recording; the figures are medians over frames.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_runtime.py
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from depthskel.config import load
from depthskel.provenance import machine_line
from depthskel.rig import Recording
from runtime.classify import DEFAULT_MODEL, load_classifier
from runtime.config import RuntimeConfig
from runtime.timing import StageTimes
from runtime.tracker import Tracker

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from support.mannequin import Mannequin, Scene, SilhouetteClassifier, ring_rig, write_recording

REPO = Path(__file__).resolve().parents[1]


def make_recording(folder: Path, frames: int) -> Path:
    """The fixed benchmark recording: 4 cameras, one person turning while walking."""
    rig = ring_rig(4, radius=3.2)
    scenes = [Scene(people=[Mannequin(-0.5 + 1.0 * k / frames, 0.2 * np.sin(k / 5), -90 + 9.0 * k)])
              for k in range(frames)]
    return write_recording(folder, rig, scenes, noise=True, random_state=7)


def run(rec: Recording, all_frames: list[dict], classifier, cameras: list[str], warmup: int,
        repeats: int) -> StageTimes:
    """Stage times of ``cameras``, on frames read once (``all_frames``: every camera of each frame)."""
    cfg = load(RuntimeConfig, None, {"cameras": cameras})
    frames = [{c: f[c] for c in cameras if c in f} for f in all_frames]
    tracker = Tracker(rec.rig, classifier, cfg)
    for i in range(warmup):
        tracker.process(frames[i % len(frames)], i, i / rec.rig.fps)
    timed = StageTimes()
    for _ in range(repeats):
        tracker = Tracker(rec.rig, classifier, cfg)  # fresh tracks each pass: births are timed too
        for i, depth in enumerate(frames):
            tracker.process(depth, i, i / rec.rig.fps)
        timed.frames.extend(tracker.times.frames)
    return timed


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--model", default=str(DEFAULT_MODEL))
    args = ap.parse_args(argv)
    if Path(args.model).is_file():
        threads = load(RuntimeConfig, None).classify.threads
        classifier, kind = load_classifier(args.model, threads), f"forest {args.model} ({threads} onnxruntime threads)"
    else:
        classifier, kind = SilhouetteClassifier(), "STAND-IN SilhouetteClassifier (no forest model found)"
    print(machine_line() + f", OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    print(f"classifier: {kind}")
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recording(make_recording(Path(tmp) / "rec", args.frames))
        import time

        t = time.perf_counter()
        all_frames = [rec.frame(i) for i in range(rec.n_frames)]
        read_ms = (time.perf_counter() - t) / rec.n_frames / len(rec.rig.cameras) * 1e3
        print(f"recording: {rec.n_frames} frames x {len(rec.rig.cameras)} cameras 640x480; "
              f"PNG read {read_ms:.1f} ms per camera-frame (not in the figures below)")
        for n in (1, 2, 4):
            times = run(rec, all_frames, classifier, rec.rig.names[:n], args.warmup, args.repeats)
            med = times.median_ms()
            total = float(np.median(times.total_ms()))
            stages = "  ".join(f"{k} {v:.1f}" for k, v in med.items())
            print(f"{n} camera(s): {stages}  | total {total:.1f} ms/frame = {1e3 / total:.1f} fps "
                  f"(median of {len(times.frames)} frames)")


if __name__ == "__main__":
    main()
