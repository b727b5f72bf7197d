"""Camera viewpoints around a person, as a camera network would see them.

A view puts an OpenCV camera at some height and horizontal distance from the
person, at some yaw around them, looking at a target point on the torso
(between the hip centre and the neck, jittered), with a little roll. A
``frontal_fraction`` of the views lies within ``frontal_half_width_deg`` of
the body's front (the runtime classifies frontal virtual views, so the
forest must see many of those); the rest are uniform over 360 degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from depthskel.camera import world_from_camera_look_at
from depthskel.config import option
from depthskel.errors import ConfigError, bad_value, check_shape
from depthskel.joints import JOINT_IDS

HIP_LEFT, HIP_RIGHT, NECK, TORSO = (JOINT_IDS[n] for n in ("hip_left", "hip_right", "neck", "torso"))


@dataclass
class ViewsConfig:
    """Distributions of camera viewpoints around the person."""

    height_m: list[float] = option(
        [0.5, 3.0], "camera height above the floor, uniform in [low, high], metres", lo=0.1, hi=6.0, length=2
    )
    distance_m: list[float] = option(
        [1.0, 5.0], "horizontal camera-to-person distance, uniform in [low, high], metres", lo=0.3, hi=15.0, length=2
    )
    frontal_fraction: float = option(
        0.5, "share of views within frontal_half_width_deg of the body's front", lo=0.0, hi=1.0
    )
    frontal_half_width_deg: float = option(30.0, "half width of the frontal yaw sector, degrees", lo=0.0, hi=180.0)
    target_torso_fraction: list[float] = option(
        [0.0, 0.8],
        "look-at point between hip centre (0) and neck (1), uniform in [low, high]",
        lo=-0.5,
        hi=1.5,
        length=2,
    )
    target_jitter_m: float = option(
        0.05, "standard deviation of the look-at point jitter per axis, metres", lo=0.0, hi=0.5
    )
    roll_jitter_deg: float = option(
        3.0, "standard deviation of the camera roll about its optical axis, degrees", lo=0.0, hi=45.0
    )

    def validate(self, where: str) -> None:
        for key in ("height_m", "distance_m", "target_torso_fraction"):
            pair = getattr(self, key)
            if pair[0] > pair[1]:
                raise ConfigError(bad_value(where, f"views.{key}", pair, "[low, high] with low <= high"))


@dataclass(frozen=True)
class View:
    """One sampled viewpoint and its metadata.

    Attributes
    ----------
    world_from_camera : (4, 4) float64
        OpenCV camera pose.
    yaw_deg : float, degrees in (-180, 180]
        Angle about z from the body's front direction to the direction from
        the person to the camera: 0 = the person faces the camera, positive
        = camera towards the person's left.
    pitch_deg : float, degrees
        Optical axis below the horizontal (positive looks down).
    distance_m : float, metres
        Horizontal distance from the camera to the person's torso joint.
    camera_height_m : float, metres
    """

    world_from_camera: np.ndarray
    yaw_deg: float
    pitch_deg: float
    distance_m: float
    camera_height_m: float


def wrap_deg(angle: np.ndarray | float):
    """Angle(s) wrapped to (-180, 180] degrees."""
    out = -((-(np.asarray(angle, dtype=np.float64) + 180.0)) % 360.0) + 180.0
    return float(out) if np.ndim(out) == 0 else out


def yaw_to_camera_deg(position_xy, heading_rad, camera_xy):
    """Yaw of a person relative to a camera, degrees (-180, 180]; 0 = facing it.

    Signed angle about z from the body's front direction to the direction from
    the person to the camera (the ``yaw_deg`` of training datasets and of
    recordings' ``gt_meta.jsonl``).

    Parameters
    ----------
    position_xy : (..., 2) float, metres, world frame
    heading_rad : (...) float, radians
        Direction the body's front faces (yaw about z, 0 = +x).
    camera_xy : (2,) float, metres, world frame
    """
    d = np.asarray(camera_xy, dtype=np.float64) - np.asarray(position_xy, dtype=np.float64)
    return wrap_deg(np.degrees(np.arctan2(d[..., 1], d[..., 0]) - np.asarray(heading_rad)))

def roll_about_axis(world_from_camera: np.ndarray, roll_rad: float) -> np.ndarray:
    """Rotate a camera about its own optical (z) axis.

    Parameters
    ----------
    world_from_camera : (4, 4) float
    roll_rad : float, radians

    Returns
    -------
    (4, 4) float64
    """
    check_shape("world_from_camera", world_from_camera, (4, 4))
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    camera_from_rolled = np.eye(4)
    camera_from_rolled[:2, :2] = [[c, -s], [s, c]]
    return np.asarray(world_from_camera, dtype=np.float64) @ camera_from_rolled


def view_metadata(
    world_from_camera: np.ndarray, joints: np.ndarray, heading_rad: float
) -> tuple[float, float, float, float]:
    """(yaw_deg, pitch_deg, distance_m, camera_height_m) of a camera relative to a person.

    Parameters
    ----------
    world_from_camera : (4, 4) float, OpenCV camera pose
    joints : (15, 3) float, metres, world frame
    heading_rad : float, radians
        Direction the body's front faces (yaw about z, 0 = +x).
    """
    check_shape("world_from_camera", world_from_camera, (4, 4))
    check_shape("joints", joints, (15, 3))
    position = world_from_camera[:3, 3]
    forward = world_from_camera[:3, 2]
    to_camera = position[:2] - joints[TORSO, :2]
    yaw = yaw_to_camera_deg(joints[TORSO, :2], heading_rad, position[:2])
    pitch = math.degrees(math.asin(float(np.clip(-forward[2], -1.0, 1.0))))
    return yaw, pitch, float(np.linalg.norm(to_camera)), float(position[2])


def sample_view(joints: np.ndarray, heading_rad: float, cfg: ViewsConfig, rng: np.random.Generator) -> View:
    """Sample one camera viewpoint looking at a person.

    Parameters
    ----------
    joints : (15, 3) float, metres, world frame
        The posed person's joints (spec order).
    heading_rad : float, radians
        Direction the body's front faces.
    cfg : ViewsConfig
    rng : numpy.random.Generator

    Returns
    -------
    View
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (15, 3))
    hip_centre = 0.5 * (joints[HIP_LEFT] + joints[HIP_RIGHT])
    t = rng.uniform(*cfg.target_torso_fraction)
    target = hip_centre + t * (joints[NECK] - hip_centre) + cfg.target_jitter_m * rng.standard_normal(3)
    if rng.random() < cfg.frontal_fraction:
        offset = math.radians(rng.uniform(-cfg.frontal_half_width_deg, cfg.frontal_half_width_deg))
    else:
        offset = rng.uniform(-math.pi, math.pi)
    direction = heading_rad + offset
    distance = rng.uniform(*cfg.distance_m)
    height = rng.uniform(*cfg.height_m)
    anchor = joints[TORSO, :2]
    position = np.array(
        [anchor[0] + distance * math.cos(direction), anchor[1] + distance * math.sin(direction), height]
    )
    if np.linalg.norm(position - target) < 0.1:  # degenerate: camera inside the target
        position[2] += 0.5
    world_from_camera = world_from_camera_look_at(position, target)
    world_from_camera = roll_about_axis(world_from_camera, math.radians(cfg.roll_jitter_deg * rng.standard_normal()))
    yaw, pitch, dist, cam_h = view_metadata(world_from_camera, joints, heading_rad)
    return View(world_from_camera, yaw, pitch, dist, cam_h)
