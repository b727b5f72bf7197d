"""Benchmark: the vote aggregation of stage 7 (offset votes to joints by mean shift), per person-frame.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_votes.py [--repeats 20]

The furnished room of ``make bench`` (``benchmarks/bench_runtime.py``, rendered once into ``data/bench/``)
with two cameras is tracked with the shipped model; every person-frame's input to
:func:`runtime.votes.joints_from_votes_of_views` (each view's classified pixels' points and their votes: the
fused view, plus one per camera with ``fuse.camera_views``) is kept, then the aggregation alone is timed on
each of them: warm-up, repeats, median over repeats of the mean over the person-frames, for the joints the
default config takes from the votes and for all 15, all views at once (as the tracker runs it) and view by
view (:func:`runtime.votes.joints_from_votes` of each). The blob rules (:func:`runtime.joints.extract_joints`)
of the same views are timed beside it. Machine and commit on the first line.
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
from runtime.votes import joints_from_votes, joints_from_votes_of_views

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_runtime import REPO, furnished_recording


def captured_inputs(rec: Recording, classifier, cfg: RuntimeConfig, cameras: list[str]):
    """Each person-frame's list of views (points, offsets, weights, joints, world_from_view), and every view's
    blob-rule arguments."""
    votes_in, blobs_in = [], []
    real_votes, real_blobs = tracker_module.joints_from_votes_of_views, tracker_module.extract_joints

    def keep_votes(views, *args, **kwargs):
        if views:
            votes_in.append(list(views))
        return real_votes(views, *args, **kwargs)

    def keep_blobs(*args, **kwargs):
        blobs_in.append(args)
        return real_blobs(*args, **kwargs)

    tracker_module.joints_from_votes_of_views, tracker_module.extract_joints = keep_votes, keep_blobs
    try:
        tracker = Tracker(rec.rig.subset(cameras), classifier, cfg)
        for i in range(rec.n_frames):
            tracker.process(rec.frame(i, cameras), i, i / rec.rig.fps)
    finally:
        tracker_module.joints_from_votes_of_views, tracker_module.extract_joints = real_votes, real_blobs
    return votes_in, blobs_in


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
    args = ap.parse_args(argv)
    print(machine_line())
    cfg = load(RuntimeConfig, None)
    classifier = load_classifier(args.model, cfg.classify.threads)
    rec = Recording(furnished_recording(Path(args.work) / f"furnished-{args.frames}", args.frames))
    votes_in, blobs_in = captured_inputs(rec, classifier, cfg, rec.rig.names[:2])
    if not votes_in:
        raise SystemExit(f"bench_votes: the model {args.model} casts no votes (no vote tables in it)")
    views = [v for frame in votes_in for v in frame]
    n_votes = np.median([int(((v[3] >= 0) & (v[2] > 0)).sum()) for v in views])
    bw = cfg.joints.vote_bandwidth
    wanted = [JOINT_IDS[n] for n in cfg.joints.vote_joints]
    every_joint = list(range(len(JOINT_NAMES)))
    at_once = median_mean_ms(lambda *frame: joints_from_votes_of_views(list(frame), bw, wanted), votes_in,
                             args.repeats)
    at_once_all = median_mean_ms(lambda *frame: joints_from_votes_of_views(list(frame), bw, every_joint), votes_in,
                                 args.repeats)
    by_view = median_mean_ms(lambda p, o, w, j, t: joints_from_votes(p, o, w, j, t, bw, wanted), views, args.repeats)
    blobs = median_mean_ms(extract_joints, blobs_in, args.repeats)
    per_frame = len(views) / len(votes_in)
    print(f"furnished room, 2 cameras, {len(votes_in)} person-frames, {len(views)} views ({per_frame:.2f} a "
          f"person-frame), median {n_votes:.0f} votes a view ({len(views[0][0])} pixels in the first)")
    print(f"vote aggregation of {', '.join(cfg.joints.vote_joints)}: {at_once:.2f} ms per person-frame, all views "
          f"at once ({at_once_all:.2f} ms for all 15 joints); view by view {by_view:.2f} ms a view "
          f"({by_view * per_frame:.2f} ms per person-frame); blob rules {blobs:.2f} ms per view; {args.repeats} "
          f"repeats, median")


if __name__ == "__main__":
    main()
