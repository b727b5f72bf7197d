"""``runtime track --rerun FILE.rrd``: every stage of every frame, for the rerun viewer.

Entities (timeline ``frame``; world frame z up, metres):

- ``world/cameras/<cam>``: the camera's pose and pinhole (static), its depth
  image, and ``world/cameras/<cam>/cloud``: its points in the world frame
  (after the tracker's floor correction), every ``CLOUD_STRIDE``-th pixel;
- ``world/fused``: the fused clouds of the people of the frame;
- ``world/skeletons/<id>``: each tracked skeleton (joints and bones);
- ``world/ground_truth/<id>``: the recording's ``gt.jsonl`` skeletons when present;
- ``virtual/<id>/depth`` and ``virtual/<id>/labels``: each person's virtual
  frontal depth image and its part labels (segmentation, the parts' colours).

Open with ``rerun FILE.rrd``. The file is written under a temporary name and
renamed when the run ends; a failed run leaves none.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from depthskel.camera import transform_points
from depthskel.errors import DataError
from depthskel.joints import BONES, JOINT_NAMES
from depthskel.parts import PALETTE, PART_NAMES
from depthskel.rig import Recording
from depthskel.skeletons import Person, read_skeletons
from runtime.cloud import points_from_depth_strided

CLOUD_STRIDE = 4
"""pixels: every 4th row and column of each camera (19,200 points of a 640x480 frame), enough to see the scene."""
GT_COLOUR = (160, 160, 160)
ID_COLOURS = np.array([(255, 255, 0), (255, 0, 255), (0, 255, 0), (0, 128, 255), (255, 128, 0), (255, 255, 255)])
"""RGB colour of each track id (cycled)."""


class RerunLogger:
    """Logs a tracking run to a ``.rrd`` file (see the module doc).

    Parameters
    ----------
    path : path of the ``.rrd`` file
    rec : Recording being tracked
    tracker : runtime.tracker.Tracker doing the tracking
    """

    def __init__(self, path: str | os.PathLike, rec: Recording, tracker):
        try:
            import rerun as rr
        except ImportError:
            raise DataError(f"{path}: logging to rerun needs the rerun-sdk package ('pip install rerun-sdk')") from None
        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self.tracker = tracker
        self.stream = rr.RecordingStream("depthskel", recording_id=str(rec.folder))
        self.stream.save(str(self._tmp))
        self._shown: set[str] = set()  # per-person entities of the last frame (cleared when gone)
        self.gt = {}
        if rec.gt_path.is_file():
            self.gt = {f.frame: f.persons for f in read_skeletons(rec.gt_path)}
        s = self.stream
        s.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        s.log("virtual", rr.AnnotationContext([(k, PART_NAMES[k], tuple(int(c) for c in PALETTE[k]))
                                               for k in range(len(PALETTE))]), static=True)
        for cam in tracker.rig.cameras:
            i = cam.intrinsics
            pose = np.asarray(cam.world_from_camera)
            s.log(f"world/cameras/{cam.name}", rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]),
                  static=True)
            s.log(f"world/cameras/{cam.name}", rr.Pinhole(image_from_camera=i.matrix, resolution=[i.width, i.height],
                                                          camera_xyz=rr.ViewCoordinates.RDF), static=True)

    def _skeleton(self, entity: str, person: Person, colour) -> None:
        rr = self.rr
        ok = np.isfinite(person.joints).all(axis=1)
        names = [n for n, k in zip(JOINT_NAMES, ok, strict=True) if k]
        self._show(f"{entity}/joints", rr.Points3D(person.joints[ok], colors=colour, radii=0.025, labels=names))
        strips = [person.joints[[a, b]] for a, b in BONES if ok[a] and ok[b]]
        self._show(f"{entity}/bones", rr.LineStrips3D(strips, colors=colour, radii=0.01))

    def _show(self, entity: str, archetype) -> None:
        self.stream.log(entity, archetype)
        self._now.add(entity)

    def log_frame(self, index: int, depth_by_camera: dict[str, np.ndarray], persons: list[Person]) -> None:
        """Log one processed frame (call right after ``tracker.process``)."""
        rr, s = self.rr, self.stream
        s.set_time("frame", sequence=index)
        for cam in self.tracker.rig.cameras:
            depth = depth_by_camera.get(cam.name)
            base = f"world/cameras/{cam.name}"
            if depth is None:
                s.log(base + "/cloud", rr.Clear(recursive=False))
                continue
            s.log(base + "/depth", rr.DepthImage(depth, meter=1.0))
            pose = self.tracker.floor_correction.get(cam.name, np.eye(4)) @ cam.world_from_camera
            pts, _ = points_from_depth_strided(depth, cam.intrinsics, CLOUD_STRIDE)
            s.log(base + "/cloud", rr.Points3D(transform_points(pose, pts), radii=0.01))
        fused = [p.cloud for p in getattr(self.tracker, "last_fused", [])]
        s.log("world/fused", rr.Points3D(np.concatenate(fused) if fused else np.zeros((0, 3)), radii=0.012,
                                         colors=(255, 80, 80)))
        self._now: set[str] = set()
        for p in persons:
            self._skeleton(f"world/skeletons/{p.id}", p, ID_COLOURS[p.id % len(ID_COLOURS)])
        if self.gt:
            for p in self.gt.get(index, []):
                self._skeleton(f"world/ground_truth/{p.id}", p, GT_COLOUR)
        for v in self.tracker.last_views:
            self._show(f"virtual/{v.track_id}/depth", rr.DepthImage(v.view.depth, meter=1.0))
            self._show(f"virtual/{v.track_id}/labels", rr.SegmentationImage(v.labels))
        for gone in sorted(self._shown - self._now):  # people no longer there leave the view
            s.log(gone, rr.Clear(recursive=False))
        self._shown = self._now

    def close(self) -> None:
        """Finish the file and give it its name."""
        self.stream.flush()
        self.stream.disconnect()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        try:
            self.stream.disconnect()
        finally:
            self._tmp.unlink(missing_ok=True)
