"""Rooms for ``synth record``: floor, walls, furniture and person-sized clutter.

Everything is a trimesh primitive in the world frame (z up, floor z = 0),
centred on the walking area at the origin. The clutter stands in a ring
around the walking area, where the cameras see it behind or beside people:
the person-sized objects (coat stand with a coat, tall plant, stack of boxes)
are the depth-only detector's hard negatives, the table and chair the usual
furniture. Objects keep clear of the directions the cameras look from so they
occlude people only partly and rarely.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from depthskel.config import option
from depthskel.errors import ConfigError, bad_value

CLUTTER_KINDS = ("coat_stand", "plant", "boxes", "table", "chair")
"""Kinds of objects a room can hold."""

FLOOR_THICKNESS_M = 0.02
WALL_THICKNESS_M = 0.10
PLACEMENT_TRIES = 200
"""Random positions tried per object before the room is declared too crowded."""

CLEARANCE_M = 0.25
"""metres: gap kept between the footprints of two objects."""


@dataclass
class RoomConfig:
    """The static scene of a recording."""

    width_m: float = option(6.0, "extent of the room along world x, metres", lo=3.0, hi=30.0)
    length_m: float = option(6.0, "extent of the room along world y, metres", lo=3.0, hi=30.0)
    walls: int = option(
        4, "walls: 2 = the one opposite the reference camera and one side wall, 3, or 4 (closed room)", lo=0, hi=4
    )
    wall_height_m: float = option(2.7, "height of the walls, metres", lo=1.0, hi=6.0)
    clutter: list[str] = option(
        list(CLUTTER_KINDS), "objects placed around the walking area", choices=CLUTTER_KINDS
    )
    clutter_ring_m: list[float] = option(
        [1.8, 2.4], "distance of the objects from the area centre, metres (min, max)", lo=0.0, hi=15.0, length=2
    )
    camera_keepout_deg: float = option(
        22.0, "objects stay at least this far in azimuth from each camera direction, degrees", lo=0.0, hi=90.0
    )

    def validate(self, where: str = "<config>"):
        lo, hi = self.clutter_ring_m
        if lo > hi:
            raise ConfigError(bad_value(where, "room.clutter_ring_m", self.clutter_ring_m, "min <= max"))
        if hi > 0.5 * min(self.width_m, self.length_m) - 0.3 and self.clutter:
            raise ConfigError(
                bad_value(
                    where,
                    "room.clutter_ring_m",
                    self.clutter_ring_m,
                    "max < half the room's smaller side minus 0.3 m "
                    f"({0.5 * min(self.width_m, self.length_m) - 0.3:g})",
                )
            )


@dataclass
class Room:
    """A built room.

    Attributes
    ----------
    meshes : list of trimesh.Trimesh
        Static geometry, metres, world frame (label 0 when rendered).
    names : list of str
        What each mesh is (``floor``, ``wall_-x``, ``coat_stand``, ...).
    footprints : (k, 3) float64
        x, y, radius (metres) of each object standing on the floor, for
        keeping people clear of it.
    half_extent : (2,) float64, metres
        Inner half-size of the room along x and y.
    """

    meshes: list = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    footprints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    half_extent: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def to_json(self) -> list[dict]:
        out = []
        for name, mesh in zip(self.names, self.meshes, strict=True):
            lo, hi = mesh.bounds
            out.append({"name": name, "bounds_min": [round(float(v), 4) for v in lo],
                        "bounds_max": [round(float(v), 4) for v in hi]})
        return out


def _placed(mesh: trimesh.Trimesh, x: float, y: float, yaw: float) -> trimesh.Trimesh:
    world_from_object = trimesh.transformations.rotation_matrix(yaw, (0, 0, 1))
    world_from_object[:2, 3] = (x, y)
    mesh.apply_transform(world_from_object)
    return mesh


def _box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def _cylinder(radius, z0, z1, sections=20, xy=(0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(
        radius=radius, segment=[(xy[0], xy[1], z0), (xy[0], xy[1], z1)], sections=sections
    )


def coat_stand(rng: np.random.Generator) -> tuple[trimesh.Trimesh, float]:
    """A coat stand 1.7-1.9 m tall with a coat hanging from it; (mesh, footprint radius)."""
    height = rng.uniform(1.7, 1.9)
    parts = [_cylinder(0.22, 0.0, 0.03), _cylinder(0.02, 0.0, height, sections=12)]
    for k in range(4):  # hooks: short bars sticking out under the top
        a = k * np.pi / 2
        hook = _box((0.16, 0.02, 0.02), (0.08, 0.0, 0.0))
        hook.apply_transform(trimesh.transformations.rotation_matrix(a, (0, 0, 1)))
        parts.append(hook.apply_translation((0.0, 0.0, height - 0.08)))
    # A coat: a solid of revolution (narrow shoulders, flared hem), flattened, hanging off one side.
    length = rng.uniform(0.9, 1.15)
    top = height - 0.06
    profile = [(0.0, top), (0.07, top), (0.2, top - 0.12), (0.22, top - 0.5), (0.27, top - length), (0.0, top - length)]
    coat = trimesh.creation.revolve(np.array(profile), sections=24)
    coat.apply_scale((1.0, 0.55, 1.0))
    parts.append(coat.apply_translation((0.1, 0.0, 0.0)))
    return trimesh.util.concatenate(parts), 0.32


def plant(rng: np.random.Generator) -> tuple[trimesh.Trimesh, float]:
    """A tall potted plant 1.5-1.9 m: pot, stem and a leafy crown of blobs."""
    top = rng.uniform(1.5, 1.9)
    pot_h = rng.uniform(0.3, 0.45)
    parts = [_cylinder(0.2, 0.0, pot_h), _cylinder(0.025, pot_h, top - 0.3, sections=10)]
    for _ in range(7):
        r = rng.uniform(0.12, 0.22)
        centre = (rng.uniform(-0.18, 0.18), rng.uniform(-0.18, 0.18), rng.uniform(top - 0.75, top - r))
        blob = trimesh.creation.icosphere(subdivisions=2, radius=r)
        blob.apply_scale((1.0, 1.0, rng.uniform(1.0, 1.6)))
        parts.append(blob.apply_translation(centre))
    return trimesh.util.concatenate(parts), 0.35


def boxes(rng: np.random.Generator) -> tuple[trimesh.Trimesh, float]:
    """A stack of 3-4 cardboard boxes 1.4-1.9 m high, each slightly turned."""
    parts, z, size = [], 0.0, rng.uniform(0.5, 0.65)
    n = int(rng.integers(3, 5))
    for k in range(n):
        h = rng.uniform(0.38, 0.5)
        w = size * rng.uniform(0.8, 1.0) * (0.93 ** k)
        b = _box((w, w * rng.uniform(0.75, 1.0), h), (0.0, 0.0, z + h / 2))
        b.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(-0.25, 0.25), (0, 0, 1)))
        parts.append(b)
        z += h
    return trimesh.util.concatenate(parts), 0.45


def table(rng: np.random.Generator) -> tuple[trimesh.Trimesh, float]:
    """A table: 1.0-1.4 x 0.7-0.9 m top at 0.72-0.78 m, four legs."""
    w, d, h = rng.uniform(1.0, 1.4), rng.uniform(0.7, 0.9), rng.uniform(0.72, 0.78)
    parts = [_box((w, d, 0.04), (0, 0, h - 0.02))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(_box((0.05, 0.05, h - 0.04), (sx * (w / 2 - 0.06), sy * (d / 2 - 0.06), (h - 0.04) / 2)))
    return trimesh.util.concatenate(parts), 0.5 * np.hypot(w, d)


def chair(rng: np.random.Generator) -> tuple[trimesh.Trimesh, float]:
    """A chair: 0.45 m seat, back rest up to 0.85-0.95 m."""
    s, h, back = 0.45, rng.uniform(0.43, 0.47), rng.uniform(0.85, 0.95)
    parts = [_box((s, s, 0.04), (0, 0, h)), _box((0.04, s, back - h), (-s / 2 + 0.02, 0, h + (back - h) / 2))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(_box((0.035, 0.035, h), (sx * (s / 2 - 0.03), sy * (s / 2 - 0.03), h / 2)))
    return trimesh.util.concatenate(parts), 0.35


MAKERS = {"coat_stand": coat_stand, "plant": plant, "boxes": boxes, "table": table, "chair": chair}


def _angle_gap_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def build_room(cfg: RoomConfig, rng: np.random.Generator, camera_azimuths_deg=(), reference_azimuth_deg=0.0) -> Room:
    """Build the floor, walls and clutter of a room.

    Parameters
    ----------
    cfg : RoomConfig
    rng : numpy Generator
    camera_azimuths_deg : sequence of float, degrees
        Directions (azimuth about the area centre, 0 = +x) the cameras look
        from; objects keep ``cfg.camera_keepout_deg`` away from them.
    reference_azimuth_deg : float, degrees
        Direction of the reference camera: the first wall stands opposite it.

    Returns
    -------
    Room
    """
    hx, hy = cfg.width_m / 2, cfg.length_m / 2
    room = Room(half_extent=np.array([hx, hy]))
    room.meshes.append(_box((cfg.width_m + 2 * WALL_THICKNESS_M, cfg.length_m + 2 * WALL_THICKNESS_M,
                             FLOOR_THICKNESS_M), (0, 0, -FLOOR_THICKNESS_M / 2)))
    room.names.append("floor")
    # Walls in order of usefulness: behind the people as the reference camera sees them first.
    sides = [("-x", (-1, 0)), ("+y", (0, 1)), ("-y", (0, -1)), ("+x", (1, 0))]
    ref = np.radians(reference_azimuth_deg)
    sides.sort(key=lambda s: np.dot(s[1], (np.cos(ref), np.sin(ref))))
    t, h = WALL_THICKNESS_M, cfg.wall_height_m
    for name, (sx, sy) in sides[: cfg.walls]:
        if sx:
            mesh = _box((t, cfg.length_m + 2 * t, h), (sx * (hx + t / 2), 0, h / 2))
        else:
            mesh = _box((cfg.width_m + 2 * t, t, h), (0, sy * (hy + t / 2), h / 2))
        room.meshes.append(mesh)
        room.names.append(f"wall_{name}")

    footprints = []
    lo, hi = cfg.clutter_ring_m
    for kind in cfg.clutter:
        mesh, radius = MAKERS[kind](rng)
        for _ in range(PLACEMENT_TRIES):
            az = rng.uniform(0.0, 360.0)
            dist = rng.uniform(lo, hi)
            x, y = dist * np.cos(np.radians(az)), dist * np.sin(np.radians(az))
            if abs(x) + radius > hx or abs(y) + radius > hy:
                continue
            if any(_angle_gap_deg(az, c) < cfg.camera_keepout_deg for c in camera_azimuths_deg):
                continue
            if any(np.hypot(x - fx, y - fy) < radius + fr + CLEARANCE_M for fx, fy, fr in footprints):
                continue
            break
        else:
            raise ConfigError(
                f"room: could not place '{kind}' clear of the cameras and the other objects after "
                f"{PLACEMENT_TRIES} tries; widen room.clutter_ring_m or lower room.camera_keepout_deg"
            )
        room.meshes.append(_placed(mesh, x, y, rng.uniform(0.0, 2 * np.pi)))
        room.names.append(kind)
        footprints.append((x, y, radius))
    room.footprints = np.array(footprints, dtype=np.float64).reshape(-1, 3)
    return room
