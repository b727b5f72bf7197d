"""Training images rebuilt the way the runtime builds its virtual view (``forest build-views``).

The runtime never classifies a camera's image. It back-projects every ``cloud.pixel_stride``-th pixel, voxelizes the
person's points (``fuse.voxel``), turns the person to face a virtual camera placed like the training camera
(:func:`runtime.frontalize.virtual_pose`) and renders the cloud into it (:func:`runtime.virtual.render_virtual`:
z-buffer, see-through removal, hole filling). That view differs from a rendered one: its outline is grown by the
hole filling, the far side of an oblique body is missing, and thin parts are sparse. A forest trained only on
rendered images learns part shapes and joint offsets that the runtime's views do not have (``runtime fidelity``
measures the gap: RUNTIME.md).

:func:`built_view` turns one rendered training image into such a view with the runtime's own functions, and labels
each of its pixels with the part of the nearest surface point of the source image. :func:`main` does it to a whole
dataset and writes a dataset of the same layout (:mod:`depthskel.dataset`), shard by shard, resumable.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from depthskel.camera import Intrinsics, points_from_pixels, transform_points
from depthskel.dataset import MANIFEST, Dataset, file_sha256, read_shard
from depthskel.dataset import manifest as dataset_manifest
from depthskel.errors import ConfigError, DataError, check_shape
from depthskel.io import atomic_write_bytes, atomic_write_json, check_writable_dir, npz_bytes
from depthskel.joints import JOINT_IDS
from depthskel.parts import IGNORE
from depthskel.progress import bar, summary
from runtime.cloud import camera_stride, points_from_depth_strided, voxel_downsample
from runtime.config import CloudConfig, DetectConfig, FuseConfig, VirtualConfig
from runtime.frontalize import virtual_pose
from runtime.virtual import render_virtual

LABEL_REACH_M = 0.08
"""metres: a built pixel farther than this from every source surface point is labelled ignore (255): a hole filled
across a gap wider than a body part is not any part."""

FACING_ERROR_DEG = 5.0
"""degrees: default standard deviation of the error added to the true facing (the runtime's facing is an
estimate)."""

MAX_SOURCE_YAW_DEG = 90.0
"""degrees: default limit of the source image's yaw; images of a person turned farther from the camera see the
back and are left out."""

SUBSET_ATTEMPTS = 8
"""Random subsets of a pose's views drawn before giving up on one that has a camera in front
(:func:`build_fused_shard`)."""

FORMAT_NOTE = "built-views/1"
"""``manifest["built_views"]["format"]``: the derivation recorded in a built dataset's manifest."""


def heading_from_yaw(torso_xy: np.ndarray, camera_xy: np.ndarray, yaw_deg: float) -> float:
    """The direction a person faces (radians about z, 0 = +x) from the dataset's ``yaw_deg`` relative to a camera.

    The inverse of :func:`synth.views.yaw_to_camera_deg`: yaw is the angle from the body's front to the direction
    from the torso to the camera.

    Parameters
    ----------
    torso_xy : (2,) float, metres, world frame
    camera_xy : (2,) float, metres, world frame
    yaw_deg : float, degrees

    Examples
    --------
    >>> round(float(np.degrees(heading_from_yaw(np.zeros(2), np.array([0.0, 3.0]), 0.0))), 6)
    90.0
    >>> round(float(np.degrees(heading_from_yaw(np.zeros(2), np.array([3.0, 0.0]), 30.0))), 6)
    -30.0
    """
    d = np.asarray(camera_xy, dtype=np.float64) - np.asarray(torso_xy, dtype=np.float64)
    return float(np.arctan2(d[1], d[0]) - np.radians(yaw_deg))


def built_view(depth: np.ndarray, labels: np.ndarray, intr: Intrinsics, world_from_camera: np.ndarray,
               torso_world: np.ndarray, yaw_deg: float, view: dict, facing_error_deg: float = 0.0,
               cloud_config=None, voxel: float | None = None, virtual_config=None,
               floor_clearance: float | None = None):
    """One rendered training image as the runtime's frontal virtual view of the same person.

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = nothing
    labels : (h, w) uint8, part ids, 0 = background, 255 = ignore
    intr : Intrinsics
        Of the source image; the virtual camera has the same.
    world_from_camera : (4, 4) float64
        Pose of the source camera.
    torso_world : (3,) float, metres, world frame
        The torso joint (the point the dataset's yaw is measured from).
    yaw_deg : float, degrees
        The person's yaw relative to the source camera (the dataset's ``yaw_deg``).
    view : dict
        ``distance_m``, ``camera_height_m`` and ``pitch_deg`` of the virtual camera
        (:func:`runtime.frontalize.virtual_pose`).
    facing_error_deg : float, degrees
        Added to the true facing, as the runtime's estimate of the facing is off by a few degrees; the person's
        yaw relative to the virtual camera is then minus this.
    cloud_config, voxel, virtual_config, floor_clearance : optional
        The runtime's ``CloudConfig``, ``fuse.voxel`` (metres), ``VirtualConfig`` and ``detect.floor_clearance``
        (metres; the training world's floor is z = 0); default: the runtime's defaults.

    Returns
    -------
    depth : (h, w) float32, metres, 0 = nothing
    labels : (h, w) uint8, part ids, 0 = background, 255 = ignore
    world_from_virtual : (4, 4) float64
    """
    check_shape("depth", depth, (intr.height, intr.width))
    check_shape("labels", labels, (intr.height, intr.width))
    check_shape("world_from_camera", world_from_camera, (4, 4))
    check_shape("torso_world", torso_world, (3,))
    heading = heading_from_yaw(torso_world[:2], np.asarray(world_from_camera)[:2, 3], yaw_deg)
    return fused_built_view([depth], [labels], [intr], [world_from_camera], heading + np.radians(facing_error_deg),
                            view, cloud_config, voxel, virtual_config, floor_clearance)


def fused_built_view(depths: list, labels: list, intrs: list, world_from_cameras: list, heading_rad: float,
                     view: dict, cloud_config=None, voxel: float | None = None, virtual_config=None,
                     floor_clearance: float | None = None):
    """Several cameras' images of one posed person as the runtime's fused frontal virtual view.

    What the runtime does to a person several cameras see (:func:`runtime.fuse.union_cloud`, then the ``points``
    renderer): every camera's strided cloud to the world, united and voxelized, turned to face a virtual camera,
    rendered. Each built pixel takes the part of the nearest surface point of any source image.

    Parameters
    ----------
    depths : list of (h, w) float, metres, 0 = nothing
    labels : list of (h, w) uint8, part ids, 0 = background, 255 = ignore
    intrs : list of Intrinsics
        Of the source images; the virtual camera has the first one's.
    world_from_cameras : list of (4, 4) float64
        Poses of the source cameras.
    heading_rad : float, radians
        The facing the virtual camera is placed in front of (0 = +x).
    view : dict
        ``distance_m``, ``camera_height_m`` and ``pitch_deg`` of the virtual camera
        (:func:`runtime.frontalize.virtual_pose`).
    cloud_config, voxel, virtual_config, floor_clearance : optional
        As :func:`built_view`.

    Returns
    -------
    depth : (h, w) float32, metres, 0 = nothing
    labels : (h, w) uint8, part ids, 0 = background, 255 = ignore
    world_from_virtual : (4, 4) float64
    """
    if not (len(depths) == len(labels) == len(intrs) == len(world_from_cameras)) or not depths:
        raise ValueError(f"depths, labels, intrs, world_from_cameras: expected the same number (>= 1) of each, got "
                         f"{len(depths)}, {len(labels)}, {len(intrs)}, {len(world_from_cameras)}")
    cloud_config = CloudConfig() if cloud_config is None else cloud_config
    voxel = FuseConfig().voxel if voxel is None else float(voxel)
    virtual_config = VirtualConfig() if virtual_config is None else virtual_config
    floor_clearance = DetectConfig().floor_clearance if floor_clearance is None else float(floor_clearance)
    intr = intrs[0]
    out_depth = np.zeros((intr.height, intr.width), np.float32)
    out_labels = np.zeros((intr.height, intr.width), np.uint8)
    clouds, seen = [], []
    for k, (depth, lab, cam_intr, pose) in enumerate(zip(depths, labels, intrs, world_from_cameras, strict=True)):
        check_shape(f"depths[{k}]", depth, (cam_intr.height, cam_intr.width))
        check_shape(f"labels[{k}]", lab, (cam_intr.height, cam_intr.width))
        check_shape(f"world_from_cameras[{k}]", pose, (4, 4))
        depth = np.asarray(depth, dtype=np.float32)
        pose = np.asarray(pose, dtype=np.float64)
        person = (lab > 0) & (depth > 0)
        # the runtime's camera cloud (every stride-th pixel of the person)
        cam, _ = points_from_depth_strided(np.where(person, depth, 0.0), cam_intr,
                                           camera_stride(cloud_config, cam_intr), cloud_config.min_depth,
                                           cloud_config.max_depth)
        world = transform_points(pose, cam)
        # the floor is z = 0 in training worlds; detection drops what is lower than its clearance (the soles)
        clouds.append(world[world[:, 2] >= floor_clearance])
        seen.append((np.argwhere(person), depth, lab, cam_intr, pose))
    world = np.concatenate(clouds)
    if len(world) < 3:
        return out_depth, out_labels, np.asarray(world_from_cameras[0], dtype=np.float64).copy()
    cloud, _ = voxel_downsample(world, voxel)
    centre = cloud[:, :2].mean(axis=0)
    world_from_virtual = virtual_pose(centre, np.array([np.cos(heading_rad), np.sin(heading_rad)]), view)
    rendered = render_virtual(cloud, world_from_virtual, intr, virtual_config)
    rows, cols = np.nonzero(rendered.depth > 0)
    if not len(rows):
        return out_depth, out_labels, world_from_virtual
    # each built pixel takes the part of the nearest surface point of the source images
    built_world = transform_points(world_from_virtual,
                                   points_from_pixels(rendered.depth, np.stack([rows, cols], axis=1), intr))
    surface = np.concatenate([transform_points(pose, points_from_pixels(depth, px, cam_intr))
                              for px, depth, _, cam_intr, pose in seen])
    dist, nearest = cKDTree(surface).query(built_world, k=1)
    part = np.concatenate([lab[px[:, 0], px[:, 1]] for px, _, lab, _, _ in seen])[nearest]
    out_depth[rows, cols] = rendered.depth[rows, cols]
    out_labels[rows, cols] = np.where(dist <= LABEL_REACH_M, part, IGNORE)
    return out_depth, out_labels, world_from_virtual


def _view_of(arrays: dict, i: int) -> dict:
    return {"distance_m": float(arrays["distance_m"][i]), "camera_height_m": float(arrays["camera_height_m"][i]),
            "pitch_deg": float(arrays["pitch_deg"][i])}


def _source_image(arrays: dict, i: int, depth_scale: float):
    """Image ``i`` of a shard as :func:`fused_built_view` takes it: depth (h, w) float32 metres, labels, Intrinsics,
    world_from_camera."""
    h, w = arrays["depth"].shape[1:]
    fx, fy, cx, cy = (float(v) for v in arrays["intrinsics"][i])
    intr = Intrinsics(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=depth_scale)
    depth = arrays["depth"][i].astype(np.float32) * depth_scale
    return depth, arrays["labels"][i], intr, arrays["world_from_camera"][i]


def _facing_error(rng: np.random.Generator, facing_error_deg: float) -> float:
    return float(rng.normal(0.0, facing_error_deg)) if facing_error_deg > 0 else 0.0


def _built_shard(arrays: dict, sources: np.ndarray, built: list, depth_scale: float, view: dict | None = None) -> dict:
    """The arrays of a built shard.

    Row ``r`` is ``built[r]`` = (depth (h, w) metres, labels, world_from_virtual, facing error degrees, what
    ``meta_json``'s ``built_view`` says of it) and keeps the other arrays of source image ``sources[r]``; with
    ``view``, the virtual camera's placement replaces the source camera's.
    """
    sources = np.asarray(sources, dtype=np.int64)
    out = {k: v[sources] for k, v in arrays.items()}
    n, (h, w) = len(sources), arrays["depth"].shape[1:]
    depth_out = np.zeros((n, h, w), np.uint16)
    labels_out = np.zeros((n, h, w), np.uint8)
    poses = np.zeros((n, 4, 4), np.float64)
    yaws = np.zeros(n, np.float32)
    metas = []
    for r, (depth, labels, world_from_virtual, error, note) in enumerate(built):
        depth_out[r] = np.clip(np.rint(depth / depth_scale), 0, np.iinfo(np.uint16).max).astype(np.uint16)
        # the person's yaw relative to the virtual camera is minus the error added to the true facing
        labels_out[r], poses[r], yaws[r] = labels, world_from_virtual, -error
        meta = json.loads(str(out["meta_json"][r]))
        meta["built_view"] = {**note, "facing_error_deg": round(error, 3)}
        metas.append(json.dumps(meta, sort_keys=True))
    out.update({"depth": depth_out, "labels": labels_out, "world_from_camera": poses, "yaw_deg": yaws,
                "meta_json": np.array(metas, dtype=str)})
    if view is not None:
        out.update({k: np.full(n, view[k], np.float32) for k in ("distance_m", "camera_height_m", "pitch_deg")})
    return out


def build_shard(arrays: dict, depth_scale: float, shard_seed: int, facing_error_deg: float = FACING_ERROR_DEG,
                max_source_yaw_deg: float = MAX_SOURCE_YAW_DEG) -> dict:
    """The images of one shard seen within ``max_source_yaw_deg`` of the front, rebuilt (:func:`built_view`).

    An image of the back is left out: the runtime shows a person whom every camera sees from behind in the
    mirrored back view, never in a frontal view built from the back alone.

    Returns
    -------
    dict
        The arrays of the built shard (as many images or fewer).
    """
    rng = np.random.default_rng(shard_seed)
    keep = np.flatnonzero(np.abs(arrays["yaw_deg"]) <= max_source_yaw_deg)
    torso = JOINT_IDS["torso"]
    built = []
    for i in keep:
        error = _facing_error(rng, facing_error_deg)
        depth, labels, intr, pose = _source_image(arrays, i, depth_scale)
        view = built_view(depth, labels, intr, pose, arrays["joints_world"][i, torso].astype(np.float64),
                          float(arrays["yaw_deg"][i]), _view_of(arrays, i), error)
        built.append((*view, error, {"source_yaw_deg": float(arrays["yaw_deg"][i])}))
    return _built_shard(arrays, keep, built, depth_scale)


def pose_groups(arrays: dict) -> list[np.ndarray]:
    """The indices of a shard's images that show the same posed body, one array per pose, in order.

    ``synth generate`` renders the ``bodies.views_per_pose`` views of one pose one after another; they share the
    body (``meta_json``'s ``body``) and the ground-truth joints exactly.
    """
    joints = np.asarray(arrays["joints_world"])
    n = len(joints)
    if n == 0:
        return []
    bodies = [json.loads(str(m)).get("body") for m in arrays["meta_json"]]
    same = np.array([bodies[i] == bodies[i - 1] and np.array_equal(joints[i], joints[i - 1]) for i in range(1, n)],
                    dtype=bool)
    starts = np.concatenate([[0], np.flatnonzero(~same) + 1])
    return [np.arange(a, b) for a, b in zip(starts, np.append(starts[1:], n), strict=True)]


def median_view(arrays: dict) -> dict:
    """The median camera placement of a shard's images (the runtime's virtual camera is the training set's median,
    :func:`forest.train.training_view`)."""
    return {k: float(np.median(arrays[k])) for k in ("distance_m", "camera_height_m", "pitch_deg")}


def build_fused_shard(arrays: dict, depth_scale: float, shard_seed: int, cameras: tuple[int, int] = (2, 4),
                      facing_error_deg: float = FACING_ERROR_DEG, max_source_yaw_deg: float = MAX_SOURCE_YAW_DEG,
                      views_per_pose: int = 1) -> dict:
    """Fused views of a shard rendered with several views per pose: a synthetic camera network per pose.

    For each pose (:func:`pose_groups`), ``views_per_pose`` times: a random number of its views in
    ``[cameras[0], cameras[1]]``, drawn at random among them, at least one within ``max_source_yaw_deg`` of the
    front (a network every camera of which sees the back shows the person in the mirrored back view), fused as the
    runtime fuses a person's cameras (:func:`fused_built_view`) into a virtual camera at the shard's median
    placement (:func:`median_view`) in front of the true facing plus an error. Poses with fewer views than
    ``cameras[0]`` give nothing.

    Returns
    -------
    dict
        The arrays of the built shard: one image per fused view; the joints, body and pose of its pose, the image
        index and intrinsics of its first camera.
    """
    low, high = int(cameras[0]), int(cameras[1])
    rng = np.random.default_rng(shard_seed)
    view = median_view(arrays) if len(arrays["depth"]) else None  # (an empty shard builds nothing)
    torso = JOINT_IDS["torso"]
    picks = []
    for group in pose_groups(arrays):
        if len(group) < low:
            continue
        for _ in range(views_per_pose):
            for _attempt in range(SUBSET_ATTEMPTS):
                chosen = rng.choice(group, size=int(rng.integers(low, min(high, len(group)) + 1)), replace=False)
                front = chosen[np.abs(arrays["yaw_deg"][chosen]) <= max_source_yaw_deg]
                if len(front):
                    # the heading is measured from a camera that sees the front (any would do: same body)
                    picks.append(np.concatenate([front[:1], chosen[chosen != front[0]]]))
                    break
    built = []
    for chosen in picks:
        error = _facing_error(rng, facing_error_deg)
        first = chosen[0]
        heading = heading_from_yaw(arrays["joints_world"][first, torso, :2].astype(np.float64),
                                   arrays["world_from_camera"][first, :2, 3], float(arrays["yaw_deg"][first]))
        depths, labels, intrs, poses = zip(*(_source_image(arrays, k, depth_scale) for k in chosen), strict=True)
        view_arrays = fused_built_view(list(depths), list(labels), list(intrs), list(poses),
                                       heading + np.radians(error), view)
        built.append((*view_arrays, error, {
            "cameras": len(chosen), "source_images": [int(arrays["image_index"][k]) for k in chosen],
            "source_yaw_deg": [round(float(arrays["yaw_deg"][k]), 3) for k in chosen]}))
    return _built_shard(arrays, [c[0] for c in picks], built, depth_scale, view)


def _shard_task(src_path: Path, source_sha256: str | None, dst: Path, name: str, image_shape, depth_scale: float,
                seed: int, facing_error_deg: float, max_source_yaw_deg: float, cameras: tuple[int, int] = (1, 1),
                views_per_pose: int = 1) -> dict:
    arrays = read_shard(src_path, image_shape)
    if tuple(cameras) == (1, 1):
        built = build_shard(arrays, depth_scale, seed, facing_error_deg, max_source_yaw_deg)
    else:
        built = build_fused_shard(arrays, depth_scale, seed, cameras, facing_error_deg, max_source_yaw_deg,
                                  views_per_pose)
    data = npz_bytes(built)
    atomic_write_bytes(dst / name, data)
    # the hashes of the bytes in hand; the source's from its manifest entry (hashed only if that has none)
    return {"name": name, "images": int(built["depth"].shape[0]), "bytes": len(data),
            "sha256": hashlib.sha256(data).hexdigest(), "source_sha256": source_sha256 or file_sha256(src_path)}


def _finished_shards(manifest_path: Path, settings: dict, entries: list[dict]) -> list[dict]:
    """The manifest entries of the shards a previous run finished from the same source shards and settings."""
    if not manifest_path.is_file():
        return []
    try:
        previous = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{manifest_path}: not valid JSON ({exc}); delete the folder to start afresh") from None
    # the source's path and fingerprint may change (a dataset grown by a resumed synth run): each shard's
    # source sha256 decides whether it is still current
    same = {k: v for k, v in previous.get("built_views", {}).items() if k not in ("source", "source_fingerprint")}
    if same != {k: v for k, v in settings.items() if k not in ("source", "source_fingerprint")}:
        raise DataError(f"{manifest_path}: built with other settings ({previous.get('built_views')}); "
                        "expected the same, or delete the folder to start afresh")
    old = {e["name"]: e for e in previous.get("shards", [])}
    folder = manifest_path.parent
    return [old[e["name"]] for e in entries if e["name"] in old and (folder / e["name"]).is_file()
            and old[e["name"]].get("source_sha256") == e.get("sha256")
            and file_sha256(folder / e["name"]) == old[e["name"]]["sha256"]]


def _check_arguments(max_images: int, facing_error_deg: float, max_source_yaw_deg: float, cameras,
                     views_per_pose: int) -> tuple[int, int]:
    """Raise ConfigError naming the first bad argument of :func:`main`; the cameras as a tuple."""
    if facing_error_deg < 0:
        raise ConfigError(f"facing_error_deg: expected >= 0, got {facing_error_deg}")
    if not 0 < max_source_yaw_deg <= 180:
        raise ConfigError(f"max_source_yaw_deg: expected in (0, 180], got {max_source_yaw_deg}")
    if max_images < 0:
        raise ConfigError(f"max_images: expected >= 0, got {max_images}")
    cameras = tuple(int(c) for c in cameras)
    if len(cameras) != 2 or not 1 <= cameras[0] <= cameras[1]:
        raise ConfigError(f"cameras: expected (fewest, most) with 1 <= fewest <= most, got {cameras}")
    if views_per_pose < 1:
        raise ConfigError(f"views_per_pose: expected >= 1, got {views_per_pose}")
    return cameras


def main(source: str | Path, out: str | Path, max_images: int = 0, facing_error_deg: float = FACING_ERROR_DEG,
         max_source_yaw_deg: float = MAX_SOURCE_YAW_DEG, seed: int = 0, workers: int = 1,
         progress: bool = True, cameras: tuple[int, int] = (1, 1), views_per_pose: int = 1) -> dict:
    """Rebuild the images of dataset ``source`` as the runtime's virtual views into dataset ``out``.

    Parameters
    ----------
    source, out : path
        Dataset folders (``out`` is created; a finished shard whose source did not change is kept, so an
        interrupted run resumes).
    max_images : int
        Rebuild the first shards holding at most this many images (0: all).
    facing_error_deg : float, degrees
        Standard deviation of the error added to the true facing (:func:`built_view`).
    max_source_yaw_deg : float, degrees
        Images of a person turned farther from their camera are left out (:func:`build_shard`).
    seed : int
        Root seed of the facing errors (shard ``k`` draws from ``seed + k``).
    workers : int
        Parallel processes (joblib).
    cameras : (2,) int
        ``(1, 1)``: every image on its own (:func:`build_shard`). Otherwise the fewest and most cameras of a fused
        view made of several views of one pose (:func:`build_fused_shard`; the source is rendered with
        ``bodies.views_per_pose`` >= ``cameras[0]``).
    views_per_pose : int
        Fused views made of each pose (with ``cameras`` other than ``(1, 1)``).

    Returns
    -------
    dict
        The manifest written.
    """
    from joblib import Parallel, delayed

    cameras = _check_arguments(max_images, facing_error_deg, max_source_yaw_deg, cameras, views_per_pose)
    src, out = Dataset(Path(source)), Path(out)
    if out.resolve() == src.folder.resolve():
        raise ConfigError(f"out: {out} is the source dataset; expected another folder")
    check_writable_dir(out, "built-views output folder")
    entries = src.manifest["shards"]
    if max_images:
        kept, total = [], 0
        for e in entries:
            if total + e["images"] > max_images and kept:
                break
            kept.append(e)
            total += e["images"]
        entries = kept
    settings = {"format": FORMAT_NOTE, "source": str(src.folder), "source_fingerprint": src.fingerprint(),
                "facing_error_deg": facing_error_deg,
                "max_source_yaw_deg": max_source_yaw_deg, "seed": seed, "label_reach_m": LABEL_REACH_M}
    if cameras != (1, 1):  # (single-camera folders built before these keys existed stay resumable)
        settings.update({"cameras": list(cameras), "views_per_pose": views_per_pose})
    manifest_path = out / MANIFEST
    done = _finished_shards(manifest_path, settings, entries)
    source_count = {e["name"]: int(e["images"]) for e in entries}
    done_names = {e["name"] for e in done}
    todo = [e for e in entries if e["name"] not in done_names]
    source_images = int(sum(e["images"] for e in entries))
    config = dict(src.manifest.get("config", {}))

    def write_manifest(shards):
        # complete once every source shard is rebuilt (a built shard may hold fewer images than its source)
        names = {s["name"] for s in shards}
        images = sum(e["images"] for e in shards) + sum(e["images"] for e in entries if e["name"] not in names)
        atomic_write_json(manifest_path, dataset_manifest(
            src.image_shape, src.depth_scale, int(src.manifest.get("seed", 0)), images, shards, config,
            built_views=settings, shard_size=src.manifest.get("shard_size")))

    write_manifest(done)
    start = time.perf_counter()
    index = {e["name"]: k for k, e in enumerate(entries)}
    tasks = (delayed(_shard_task)(src.folder / e["name"], e.get("sha256"), out, e["name"], src.image_shape,
                                  src.depth_scale, seed + index[e["name"]], facing_error_deg, max_source_yaw_deg,
                                  cameras, views_per_pose)
             for e in todo)
    ticker = bar(total=sum(e["images"] for e in todo), desc="build-views", unit="img", disable=not progress)
    finished = list(done)
    for entry in Parallel(n_jobs=workers, return_as="generator_unordered")(tasks):
        finished.append(entry)
        write_manifest(finished)
        ticker.update(source_count[entry["name"]])
    ticker.close()
    seconds = time.perf_counter() - start
    read = sum(e["images"] for e in todo)
    built = sum(e["images"] for e in finished) - sum(e["images"] for e in done)
    what = ("rebuilt into {out} (the rest see the back)" if cameras == (1, 1) else
            f"fused views of {cameras[0]}-{cameras[1]} cameras built into {out}")
    summary(f"forest build-views: {read} images read from {src.folder}, {built} {what.format(out=out)}, "
            f"{len(done)} shards kept, in {seconds:.0f} s ({read / max(seconds, 1e-9):.1f} images/s); "
            f"{source_images} source images in all")
    return json.loads(manifest_path.read_text())
