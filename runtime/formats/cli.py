"""The ``runtime`` subcommands of this package: ``import``, ``calibrate-floor``, ``export``."""

from __future__ import annotations

from depthskel.config import load


def _split(value: str | None) -> list[str] | None:
    return [v.strip() for v in value.split(",") if v.strip()] if value else None


def _import(args) -> int:
    from runtime.formats import importing

    overrides = {
        "format": args.format,
        "sources": list(args.source),
        "out": args.out,
        "topics": _split(args.topics),
        "world_frame": args.world_frame,
        "sync_tolerance": args.sync_tolerance,
        "calibration": args.calibration,
        "reference": args.reference,
    }
    importing.main(load(importing.ImportConfig, args.config, overrides))
    return 0


def _calibrate_floor(args) -> int:
    from runtime.formats import floor

    overrides = {"recording": args.recording, "frames": args.frames, "cameras": _split(args.cameras)}
    floor.main(load(floor.FloorCalibrationConfig, args.config, overrides))
    return 0


def _export(args) -> int:
    from runtime.formats import export

    overrides = {"skeletons": args.skeletons, "format": args.format, "out": args.out, "fps": args.fps}
    export.main(load(export.ExportConfig, args.config, overrides))
    return 0


def add_parsers(sub) -> None:
    """Add the subcommands to the ``runtime`` parser's subparsers."""
    from runtime.formats.importing import FORMATS

    i = sub.add_parser("import", help="turn a ROS bag, RealSense bag or TUM folders into a depth-rig/1 recording")
    i.add_argument("format", choices=FORMATS, help="what SOURCE is")
    i.add_argument("source", nargs="+", help="ROS 1 .bag file(s), a ROS 2 bag folder, or TUM folders (one per camera)")
    i.add_argument("--out", required=True, help="recording folder to write (new or empty)")
    i.add_argument("--topics", help="comma-separated depth image topics (default: every depth topic with a CameraInfo)")
    i.add_argument("--world-frame", help="tf frame of the world, z up and floor z = 0 (default: world)")
    i.add_argument("--sync-tolerance", type=float, metavar="S",
                   help="seconds within which frames of different cameras pair (default: half a frame interval)")
    i.add_argument("--calibration", metavar="FILE", help="OpenCV YAML or OpenPTrack camera_poses.yaml")
    i.add_argument("--reference", metavar="CAM", help="reference camera C0 (default: the first)")
    i.add_argument("--config", help="TOML of runtime.formats.importing.ImportConfig")
    i.set_defaults(handler=_import)

    f = sub.add_parser("calibrate-floor", help="fit the floor and rewrite rig.json so z is up and the floor z = 0")
    f.add_argument("recording", help="recording folder (its rig.json is rewritten)")
    f.add_argument("--frames", type=int, help="frames per camera whose median depth is fitted (default: 10)")
    f.add_argument("--cameras", help="comma-separated cameras to recalibrate (default: all)")
    f.add_argument("--config", help="TOML of runtime.formats.floor.FloorCalibrationConfig")
    f.set_defaults(handler=_calibrate_floor)

    e = sub.add_parser("export", help="skeletons/1 to BVH (one file per track) or CSV")
    e.add_argument("skeletons", help="a skeletons/1 file (skeletons.jsonl or gt.jsonl)")
    e.add_argument("--format", required=True, choices=("bvh", "csv"))
    e.add_argument("--out", required=True, help="output file (bvh: NAME.bvh becomes NAME_id<ID>.bvh per track)")
    e.add_argument("--fps", type=float, help="frame rate (default: from the skeletons' times)")
    e.add_argument("--config", help="TOML of runtime.formats.export.ExportConfig")
    e.set_defaults(handler=_export)
