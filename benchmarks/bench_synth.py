"""Benchmark of ``synth generate``'s hot path: images per second for ONE worker.

640x480 images, Kinect v1 noise on, the default config (bodies built every
``images_per_body`` images, shard compression included). After a warm-up
shard, the median over repeats of whole shards is reported, with a
breakdown per stage (posing, rendering, noise, depth conversion and
compression, body building) and the process's peak memory.

Usage::

    python benchmarks/bench_synth.py [--images 48] [--repeats 3] [--llvmpipe-threads 1]

``--llvmpipe-threads`` sets LP_NUM_THREADS, the rasterizer threads of Mesa's
software renderer (synth.render defaults it to 1; 0 rasterises in the
calling thread; unset, Mesa starts one per core).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--images", type=int, default=48, help="images per timed shard (default 48)")
    parser.add_argument("--repeats", type=int, default=3, help="timed shards (default 3)")
    parser.add_argument("--llvmpipe-threads", type=int, default=None, help="LP_NUM_THREADS for Mesa llvmpipe")
    parser.add_argument("--noise", default="kinect_v1", choices=("kinect_v1", "kinect_v2", "none"))
    args = parser.parse_args(argv)
    if args.llvmpipe_threads is not None:
        os.environ["LP_NUM_THREADS"] = str(args.llvmpipe_threads)
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    import numpy as np

    import synth.render  # noqa: F401  (sets the rendering environment defaults)
    from depthskel import config as cfglib
    from depthskel.io import npz_bytes
    from depthskel.provenance import machine_line, peak_memory_mb
    from synth import generate
    from synth.body import BodyModel, sample_shape
    from synth.noise import apply_noise
    from synth.pose import sample_pose
    from synth.views import sample_view

    cfg = cfglib.load(generate.SynthConfig, ROOT / "configs" / "synth" / "default.toml", {"noise.model": args.noise})
    intr = cfg.camera.intrinsics()
    print(machine_line() + f", numpy {np.__version__}")
    print(
        f"config: {intr.width}x{intr.height}, noise {cfg.noise.model}, images_per_body {cfg.bodies.images_per_body}, "
        f"views_per_pose {cfg.bodies.views_per_pose}, zlib level {cfg.output.compress_level}, "
        f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', '(Mesa default)')}"
    )

    # Warm-up: GL context, shader compilation, first body.
    npz_bytes(generate.render_shard(cfg, 0, 0, 0, 8), cfg.output.compress_level)

    rates, cpu_rates = [], []
    for r in range(args.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        arrays = generate.render_shard(cfg, 0, 1 + r, 0, args.images)
        data = npz_bytes(arrays, cfg.output.compress_level)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        rates.append(args.images / seconds)
        cpu_rates.append(args.images / cpu)
        print(
            f"  repeat {r}: {args.images} images in {seconds:.2f} s wall, {cpu:.2f} s CPU: "
            f"{rates[-1]:.1f} images/s wall, {cpu_rates[-1]:.1f} images per CPU-second; shard {len(data) / 1e6:.1f} MB"
        )
    print(f"images/s, one worker, median of {args.repeats}: {statistics.median(rates):.1f} wall-clock")
    print(
        "images per CPU-second (all threads of the process, robust to a busy machine), median: "
        f"{statistics.median(cpu_rates):.1f}"
    )
    print(f"load average during the run: {os.getloadavg()[0]:.2f}")

    # Per-stage breakdown on the same kind of work.
    rng = np.random.default_rng(0)
    renderer = generate._renderer_for(cfg.camera)
    t0 = time.process_time()
    body = BodyModel(sample_shape(rng))
    t_build = time.process_time() - t0
    n = 30
    stages = {"pose": [], "view": [], "render": [], "noise": [], "to_uint16": []}
    depth_stack = np.zeros((n, intr.height, intr.width), np.uint16)
    label_stack = np.zeros((n, intr.height, intr.width), np.uint8)
    clock = time.process_time  # CPU time: stage costs without other processes' interference
    for i in range(n):
        t = clock()
        posed = body.pose(sample_pose(rng))
        stages["pose"].append(clock() - t)
        t = clock()
        view = sample_view(posed.joints, posed.heading_rad, cfg.views, rng)
        stages["view"].append(clock() - t)
        t = clock()
        depth, labels = renderer.render(posed, view.world_from_camera)
        stages["render"].append(clock() - t)
        t = clock()
        depth, labels = apply_noise(depth, labels, intr, cfg.noise, rng)
        stages["noise"].append(clock() - t)
        t = clock()
        depth_stack[i] = np.clip(np.rint(depth / intr.depth_scale), 0, 65535).astype(np.uint16)
        label_stack[i] = labels
        stages["to_uint16"].append(clock() - t)
    t = clock()
    npz_bytes({"depth": depth_stack, "labels": label_stack}, cfg.output.compress_level)
    t_zip = (clock() - t) / n
    print(
        "per image, median CPU ms: "
        + ", ".join(f"{k} {1e3 * statistics.median(v):.1f}" for k, v in stages.items())
        + f", compression {1e3 * t_zip:.1f}, body build {1e3 * t_build:.0f} once per "
        f"{cfg.bodies.images_per_body} images "
        f"({1e3 * t_build / cfg.bodies.images_per_body:.1f} per image)"
    )
    peak = peak_memory_mb()["self"]
    print(f"peak memory (ru_maxrss): {peak:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
