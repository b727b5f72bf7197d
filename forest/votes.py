"""Offset joint votes stored in the forest's leaves (Girshick et al. ICCV 2011; Shotton et al. PAMI 2013).

Every leaf of every tree also stores, for up to :data:`VOTES_PER_LEAF` joints,
the 3D offset from a training pixel's surface point to that joint (camera
frame, metres) and a weight: the training pixels are pushed through the
trained trees (the ONNX graph itself, with its leaf indices as an extra
output), and for each (leaf, joint) the offsets shorter than the joint's
radius (:data:`VOTE_RADIUS`) are reduced to their mode: their mean, then
the mean of those within :data:`MODE_RADIUS` of it (one flat-kernel mean-shift
step from the mean, enough for the mostly unimodal offsets of one leaf). The
weight is the share of the leaf's pixels in that mode. The joints with the
largest weights are kept.

At run time each classified pixel of the virtual view casts, per tree, those
votes (its surface point plus the offset rotated into the world); each joint
is then the strongest mode of its weighted votes (:mod:`runtime.votes`).
Joints hidden from the view (a knee behind a skirt, the far leg) are voted
for by what is visible.

The vote tables live in the same ONNX file (:func:`add_votes`): three
initializers gathered by the leaf indices into three more graph outputs, so
the model stays one self-contained file and the runtime one session call.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from depthskel.camera import Intrinsics, points_from_pixels, transform_points
from depthskel.dataset import Dataset
from depthskel.errors import ConfigError, DataError
from depthskel.io import atomic_write_bytes
from depthskel.joints import JOINT_IDS, JOINT_NAMES, N_JOINTS, facing_direction
from depthskel.progress import bar, summary
from forest.classifier import MIRROR_VOTE_OUTPUTS, VOTE_OUTPUTS
from forest.sampling import depth_metres, sample_pixels

log = logging.getLogger(__name__)

VOTES_PER_LEAF = 3
"""Joints each leaf votes for (the strongest by weight): a leaf on a thigh votes for its hip, its knee and
maybe its ankle; 3 x 9 bytes a leaf keeps the shipped model (about 256,000 leaves) under 7 MB more."""

VOTE_RADIUS: dict[str, float] = {
    "head": 0.35, "neck": 0.35, "shoulder": 0.4, "elbow": 0.4, "wrist": 0.45,
    "hip": 0.5, "knee": 0.5, "ankle": 0.55, "torso": 0.45,
}
"""metres: offsets longer than this are not stored (Shotton et al. learnt 0.2-0.6 m per joint; a pixel
farther than a limb's length from a joint knows little about it)."""

MODE_RADIUS = 0.10
"""metres: offsets within this of their mean form the leaf's mode for that joint."""

MIRROR_VOTES_PER_LEAF = 2
"""Joints each leaf votes for in the mirrored back views' tables (2 x 9 bytes a leaf: the model stays under
40 MB with both tables)."""

MIRROR_PIXELS_FACTOR = 2
"""The mirrored back views sample this many times the pixels of an image (a third of the training images are
back views: their tables get about as many samples as the frontal ones)."""

OUTPUTS = VOTE_OUTPUTS
"""Names of the graph outputs :func:`add_votes` adds: (n, T, K, 3) float32 metres, (n, T, K) float32,
(n, T, K) int32 joint index (-1: no vote)."""

MIRROR_OUTPUTS = MIRROR_VOTE_OUTPUTS
"""The same for the mirrored back views' tables (:func:`mirrored_back_view`), when the model has them."""


def radius_of(joint: str) -> float:
    """The vote radius of a joint name of :data:`depthskel.joints.JOINT_NAMES`."""
    return VOTE_RADIUS[joint.split("_")[0]]


def _leaf_tensor(model: onnx.ModelProto) -> str:
    """Name of the (n, T) leaf-index tensor of a forest graph (the indices gathered from ``leaf_values``)."""
    for node in model.graph.node:
        if node.op_type == "Gather" and node.input[0] == "leaf_values":
            return node.input[1]
    raise DataError("model: no Gather of 'leaf_values' in the graph; expected a depthskel forest graph")


def with_leaf_output(model: onnx.ModelProto) -> onnx.ModelProto:
    """A copy of a forest model that also outputs ``leaves`` (n, T) int32, the leaf of each tree."""
    out = onnx.ModelProto()
    out.CopyFrom(model)
    leaf = _leaf_tensor(out)
    out.graph.node.append(helper.make_node("Identity", [leaf], ["leaves"], name="out_leaves"))
    out.graph.output.append(helper.make_tensor_value_info("leaves", TensorProto.INT32, ["n", "t"]))
    return out


def leaf_offsets(leaves: np.ndarray, offsets: np.ndarray, n_leaves: int,
                 per_leaf: int = VOTES_PER_LEAF) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reduce per-sample joint offsets to per-leaf vote tables (:func:`leaf_modes`, :func:`strongest_votes`).

    Parameters
    ----------
    leaves : (s, T) int64, leaf index (global over trees) of each sample in each tree
    offsets : (s, 15, 3) float32, metres, camera frame: joint minus surface point
    n_leaves : int, leaves of the whole forest
    per_leaf : int, joints kept per leaf (K)

    Returns
    -------
    vote_offsets : (n_leaves, K, 3) float16, metres
    vote_weights : (n_leaves, K) float16, share of the leaf's samples in the mode
    vote_joints : (n_leaves, K) int8, joint index, -1 where the leaf has no vote
    """
    return strongest_votes(*leaf_modes(leaves, offsets, n_leaves), per_leaf)


def leaf_modes(leaves: np.ndarray, offsets: np.ndarray, n_leaves: int,
               joints=range(N_JOINTS)) -> tuple[np.ndarray, np.ndarray]:
    """Each leaf's mode of the offsets to each of ``joints`` (default: every joint), and its weight.

    Parameters
    ----------
    leaves : (s, T) int64, leaf index (global over trees) of each sample in each tree
    offsets : (s, 15, 3) float32, metres, camera frame: joint minus surface point
    n_leaves : int, leaves of the whole forest
    joints : iterable of int
        Joint indices whose modes are computed; the others' rows stay 0 (no vote).

    Returns
    -------
    mode : (n_leaves, 15, 3) float64, metres
        Mean of the offsets within :data:`MODE_RADIUS` of the mean of those shorter than the joint's radius.
    weight : (n_leaves, 15) float64
        Share of the leaf's samples in the mode (0: no vote).
    """
    s, n_trees = leaves.shape
    if offsets.shape != (s, N_JOINTS, 3):
        raise ValueError(f"offsets: expected shape ({s}, {N_JOINTS}, 3), got {offsets.shape}")
    radius = np.array([radius_of(j) for j in JOINT_NAMES])
    flat_leaf = leaves.reshape(-1)  # sample-major, then tree
    sample = np.repeat(np.arange(s), n_trees)
    count = np.bincount(flat_leaf, minlength=n_leaves).astype(np.float64)
    mode = np.zeros((n_leaves, N_JOINTS, 3))
    weight = np.zeros((n_leaves, N_JOINTS))
    for j in joints:
        off = offsets[sample, j].astype(np.float64)  # (s T, 3)
        near = np.linalg.norm(off, axis=1) <= radius[j]
        lf, o = flat_leaf[near], off[near]
        n = np.bincount(lf, minlength=n_leaves).astype(np.float64)
        mean = np.stack([np.bincount(lf, o[:, a], n_leaves) for a in range(3)], axis=1) / np.maximum(n, 1)[:, None]
        close = np.linalg.norm(o - mean[lf], axis=1) <= MODE_RADIUS
        lf, o = lf[close], o[close]
        m = np.bincount(lf, minlength=n_leaves).astype(np.float64)
        mode[:, j] = (
            np.stack([np.bincount(lf, o[:, a], n_leaves) for a in range(3)], axis=1) / np.maximum(m, 1)[:, None]
        )
        weight[:, j] = m / np.maximum(count, 1)
    return mode, weight


def strongest_votes(mode: np.ndarray, weight: np.ndarray, per_leaf: int = VOTES_PER_LEAF):
    """The ``per_leaf`` strongest of each leaf's joint modes (:func:`leaf_modes`), as stored in a model.

    Returns
    -------
    vote_offsets : (n_leaves, K, 3) float16, vote_weights : (n_leaves, K) float16,
    vote_joints : (n_leaves, K) int8 (-1 where the leaf has no vote)
    """
    n_leaves = len(weight)
    top = np.argsort(-weight, axis=1)[:, :per_leaf]  # (L, K)
    rows = np.arange(n_leaves)[:, None]
    w = weight[rows, top]
    joints = np.where(w > 0, top, -1).astype(np.int8)
    return mode[rows, top].astype(np.float16), w.astype(np.float16), joints


def merged_votes(sources: list[tuple[np.ndarray, np.ndarray, list[int]]], n_leaves: int,
                 per_leaf: int = VOTES_PER_LEAF):
    """Vote tables whose joints are learnt from different training images.

    Parameters
    ----------
    sources : list of (leaves (s, T) int64, offsets (s, 15, 3) float32, joint indices)
        Each joint's modes come from the one source listing it (every joint exactly once).
    n_leaves : int
    per_leaf : int

    Returns
    -------
    The tables of :func:`strongest_votes`.
    """
    listed = sorted(j for _, _, joints in sources for j in joints)
    if listed != list(range(N_JOINTS)):
        raise ValueError(f"sources: expected every joint index 0..{N_JOINTS - 1} exactly once, got {listed}")
    mode, weight = np.zeros((n_leaves, N_JOINTS, 3)), np.zeros((n_leaves, N_JOINTS))
    for leaves, offsets, joints in sources:
        m, w = leaf_modes(leaves, offsets, n_leaves, joints)
        mode[:, joints], weight[:, joints] = m[:, joints], w[:, joints]
    return strongest_votes(mode, weight, per_leaf)


def _gather_tables(g, leaf: str, prefix: str, outputs: tuple[str, str, str], tables) -> None:
    """Add three vote tables (initializers ``<prefix>_*_table``), their Gathers by the leaf indices and the
    Casts to the graph outputs ``outputs`` (offsets float32, weights float32, joints int32)."""
    vote_offsets, vote_weights, vote_joints = tables
    g.initializer.extend([
        numpy_helper.from_array(np.ascontiguousarray(vote_offsets, dtype=np.float16), f"{prefix}_offset_table"),
        numpy_helper.from_array(np.ascontiguousarray(vote_weights, dtype=np.float16), f"{prefix}_weight_table"),
        numpy_helper.from_array(np.ascontiguousarray(vote_joints, dtype=np.int8), f"{prefix}_joint_table"),
    ])
    nodes = f"{prefix}s"  # node names start with votes_ / mirror_votes_ (strip_votes)
    for (what, small, cast), name in zip((("offset", "f16", TensorProto.FLOAT), ("weight", "f16", TensorProto.FLOAT),
                                          ("joint", "i8", TensorProto.INT32)), outputs, strict=True):
        g.node.extend([
            helper.make_node("Gather", [f"{prefix}_{what}_table", leaf], [f"{name}_{small}"],
                             name=f"{nodes}_gather_{what}s"),
            helper.make_node("Cast", [f"{name}_{small}"], [name], to=cast, name=f"{nodes}_{what}s"),
        ])
    k = vote_offsets.shape[1]
    g.output.extend([
        helper.make_tensor_value_info(outputs[0], TensorProto.FLOAT, ["n", "t", k, 3]),
        helper.make_tensor_value_info(outputs[1], TensorProto.FLOAT, ["n", "t", k]),
        helper.make_tensor_value_info(outputs[2], TensorProto.INT32, ["n", "t", k]),
    ])


def add_votes(model: onnx.ModelProto, vote_offsets: np.ndarray, vote_weights: np.ndarray,
              vote_joints: np.ndarray, info: dict, mirror: tuple | None = None) -> onnx.ModelProto:
    """A copy of a forest model with the vote tables and the :data:`OUTPUTS` that gather them.

    Parameters
    ----------
    model : onnx.ModelProto, a depthskel forest (without votes)
    vote_offsets : (L, K, 3) float16, vote_weights : (L, K) float16, vote_joints : (L, K) int8
    info : dict, stored as the JSON metadata ``votes`` (how they were made)
    mirror : (offsets, weights, joints), optional
        The mirrored back views' tables (same layout, their own K), gathered into :data:`MIRROR_OUTPUTS`.
    """
    out = onnx.ModelProto()
    out.CopyFrom(model)
    names = {o.name for o in out.graph.output}
    if any(n in names for n in OUTPUTS + MIRROR_OUTPUTS):
        raise DataError("model: already has vote outputs")
    leaf = _leaf_tensor(out)
    g = out.graph
    _gather_tables(g, leaf, "vote", OUTPUTS, (vote_offsets, vote_weights, vote_joints))
    if mirror is not None:
        _gather_tables(g, leaf, "mirror_vote", MIRROR_OUTPUTS, mirror)
    props = {p.key: p.value for p in out.metadata_props}
    props["votes"] = json.dumps(info)
    del out.metadata_props[:]
    helper.set_model_props(out, props)
    onnx.checker.check_model(out)
    return out


def strip_votes(model: onnx.ModelProto) -> onnx.ModelProto:
    """A copy of a forest model without vote tables and outputs (to recompute them)."""
    out = onnx.ModelProto()
    out.CopyFrom(model)
    g = out.graph
    keep_nodes = [n for n in g.node if not n.name.startswith(("votes_", "mirror_votes_"))]
    del g.node[:]
    g.node.extend(keep_nodes)
    keep_out = [o for o in g.output if o.name not in OUTPUTS + MIRROR_OUTPUTS]
    del g.output[:]
    g.output.extend(keep_out)
    keep_init = [i for i in g.initializer if not i.name.startswith(("vote_", "mirror_vote_"))]
    del g.initializer[:]
    g.initializer.extend(keep_init)
    props = {p.key: p.value for p in out.metadata_props if p.key != "votes"}
    del out.metadata_props[:]
    helper.set_model_props(out, props)
    return out


def seen_from_back(joints_world: np.ndarray, world_from_camera: np.ndarray) -> bool:
    """Whether a training camera stands behind the person's shoulder line (it sees the back).

    Parameters
    ----------
    joints_world : (15, 3) float, metres, world frame (z up)
    world_from_camera : (4, 4) float, pose of the camera
    """
    front = facing_direction(joints_world)
    to_camera = (np.asarray(world_from_camera)[:3, 3] - joints_world[JOINT_IDS["torso"]])[:2]
    return bool(np.all(np.isfinite(front)) and front @ to_camera < 0)


def mirrored_back_view(depth: np.ndarray, labels: np.ndarray, intr: Intrinsics, joints_cam: np.ndarray):
    """A back view as the runtime's mirrored back view shows it: columns flipped, the camera frame reflected.

    The runtime views a person whom its cameras see from behind from behind, reflected (x -> -x,
    ``runtime.frontalize.MIRROR_X``); flipping a training back view's columns about ``cx`` (with ``cx`` moved
    to ``width - 1 - cx``) is that reflection, so its pixels' offsets are the ones such views need. The
    joints keep their names: the person's left stays the person's left.

    Parameters
    ----------
    depth : (h, w) float32, metres; labels : (h, w) uint8
    intr : Intrinsics of the view
    joints_cam : (15, 3) float, metres, camera frame

    Returns
    -------
    depth, labels (flipped), Intrinsics (cx moved), joints (15, 3) in the reflected frame
    """
    flipped = Intrinsics(width=intr.width, height=intr.height, fx=intr.fx, fy=intr.fy,
                         cx=intr.width - 1 - intr.cx, cy=intr.cy)
    return (np.ascontiguousarray(depth[:, ::-1]), np.ascontiguousarray(labels[:, ::-1]), flipped,
            joints_cam * np.array([-1.0, 1.0, 1.0]))


def _training_images(datasets: list[Dataset], max_images: int, label: str, progress: bool):
    """Each training image as (depth m, depth units, labels, Intrinsics, joints (15, 3) world, world_from_camera)."""
    total = sum(d.n_images for d in datasets)
    total = min(total, max_images) if max_images else total
    done = 0
    with bar(total, label, unit="img", disable=not progress) as pbar:
        for ds in datasets:
            for _, arrays in ds.iter_shards():
                for i in range(len(arrays["depth"])):
                    if done >= total:
                        return
                    pbar.update(1)
                    done += 1
                    units = arrays["depth"][i]
                    depth = depth_metres(units, ds.depth_scale)
                    fx, fy, cx, cy = arrays["intrinsics"][i]
                    intr = Intrinsics(width=depth.shape[1], height=depth.shape[0], fx=fx, fy=fy, cx=cx, cy=cy)
                    yield (depth, units, arrays["labels"][i], intr, arrays["joints_world"][i].astype(np.float64),
                           arrays["world_from_camera"][i])


def collect_offsets(model: onnx.ModelProto, datasets: list[Dataset], pixels_per_image: int, seed: int,
                    progress: bool = True, max_images: int = 0, mirror: bool = False,
                    mirror_datasets: list[Dataset] | None = None):
    """Push sampled training pixels through the forest: their leaves and their joint offsets.

    With ``mirror``, the back views (:func:`seen_from_back`) of ``mirror_datasets`` (all their images;
    default: of the ``datasets`` images used) are mirrored (:func:`mirrored_back_view`) and sampled
    (:data:`MIRROR_PIXELS_FACTOR` x ``pixels_per_image`` pixels) for the mirrored back views' tables.

    Returns
    -------
    leaves : (s, T) int64, offsets : (s, 15, 3) float32 metres camera frame, images : int,
    and with ``mirror`` also (leaves, offsets, images) of the mirrored back views
    """
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    session = ort.InferenceSession(with_leaf_output(model).SerializeToString(), opts,
                                   providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(seed)
    sets = {"front": ([], [], [0]), "mirror": ([], [], [0])}

    def push(key, depth, units, labels, intr, joints_cam, n_pixels):
        # every part alike (balance 1): leaves of small parts need samples too
        px = sample_pixels(labels, units, n_pixels, 1.0, rng)
        if len(px) == 0:
            return
        surface = points_from_pixels(depth, px, intr)
        out = session.run(["leaves"], {"depth": depth, "pixels": px})[0]
        sets[key][0].append(out.astype(np.int64))
        sets[key][1].append((joints_cam[None, :, :] - surface[:, None, :]).astype(np.float32))
        sets[key][2][0] += 1

    def push_mirrored(depth, units, labels, intr, joints_world, world_from_camera, joints_cam):
        if seen_from_back(joints_world, world_from_camera):
            m_depth, m_labels, m_intr, m_joints = mirrored_back_view(depth, labels, intr, joints_cam)
            push("mirror", m_depth, np.ascontiguousarray(units[:, ::-1]), m_labels, m_intr, m_joints,
                 MIRROR_PIXELS_FACTOR * pixels_per_image)

    for depth, units, labels, intr, joints_world, wfc in _training_images(datasets, max_images,
                                                                          "votes: training pixels", progress):
        joints = transform_points(np.linalg.inv(wfc), joints_world)
        push("front", depth, units, labels, intr, joints, pixels_per_image)
        if mirror and mirror_datasets is None:
            push_mirrored(depth, units, labels, intr, joints_world, wfc, joints)
    if mirror and mirror_datasets is not None:
        for depth, units, labels, intr, joints_world, wfc in _training_images(
                mirror_datasets, 0, "votes: mirrored back views", progress):
            push_mirrored(depth, units, labels, intr, joints_world, wfc,
                          transform_points(np.linalg.inv(wfc), joints_world))
    leaves, offsets, n = sets["front"]
    if not leaves:
        raise DataError("votes: no training pixels (datasets without foreground)")
    front = (np.concatenate(leaves), np.concatenate(offsets), n[0])
    if not mirror:
        return front
    m_leaves, m_offsets, m_n = sets["mirror"]
    if not m_leaves:  # no back views among the images: no mirrored tables
        return (*front, np.zeros((0, front[0].shape[1]), np.int64), np.zeros((0, N_JOINTS, 3), np.float32), 0)
    return (*front, np.concatenate(m_leaves), np.concatenate(m_offsets), m_n[0])


def main(model_path: str | Path, data: list[str | Path], out: str | Path, pixels_per_image: int = 1000,
         seed: int = 0, progress: bool = True, max_images: int = 0, mirror: bool = True,
         mirror_data: list[str | Path] | None = None, joint_data: list[str | Path] | None = None,
         data_joints: list[str] | tuple[str, ...] = ()) -> dict:
    """Compute the vote tables of a forest model from training datasets and write the model with them.

    With ``mirror`` (default) also the mirrored back views' tables, from the images of ``mirror_data``
    (default: of ``data``) that see the person's back (:func:`mirrored_back_view`).

    With ``joint_data``, the front tables of every joint not in ``data_joints`` are learnt from the images of
    ``joint_data`` instead (the same ``max_images``, ``pixels_per_image`` and ``seed``; :func:`merged_votes`):
    e.g. the upper body's from training images rebuilt as the runtime's views (:mod:`forest.built_views`), the
    legs' from rendered ones."""
    start = time.perf_counter()
    if data_joints and not joint_data:
        raise ConfigError("data_joints: given without joint_data; expected the datasets of the other joints too")
    unknown = [j for j in data_joints if j not in JOINT_NAMES]
    if unknown:
        raise ConfigError(f"data_joints: {', '.join(map(repr, unknown))} not joint names; expected names of "
                          "depthskel.joints.JOINT_NAMES")
    model_path, out = Path(model_path), Path(out)
    if not model_path.is_file():
        raise DataError(f"{model_path}: model file not found")
    model = strip_votes(onnx.load(str(model_path)))
    props = {p.key: p.value for p in model.metadata_props}
    n_leaves = int(props.get("n_leaves", 0)) or int(numpy_helper.to_array(
        next(i for i in model.graph.initializer if i.name == "leaf_values")).shape[0])
    datasets = [Dataset(Path(d)) for d in data]
    mirror_sets = [Dataset(Path(d)) for d in mirror_data] if mirror_data else None
    collected = collect_offsets(model, datasets, pixels_per_image, seed, progress, max_images, mirror, mirror_sets)
    leaves, offsets, images = collected[:3]
    info = {
        "per_leaf": VOTES_PER_LEAF, "radius_m": VOTE_RADIUS, "mode_radius_m": MODE_RADIUS,
        "images": images, "samples": int(len(leaves)), "pixels_per_image": pixels_per_image, "seed": seed,
        "datasets": [str(d) for d in data],
    }
    # every joint from ``data``, or those of data_joints and the others from ``joint_data``
    own = [JOINT_NAMES.index(j) for j in data_joints] if joint_data else list(range(N_JOINTS))
    sources = [(leaves, offsets, own)]
    if joint_data:
        other = [j for j in range(N_JOINTS) if j not in own]
        j_leaves, j_offsets, j_images = collect_offsets(model, [Dataset(Path(d)) for d in joint_data],
                                                        pixels_per_image, seed, progress, max_images)
        sources.append((j_leaves, j_offsets, other))
        info.update({"data_joints": [JOINT_NAMES[j] for j in own], "joint_datasets": [str(d) for d in joint_data],
                     "joint_images": j_images, "joint_samples": int(len(j_leaves))})
    vo, vw, vj = merged_votes(sources, n_leaves)
    info["leaves_with_votes"] = float((vj[:, 0] >= 0).mean())
    tables = None
    if mirror and collected[5] == 0:
        log.warning("votes: no back views among the images of %s: no mirrored back views' tables",
                    ", ".join(str(d) for d in (mirror_data or data)))
        mirror = False
    if mirror:
        m_leaves, m_offsets, m_images = collected[3:]
        tables = leaf_offsets(m_leaves, m_offsets, n_leaves, MIRROR_VOTES_PER_LEAF)
        info.update({"mirror_per_leaf": MIRROR_VOTES_PER_LEAF, "mirror_images": m_images,
                     "mirror_datasets": [str(d) for d in (mirror_data or data)],
                     "mirror_samples": int(len(m_leaves)),
                     "mirror_leaves_with_votes": float((tables[2][:, 0] >= 0).mean())})
    voted = add_votes(model, vo, vw, vj, info, tables)
    atomic_write_bytes(out, voted.SerializeToString())
    info["seconds"] = round(time.perf_counter() - start, 1)
    mirrored = (f", mirrored back views {info['mirror_samples']:,} pixels of {info['mirror_images']} images "
                f"({info['mirror_leaves_with_votes']:.1%} of leaves vote)") if mirror else ""
    summary(f"votes: {len(leaves):,} pixels of {images} images through {n_leaves:,} leaves, "
            f"{info['leaves_with_votes']:.1%} of leaves vote{mirrored}; {out} ({out.stat().st_size / 1e6:.1f} MB) "
            f"in {info['seconds']} s")
    return info
