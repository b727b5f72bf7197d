"""Benchmark: the front/back classifier of stage 4 (forest/frontback.py), per person-frame and camera.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_frontback.py [--recording DIR] [--repeats 20]

A one-camera recording (default: the suite's cameras_1 under ``data/eval/``, made by ``runtime eval-suite
--recordings cameras_1``) is tracked with the shipped models; every detection the classifier is asked about is
kept (its pixels, depths and stride), then the crop (:func:`forest.frontback.crop_features`) and the
classification (:meth:`forest.frontback.FrontBackClassifier.p_front`) are timed on each of them: warm-up,
repeats, median over repeats of the mean over the crops. With one camera the classifier runs once per
person-frame (the two candidate views are always mirror images); with k cameras on one side, k crops in one
call. Machine and commit on the first line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import runtime.tracker as tracker_module
from depthskel.config import load
from depthskel.provenance import machine_line
from depthskel.rig import Recording
from forest.frontback import load_frontback
from runtime.classify import DEFAULT_MODEL, load_classifier
from runtime.config import RuntimeConfig
from runtime.tracker import Tracker

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_votes import median_mean_ms

REPO = Path(__file__).resolve().parents[1]


def captured_crops(rec: Recording, classifier, cfg: RuntimeConfig) -> list[tuple]:
    """The (pixels, depths, stride) of every crop the tracker classifies front/back over the recording."""
    kept = []
    real = tracker_module.crop_features

    def keep(pixels, depth_m, stride):
        kept.append((pixels.copy(), np.asarray(depth_m).copy(), stride))
        return real(pixels, depth_m, stride)

    tracker_module.crop_features = keep
    try:
        tracker = Tracker(rec.rig, classifier, cfg)
        for i in range(rec.n_frames):
            tracker.process(rec.frame(i), i, i / rec.rig.fps)
    finally:
        tracker_module.crop_features = real
    return kept


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    found = sorted((REPO / "data" / "eval").glob("cameras_1-*"))
    ap.add_argument("--recording", default=str(found[0]) if found else "",
                    help="a one-camera depth-rig/1 recording (default: data/eval/cameras_1-*)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--model", default=str(DEFAULT_MODEL))
    args = ap.parse_args(argv)
    if not args.recording or not Path(args.recording).is_dir():
        raise SystemExit("bench_frontback: no recording; make one with: runtime eval-suite --recordings cameras_1 "
                         "--methods single-detect (or give --recording)")
    print(machine_line())
    cfg = load(RuntimeConfig, None)
    classifier = load_classifier(args.model, cfg.classify.threads, cfg.classify.backend)
    rec = Recording(args.recording)
    crops = captured_crops(rec, classifier, cfg)
    if not crops:
        raise SystemExit(f"bench_frontback: {args.recording}: the tracker asked the classifier about no one")
    model = load_frontback(cfg.frontalize.frontback_model)
    crop_ms = median_mean_ms(tracker_module.crop_features, crops, args.repeats)
    feats = [(tracker_module.crop_features(*c)[None],) for c in crops]
    predict_ms = median_mean_ms(model.p_front, feats, args.repeats)
    print(f"{Path(args.recording).name}: {len(crops)} crops over {rec.n_frames} frames, median "
          f"{np.median([len(c[0]) for c in crops]):.0f} pixels a crop")
    print(f"front/back: crop {crop_ms:.3f} ms, classification {predict_ms:.3f} ms, together {crop_ms + predict_ms:.3f} "
          f"ms per crop (one camera: per person-frame); {args.repeats} repeats, median")


if __name__ == "__main__":
    main()
