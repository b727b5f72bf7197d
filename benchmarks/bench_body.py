"""Body build and posing speed: median of repeats after a warm-up.

Run: ``.venv/bin/python benchmarks/bench_body.py [--builds N] [--poses N]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from depthskel.provenance import machine_line
from synth.body import BodyModel, sample_shape
from synth.pose import sample_pose


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--builds", type=int, default=5, help="bodies to build (after one warm-up)")
    ap.add_argument("--poses", type=int, default=200, help="poses per body")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(machine_line())
    rng = np.random.default_rng(args.seed)
    BodyModel(sample_shape(rng))  # warm-up (imports, caches)
    build_ms, pose_ms, sample_ms, faces = [], [], [], []
    for _ in range(args.builds):
        t0 = time.perf_counter()
        model = BodyModel(sample_shape(rng))
        build_ms.append(1e3 * (time.perf_counter() - t0))
        faces.append(model.n_faces)
        poses = []
        for _ in range(args.poses):
            t0 = time.perf_counter()
            poses.append(sample_pose(rng))
            sample_ms.append(1e3 * (time.perf_counter() - t0))
        model.pose(poses[0])  # warm-up
        for p in poses:
            t0 = time.perf_counter()
            model.pose(p)
            pose_ms.append(1e3 * (time.perf_counter() - t0))
    print(f"body build: median {statistics.median(build_ms):.0f} ms (min {min(build_ms):.0f}, "
          f"max {max(build_ms):.0f}) over {len(build_ms)} bodies, faces median {int(statistics.median(faces))}")
    print(f"pose (FK + skinning + grounding): median {statistics.median(pose_ms):.2f} ms over {len(pose_ms)}")
    print(f"sample_pose: median {statistics.median(sample_ms):.2f} ms over {len(sample_ms)}")


if __name__ == "__main__":
    main()
