"""ROS bags (ROS 1 ``.bag``, ROS 2 folders with sqlite3 or MCAP storage) and Intel RealSense bags.

Read through the pure-Python ``rosbags`` library. One camera per depth
topic: a ``sensor_msgs/Image`` in ``16UC1`` (millimetres, REP 118; also
``mono16``) or ``32FC1`` (metres), with its ``sensor_msgs/CameraInfo`` (the
``camera_info`` topic beside it, or the CameraInfo topic with the same
``frame_id``). Its pose is that of the image's ``header.frame_id`` in the
world frame, through the transforms of ``/tf_static`` (and the first value of
each ``/tf`` transform: cameras are assumed not to move).

RealSense bags are ROS 1 bags with their own layout:
``/device_D/sensor_S/Depth_N/image/data``, ``.../info/camera_info`` and the
depth unit in ``/device_D/sensor_S/option/Depth Units/value``; they carry no
world pose (use ``--calibration`` or ``runtime calibrate-floor``).

Bad input is reported before anything is written: no depth topic, a depth
topic without CameraInfo, no transform, a frame id not in the tf tree, a
world frame not connected to it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path, PurePosixPath

import numpy as np

from depthskel.camera import Intrinsics, rigidity_error
from depthskel.errors import DataError
from runtime.formats.importing import ImportConfig, SourceCamera, Warnings

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_TOPICS = ("/tf_static", "/tf")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
MM = 0.001
"""metres per unit of 16UC1 depth (REP 118: millimetres)."""
FINE_SCALE = 0.0001
"""metres per unit used for 32FC1 depth that is not whole millimetres (0.1 mm; reaches 6.55 m)."""
MOVING_TF_M = 0.01
"""metres: a /tf camera transform moving more than this over the bag is reported (the first value is used)."""
_REALSENSE_DEPTH = re.compile(r"^/device_(\d+)/sensor_(\d+)/Depth_(\d+)/image/data$")
_NAME_BAD = re.compile(r"[^A-Za-z0-9_.-]+")


def stamp_ns(msg) -> int:
    """Header stamp of a message in nanoseconds."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _field(msg, *names):
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    raise AttributeError(names[0])


def intrinsics_from_camera_info(msg, depth_scale: float, where: str) -> Intrinsics:
    """Intrinsics of a ``sensor_msgs/CameraInfo`` (``K`` row-major, ``width``, ``height``)."""
    k = np.asarray(_field(msg, "k", "K"), dtype=np.float64).ravel()
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise DataError(f"{where}: camera matrix K is {k.tolist()}; expected fx > 0 and fy > 0 (an uncalibrated "
                        "camera info?)")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise DataError(f"{where}: image size {msg.width}x{msg.height} in the camera info; expected > 0")
    return Intrinsics(width=int(msg.width), height=int(msg.height), fx=float(k[0]), fy=float(k[4]),
                      cx=float(k[2]), cy=float(k[5]), depth_scale=depth_scale)


def image_array(msg, where: str) -> np.ndarray:
    """The pixels of a depth ``sensor_msgs/Image``: (h, w) uint16 or float32 (row padding and byte order undone)."""
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise DataError(f"{where}: image encoding {enc!r}; expected one of {', '.join(DEPTH_ENCODINGS)}")
    kind = "f4" if enc == "32FC1" else "u2"
    dtype = np.dtype((">" if msg.is_bigendian else "<") + kind)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.frombuffer(memoryview(msg.data), dtype=np.uint8) if not isinstance(msg.data, np.ndarray) else msg.data
    if step < w * dtype.itemsize or data.size < h * step:
        raise DataError(f"{where}: image of {w}x{h} {enc} has step {step} and {data.size} bytes; expected at least "
                        f"{w * dtype.itemsize} bytes per row")
    rows = np.ascontiguousarray(data[: h * step].reshape(h, step)[:, : w * dtype.itemsize])
    return rows.view(dtype).reshape(h, w).astype(dtype.newbyteorder("="))


def metres_to_units(depth: np.ndarray, scale: float) -> tuple[np.ndarray, float, int]:
    """32FC1 metres to integer units: (units uint16, largest rounding error in metres, pixels out of range)."""
    depth = depth.astype(np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    units = np.zeros(depth.shape, np.float64)
    units[valid] = np.round(depth[valid] / scale)
    over = valid & (units > 65535)
    units[over] = 0
    ok = valid & ~over
    err = float(np.abs(units[ok] * scale - depth[ok]).max()) if ok.any() else 0.0
    return units.astype(np.uint16), err, int(over.sum())


def choose_float_scale(depth: np.ndarray) -> float:
    """Depth scale for a 32FC1 camera: millimetres when its values are whole millimetres, else 0.1 mm."""
    valid = depth[np.isfinite(depth) & (depth > 0)].astype(np.float64)
    if valid.size == 0:
        return MM
    # float32 holds a depth of a few metres to ~0.5 um: whole millimetres are within 1 um of k * 1 mm
    if np.abs(np.round(valid / MM) * MM - valid).max() < 1e-6 or valid.max() > 65535 * FINE_SCALE:
        return MM
    return FINE_SCALE


# -- transforms ------------------------------------------------------------------------------------
def transform_matrix(t) -> np.ndarray:
    """(4, 4) float64 of a ``geometry_msgs/Transform`` (translation, rotation quaternion x y z w)."""
    from scipy.spatial.transform import Rotation

    q = np.array([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w], dtype=np.float64)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-6:
        raise ValueError(f"rotation quaternion {q.tolist()} is not a rotation")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    out[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
    return out


class TfTree:
    """Parent links of tf frames: ``parent_from_child`` per child frame."""

    def __init__(self):
        self.links: dict[str, tuple[str, np.ndarray]] = {}

    @property
    def frames(self) -> set[str]:
        return set(self.links) | {p for p, _ in self.links.values()}

    def add(self, parent: str, child: str, parent_from_child: np.ndarray) -> None:
        self.links[child.lstrip("/")] = (parent.lstrip("/"), parent_from_child)

    def _to_root(self, frame: str) -> tuple[list[str], np.ndarray]:
        chain, pose = [frame], np.eye(4)
        while frame in self.links:
            parent, parent_from_child = self.links[frame]
            pose = parent_from_child @ pose
            frame = parent
            if frame in chain:
                raise DataError(f"tf: the transforms form a loop through frame '{frame}'")
            chain.append(frame)
        return chain, pose  # pose: root_from_<first frame>

    def lookup(self, target: str, source: str) -> np.ndarray:
        """``target_from_source`` through the tree (raises DataError naming what is missing)."""
        target, source = target.lstrip("/"), source.lstrip("/")
        frames = self.frames
        listing = ", ".join(sorted(frames)) or "none"
        if source not in frames:
            raise DataError(f"tf: frame id '{source}' is not in the tf tree (frames: {listing})")
        if target not in frames:
            raise DataError(f"tf: world frame '{target}' is not in the tf tree (frames: {listing}); "
                            "choose it with --world-frame")
        chain_s, root_from_source = self._to_root(source)
        chain_t, root_from_target = self._to_root(target)
        if chain_s[-1] != chain_t[-1]:
            raise DataError(f"tf: no chain of transforms between '{target}' and '{source}' (their trees have "
                            f"roots '{chain_t[-1]}' and '{chain_s[-1]}'): a transform is missing")
        return np.linalg.inv(root_from_target) @ root_from_source


# -- the source ------------------------------------------------------------------------------------
def _open_reader(paths: list[Path]):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    for p in paths:
        if not p.exists():
            raise DataError(f"{p}: bag not found")
    if len(paths) > 1 and any(p.suffix != ".bag" for p in paths):
        raise DataError(f"{paths[0]}: several sources must all be ROS 1 .bag files (a ROS 2 bag is one folder)")
    try:
        reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error types for unreadable bags
        raise DataError(f"{paths[0]}: not a readable ROS bag ({type(exc).__name__}: {exc})") from None
    return reader


def _first(reader, connections):
    for conn, _, raw in reader.messages(connections=connections):
        return reader.deserialize(raw, conn.msgtype)
    return None


def _camera_name(topic: str, topics: list[str], realsense: bool) -> str:
    parts = PurePosixPath(topic).parts[1:]
    first = parts[0] if parts else topic
    if realsense or sum(1 for t in topics if PurePosixPath(t).parts[1:2] == (first,)) == 1:
        name = first
    else:
        name = "_".join(parts)
    return _NAME_BAD.sub("_", name).strip("_") or "camera"


class BagSource:
    """Depth cameras of one ROS bag (or several ROS 1 bag files): see the module doc."""

    def __init__(self, config: ImportConfig):
        self.config = config
        self.paths = [Path(p) for p in config.sources]
        self.where = str(self.paths[0])
        self.realsense = config.format == "realsense"
        self.warnings = Warnings()
        self.pose_errors: dict[str, str] = {}
        self.max_rounding_m = 0.0
        reader = _open_reader(self.paths)
        try:
            self._scan(reader)
        finally:
            reader.close()

    # pass 1: topics, camera infos, transforms
    def _scan(self, reader) -> None:  # noqa: C901 (a flat list of message checks; split in a later round)
        cfg = self.config
        by_topic: dict[str, list] = {}
        for c in reader.connections:
            by_topic.setdefault(c.topic, []).append(c)
        types = {t: cs[0].msgtype for t, cs in by_topic.items()}
        images = sorted(t for t, m in types.items() if m == IMAGE)
        if self.realsense:
            images = [t for t in images if _REALSENSE_DEPTH.match(t)]
        if cfg.topics:
            for t in cfg.topics:
                if t not in types:
                    raise DataError(f"{self.where}: topic '{t}' given with --topics is not in the bag; topics are "
                                    + ", ".join(sorted(types)))
                if types[t] != IMAGE:
                    raise DataError(f"{self.where}: topic '{t}' is a {types[t]}; expected {IMAGE}")
            candidates = list(cfg.topics)
        else:
            candidates = images
        infos = {t: _first(reader, cs) for t, cs in by_topic.items() if types[t] == CAMERA_INFO}
        chosen = []
        for topic in candidates:
            msg = _first(reader, by_topic[topic])
            if msg is None or str(msg.encoding) not in DEPTH_ENCODINGS:
                if cfg.topics:
                    enc = "no message" if msg is None else f"encoding {msg.encoding!r}"
                    raise DataError(f"{self.where}: topic '{topic}' has {enc}; expected depth images in "
                                    + " or ".join(DEPTH_ENCODINGS))
                continue
            info_topic = self._info_topic(topic, msg, infos)
            if info_topic is None:
                text = (f"{self.where}: depth topic '{topic}' has no sensor_msgs/CameraInfo (looked for "
                        f"'{self._info_candidates(topic)[0]}' and a CameraInfo with frame id "
                        f"'{msg.header.frame_id}'): its intrinsics are unknown")
                if cfg.topics:
                    raise DataError(text)
                self.warnings.warn("depth topic without CameraInfo (skipped)", text + "; topic skipped")
                continue
            chosen.append((topic, msg, info_topic))
        if not chosen:
            depthless = ", ".join(images) or "none"
            raise DataError(f"{self.where}: no depth image topic to import (a {IMAGE} in "
                            f"{' or '.join(DEPTH_ENCODINGS)} with a CameraInfo); image topics: {depthless}; "
                            f"topics: {', '.join(sorted(types)) or 'none'}")
        tree = self._tf_tree(reader, by_topic) if not self.realsense else None
        names = [t for t, _, _ in chosen]
        self.cameras: list[SourceCamera] = []
        self.connections = []
        self.topic_camera: dict[str, str] = {}
        self.float_scale: dict[str, float] = {}
        for topic, msg, info_topic in chosen:
            name = _camera_name(topic, names, self.realsense)
            if name in self.topic_camera.values():
                raise DataError(f"{self.where}: two depth topics give the camera name '{name}'; choose with --topics")
            enc = str(msg.encoding)
            where = f"{self.where}: {info_topic}"
            if enc == "32FC1":
                scale = choose_float_scale(image_array(msg, f"{self.where}: {topic}"))
                self.float_scale[name] = scale
            else:
                scale = self._realsense_units(reader, by_topic, topic) if self.realsense else MM
            info = infos[info_topic]
            intr = intrinsics_from_camera_info(info, scale, where)
            d = np.asarray(_field(info, "d", "D"), dtype=np.float64)
            if d.size and np.abs(d).max() > 1e-9:
                self.warnings.warn("distortion not corrected", f"{where}: distortion {d.tolist()} is not undone "
                                   "(depth-rig/1 cameras are pinhole; depth images are usually rectified)")
            frame_id = str(msg.header.frame_id).lstrip("/")
            pose = None
            if tree is not None:
                try:
                    pose = tree.lookup(cfg.world_frame, frame_id) if tree.links else None
                    if pose is None:
                        raise DataError(f"{self.where}: the bag has no {' or '.join(TF_TOPICS)} transforms: the "
                                        f"pose of camera '{name}' (frame '{frame_id}') is unknown; give "
                                        "--calibration FILE")
                except DataError as exc:
                    text = str(exc) if str(exc).startswith(self.where) else f"{self.where}: topic '{topic}': {exc}"
                    if not cfg.calibration:
                        raise DataError(text) from None
                    self.pose_errors[name] = text
                if pose is not None and rigidity_error(pose) > 1e-6:
                    raise DataError(f"{self.where}: the tf chain from '{cfg.world_frame}' to '{frame_id}' is "
                                    "not a rigid transform")
            self.topic_camera[topic] = name
            self.connections += by_topic[topic]
            self.cameras.append(SourceCamera(name, intr, pose, topic, frame_id, enc))
        self.n_images = sum(c.msgcount for c in self.connections)

    def _info_candidates(self, topic: str) -> list[str]:
        m = _REALSENSE_DEPTH.match(topic)
        if m:
            return [f"/device_{m[1]}/sensor_{m[2]}/Depth_{m[3]}/info/camera_info"]
        return [str(PurePosixPath(topic).parent / "camera_info")]

    def _info_topic(self, topic: str, image, infos: dict) -> str | None:
        for t in self._info_candidates(topic):
            if infos.get(t) is not None:
                return t
        same = [t for t, m in infos.items() if m is not None and m.header.frame_id == image.header.frame_id]
        return same[0] if len(same) == 1 else None

    def _realsense_units(self, reader, by_topic, topic: str) -> float:
        m = _REALSENSE_DEPTH.match(topic)
        unit_topic = f"/device_{m[1]}/sensor_{m[2]}/option/Depth Units/value"
        msg = _first(reader, by_topic[unit_topic]) if unit_topic in by_topic else None
        if msg is None:
            self.warnings.warn("no depth units", f"{self.where}: no '{unit_topic}'; depth taken as millimetres")
            return MM
        # a float32 in the bag: 0.0001 arrives as 9.99999974e-05; its shortest decimal is the unit meant
        value = float(str(np.float32(msg.data)))
        if not np.isfinite(value) or value <= 0:
            raise DataError(f"{self.where}: '{unit_topic}' is {value}; expected metres per unit > 0")
        return value

    def _tf_tree(self, reader, by_topic) -> TfTree:
        tree = TfTree()
        first_dynamic: dict[str, np.ndarray] = {}
        for topic in TF_TOPICS:
            for conn, _, raw in reader.messages(connections=by_topic.get(topic, [])):
                msg = reader.deserialize(raw, conn.msgtype)
                for ts in getattr(msg, "transforms", []):
                    parent, child = str(ts.header.frame_id).lstrip("/"), str(ts.child_frame_id).lstrip("/")
                    try:
                        pose = transform_matrix(ts.transform)
                    except ValueError as exc:
                        raise DataError(f"{self.where}: {topic} transform '{parent}' -> '{child}': {exc}") from None
                    if topic == "/tf_static":
                        tree.add(parent, child, pose)
                    elif child not in first_dynamic:
                        first_dynamic[child] = pose
                        if child not in tree.links:
                            tree.add(parent, child, pose)
                    elif np.linalg.norm(pose[:3, 3] - first_dynamic[child][:3, 3]) > MOVING_TF_M:
                        self.warnings.warn("moving /tf transform", f"{self.where}: /tf transform '{parent}' -> "
                                           f"'{child}' moves by more than {MOVING_TF_M * 100:.0f} cm; its first "
                                           "value is used (cameras are assumed fixed)")
        return tree

    # pass 2: the images
    def images(self) -> Iterator[tuple[str, int, np.ndarray]]:
        reader = _open_reader(self.paths)
        try:
            connections = [c for c in reader.connections if c.topic in self.topic_camera]
            for conn, _, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, conn.msgtype)
                name = self.topic_camera[conn.topic]
                pixels = image_array(msg, f"{self.where}: {conn.topic}")
                if pixels.dtype == np.float32:
                    units, err, over = metres_to_units(pixels, self.float_scale[name])
                    self.max_rounding_m = max(self.max_rounding_m, err)
                    if over:
                        self.warnings.warn("depth beyond the unit range (set to 0)",
                                           f"{self.where}: {conn.topic}: {over} pixels deeper than "
                                           f"{65535 * self.float_scale[name]:.2f} m written as no measurement")
                    if err > 1e-6:
                        self.warnings.warn("32FC1 depth rounded", f"{self.where}: {conn.topic}: 32FC1 depth "
                                           f"rounded to {self.float_scale[name] * 1000:g} mm units "
                                           f"(largest error so far {err * 1000:.3f} mm)")
                else:
                    units = pixels
                yield name, stamp_ns(msg), units
        finally:
            reader.close()
