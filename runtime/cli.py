"""The ``runtime`` command.

- ``runtime track RECORDING --out DIR [...]``: skeletons of a recording;
- ``runtime eval RECORDING --out DIR [--methods ...] [--model M]``: every method scored against ``gt.jsonl``;
- ``runtime eval --pred skeletons.jsonl RECORDING --out DIR [--name NAME]``: score an existing output;
- ``runtime eval-suite [--config configs/eval/suite.toml] --out reports/eval [--model M]``: the whole suite;
- ``runtime fidelity RECORDING --out DIR``: the virtual view against the ideal one (true body, same camera).
- ``runtime oracle RECORDING... --out DIR``: the pipeline's error with ground-truth labels and offset votes.
- ``runtime import rosbag|realsense|tum SOURCE... --out REC``, ``runtime calibrate-floor REC``,
  ``runtime export SKELETONS --format bvh|csv --out FILE``: see runtime/formats/.
- ``runtime node --connect tcp://MASTER:PORT (--replay REC --camera NAME [--realtime] | --realsense [SERIAL]
  --camera NAME)``: one camera of a network (docs/NETWORK.md);
- ``runtime master --rig RIG.json --bind tcp://*:PORT --out DIR [--publish tcp://*:PORT2]``: the network's master.
"""

from __future__ import annotations

import argparse
import logging
import sys

from depthskel import version_text
from depthskel.config import load
from depthskel.errors import Interrupted, ProjectError, exit_code
from runtime.config import RuntimeConfig


def _track(args) -> int:
    from runtime import track

    overrides = {
        "recording": args.recording,
        "out": args.out,
        "model": args.model,
        "cameras": [c for c in args.cameras.split(",") if c] if args.cameras else None,
        "video": True if args.video else None,
        "fuse.icp": True if args.icp else None,
        "frontalize.enabled": False if args.no_frontalize else None,
        "max_frames": args.max_frames,
        "max_frame_gap": args.max_gap,
        "background.enabled": False if args.no_background else None,
        "background.file": args.background,
    }
    if args.single_view:
        overrides["method"] = "single-detect"
        overrides["single_view"] = args.single_view
    if args.method:
        overrides["method"] = args.method
    config = load(RuntimeConfig, args.config, overrides)
    track.main(config, rerun=args.rerun)
    return 0


def _methods_arg(value: str | None) -> list[str] | None:
    from runtime.evaluation.evaluate import check_methods

    if value is None:
        return None
    names = [m.strip() for m in value.split(",") if m.strip()]
    check_methods(names, "command line", "--methods")
    return names


def _eval(args) -> int:
    from runtime.evaluation import evaluate

    overrides = {
        "recording": args.recording,
        "out": args.out,
        "methods": _methods_arg(args.methods),
        "model": args.model,
        "pred": args.pred,
        "name": args.name,
        "max_frames": args.max_frames,
    }
    evaluate.main(evaluate.load_eval_config(args.config, overrides))
    return 0


def _eval_suite(args) -> int:
    from runtime.evaluation import evaluate

    overrides = {
        "out": args.out,
        "model": args.model,
        "methods": _methods_arg(args.methods),
        "recordings": [r for r in args.recordings.split(",") if r] if args.recordings else None,
        "frames": args.frames,
        "work": args.work,
    }
    evaluate.suite_main(evaluate.load_suite_config(args.config, overrides))
    return 0


def _fidelity(args) -> int:
    from runtime.evaluation import fidelity

    overrides = {
        "recording": args.recording,
        "out": args.out,
        "model": args.model,
        "renderers": [r for r in args.renderers.split(",") if r] if args.renderers else None,
        "camera_counts": [int(k) for k in args.cameras.split(",") if k] if args.cameras else None,
        "max_frames": args.max_frames,
    }
    fidelity.main(load(fidelity.FidelityConfig, args.config, overrides))
    return 0


def _oracle(args) -> int:
    from runtime.evaluation import oracle

    overrides = {
        "recordings": list(args.recordings) or None,
        "out": args.out,
        "frames": args.frames,
        "modes": [m for m in args.modes.split(",") if m] if args.modes else None,
        "methods": [m for m in args.methods.split(",") if m] if args.methods else None,
    }
    oracle.main(load(oracle.OracleConfig, args.config, overrides))
    return 0


def _node(args) -> int:
    from runtime.net import node
    from runtime.net.config import NodeConfig

    overrides = {
        "connect": args.connect,
        "replay": args.replay,
        "camera": args.camera,
        "realtime": True if args.realtime else None,
        "realsense": True if args.realsense is not None else None,
        "serial": args.realsense or None,
        "max_frames": args.max_frames,
        "wait": args.wait,
    }
    node.main(load(NodeConfig, args.config, overrides))
    return 0


def _master(args) -> int:
    from runtime.net import master
    from runtime.net.config import MasterConfig

    overrides = {
        "rig": args.rig,
        "bind": args.bind,
        "out": args.out,
        "publish": args.publish,
        "sync_tolerance": args.sync_tolerance,
        "max_wait": args.max_wait,
        "node_timeout": args.node_timeout,
        "idle_timeout": args.idle_timeout,
        "join_timeout": args.join_timeout,
        "runtime.model": args.model,
    }
    master.main(load(MasterConfig, args.config, overrides))
    return 0


def _add_network(sub) -> None:
    n = sub.add_parser("node", help="one camera of a network: detect people, send them to the master")
    n.add_argument("--connect", required=True, metavar="tcp://MASTER:PORT", help="the master's endpoint")
    n.add_argument("--replay", metavar="REC", help="source: replay this depth-rig/1 recording's camera")
    n.add_argument("--realsense", nargs="?", const="", metavar="SERIAL",
                   help="source: a RealSense device (its serial; default the first); needs pyrealsense2")
    n.add_argument("--camera", help="the rig camera this node is (the recording's camera with --replay)")
    n.add_argument("--realtime", action="store_true", help="replay at the recording's fps, as a live camera")
    n.add_argument("--max-frames", type=int, help="stop after this many frames")
    n.add_argument("--wait", type=float, help="seconds to wait for the master (default 30)")
    n.add_argument("--config", help="TOML config of runtime.net.config.NodeConfig")
    n.set_defaults(handler=_node)
    m = sub.add_parser("master", help="the network's master: pair, fuse, classify, track, write and publish")
    m.add_argument("--rig", required=True, help="rig.json of the network (or a recording folder)")
    m.add_argument("--bind", required=True, metavar="tcp://*:PORT", help="endpoint the nodes connect to")
    m.add_argument("--out", required=True, help="output folder (skeletons.jsonl, sync.jsonl, summary.json)")
    m.add_argument("--publish", metavar="tcp://*:PORT2", help="publish each frame's skeletons (JSON, PUB/SUB)")
    m.add_argument("--sync-tolerance", type=float, help="seconds: frames this close in time pair (default 0.015)")
    m.add_argument("--max-wait", type=float, help="seconds a frame waits for a missing camera (default 0.5)")
    m.add_argument("--node-timeout", type=float, help="seconds of silence after which a node is lost (default 2)")
    m.add_argument("--idle-timeout", type=float, help="seconds without data after which the master stops (60)")
    m.add_argument("--join-timeout", type=float, help="seconds to wait for every camera's node (default 10)")
    m.add_argument("--model", help="forest ONNX model (default: models/forest.onnx)")
    m.add_argument("--config", help="TOML config of runtime.net.config.MasterConfig (pipeline under [runtime])")
    m.set_defaults(handler=_master)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="runtime", description=__doc__)
    parser.add_argument("--version", action="version", version=version_text("runtime"))
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("track", help="track skeletons in a depth-rig/1 recording")
    t.add_argument("recording", help="recording folder (with rig.json)")
    t.add_argument("--out", required=True, help="output folder")
    t.add_argument("--config", help="TOML config (default: built-in defaults, see configs/runtime/default.toml)")
    t.add_argument("--model", help="forest ONNX model (default: models/forest.onnx)")
    t.add_argument("--cameras", help="comma-separated cameras to use (default: all)")
    t.add_argument("--single-view", metavar="CAM", help="run the chain on this camera alone")
    t.add_argument("--method", choices=("multi-fused", "single-detect", "single-raw"), help="pipeline variant")
    t.add_argument("--no-frontalize", action="store_true", help="view people from the reference camera's side")
    t.add_argument("--icp", action="store_true", help="refine each camera's cloud with ICP before fusing")
    t.add_argument("--video", action="store_true", help="also write video.mp4")
    t.add_argument("--max-frames", type=int, help="stop after this many frames")
    t.add_argument("--max-gap", type=int, help="longest run of frames missing from every camera accepted (default 30)")
    t.add_argument("--rerun", metavar="FILE.rrd", help="also log clouds, views and skeletons to a rerun file")
    t.add_argument(
        "--no-background",
        action="store_true",
        help="no background model: every pixel goes to detection (fixed cameras learn their room by default)",
    )
    t.add_argument("--background", metavar="FILE",
                   help="start from this saved background (background.npz written by an earlier run)")
    t.set_defaults(handler=_track)

    from runtime.evaluation.evaluate import METHOD_NAMES

    e = sub.add_parser("eval", help="score methods (or a skeletons/1 file) against a recording's gt.jsonl")
    e.add_argument("recording", help="recording folder (with rig.json and gt.jsonl)")
    e.add_argument("--out", required=True, help="report folder (report.md, report.json, PNG plots)")
    e.add_argument("--methods", help="comma-separated methods (default: all): " + ", ".join(METHOD_NAMES))
    e.add_argument("--model", help="forest ONNX model (default: models/forest.onnx)")
    e.add_argument("--pred", metavar="SKELETONS", help="score this skeletons/1 file instead of running methods")
    e.add_argument("--name", help="row name of --pred in the report (default: prediction)")
    e.add_argument("--config", help="TOML config of runtime.evaluation.evaluate.EvalConfig (runtime, scorer settings)")
    e.add_argument("--max-frames", type=int, help="evaluate only the first this many frames")
    e.set_defaults(handler=_eval)

    s = sub.add_parser("eval-suite", help="render the evaluation suite, evaluate every recording, summarise")
    s.add_argument("--config", help="suite TOML (default: configs/eval/suite.toml of the repository)")
    s.add_argument("--out", help="report folder (default: the config's, reports/eval)")
    s.add_argument("--model", help="forest ONNX model (default: models/forest.onnx)")
    s.add_argument("--methods", help="comma-separated methods (default: the config's)")
    s.add_argument("--recordings", help="comma-separated recording config names (default: the config's)")
    s.add_argument("--frames", type=int, help="frames of every recording (default: the config's)")
    s.add_argument("--work", help="folder of the rendered recordings (default: the config's, data/eval)")
    s.set_defaults(handler=_eval_suite)

    f = sub.add_parser("fidelity", help="the virtual view against the true body rendered from the same camera")
    f.add_argument("recording", help="a recording written by synth record")
    f.add_argument("--out", required=True, help="report folder (fidelity.md, fidelity.json, views_*.png)")
    f.add_argument("--model", help="forest ONNX model (default: models/forest.onnx)")
    f.add_argument("--renderers", help="comma-separated: points, surfaces (default: both)")
    f.add_argument("--cameras", help="comma-separated camera counts (default: 1..n)")
    f.add_argument("--max-frames", type=int, help="only the first this many frames")
    f.add_argument("--config", help="TOML config of runtime.evaluation.fidelity.FidelityConfig")
    f.set_defaults(handler=_fidelity)

    o = sub.add_parser("oracle", help="the pipeline's error with ground-truth labels (and offset votes)")
    o.add_argument("recordings", nargs="*", help="recordings written by synth record")
    o.add_argument("--out", required=True, help="report folder (oracle.md, oracle.json, config.toml)")
    o.add_argument("--frames", type=int, help="the first this many frames of each recording (0: all)")
    o.add_argument("--modes", help="comma-separated: labels, votes (default: both)")
    o.add_argument("--methods", help="comma-separated: multi-fused, multi-skeleton (default: multi-fused)")
    o.add_argument("--config", help="TOML config of runtime.evaluation.oracle.OracleConfig")
    o.set_defaults(handler=_oracle)
    from runtime.formats import cli as formats_cli

    formats_cli.add_parsers(sub)
    _add_network(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except Interrupted as exc:
        print(f"runtime: interrupted: {exc}", file=sys.stderr)
        return exc.exit_code
    except ProjectError as exc:
        print(f"runtime: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:  # SIGINT outside a job's frame loop (rendering the suite's recordings)
        print("runtime: interrupted: SIGINT; staged outputs dropped, earlier outputs kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
