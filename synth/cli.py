"""The ``synth`` command: ``synth generate``, ``synth preview``, ``synth demo``, ``synth record``.

Each subcommand is one ``_add_<name>(subparsers)`` function that declares its
arguments and sets ``handler``; a handler only turns arguments into a call of
a module-level ``main``-style function. Adding a subcommand is adding one such
function to :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from depthskel import version_text
from depthskel.errors import ProjectError

# Headless rendering: EGL unless the user chose another PyOpenGL platform.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def _add_generate(sub) -> None:
    p = sub.add_parser("generate", help="render a labelled synthetic depth dataset (resumable)")
    p.add_argument(
        "--config", default=None, help="TOML config (default: built-in defaults, see configs/synth/default.toml)"
    )
    p.add_argument("--out", required=True, help="dataset folder")
    p.add_argument("--images", type=int, required=True, help="number of images")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help="parallel workers (default 1)")
    p.add_argument(
        "--backend", default="loky", choices=("loky", "threading", "dask"), help="joblib backend (default loky)"
    )
    p.add_argument("--scheduler", default=None, help="dask.distributed scheduler address (with --backend dask)")
    p.add_argument("--bvh", default=None, help="folder of .bvh motions to mix into the poses")
    p.add_argument("--overwrite", action="store_true", help="start afresh in a folder made with another config or seed")

    def handler(args) -> int:
        from synth import generate

        generate.main(
            args.config,
            args.out,
            images=args.images,
            seed=args.seed,
            workers=args.workers,
            backend=args.backend,
            scheduler=args.scheduler,
            bvh=args.bvh,
            overwrite=args.overwrite,
        )
        return 0

    p.set_defaults(handler=handler)


def _add_preview(sub) -> None:
    p = sub.add_parser("preview", help="contact sheet PNG of a dataset's first images")
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--n", type=int, default=24, help="number of images (default 24)")

    def handler(args) -> int:
        from depthskel.progress import summary
        from synth import preview

        if args.n < 1:
            raise ProjectError(f"arguments: key 'n' is {args.n}; expected an integer >= 1")
        path = preview.main(args.dataset, args.out, n=args.n)
        summary(f"synth preview: {args.n} images -> {path}")
        return 0

    p.set_defaults(handler=handler)


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="small default dataset and its contact sheet")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--images", type=int, default=24, help="number of images (default 24)")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")

    def handler(args) -> int:
        from depthskel.progress import summary
        from synth import preview

        data, sheet = preview.demo(args.out, images=args.images, seed=args.seed)
        summary(f"synth demo: dataset {data}, contact sheet {sheet}")
        return 0

    p.set_defaults(handler=handler)


def _add_record(sub) -> None:
    p = sub.add_parser("record", help="multi-camera depth-rig/1 recording with ground-truth skeletons (resumable)")
    p.add_argument("--config", required=True, help="TOML config (see configs/record/)")
    p.add_argument("--out", required=True, help="recording folder")
    p.add_argument("--seed", type=int, default=None, help="scene seed (default: the config's, >= 5,000,000)")
    p.add_argument("--overwrite", action="store_true", help="start afresh in a folder made with another config or seed")

    def handler(args) -> int:
        from synth import record

        record.main(args.config, args.out, seed=args.seed, overwrite=args.overwrite)
        return 0

    p.set_defaults(handler=handler)


def _add_derive_poses(sub) -> None:
    p = sub.add_parser("derive-poses", help="pose set (.npz of joint rotations) from a folder of BVH motions")
    p.add_argument("bvh_dir", help="folder of .bvh files (searched recursively)")
    p.add_argument("--out", required=True, help="pose-set .npz to write")
    p.add_argument("--step", type=int, default=4, help="every step-th frame of each file (default 4)")
    p.add_argument("--exclude-subject", type=int, action="append", default=[],
                   help="CMU subject number left out (repeatable; files named <subject>_<trial>.bvh)")
    p.add_argument("--only-subject", type=int, action="append", default=[], help="keep only these subjects")
    p.add_argument("--max-poses", type=int, default=0, help="at most this many source frames (0 = all)")
    p.add_argument("--no-mirror", action="store_true", help="do not add the left-right mirror of each pose")

    def handler(args) -> int:
        from synth import poseset

        if args.step < 1 or args.max_poses < 0:
            raise ProjectError(f"arguments: step {args.step} / max-poses {args.max_poses}; expected step >= 1, "
                               "max-poses >= 0")
        files = poseset.select_files(args.bvh_dir, args.exclude_subject, args.only_subject)
        poseset.derive(files, Path(args.out), step=args.step, mirror=not args.no_mirror, max_poses=args.max_poses)
        return 0

    p.set_defaults(handler=handler)


SUBCOMMANDS = [_add_generate, _add_preview, _add_demo, _add_record, _add_derive_poses]
"""Functions that each add one subcommand to the parser."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="synth", description="Synthetic labelled depth images of procedural people.")
    parser.add_argument("--version", action="version", version=version_text("synth"))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``synth`` console command; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except ProjectError as exc:
        print(f"synth {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"synth {args.command}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
