"""Hand-made test people and scenes for the runtime's tests and benchmark.

A :class:`Mannequin` is a person built of ellipsoids (head, neck, chest,
pelvis, arms, legs, feet pointing forward) with known joint centres in the
order of :mod:`depthskel.joints` and a part label per ellipsoid, split and
overridden like the part table of CONVENTIONS.md (chest/hip at the navel,
left/right by the sagittal plane, shoulder/elbow/knee regions around the
joints). :func:`render` ray-casts a :class:`Scene` (people, boxes, the floor
z = 0) exactly into any calibrated camera, giving a depth image in metres and
its label image.

:class:`SilhouetteClassifier` is a stand-in for the forest: it labels the
pixels of a frontal virtual view by where they lie on the silhouette
(height above the floor, side of the body's centre line), following the
mannequin's proportions. It only works on frontal views of upright people,
which is what the virtual camera gives it, and is used where no trained
forest is available (tests, the benchmark).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depthskel.camera import KINECT_V1, Intrinsics, world_from_camera_look_at
from depthskel.errors import check_shape
from depthskel.joints import JOINT_IDS
from depthskel.parts import N_PARTS, PART_IDS
from depthskel.rig import CameraSpec, Rig, write_frame, write_rig
from depthskel.skeletons import Frame, Person, write_skeletons

REFERENCE_HEIGHT = 1.75
"""metres: height of the mannequin at scale 1 (every length below is for it)."""
NAVEL = 1.05
"""metres: height of the chest/hip boundary at scale 1."""
CROTCH = 0.82
"""metres: top of the legs at scale 1."""
SHOULDER_REGION = 0.08
"""metres: radius of the shoulder label region around the joint (CONVENTIONS.md)."""
ELBOW_REGION = 0.06
KNEE_REGION = 0.08
UPPER_ARM, FOREARM, HAND = 0.29, 0.26, 0.18
"""metres: segment lengths at scale 1."""


def kinect_noise_sigma(z: np.ndarray) -> np.ndarray:
    """Kinect v1 depth noise, metres (grows with the square of the depth)."""
    return 0.0012 + 0.0019 * (np.asarray(z) - 0.4) ** 2


@dataclass
class Mannequin:
    """A standing person made of ellipsoids.

    Attributes
    ----------
    x, y : float, metres, world frame
        Position on the floor (between the feet).
    yaw_deg : float, degrees
        Facing direction: the person looks along (cos yaw, sin yaw, 0).
    height : float, metres
    arm_abduction_deg : float, degrees
        Arms raised sideways from hanging (0) towards horizontal (90).
    elbow_flex_deg : float, degrees
        Forearms bent forward from straight.
    """

    x: float = 0.0
    y: float = 0.0
    yaw_deg: float = 0.0
    height: float = 1.75
    arm_abduction_deg: float = 20.0
    elbow_flex_deg: float = 10.0

    @property
    def scale(self) -> float:
        return self.height / REFERENCE_HEIGHT

    @property
    def world_from_body(self) -> np.ndarray:
        """(4, 4) float64: body frame (x forward, y to the person's left, z up) to world."""
        a = np.radians(self.yaw_deg)
        out = np.eye(4)
        out[:2, 0] = (np.cos(a), np.sin(a))
        out[:2, 1] = (-np.sin(a), np.cos(a))
        out[:2, 3] = (self.x, self.y)
        return out

    def _body_joints(self) -> dict[str, np.ndarray]:
        s = self.scale
        a, b = np.radians(self.arm_abduction_deg), np.radians(self.elbow_flex_deg)
        j = {
            "head": (0, 0, 1.635),
            "neck": (0, 0, 1.45),
            "shoulder_left": (0, 0.19, 1.42),
            "shoulder_right": (0, -0.19, 1.42),
            "hip_left": (0, 0.09, 0.92),
            "hip_right": (0, -0.09, 0.92),
            "knee_left": (0.01, 0.09, 0.50),
            "knee_right": (0.01, -0.09, 0.50),
            "ankle_left": (0, 0.09, 0.08),
            "ankle_right": (0, -0.09, 0.08),
        }
        j = {k: np.array(v, dtype=np.float64) * s for k, v in j.items()}
        for side, sign in (("left", 1.0), ("right", -1.0)):
            up = np.array([0.0, sign * np.sin(a), -np.cos(a)])
            fore = np.array([np.sin(b), sign * np.sin(a) * np.cos(b), -np.cos(a) * np.cos(b)])
            j[f"elbow_{side}"] = j[f"shoulder_{side}"] + UPPER_ARM * s * up
            j[f"wrist_{side}"] = j[f"elbow_{side}"] + FOREARM * s * fore
            j[f"hand_end_{side}"] = j[f"wrist_{side}"] + HAND * s * fore
        j["torso"] = 0.5 * (j["neck"] + 0.5 * (j["hip_left"] + j["hip_right"]))
        return j

    def joints(self) -> np.ndarray:
        """(15, 3) float64, metres, world frame: the joint centres in the spec's order."""
        j = self._body_joints()
        body = np.array([j[name] for name in JOINT_IDS])
        t = self.world_from_body
        return body @ t[:3, :3].T + t[:3, 3]

    def primitives(self) -> list[Ellipsoid]:
        """The ellipsoids of the body, world frame."""
        s = self.scale
        j = self._body_joints()
        t = self.world_from_body
        out = [
            Ellipsoid("head", (0, 0, 1.635 * s), np.eye(3), np.array([0.095, 0.08, 0.115]) * s),
            Ellipsoid("neck", (0, 0, 1.49 * s), np.eye(3), np.array([0.055, 0.055, 0.08]) * s),
            Ellipsoid("torso", (0, 0, 1.24 * s), np.eye(3), np.array([0.115, 0.175, 0.24]) * s),
            Ellipsoid("torso", (0, 0, 0.96 * s), np.eye(3), np.array([0.11, 0.165, 0.15]) * s),
        ]
        for side in ("left", "right"):
            out.append(_segment(f"upperarm_{side}", j[f"shoulder_{side}"], j[f"elbow_{side}"], 0.045 * s))
            out.append(_segment(f"forearm_{side}", j[f"elbow_{side}"], j[f"wrist_{side}"], 0.037 * s))
            out.append(_segment(f"hand_{side}", j[f"wrist_{side}"], j[f"hand_end_{side}"], 0.03 * s))
            out.append(_segment(f"thigh_{side}", j[f"hip_{side}"] + (0, 0, 0.04 * s), j[f"knee_{side}"], 0.075 * s))
            out.append(_segment(f"shin_{side}", j[f"knee_{side}"], j[f"ankle_{side}"], 0.052 * s))
            out.append(Ellipsoid(f"foot_{side}", j[f"ankle_{side}"] + np.array([0.07, 0, -0.04]) * s,
                                 np.eye(3), np.array([0.12, 0.045, 0.04]) * s))
        for e in out:
            e.centre = t[:3, :3] @ np.asarray(e.centre, dtype=np.float64) + t[:3, 3]
            e.axes = t[:3, :3] @ e.axes
        return out

    def relabel(self, points: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Part labels of surface points, refined as CONVENTIONS.md defines the parts.

        Parameters
        ----------
        points : (n, 3) float, metres, world frame, on this mannequin
        labels : (n,) uint8, the label of the ellipsoid each point is on
            (``torso`` points carry :data:`TORSO`)

        Returns
        -------
        (n,) uint8 part ids
        """
        inv = np.linalg.inv(self.world_from_body)
        local = points @ inv[:3, :3].T + inv[:3, 3]
        s = self.scale
        left = local[:, 1] > 0
        out = labels.copy()
        torso = labels == TORSO
        chest = local[:, 2] >= NAVEL * s
        out[torso & chest] = np.where(left[torso & chest], PART_IDS["chest_left"], PART_IDS["chest_right"])
        out[torso & ~chest] = np.where(left[torso & ~chest], PART_IDS["hip_left"], PART_IDS["hip_right"])
        j = self._body_joints()
        for side in ("left", "right"):
            arm = np.isin(labels, [TORSO, PART_IDS[f"upperarm_{side}"], PART_IDS["neck"]])
            near = np.linalg.norm(local - j[f"shoulder_{side}"], axis=1) < SHOULDER_REGION * s
            out[arm & near] = PART_IDS[f"shoulder_{side}"]
            arm = np.isin(labels, [PART_IDS[f"upperarm_{side}"], PART_IDS[f"forearm_{side}"]])
            near = np.linalg.norm(local - j[f"elbow_{side}"], axis=1) < ELBOW_REGION * s
            out[arm & near] = PART_IDS[f"elbow_{side}"]
            leg = np.isin(labels, [PART_IDS[f"thigh_{side}"], PART_IDS[f"shin_{side}"]])
            near = np.linalg.norm(local - j[f"knee_{side}"], axis=1) < KNEE_REGION * s
            out[leg & near] = PART_IDS[f"knee_{side}"]
        return out


TORSO = 100
"""Provisional label of torso surface before the chest/hip, left/right split."""


@dataclass
class Ellipsoid:
    """An ellipsoid: centre, axes (columns, unit) and semi-axes, world frame, metres."""

    part: str
    centre: np.ndarray
    axes: np.ndarray
    radii: np.ndarray

    @property
    def label(self) -> int:
        return TORSO if self.part == "torso" else PART_IDS[self.part]

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """(n,) ray parameter of the first hit (inf for a miss) of rays origin + t dirs."""
        o = (self.axes.T @ (origin - self.centre)) / self.radii
        d = (dirs @ self.axes) / self.radii
        a = np.einsum("ij,ij->i", d, d)
        b = 2.0 * d @ o
        c = o @ o - 1.0
        disc = b * b - 4 * a * c
        t = np.full(len(dirs), np.inf)
        hit = disc >= 0
        t_hit = (-b[hit] - np.sqrt(disc[hit])) / (2 * a[hit])
        t[np.nonzero(hit)[0][t_hit > 0]] = t_hit[t_hit > 0]
        return t

    def corners(self) -> np.ndarray:
        """(8, 3) corners of its bounding box."""
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
        return self.centre + (signs * self.radii) @ self.axes.T


def _segment(part: str, a: np.ndarray, b: np.ndarray, radius: float) -> Ellipsoid:
    """An ellipsoid along the segment a-b, reaching a little past its ends."""
    axis = b - a
    length = np.linalg.norm(axis)
    z = axis / length
    x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Ellipsoid(
        part, 0.5 * (a + b), np.stack([x, y, z], axis=1), np.array([radius, radius, 0.5 * length + 0.6 * radius])
    )


@dataclass
class Box:
    """A box standing on the floor (an object that is not a person).

    Attributes
    ----------
    x, y : float, metres, centre of its footprint
    size : (3,) float, metres, extents along its own x, y and z
    yaw_deg : float, degrees
    """

    x: float = 0.0
    y: float = 0.0
    size: tuple[float, float, float] = (0.5, 0.5, 1.8)
    yaw_deg: float = 0.0

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        a = np.radians(self.yaw_deg)
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        half = np.asarray(self.size) / 2
        centre = np.array([self.x, self.y, half[2]])
        o = rot.T @ (origin - centre)
        d = dirs @ rot
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - o) / d
            t2 = (half - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        return np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)

    def corners(self) -> np.ndarray:
        a = np.radians(self.yaw_deg)
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        half = np.asarray(self.size) / 2
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
        return np.array([self.x, self.y, half[2]]) + (signs * half) @ rot.T


@dataclass
class Scene:
    """People, boxes and (optionally) the floor plane z = 0."""

    people: list[Mannequin] = field(default_factory=list)
    boxes: list[Box] = field(default_factory=list)
    floor: bool = True
    floor_extent: float = 5.0
    """metres: the floor is the square |x|, |y| <= this (a room, not an endless plane)."""


def _bbox_pixels(corners_world: np.ndarray, camera_from_world: np.ndarray, intr: Intrinsics):
    """Pixel box (r0, r1, c0, c1) covering the projected corners, or the whole image."""
    cam = corners_world @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    if np.any(cam[:, 2] <= 0.05):
        return 0, intr.height, 0, intr.width
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    c0, c1 = int(max(0, np.floor(u.min()))), int(min(intr.width, np.ceil(u.max()) + 1))
    r0, r1 = int(max(0, np.floor(v.min()))), int(min(intr.height, np.ceil(v.max()) + 1))
    return r0, max(r0, r1), c0, max(c0, c1)


def render(
    scene: Scene, camera: CameraSpec, noise: bool = False, random_state=None
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast a scene into a camera.

    Parameters
    ----------
    scene : Scene
    camera : CameraSpec
    noise : bool
        Add Kinect v1 depth noise (:func:`kinect_noise_sigma`).
    random_state : int or numpy Generator, optional

    Returns
    -------
    depth : (h, w) float32, metres, 0 = no measurement
    labels : (h, w) uint8, part ids (0 for floor, boxes and nothing)
    """
    intr = camera.intrinsics
    h, w = intr.height, intr.width
    world_from_camera = np.asarray(camera.world_from_camera, dtype=np.float64)
    camera_from_world = np.linalg.inv(world_from_camera)
    origin = world_from_camera[:3, 3]
    rot = world_from_camera[:3, :3]
    depth = np.full((h, w), np.inf)
    labels = np.zeros((h, w), np.uint8)
    owner = np.full((h, w), -1, np.int64)

    def cast(r0, r1, c0, c1):
        rr, cc = np.mgrid[r0:r1, c0:c1]
        rays = np.stack([(cc.ravel() - intr.cx) / intr.fx, (rr.ravel() - intr.cy) / intr.fy,
                         np.ones(rr.size)], axis=1)
        return rr.ravel(), cc.ravel(), rays @ rot.T  # t along these is the camera depth

    if scene.floor:
        rr, cc, dirs = cast(0, h, 0, w)
        with np.errstate(divide="ignore"):
            t = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
        hit = origin[:2] + t[:, None] * dirs[:, :2]
        t[np.any(np.abs(hit) > scene.floor_extent, axis=1)] = np.inf
        depth[rr, cc] = t
    items = [(k, e) for k, m in enumerate(scene.people) for e in m.primitives()]
    items += [(-1, b) for b in scene.boxes]
    for k, prim in items:
        rr, cc, dirs = cast(*_bbox_pixels(prim.corners(), camera_from_world, intr))
        if len(rr) == 0:
            continue
        t = prim.intersect(origin, dirs)
        closer = t < depth[rr, cc]
        rr, cc = rr[closer], cc[closer]
        depth[rr, cc] = t[closer]
        labels[rr, cc] = prim.label if k >= 0 else 0
        owner[rr, cc] = k
    for k, m in enumerate(scene.people):
        rr, cc = np.nonzero(owner == k)
        if len(rr) == 0:
            continue
        z = depth[rr, cc]
        rays = np.stack([(cc - intr.cx) / intr.fx * z, (rr - intr.cy) / intr.fy * z, z], axis=1)
        labels[rr, cc] = m.relabel(rays @ rot.T + origin, labels[rr, cc])
    depth[~np.isfinite(depth)] = 0.0
    if noise:
        rng = np.random.default_rng(random_state)
        valid = depth > 0
        depth[valid] += rng.normal(size=valid.sum()) * kinect_noise_sigma(depth[valid])
    return depth.astype(np.float32), labels


def ring_rig(
    n_cameras: int = 2, radius: float = 3.5, height: float = 2.5, target=(0.0, 0.0, 1.0),
    intrinsics: Intrinsics = KINECT_V1, start_deg: float = -90.0,
) -> Rig:
    """Cameras evenly spaced on a circle around ``target``, 2.5 m high, tilted down at it.

    Camera 0 is at angle ``start_deg`` (default: on the -y side, looking along +y).
    """
    cams = []
    for k in range(n_cameras):
        a = np.radians(start_deg + 360.0 * k / n_cameras)
        pos = np.array([target[0] + radius * np.cos(a), target[1] + radius * np.sin(a), height])
        cams.append(CameraSpec(f"cam{k}", intrinsics, world_from_camera_look_at(pos, np.asarray(target, float))))
    return Rig(cameras=tuple(cams), fps=30.0, reference="cam0")


def write_recording(
    folder: str | Path, rig: Rig, scenes: list[Scene], noise: bool = False, random_state=0
) -> Path:
    """Write a ``depth-rig/1`` recording of scenes (one per frame) and its ``gt.jsonl``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_rig(folder, rig)
    rng = np.random.default_rng(random_state)
    frames = []
    for i, scene in enumerate(scenes):
        for cam in rig.cameras:
            depth, _ = render(scene, cam, noise=noise, random_state=rng)
            write_frame(folder, cam, i, depth)
        persons = [Person(id=k, joints=m.joints()) for k, m in enumerate(scene.people)]
        frames.append(Frame(frame=i, time=i / rig.fps, persons=persons))
    write_skeletons(folder / "gt.jsonl", frames)
    return folder


DEFAULT_TRAINING_VIEW = {
    "distance_m": 2.8,
    "camera_height_m": 1.3,
    "pitch_deg": 8.0,
    "intrinsics": {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480},
}
"""A plausible view of a forest's training images (used by the stand-in classifier)."""


class SilhouetteClassifier:
    """Stand-in for the forest: labels a frontal view by position on the silhouette.

    Each valid pixel is back-projected with the training intrinsics and put in
    an upright frame with the training camera's height and pitch; its height
    above the floor and its side of the body's centre line (image right is the
    person's left: they face the camera) choose the part, using the
    mannequin's proportions scaled to the silhouette's height.

    Parameters
    ----------
    training_view : dict, optional
        As ``PartClassifier.training_view`` (default :data:`DEFAULT_TRAINING_VIEW`).
    confidence : float
        Probability given to the chosen part; the rest is shared evenly.
    """

    def __init__(self, training_view: dict | None = None, confidence: float = 0.9):
        self.training_view = dict(training_view or DEFAULT_TRAINING_VIEW)
        self.confidence = confidence

    def upright(self, depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """(n, 2) float64, metres: (lateral to image right, height above floor) of pixels."""
        i = self.training_view["intrinsics"]
        pitch = np.radians(self.training_view["pitch_deg"])
        z = depth[pixels[:, 0], pixels[:, 1]].astype(np.float64)
        x = (pixels[:, 1] - i["cx"]) * z / i["fx"]
        y = (pixels[:, 0] - i["cy"]) * z / i["fy"]
        up = self.training_view["camera_height_m"] - y * np.cos(pitch) - z * np.sin(pitch)
        return np.stack([x, up], axis=1)

    def predict(self, depth: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        check_shape("pixels", pixels, (None, 2))
        all_px = np.argwhere(depth[::4, ::4] > 0) * 4  # the silhouette's extent, cheaply
        labels = np.full(len(pixels), PART_IDS["chest_left"], np.uint8)
        if len(all_px) and len(pixels):
            every = self.upright(depth, all_px)
            s = every[:, 1].max() / REFERENCE_HEIGHT
            band = (every[:, 1] > 1.1 * s) & (every[:, 1] < 1.4 * s)
            centre = np.median(every[band, 0]) if band.any() else np.median(every[:, 0])
            lat, up = self.upright(depth, pixels).T
            labels = self._rules((lat - centre) / s, up / s)
        probs = np.full((len(pixels), N_PARTS), (1 - self.confidence) / (N_PARTS - 1), np.float32)
        probs[np.arange(len(pixels)), labels.astype(np.int64) - 1] = self.confidence
        return labels, probs

    @staticmethod
    def _rules(lat: np.ndarray, up: np.ndarray) -> np.ndarray:
        """Part ids from (lateral, height) at scale 1; lateral > 0 is the person's left."""
        left = lat > 0

        def ids(name: str) -> np.ndarray:
            return np.where(left, PART_IDS[f"{name}_left"], PART_IDS[f"{name}_right"]).astype(np.uint8)

        out = np.where(up >= NAVEL, ids("chest"), ids("hip"))
        alat = np.abs(lat)
        shoulder_h = 1.42
        elbow_h = shoulder_h - UPPER_ARM * np.cos(np.radians(20.0))
        wrist_h = elbow_h - FOREARM * np.cos(np.radians(20.0))
        arm = (alat > 0.185) & (up > 0.6) & (up < 1.45)
        out = np.where(arm & (up < wrist_h), ids("hand"), out)
        out = np.where(arm & (up >= wrist_h), ids("forearm"), out)
        out = np.where(arm & (up >= elbow_h), ids("upperarm"), out)
        out = np.where(arm & (np.abs(up - elbow_h) < ELBOW_REGION), ids("elbow"), out)
        out = np.where((alat > 0.11) & (alat < 0.27) & (up > shoulder_h - SHOULDER_REGION) & (up < 1.5),
                       ids("shoulder"), out)
        leg = (up < CROTCH) & ~arm
        out = np.where(leg & (up >= 0.12), ids("shin"), out)
        out = np.where(leg & (up >= 0.58), ids("thigh"), out)
        out = np.where(leg & (np.abs(up - 0.50) < KNEE_REGION), ids("knee"), out)
        out = np.where(leg & (up < 0.12), ids("foot"), out)
        out = np.where((up > 1.445) & (alat < 0.11), PART_IDS["neck"], out)
        out = np.where(up > 1.52, PART_IDS["head"], out)
        return out.astype(np.uint8)


def bench_classifier(model) -> tuple[object, str]:
    """The classifier a benchmark runs, and the line that says what it is.

    The forest at ``model`` with the runtime config's ``classify.threads`` and
    ``classify.backend``, or :class:`SilhouetteClassifier` (said so) when there
    is no model file.
    """
    from pathlib import Path

    from depthskel.config import load
    from runtime.classify import load_classifier
    from runtime.config import RuntimeConfig

    if not Path(model).is_file():
        return SilhouetteClassifier(), "STAND-IN SilhouetteClassifier (no forest model found)"
    cfg = load(RuntimeConfig, None).classify
    classifier = load_classifier(model, cfg.threads, cfg.backend)
    return classifier, f"forest {model} ({getattr(classifier, 'backend', '?')} traversal, {cfg.threads} threads)"
