"""Benchmark: the virtual view of one person (stage 5), points against surfaces, 1 / 2 / 4 cameras.

    .venv/bin/python benchmarks/bench_virtual.py [--repeats 30]

A hand-made person (tests/support/mannequin.py) ray-cast with Kinect v1 noise into 1, 2 or 4 Kinect v1
cameras 3.5 m away, detected and fused as the runtime does; then the virtual view is rendered from the front
with each renderer. Surfaces are timed with their meshing (made once per person-frame in the tracker).
Warm-up, repeats, median ms per person-frame; machine and commit on the first line.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from depthskel.camera import world_from_camera_look_at
from depthskel.config import load
from depthskel.provenance import machine_line
from runtime.cloud import camera_cloud, camera_stride
from runtime.config import RuntimeConfig
from runtime.detect import detect_people
from runtime.fuse import fuse
from runtime.virtual import SurfacePatch, camera_patch, render_surfaces, render_virtual

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from support.mannequin import Mannequin, Scene, render, ring_rig


def person_views(n_cameras: int, cfg: RuntimeConfig):
    """The fused person seen by ``n_cameras`` and the cameras' rig."""
    rig = ring_rig(n_cameras)
    scene = Scene(people=[Mannequin(0.0, 0.0, -60.0)])
    dets = {}
    for k, cam in enumerate(rig.cameras):
        depth, _ = render(scene, cam, noise=True, random_state=k)
        dets[cam.name] = detect_people(camera_cloud(depth, cam.name, cam.intrinsics, cam.world_from_camera,
                                                    cfg.cloud), cfg.detect)
    (person,) = fuse(dets, rig.names, cfg.fuse)
    return person, rig


def patches_of(person, rig, cfg: RuntimeConfig) -> list[SurfacePatch]:
    """The tracker's meshing (runtime.virtual.camera_patch) without its floor-spill step."""
    bg = cfg.background
    return [camera_patch(d.camera, d.points_cam, d.pixels, d.points_world, rig.camera(d.camera).intrinsics.fx,
                         camera_stride(cfg.cloud, rig.camera(d.camera).intrinsics), cfg.virtual,
                         (bg.sigma_a, bg.sigma_b, bg.sigma_z0))
            for d in person.detections]


def median_ms(fn, repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args(argv)
    print(machine_line())
    cfg = load(RuntimeConfig, None)
    intr = ring_rig(1).cameras[0].intrinsics
    wfv = world_from_camera_look_at(np.array([3.1 * np.cos(np.radians(-60)), 3.1 * np.sin(np.radians(-60)), 1.7]),
                                    np.array([0.0, 0.0, 1.0]))
    for n in (1, 2, 4):
        person, rig = person_views(n, cfg)
        points = median_ms(lambda p=person: render_virtual(p.cloud, wfv, intr, cfg.virtual), args.repeats)
        surfaces = median_ms(
            lambda p=person, r=rig: render_surfaces(patches_of(p, r, cfg), wfv, intr, cfg.virtual), args.repeats)
        print(f"{n} camera(s): points {points:.2f} ms, surfaces {surfaces:.2f} ms (meshing included) per "
              f"person-frame; difference {surfaces - points:+.2f} ms; {args.repeats} repeats, median")


if __name__ == "__main__":
    main()
