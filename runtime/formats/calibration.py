"""Calibration files in the formats people have: OpenCV YAML and OpenPTrack ``camera_poses.yaml``.

OpenCV YAML (read with ``cv2.FileStorage``, as ``cv::FileStorage`` writes
it). Either one camera at the top level or a ``cameras`` map of them by name
(the recording's camera name or the ROS ``frame_id``)::

    %YAML:1.0
    ---
    cameras:
      cam0:
        image_width: 640
        image_height: 480
        camera_matrix: !!opencv-matrix        # 3x3 K (also accepted: K)
          rows: 3
          cols: 3
          dt: d
          data: [525., 0., 319.5, 0., 527., 239.5, 0., 0., 1.]
        world_from_camera: !!opencv-matrix    # 4x4; or camera_from_world (4x4),
          ...                                 # or rvec + tvec (3x1, camera_from_world,
                                              # what cv2.solvePnP / calibrateCamera give)

OpenPTrack's ``camera_poses.yaml`` (``opt_calibration``)::

    poses:
      kinect1:
        translation: {x: 1.2, y: 0.3, z: 2.5}
        rotation: {x: 0.1, y: 0.2, z: 0.3, w: 0.9}

each pose being that of the camera's optical frame in the world frame. It has
no intrinsics (they come from the data).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel import tolerances
from depthskel.camera import Intrinsics, invert_rigid, rigidity_error
from depthskel.errors import DataError


@dataclass(frozen=True)
class CalibrationEntry:
    """What a calibration file says about one camera (None: it says nothing)."""

    intrinsics: Intrinsics | None
    world_from_camera: np.ndarray | None


def _check_pose(pose: np.ndarray, where: str) -> np.ndarray:
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise DataError(f"{where}: expected a 4x4 matrix of numbers, got shape {pose.shape}")
    if rigidity_error(pose) > tolerances.RIGID_TOLERANCE:
        raise DataError(f"{where}: not a rigid transform (rotation not orthonormal with det +1 or last row "
                        f"not 0 0 0 1; error {rigidity_error(pose):.2g})")
    return pose


def _mat(node, where: str) -> np.ndarray | None:
    if node.empty():
        return None
    m = node.mat()
    if m is None:
        raise DataError(f"{where}: expected an !!opencv-matrix")
    return np.asarray(m, dtype=np.float64)


def _opencv_camera(node, where: str) -> CalibrationEntry:
    import cv2

    k = _mat(node.getNode("camera_matrix"), f"{where}.camera_matrix")
    if k is None:
        k = _mat(node.getNode("K"), f"{where}.K")
    intr = None
    if k is not None:
        if k.shape != (3, 3) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise DataError(f"{where}.camera_matrix: expected a 3x3 K with fx, fy > 0, got {k.tolist()}")
        w, h = node.getNode("image_width"), node.getNode("image_height")
        if w.empty() or h.empty():
            raise DataError(f"{where}: camera_matrix needs image_width and image_height beside it")
        intr = Intrinsics(width=int(w.real()), height=int(h.real()), fx=float(k[0, 0]), fy=float(k[1, 1]),
                          cx=float(k[0, 2]), cy=float(k[1, 2]))
    pose = _mat(node.getNode("world_from_camera"), f"{where}.world_from_camera")
    if pose is not None:
        pose = _check_pose(pose, f"{where}.world_from_camera")
    else:
        inv = _mat(node.getNode("camera_from_world"), f"{where}.camera_from_world")
        rvec, tvec = _mat(node.getNode("rvec"), f"{where}.rvec"), _mat(node.getNode("tvec"), f"{where}.tvec")
        if inv is not None:
            pose = invert_rigid(_check_pose(inv, f"{where}.camera_from_world"))
        elif rvec is not None or tvec is not None:
            if rvec is None or tvec is None or rvec.size != 3 or tvec.size != 3:
                raise DataError(f"{where}: rvec and tvec must both be given, 3 numbers each")
            camera_from_world = np.eye(4)
            camera_from_world[:3, :3] = cv2.Rodrigues(rvec.reshape(3, 1))[0]
            camera_from_world[:3, 3] = tvec.ravel()
            pose = invert_rigid(camera_from_world)
    if intr is None and pose is None:
        raise DataError(f"{where}: neither camera_matrix nor a pose (world_from_camera, camera_from_world, "
                        "rvec/tvec)")
    return CalibrationEntry(intr, pose)


def read_opencv_yaml(path: Path) -> dict[str, CalibrationEntry]:
    """Cameras of an OpenCV FileStorage YAML file (see the module doc)."""
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise DataError(f"{path}: not an OpenCV FileStorage file ({str(exc).strip().splitlines()[-1]})") from None
    if not fs.isOpened():
        raise DataError(f"{path}: cannot be opened as an OpenCV FileStorage file")
    try:
        cams = fs.getNode("cameras")
        if cams.empty():
            return {"": _opencv_camera(fs.root(), str(path))}
        if not cams.isMap():
            raise DataError(f"{path}: key 'cameras' must map camera names to their calibration")
        return {name: _opencv_camera(cams.getNode(name), f"{path}: cameras.{name}") for name in cams.keys()}
    finally:
        fs.release()


def read_openptrack(path: Path, data: dict) -> dict[str, CalibrationEntry]:
    """Poses of an OpenPTrack ``camera_poses.yaml`` (see the module doc)."""
    from scipy.spatial.transform import Rotation

    poses = data.get("poses")
    if not isinstance(poses, dict) or not poses:
        raise DataError(f"{path}: key 'poses' must map camera names to translation and rotation")
    out = {}
    for name, entry in poses.items():
        where = f"{path}: poses.{name}"
        try:
            t = [float(entry["translation"][k]) for k in "xyz"]
            q = np.array([float(entry["rotation"][k]) for k in "xyzw"])
        except (KeyError, TypeError, ValueError):
            raise DataError(f"{where}: expected translation {{x, y, z}} and rotation {{x, y, z, w}}") from None
        if not np.all(np.isfinite(t)) or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1) > 1e-3:
            raise DataError(f"{where}: rotation {q.tolist()} is not a unit quaternion (x, y, z, w)")
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        pose[:3, 3] = t
        out[str(name)] = CalibrationEntry(None, pose)
    return out


def read_calibration(path: str | Path) -> dict[str, CalibrationEntry]:
    """The cameras of a calibration file, by name (``""``: a single unnamed camera).

    Raises
    ------
    DataError
        Missing file, a format that is neither, or a bad entry (named).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: calibration file not found")
    text = path.read_text(errors="replace")
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        return read_opencv_yaml(path)
    from ruamel.yaml import YAML, YAMLError

    try:
        data = YAML(typ="safe").load(text)
    except YAMLError as exc:
        raise DataError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if isinstance(data, dict) and "poses" in data:
        return read_openptrack(path, data)
    return read_opencv_yaml(path)
