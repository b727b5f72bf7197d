"""Benchmark: classify one 640x480 frame (one person at ~2.5 m, ~25,000 foreground
pixels) with each traversal (onnxruntime's graph, the compiled one of forest.compiled)
on one and two threads, votes included when the model has them. Warm-up, repeats,
median in ms; "cold" runs evict the caches before each call (64 MB written), as the
runtime's other stages do between two classifications.

    .venv/bin/python benchmarks/bench_forest.py [--model models/forest.onnx] [--data DATASET]

The frame is the dataset image whose distance is closest to 2.5 m (``--data``),
else a hand-made person (forest.testdata) at 2.5 m. Without a model file a
depth-20 forest is trained on hand-made data first (its size is printed; the
shipped model's node count is what matters for speed).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from depthskel.provenance import machine_line

ROOT = Path(__file__).resolve().parents[1]
TARGET_MS = 25.0
TARGET_PIXELS = 25_000


def frame_from_dataset(folder: Path) -> np.ndarray:
    from depthskel.dataset import Dataset
    from forest.sampling import depth_metres, foreground

    ds = Dataset(folder)
    best = None
    for _, arrays in ds.iter_shards():
        for i in range(len(arrays["depth"])):
            fg = foreground(arrays["labels"][i], arrays["depth"][i]).sum()
            score = abs(float(arrays["distance_m"][i]) - 2.5) + abs(fg - TARGET_PIXELS) / 1e5
            if best is None or score < best[0]:
                best = (score, depth_metres(arrays["depth"][i], ds.depth_scale))
        break  # the first shard is enough
    return best[1]


def toy_model(path: Path) -> None:
    from depthskel.camera import KINECT_V1
    from forest import features, onnx_export, testdata
    from forest.model import PartForest

    rng = np.random.default_rng(0)
    off = features.draw_offsets(200, 129.0, 0.25, rng)
    X, y = [], []
    for _ in range(40):
        d, lab = testdata.toy_image(KINECT_V1, rng.uniform(1.5, 4.0), rng.uniform(100, 540), rng)
        pix = np.argwhere(lab > 0)
        pix = pix[rng.choice(len(pix), min(len(pix), 3000), replace=False)]
        X.append(features.depth_features(d, pix, off))
        y.append(lab[pix[:, 0], pix[:, 1]])
    f = PartForest(offsets=off, max_depth=20, min_samples_leaf=1, random_state=0).fit(
        np.concatenate(X), np.concatenate(y)
    )
    m = onnx_export.build_model(f.tables_, off, {"training_view": "{}"})
    path.write_bytes(m.SerializeToString())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "forest.onnx"))
    ap.add_argument("--data", default=None, help="dataset to take the frame from")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    args = ap.parse_args(argv)
    from depthskel.camera import KINECT_V1
    from forest import compiled, testdata
    from forest.classifier import PartClassifier

    model = Path(args.model)
    if not model.is_file():
        model = Path(tempfile.mkdtemp()) / "toy.onnx"
        print(f"{args.model} not found: training a depth-20 toy forest -> {model}")
        toy_model(model)
    if args.data:
        depth = frame_from_dataset(Path(args.data))
        source = f"dataset {args.data}"
    else:
        depth, _ = testdata.toy_image(KINECT_V1, 2.5, 320.0, np.random.default_rng(0))
        source = "hand-made person at 2.5 m"
    pixels = np.argwhere(depth > 0).astype(np.int64)
    print(machine_line())
    meta = PartClassifier(model, threads=1, backend="onnxruntime").metadata
    print(f"model: {model} ({model.stat().st_size / 2**20:.1f} MB, {meta.get('n_trees')} trees, depth "
          f"{meta.get('depth')}, {int(meta.get('n_nodes', 0)):,} nodes, votes: {'votes' in meta})")
    print(f"frame: 640x480, {source}, {len(pixels):,} foreground pixels; every 2nd row and column "
          f"({len(pixels[(pixels % 2 == 0).all(axis=1)]):,}) as the runtime classifies")
    grid = pixels[(pixels % 2 == 0).all(axis=1)]
    junk = np.zeros(64 * 2**20 // 8)
    backends = ["onnxruntime"] + (["compiled"] if compiled.available() else [])
    for backend in backends:
        for threads in (1, 2):
            clf = PartClassifier(model, threads=threads, backend=backend)
            for name, px in (("all pixels", pixels), ("stride-2 grid", grid)):
                for cold in (False, True):
                    wall, cpu = timed(clf, depth, px, args.warmup, args.repeats, junk if cold else None)
                    print(f"{backend:11s} {threads} thread(s), {name:13s} {'cold' if cold else 'warm'}: "
                          f"median {wall:6.1f} ms (CPU {cpu:5.1f} ms)"
                          + (f"  target {TARGET_MS:.0f} ms" if name == "all pixels" and not cold else ""))


def timed(clf, depth, pixels, warmup: int, repeats: int, junk: np.ndarray | None) -> tuple[float, float]:
    """Median wall and process-CPU ms of ``predict_votes``; ``junk`` written before each call evicts the caches."""
    for _ in range(warmup):
        clf.predict_votes(depth, pixels)
    times, cpu = [], []
    for _ in range(repeats):
        if junk is not None:
            junk += 1.0
        t0, c0 = time.perf_counter(), time.process_time()
        clf.predict_votes(depth, pixels)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(times)) * 1e3, float(np.median(cpu)) * 1e3


if __name__ == "__main__":
    main()
