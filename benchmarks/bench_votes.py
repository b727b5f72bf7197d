"""Benchmark: the vote aggregation of stage 7 (offset votes to joints by mean shift), per person-frame.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_votes.py [--repeats 20]

The furnished room of ``make bench`` (``benchmarks/bench_runtime.py``, rendered once into ``data/bench/``)
with two cameras (``--cameras``) is tracked with the shipped model; every view's input to
:func:`runtime.votes.joints_from_votes` (the classified pixels' points and their votes) is kept, then the
aggregation alone is timed on each of them: warm-up, repeats, median over repeats of the mean over the
views, for the joints the default config takes from the votes and for all 15. A person-frame has one view,
the fused one, plus one per camera with ``fuse.camera_views``: the per-person-frame figure is the per-view
one times the views per person-frame. The blob rules (:func:`runtime.joints.extract_joints`) of the same
views are timed beside it. Machine and commit on the first line.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import runtime.tracker as tracker_module
from depthskel.config import load
from depthskel.joints import JOINT_IDS, JOINT_NAMES
from depthskel.provenance import machine_line
from depthskel.rig import Recording
from runtime.classify import DEFAULT_MODEL, load_classifier
from runtime.config import RuntimeConfig
from runtime.joints import extract_joints
from runtime.tracker import Tracker
from runtime.votes import joints_from_votes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_runtime import REPO, furnished_recording


def captured_inputs(rec: Recording, classifier, cfg: RuntimeConfig, cameras: list[str]):
    """Each person-frame's (points, offsets, weights, joints, world_from_view) and blob-rule arguments."""
    votes_in, blobs_in = [], []
    real_votes, real_blobs = tracker_module.joints_from_votes, tracker_module.extract_joints

    def keep_votes(*args, **kwargs):
        votes_in.append(args[:5])
        return real_votes(*args, **kwargs)

    def keep_blobs(*args, **kwargs):
        blobs_in.append(args)
        return real_blobs(*args, **kwargs)

    tracker_module.joints_from_votes, tracker_module.extract_joints = keep_votes, keep_blobs
    person_frames = 0
    try:
        tracker = Tracker(rec.rig.subset(cameras), classifier, cfg)
        for i in range(rec.n_frames):
            tracker.process(rec.frame(i, cameras), i, i / rec.rig.fps)
            person_frames += len(tracker.last_views)
    finally:
        tracker_module.joints_from_votes, tracker_module.extract_joints = real_votes, real_blobs
    return votes_in, blobs_in, person_frames


def median_mean_ms(fn, inputs, repeats: int, warmup: int = 1) -> float:
    """Median over ``repeats`` passes of the mean ms of ``fn(*x)`` over ``inputs``."""
    for _ in range(warmup):
        for x in inputs:
            fn(*x)
    passes = []
    for _ in range(repeats):
        start = time.perf_counter()
        for x in inputs:
            fn(*x)
        passes.append((time.perf_counter() - start) * 1e3 / max(len(inputs), 1))
    return float(np.median(passes))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--frames", type=int, default=45, help="frames of the furnished recording")
    ap.add_argument("--work", default=str(REPO / "data" / "bench"), help="folder of the furnished recording")
    ap.add_argument("--model", default=str(DEFAULT_MODEL))
    ap.add_argument("--cameras", type=int, default=2, help="cameras of the furnished recording (1-4)")
    args = ap.parse_args(argv)
    print(machine_line())
    cfg = load(RuntimeConfig, None)
    classifier = load_classifier(args.model, cfg.classify.threads, cfg.classify.backend)
    rec = Recording(furnished_recording(Path(args.work) / f"furnished-{args.frames}", args.frames))
    votes_in, blobs_in, person_frames = captured_inputs(rec, classifier, cfg, rec.rig.names[:args.cameras])
    if not votes_in:
        raise SystemExit(f"bench_votes: the model {args.model} casts no votes (no vote tables in it)")
    n_votes = np.median([int(((x[3] >= 0) & (x[2] > 0)).sum()) for x in votes_in])
    bw = cfg.joints.vote_bandwidth
    wanted = [JOINT_IDS[n] for n in cfg.joints.vote_joints]
    default = median_mean_ms(lambda p, o, w, j, t: joints_from_votes(p, o, w, j, t, bw, wanted), votes_in,
                             args.repeats)
    every = median_mean_ms(lambda p, o, w, j, t: joints_from_votes(p, o, w, j, t, bw, list(range(len(JOINT_NAMES)))),
                           votes_in, args.repeats)
    blobs = median_mean_ms(extract_joints, blobs_in, args.repeats)
    views = len(votes_in) / max(person_frames, 1)
    print(f"furnished room, {args.cameras} camera(s), {person_frames} person-frames, {len(votes_in)} views "
          f"({views:.2f} a person-frame), median {n_votes:.0f} votes a view "
          f"({len(votes_in[0][0])} pixels in the first)")
    print(f"vote aggregation: {default:.2f} ms per view for {', '.join(cfg.joints.vote_joints)} "
          f"({default * views:.2f} ms per person-frame); {every:.2f} ms per view for all 15 joints; blob rules "
          f"{blobs:.2f} ms per view; {args.repeats} repeats, median")


if __name__ == "__main__":
    main()
