"""The ``forest`` command: train, eval, make-model, votes, build-views, train-frontback and info (print a model's
metadata)."""

from __future__ import annotations

import argparse
import json
import sys

from depthskel import config as dsconfig
from depthskel import version_text
from depthskel.errors import ProjectError
from forest.built_views import FACING_ERROR_DEG, MAX_SOURCE_YAW_DEG
from forest.config import ForestConfig


def _config(args) -> ForestConfig:
    return dsconfig.load(ForestConfig, args.config)


def _train(args) -> None:
    from forest import train

    train.main(_config(args), args.data, args.out, backend=args.backend, scheduler=args.scheduler,
               progress=not args.quiet)


def _eval(args) -> None:
    from forest import evaluate

    evaluate.main(_config(args), args.model, args.data, args.out, progress=not args.quiet)


def _make_model(args) -> None:
    from forest import make_model

    make_model.main(_config(args), args.work, args.out, backend=args.backend, scheduler=args.scheduler,
                    progress=not args.quiet)


def _votes(args) -> None:
    from forest import votes

    votes.main(args.model, args.data, args.out, pixels_per_image=args.pixels_per_image, seed=args.seed,
               progress=not args.quiet, max_images=args.max_images, mirror=not args.no_mirror,
               mirror_data=args.mirror_data, joint_data=args.joint_data, data_joints=args.data_joint or ())


def _build_views(args) -> None:
    from forest import built_views

    built_views.main(args.data, args.out, max_images=args.max_images, facing_error_deg=args.facing_error_deg,
                     max_source_yaw_deg=args.max_source_yaw_deg, seed=args.seed, workers=args.workers,
                     progress=not args.quiet, cameras=tuple(args.cameras), views_per_pose=args.views_per_pose)


def _train_frontback(args) -> None:
    from forest import frontback

    frontback.main(args.data, args.out, _config(args).frontback, progress=not args.quiet,
                   frontal_data=args.frontal_data or ())


def _info(args) -> None:
    from forest.classifier import read_metadata

    meta = read_metadata(args.model)
    meta.pop("offsets", None)
    print(json.dumps(meta, indent=2))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="forest", description="Per-pixel 24-part random forest on depth images.")
    parser.add_argument("--version", action="version", version=version_text("forest"))
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p, backend=True):
        p.add_argument("--config", default=None, help="forest config TOML (default: built-in defaults)")
        p.add_argument("--quiet", action="store_true", help="no progress bars")
        if backend:
            p.add_argument("--backend", default="loky", choices=("loky", "threading", "dask"),
                           help="joblib backend of tree building")
            p.add_argument("--scheduler", default=None, help="dask.distributed scheduler address (with --backend dask)")

    p = sub.add_parser("train", help="train a forest on datasets and export it to ONNX")
    p.add_argument("--data", action="append", required=True, help="dataset folder (repeatable)")
    p.add_argument("--out", required=True, help="model path, e.g. models/NAME.onnx")
    common(p)
    p.set_defaults(func=_train)

    p = sub.add_parser("eval", help="score a model on every foreground pixel of datasets")
    p.add_argument("--model", required=True)
    p.add_argument("--data", action="append", required=True)
    p.add_argument("--out", required=True, help="report folder")
    common(p, backend=False)
    p.set_defaults(func=_eval)

    p = sub.add_parser("make-model", help="generate data with synth, train, export and evaluate the shipped model")
    p.add_argument("--work", required=True, help="work folder for the generated datasets")
    p.add_argument("--out", required=True, help="model path, e.g. models/forest.onnx")
    common(p)
    p.set_defaults(func=_make_model)

    p = sub.add_parser("votes", help="store offset joint votes in a model's leaves, learnt from training datasets")
    p.add_argument("--model", required=True, help="a forest model (its votes, if any, are replaced)")
    p.add_argument("--data", action="append", required=True, help="training dataset folder (repeatable)")
    p.add_argument("--out", required=True, help="model path to write (may be --model)")
    p.add_argument("--pixels-per-image", type=int, default=1000, help="training pixels drawn per image")
    p.add_argument("--seed", type=int, default=0, help="seed of the pixel draw")
    p.add_argument("--max-images", type=int, default=0, help="use at most this many images (0: all)")
    p.add_argument("--no-mirror", action="store_true",
                   help="no tables for mirrored back views (learnt from the images that see the back)")
    p.add_argument("--mirror-data", action="append",
                   help="dataset folder whose back views teach the mirrored tables (repeatable; default --data)")
    p.add_argument("--joint-data", action="append",
                   help="dataset folder (repeatable) that teaches the front tables of every joint not named by "
                        "--data-joint (e.g. rendered images for the legs, --data rebuilt views for the upper body)")
    p.add_argument("--data-joint", action="append",
                   help="with --joint-data: a joint (name of depthskel.joints) learnt from --data (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_votes)

    p = sub.add_parser("build-views", help="rebuild a dataset's images as the runtime builds its virtual view")
    p.add_argument("--data", required=True, help="source dataset folder (synth generate)")
    p.add_argument("--out", required=True, help="dataset folder to write (resumed when it holds a finished part)")
    p.add_argument("--max-images", type=int, default=0, help="the first shards holding at most this many images "
                                                             "(0: all)")
    p.add_argument("--facing-error-deg", type=float, default=FACING_ERROR_DEG,
                   help="degrees: standard deviation of the error added to the true facing")
    p.add_argument("--max-source-yaw-deg", type=float, default=MAX_SOURCE_YAW_DEG,
                   help="degrees: images of a person turned farther from their camera are left out")
    p.add_argument("--cameras", type=int, nargs=2, default=(1, 1), metavar=("FEWEST", "MOST"),
                   help="fuse this many views of one pose (a dataset made with synth bodies.views_per_pose >= "
                        "FEWEST) as the runtime fuses a person's cameras; 1 1 (default): every image on its own")
    p.add_argument("--views-per-pose", type=int, default=1, help="fused views made of each pose (with --cameras)")
    p.add_argument("--seed", type=int, default=0, help="root seed of the facing errors")
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_build_views)

    p = sub.add_parser("train-frontback", help="train the front/back classifier of one camera's depth of a person "
                                               "(forest/frontback.py) on datasets of every yaw")
    p.add_argument("--data", action="append", required=True, help="dataset folder (repeatable)")
    p.add_argument("--frontal-data", action="append", help="mostly frontal dataset folder (repeatable): its back "
                   "views and frontback.train_front_keep of its front views")
    p.add_argument("--out", required=True, help="model path, e.g. models/frontback.onnx")
    common(p, backend=False)
    p.set_defaults(func=_train_frontback)

    p = sub.add_parser("info", help="print a model's metadata")
    p.add_argument("--model", required=True)
    p.set_defaults(func=_info)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except ProjectError as exc:
        print(f"forest: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
