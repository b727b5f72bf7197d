"""Benchmark of the camera network on this machine: wire size, latency, and the master's frame rate.

The recording is bench_runtime's (a ring of four Kinect v1 cameras, 640x480, 30 fps, one mannequin turning
while walking, Kinect depth noise). Three measurements:

1. bytes per camera-frame on the wire (a ``frame`` message: header and the detections' arrays, per codec)
   against the raw depth image (640x480 uint16, what a node would send without the per-camera stage) and
   the recording's PNG;
2. the master's frame rate with 2 and 4 nodes: real ``runtime node`` processes replaying as fast as they go
   (``--realtime`` off), the master in this process with the forest (``models/forest.onnx``), frames per
   second between the master's first and last output (after ``--warmup`` frames), median of ``--repeats``
   runs; nodes and master share the machine's cores;
3. latency from a node's frame time to the master's output of that frame (median, 95th percentile over
   camera-frames), nodes replaying in real time at the recording's 30 fps (faster than this machine's master:
   frames older than ``max_latency`` are skipped) and at ``--slow-fps`` (one the master keeps up with).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_network.py
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from depthskel.config import load
from depthskel.provenance import machine_line
from depthskel.rig import Recording, frame_path, read_rig, write_rig
from runtime.classify import DEFAULT_MODEL
from runtime.config import RuntimeConfig
from runtime.net import master, wire
from runtime.net.config import MasterConfig
from runtime.tracker import Tracker

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_runtime import open_recording

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from support.mannequin import bench_classifier  # noqa: E402


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wire_sizes(rec: Recording) -> None:
    """Median bytes of a camera-frame's message per codec, against the raw image and its PNG."""
    cfg = load(RuntimeConfig, None)
    sizes = {c: [] for c in wire.ENCODINGS}
    points = []
    for name in rec.rig.names:
        tracker = Tracker(rec.rig.subset([name]), None, cfg)
        for i in range(rec.n_frames):
            dets = tracker.camera_stage(name, rec.depth(name, i))
            entries, arrays = wire.detections_to_wire(dets)
            points.append(sum(len(d.cloud) for d in dets))
            head = {"type": "frame", "node": "bench", "camera": name, "frame": i, "time": i / rec.rig.fps,
                    "sent": 0.0, "clock": "wall", "detections": entries}
            for codec in wire.ENCODINGS:
                sizes[codec].append(sum(len(p) for p in wire.encode(head, arrays, codec)))
    intr = rec.rig.cameras[0].intrinsics
    raw = intr.width * intr.height * 2
    png = np.median([frame_path(rec.folder, n, i).stat().st_size for n in rec.rig.names for i in range(rec.n_frames)])
    print(f"wire: {len(points)} camera-frames, median {np.median(points):.0f} cloud voxels per camera-frame; raw depth "
          f"{raw} B, its PNG median {png:.0f} B")
    for codec, s in sizes.items():
        med = float(np.median(s))
        print(f"  {codec:13s} median {med:8.0f} B per camera-frame = {100 * med / raw:5.2f} % of raw depth "
              f"({raw / med:5.1f}x smaller), {100 * med / png:5.1f} % of the PNG")


def run_network(rec: Recording, classifier, cameras: list[str], realtime: bool, out: Path) -> dict:
    """One session: master here, one node process per camera; returns the master's summary."""
    port = _port()
    cfg = load(MasterConfig, None, {"rig": str(rec.folder), "bind": f"tcp://127.0.0.1:{port}", "out": str(out),
                                     "runtime.cameras": cameras, "idle_timeout": 60.0, "max_wait": 2.0,
                                     "node_timeout": 10.0})
    bound, result = threading.Event(), {}
    t = threading.Thread(target=lambda: result.update(master.main(cfg, classifier, bound=bound)), daemon=True)
    t.start()
    if not bound.wait(60):
        raise RuntimeError("master did not bind")
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-m", "runtime.cli", "node", "--connect", f"tcp://127.0.0.1:{port}",
                               "--replay", str(rec.folder), "--camera", c] + (["--realtime"] if realtime else []),
                              env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for c in cameras]
    for p in procs:
        p.wait(600)
    t.join(120)
    return result


def fps_after_warmup(summary: dict, warmup: int) -> float:
    """Frames per second of the master's output after the first ``warmup`` frames."""
    done = [json.loads(line)["done"] for line in Path(summary["sync"]).read_text().splitlines()]
    done = done[warmup:]
    return (len(done) - 1) / (done[-1] - done[0]) if len(done) > 1 and done[-1] > done[0] else float("nan")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--slow-fps", type=float, default=2.0,
                    help="also measure latency with the rig at this fps (one the master keeps up with)")
    ap.add_argument("--model", default=str(DEFAULT_MODEL))
    ap.add_argument("--skip-fps", action="store_true", help="measure wire sizes and latency only")
    args = ap.parse_args(argv)
    classifier, kind = bench_classifier(args.model)
    print(machine_line() + f", OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    print(f"classifier: {kind}")
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recording(open_recording(Path(tmp) / "rec", args.frames))
        print(f"recording: {rec.n_frames} frames x {len(rec.rig.cameras)} cameras 640x480 at {rec.rig.fps:g} fps")
        wire_sizes(rec)
        for n in () if args.skip_fps else (2, 4):
            runs = [run_network(rec, classifier, rec.rig.names[:n], False, Path(tmp) / f"fps{n}-{k}")
                    for k in range(args.repeats)]
            fps = [fps_after_warmup(r, args.warmup) for r in runs]
            stages = "  ".join(f"{k} {v:.1f}" for k, v in runs[-1]["stage_ms"].items())
            print(f"master, {n} nodes as fast as they go: {np.median(fps):.1f} fps (median of {len(fps)} runs: "
                  f"{', '.join(f'{f:.1f}' for f in fps)}); {runs[-1]['complete_fraction'] * 100:.0f} % frames with "
                  f"every camera; master ms/frame (median): {stages}")
        slow = Path(tmp) / "slow"
        slow.mkdir()
        for item in rec.folder.iterdir():
            (slow / item.name).symlink_to(item)
        (slow / "rig.json").unlink()
        rig = read_rig(rec.folder)
        write_rig(slow, type(rig)(cameras=rig.cameras, fps=args.slow_fps, reference=rig.reference))
        for folder, label in ((rec.folder, f"{rec.rig.fps:g} fps"), (slow, f"{args.slow_fps:g} fps")):
            for n in (2, 4):
                r = run_network(Recording(folder), classifier, rec.rig.names[:n], True, Path(tmp) / f"lat{n}-{label}")
                lat = r["latency_ms"]
                print(f"latency, {n} nodes in real time at {label}: median {lat['median']:.0f} ms, p95 "
                      f"{lat['p95']:.0f} ms over {lat['n']} camera-frames; {r['frames']} of {rec.n_frames} frames "
                      f"tracked ({r['stale']} skipped as stale: keep_up, max_latency), "
                      f"{r['complete_fraction'] * 100:.0f} % of them with every camera, {r['late']} late "
                      f"camera-frames, {sum(c['frames_received'] for c in r['cameras'].values())} camera-frames "
                      "received")


if __name__ == "__main__":
    main()
