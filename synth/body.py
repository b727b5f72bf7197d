"""Procedural human bodies: shape parameters, a labelled skinned mesh, posing.

A body is built in code from a :class:`BodyShape` (no downloaded mesh): a
signed-distance field of the rest pose is made as a smooth union of tapered
capsules, ellipsoids and stacked-ellipse profiles (torso with waist, chest,
buttocks and bust, head with jaw and nose, flattened hands with a thumb,
wedge feet, clothing as extra shells), meshed by marching cubes on a ~1.2 cm
grid and lightly Taubin-smoothed. Every face gets one of the 24 parts of
:mod:`depthskel.parts` from the rest skeleton following the spec's part
extents; every vertex gets linear-blend-skinning weights on up to
:data:`MAX_INFLUENCES` bones. :meth:`BodyModel.pose` then only runs forward
kinematics and one sparse blend, a few milliseconds.

Frames: the body frame of :mod:`synth.skeleton` (faces +x, own left +y, z up,
soles on z = 0); posed bodies are in the world frame (z up, floor z = 0),
rotated by the pose heading about z and moved to the pose's floor position.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from depthskel.errors import check_shape
from depthskel.parts import PART_IDS
from synth import skeleton as sk
from synth.pose import Pose, rot_z
from synth.shape import LOWER_GARMENTS, SHAPE_RANGES, BodyShape, sample_shape  # noqa: F401

# re-exported: the mesh code and its callers use the shape as synth.body.BodyShape
# --------------------------------------------------------- mesh constants
VOXEL_M = 0.013
"""metres: marching-cubes grid spacing (about 25k-40k faces per body)."""
BAND_M = 0.05
"""metres: the distance field is only resolved this far from the surface."""
SMOOTH_ITERATIONS = 4
"""Taubin smoothing passes on the marching-cubes mesh."""
BLEND_TRUNK_M = 0.025
"""metres: smooth-union radius where limbs, neck and trunk meet."""
BLEND_LIMB_M = 0.015
"""metres: smooth-union radius between parts of one limb."""
BLEND_GARMENT_M = 0.006
"""metres: small blend so garment hems stay visible as a step."""
MAX_INFLUENCES = 4
"""Bones per vertex in the skinning weights."""
SKIN_FALLOFF = 0.014
"""Fraction of stature: width of the skinning-weight falloff with distance."""
SHOULDER_PART_RADIUS_M = 0.08
"""metres: shoulder part = surface within this of the shoulder joint centre (spec)."""
ELBOW_PART_RADIUS_M = 0.06
"""metres: elbow part radius about the elbow joint centre (spec)."""
KNEE_PART_RADIUS_M = 0.08
"""metres: knee part radius about the knee joint centre (spec)."""
HIP_THIGH_BORDER = 0.025
"""Fraction of stature: the hip/thigh part border (groin line) below the hip joint centre."""
GARMENT_SURFACE_M = 0.004
"""metres: a vertex this close to a garment/hair surface and outside the
bare body is garment/hair (for labels and skinning)."""

# Trunk profile: (level u on the hip-centre(0)..shoulder-top(1) span,
# half width female, male, front depth female, male, back depth female, male),
# fractions of stature at BMI 22.
TRUNK_PROFILE = np.array(
    [
        (-0.13, 0.080, 0.072, 0.045, 0.045, 0.055, 0.050),
        (-0.05, 0.096, 0.084, 0.052, 0.052, 0.068, 0.060),
        (0.05, 0.101, 0.091, 0.055, 0.055, 0.072, 0.064),
        (0.17, 0.096, 0.088, 0.054, 0.055, 0.064, 0.058),
        (0.32, 0.076, 0.082, 0.050, 0.054, 0.050, 0.050),
        (0.50, 0.080, 0.088, 0.055, 0.060, 0.050, 0.054),
        (0.68, 0.086, 0.097, 0.060, 0.066, 0.055, 0.060),
        (0.85, 0.088, 0.103, 0.052, 0.058, 0.058, 0.062),
        (1.00, 0.072, 0.086, 0.034, 0.038, 0.046, 0.050),
    ]
)
TRUNK_TOP_U = 1.03
"""Trunk profile cut level (the neck and shoulders close the top)."""


# --------------------------------------------------------------- SDF parts
def smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields; blend radius ``k`` metres.

    Far apart (more than ``k``) it is the plain minimum; where both fields are
    equal it dips ``k / 4`` below them, which rounds the crease of a union.

    >>> smooth_min(np.array([0.1, 0.0]), np.array([0.5, 0.0]), 0.04)
    array([ 0.1 , -0.01])
    >>> smooth_min(np.array([0.1]), np.array([0.5]), 0.0)
    array([0.1])
    """
    if k <= 0:
        return np.minimum(a, b)
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def smooth_max(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth maximum (smooth intersection); radius ``k`` metres.

    >>> smooth_max(np.array([0.1, 0.0]), np.array([0.5, 0.0]), 0.04)
    array([0.5 , 0.01])
    """
    return -smooth_min(-a, -b, k)


def _frame(axis: np.ndarray, e1_hint: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    if e1_hint is None:
        e1_hint = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = e1_hint - axis * np.dot(e1_hint, axis)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def tapered_capsule(points, a, b, ra, rb, e1=None, aspect=1.0) -> np.ndarray:
    """Approximate signed distance to a tapered capsule with elliptic section.

    Parameters
    ----------
    points : (n, 3) float64, metres
    a, b : (3,) float64, metres
        Axis end points.
    ra, rb : float, metres
        Radius along ``e1`` at ``a`` and at ``b`` (linear in between, round caps).
    e1 : (3,) float64, optional
        Direction of the first section axis (projected perpendicular to the axis).
    aspect : float
        Second section radius / first.

    Returns
    -------
    (n,) float64, metres, negative inside

    A capsule from the origin 1 m up z, radius 0.1 m at the bottom and 0.05 m at the
    top: the base centre is 0.1 m inside, a point level with its middle 0.5 m off the
    axis is 0.5 - 0.075 m outside, a point 0.2 m above the top cap 0.15 m outside.

    >>> pts = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.5], [0.0, 0.0, 1.2]])
    >>> tapered_capsule(pts, (0, 0, 0), (0, 0, 1), 0.1, 0.05).round(6)
    array([-0.1  ,  0.425,  0.15 ])
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ab = b - a
    length = np.linalg.norm(ab)
    axis = ab / length
    u1, u2 = _frame(axis, None if e1 is None else np.asarray(e1, float))
    q = points - a
    t = q @ axis
    tc = np.clip(t, 0.0, length)
    c1 = q @ u1
    c2 = (q @ u2) / aspect
    r = ra + (rb - ra) * (tc / length)
    return (np.sqrt(c1 * c1 + c2 * c2 + (t - tc) ** 2) - r) * min(1.0, aspect)


def ellipsoid(points, centre, radii, rotation=None) -> np.ndarray:
    """Approximate signed distance to an ellipsoid (the gradient-scaled estimate).

    Parameters
    ----------
    points : (n, 3) float64, metres
    centre : (3,) float64, metres
    radii : (3,) float64, metres
        Semi-axes along the columns of ``rotation`` (body axes by default).
    rotation : (3, 3) float64, optional

    Returns
    -------
    (n,) float64, metres

    Exact on the axes of a sphere; negative inside, zero on the surface:

    >>> pts = np.array([[0.3, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.2]])
    >>> ellipsoid(pts, (0, 0, 0), (0.1, 0.1, 0.1)).round(6)
    array([0.2, 0. , 0.1])
    """
    q = points - np.asarray(centre, float)
    if rotation is not None:
        q = q @ np.asarray(rotation, float)
    r = np.asarray(radii, float)
    k0 = np.linalg.norm(q / r, axis=1)
    k1 = np.linalg.norm(q / (r * r), axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def profile_solid(points, z_levels, half_width, front, back, x_centre=0.0, y_centre=0.0,
                  cap_blend=0.03, z_cut=None) -> np.ndarray:
    """Signed distance to a vertical stack of ellipses (trunk, skirt).

    Parameters
    ----------
    points : (n, 3) float64, metres, body frame
    z_levels : (m,) float64, metres, increasing
    half_width, front, back : (m,) float64, metres
        Semi-axis along y, toward +x and toward -x at each level (linear in between).
    x_centre, y_centre : float, metres
    cap_blend : float, metres
        Rounding of the bottom and top cuts.
    z_cut : (float, float), optional
        Bottom and top cut heights (default: the first and last level).

    Returns
    -------
    (n,) float64, metres
    """
    z = points[:, 2]
    w = np.interp(z, z_levels, half_width)
    f = np.interp(z, z_levels, front)
    bk = np.interp(z, z_levels, back)
    x = points[:, 0] - x_centre
    y = points[:, 1] - y_centre
    d = np.where(x > 0, f, bk)
    k0 = np.sqrt((x / d) ** 2 + (y / w) ** 2)
    k1 = np.sqrt((x / (d * d)) ** 2 + (y / (w * w)) ** 2)
    dist = k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)
    lo, hi = z_cut if z_cut is not None else (z_levels[0], z_levels[-1])
    dist = smooth_max(dist, lo - z, cap_blend)
    return smooth_max(dist, z - hi, cap_blend)


@dataclass
class _Primitive:
    """One solid of the body's distance field."""

    tag: str  # body segment class, or "garment" / "hair"
    group: str  # "core", "leg_l", "leg_r", "garment", "hair"
    sdf: Callable[[np.ndarray], np.ndarray]
    lo: np.ndarray  # (3,) bounding box, metres
    hi: np.ndarray
    blend: float


def _box_of_segment(a, b, r):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.minimum(a, b) - r, np.maximum(a, b) + r


@dataclass
class _Trunk:
    """The trunk's elliptical profile, shared by the garments that follow it."""

    u: np.ndarray  # (k,) profile heights as fractions of hip -> shoulder top
    zl: np.ndarray  # (k,) metres
    width: np.ndarray  # (k,) half widths, metres
    front: np.ndarray  # (k,) metres in front of the spine line
    back: np.ndarray  # (k,) metres behind it
    hip_z: float
    span: float
    top_z: float
    lo: np.ndarray  # (3,) bounding box of the torso solid
    hi: np.ndarray


@dataclass
class _Head:
    cranium_c: np.ndarray  # (3,) metres
    cranium_r: np.ndarray  # (3,) metres
    eye_z: float


class _Solids:
    """The solids of one body being built, with the measures every part needs."""

    def __init__(self, shape: BodyShape, skel: sk.Skeleton):
        self.shape, self.skel = shape, skel
        self.H = shape.stature_m
        self.P = skel.position
        self.g = np.sqrt(shape.bmi / 22.0)  # girth factor: cross-section area ~ BMI
        self.fem = 1.0 - shape.sex
        self.limb_g = 1.0 + 0.75 * (self.g - 1.0)
        self.prims: list[_Primitive] = []

    def add(self, tag, group, fn, lo, hi, blend):
        self.prims.append(_Primitive(tag, group, fn, np.asarray(lo, float), np.asarray(hi, float), blend))

    def capsule(self, tag, group, a, b, ra, rb, blend, e1=None, aspect=1.0):
        a, b = np.asarray(a, float), np.asarray(b, float)
        lo, hi = _box_of_segment(a, b, max(ra, rb) * max(1.0, aspect))
        self.add(tag, group, lambda p: tapered_capsule(p, a, b, ra, rb, e1, aspect), lo, hi, blend)

    def blob(self, tag, group, c, radii, blend, rotation=None):
        c = np.asarray(c, float)
        radii = np.asarray(radii, float)
        R = max(radii)
        self.add(tag, group, lambda p: ellipsoid(p, c, radii, rotation), c - R, c + R, blend)


def _primitives(shape: BodyShape, skel: sk.Skeleton) -> list[_Primitive]:
    """The solids of one body, in its rest pose (trunk, head, arms, legs, then garments and hair)."""
    b = _Solids(shape, skel)
    trunk = _add_trunk(b)
    head = _add_neck_and_head(b)
    for s, t in ((1, "l"), (-1, "r")):
        _add_arm(b, s, t)
    leg_g = b.limb_g * (1.0 + 0.04 * b.fem)
    for s, t in ((1, "l"), (-1, "r")):
        _add_leg(b, s, t, leg_g)
    if shape.top_bulk_m > 0.0:
        _add_top(b, trunk)
    if shape.lower_garment in ("skirt", "dress"):
        _add_skirt(b, trunk, leg_g)
    if shape.hair_volume > 0.0:
        _add_hair(b, head)
    return b.prims


def _add_trunk(b: _Solids) -> _Trunk:
    """Stacked ellipses from the hips to the shoulders, then buttocks and bust."""
    shape, skel, H, P, g, fem = b.shape, b.skel, b.H, b.P, b.g, b.fem
    hip_z = P("hip_l")[2]
    span = skel.shoulder_top_z - hip_z
    tp = TRUNK_PROFILE
    u = tp[:, 0]
    zl = hip_z + u * span
    width = (fem * tp[:, 1] + shape.sex * tp[:, 2]) * H
    front = (fem * tp[:, 3] + shape.sex * tp[:, 4]) * H
    back = (fem * tp[:, 5] + shape.sex * tp[:, 6]) * H
    # bone-structure widths (shoulders, pelvis) follow the skeleton, soft tissue follows BMI
    upper = np.clip((u - 0.4) / 0.6, 0.0, 1.0)
    lower = np.clip((0.3 - u) / 0.3, 0.0, 1.0)
    width *= 1.0 + (shape.shoulder_width - 1.0) * upper + (shape.hip_width - 1.0) * lower
    width *= 1.0 + 0.85 * (g - 1.0) * (1.0 - 0.5 * upper)
    belly = 0.045 * H * max(0.0, shape.bmi - 24.0) / 14.0 * np.exp(-(((u - 0.3) / 0.22) ** 2))
    front = front * (1.0 + 0.9 * (g - 1.0)) * shape.torso_depth + belly
    back = back * (1.0 + 0.7 * (g - 1.0)) * shape.torso_depth
    top_z = hip_z + TRUNK_TOP_U * span
    t_lo = np.array([-back.max(), -width.max(), zl[0] - 0.03])
    t_hi = np.array([front.max(), width.max(), top_z + 0.03])
    b.add("torso", "core", lambda p: profile_solid(p, zl, width, front, back, cap_blend=0.035,
                                                   z_cut=(zl[0], top_z)), t_lo, t_hi, 0.0)
    # buttocks and bust
    bz = hip_z + 0.0 * span
    for s in (1, -1):
        b.blob("torso", "core", (-np.interp(bz, zl, back) * 0.5, s * 0.042 * H, bz - 0.010 * H),
               np.array([0.046, 0.050, 0.062]) * H * (1.0 + 0.6 * (g - 1.0)) * (1.0 + 0.1 * fem), 0.045)
    if shape.bust > 0.0:
        cz = hip_z + 0.70 * span
        r = (0.022 + 0.022 * shape.bust) * H * (1.0 + 0.5 * (g - 1.0))
        for s in (1, -1):
            c = (np.interp(cz, zl, front) - 0.75 * r, s * 0.046 * H, cz)
            b.blob("torso", "core", c, (r, r, r * 0.95), BLEND_TRUNK_M)
    return _Trunk(u, zl, width, front, back, hip_z, span, top_z, t_lo, t_hi)


def _add_neck_and_head(b: _Solids) -> _Head:
    """Neck capsule, cranium, jaw, nose and ears."""
    shape, skel, H, P, g, fem = b.shape, b.skel, b.H, b.P, b.g, b.fem
    hs = shape.head_scale
    neck_r = (0.030 * fem + 0.034 * shape.sex) * H * (1.0 + 0.5 * (g - 1.0))
    nb = P("neck_base")
    b.capsule("neck", "core", nb - np.array([0.0, 0.0, 0.04 * H]), P("head") + np.array([-0.004 * H, 0, 0]),
              neck_r * 1.08, neck_r, BLEND_TRUNK_M, e1=(1.0, 0.0, 0.0), aspect=1.05)
    cranium_c = np.array([-0.004 * H, 0.0, H - 0.062 * H * hs])
    cranium_r = np.array([0.057, 0.047, 0.062]) * H * hs
    b.blob("head", "core", cranium_c, cranium_r, 0.0)
    jaw_c = np.array([0.024 * H * hs, 0.0, skel.chin_z + 0.040 * H * hs])
    b.blob("head", "core", jaw_c, np.array([0.040, 0.036 + 0.002 * shape.sex, 0.040]) * H * hs, 0.02)
    eye_z = H - 0.064 * H * hs
    b.capsule("head", "core", (0.050 * H * hs, 0.0, eye_z - 0.002 * H),
              (0.064 * H * hs, 0.0, eye_z - 0.026 * H * hs), 0.006 * H, 0.009 * H, 0.012)
    for s in (1, -1):  # ears: small flat blobs, a side cue for the head's orientation
        b.blob("head", "core", (-0.004 * H, s * 0.047 * H * hs, eye_z - 0.01 * H),
               np.array([0.014, 0.008, 0.02]) * H, 0.008)
    return _Head(cranium_c, cranium_r, eye_z)


def _add_arm(b: _Solids, s: int, t: str) -> None:
    """One arm (side ``s`` = +1 left, -1 right; suffix ``t``): shoulder, arm, hand, sleeve."""
    shape, skel, H, P, limb_g = b.shape, b.skel, b.H, b.P, b.limb_g
    top = shape.top_bulk_m
    nb = P("neck_base")
    sh, el, wr, he = P(f"shoulder_{t}"), P(f"elbow_{t}"), P(f"wrist_{t}"), P(f"hand_end_{t}")
    d = sk.rest_arm_direction(s)
    across = np.cross(d, [1.0, 0.0, 0.0])  # palm normal direction (the hand is flat in x-d plane)
    arm_g = limb_g * (0.92 + 0.08 * shape.sex)
    r_sh, r_el, r_fa, r_wr = 0.028 * H * arm_g, 0.021 * H * arm_g, 0.022 * H * arm_g, 0.0145 * H * arm_g
    b.capsule("torso", "core", (nb[0], s * 0.03 * H, skel.shoulder_top_z - 0.022 * H),
              sh + np.array([0.0, -s * 0.01 * H, 0.006 * H]), 0.030 * H * limb_g, 0.036 * H * limb_g,
              BLEND_TRUNK_M)
    b.blob(f"upperarm_{t}", "core", sh + d * 0.01 * H + np.array([0.0, s * 0.006 * H, 0.0]),
           np.array([0.040, 0.036, 0.040]) * H * arm_g, BLEND_TRUNK_M)
    b.capsule(f"upperarm_{t}", "core", sh, el, r_sh, r_el, BLEND_LIMB_M)
    mid = el + 0.25 * (wr - el)
    b.capsule(f"forearm_{t}", "core", el, mid, r_el, r_fa, BLEND_LIMB_M, e1=(1.0, 0.0, 0.0), aspect=0.85)
    b.capsule(f"forearm_{t}", "core", mid, wr, r_fa, r_wr, BLEND_LIMB_M, e1=(1.0, 0.0, 0.0), aspect=0.75)
    hand_len = np.linalg.norm(he - wr)
    palm_end = wr + d * 0.50 * hand_len
    hw = 0.024 * H * arm_g ** 0.3
    b.capsule(f"hand_{t}", "core", wr + d * 0.1 * hand_len, palm_end, hw * 0.85, hw, 0.012,
              e1=(1.0, 0.0, 0.0), aspect=0.45)
    b.capsule(f"hand_{t}", "core", palm_end, he - d * 0.012 * H, hw * 0.95, hw * 0.7, 0.01,
              e1=(1.0, 0.0, 0.0), aspect=0.4)
    thumb_a = wr + d * 0.18 * hand_len + np.array([0.015 * H, 0, 0]) - across * 0.004 * H
    thumb_b = wr + d * 0.55 * hand_len + np.array([0.034 * H, 0, 0]) - across * 0.008 * H
    b.capsule(f"hand_{t}", "core", thumb_a, thumb_b, 0.0085 * H, 0.0065 * H, 0.01)
    # sleeves of the top: a shell over the upper arm (and forearm for long sleeves)
    if shape.sleeve_length > 0.0 and top > 0.0:
        arm_len = np.linalg.norm(wr - sh)
        end = sh + d * arm_len * shape.sleeve_length
        r_end = np.interp(shape.sleeve_length * arm_len, [0, np.linalg.norm(el - sh), arm_len],
                          [r_sh, r_el, r_wr])
        b.capsule("garment", "garment", sh + np.array([0, 0, 0.005 * H]), end, r_sh + top * 0.9,
                  r_end + top * 0.7, BLEND_GARMENT_M)


def _add_leg(b: _Solids, s: int, t: str, leg_g: float) -> None:
    """One leg: thigh, shin, calf, wedge foot, and trousers or shorts over it."""
    shape, H, P = b.shape, b.H, b.P
    hp, kn, an, to, te = (P(f"{n}_{t}") for n in ("hip", "knee", "ankle", "toe", "toe_end"))
    grp = f"leg_{t}"
    r_th, r_kn, r_ca, r_an = 0.050 * H * leg_g, 0.032 * H * leg_g, 0.031 * H * leg_g, 0.0185 * H * leg_g ** 0.5
    thigh_top = hp + np.array([0.0, s * 0.012 * H, -0.012 * H])
    b.capsule(f"thigh_{t}", grp, thigh_top, kn, r_th, r_kn, BLEND_LIMB_M)
    b.capsule(f"shin_{t}", grp, kn, an, r_kn * 0.98, r_an, BLEND_LIMB_M)
    calf_c = kn + 0.32 * (an - kn) + np.array([-0.010 * H, 0.0, 0.0])
    b.blob(f"shin_{t}", grp, calf_c, (r_ca, r_ca * 0.95, 0.075 * H), BLEND_LIMB_M)
    _add_foot(b, t, grp, an, te)
    if shape.lower_garment in ("trousers", "shorts"):
        # trousers / shorts: a shell over the leg down to the hem
        gb = shape.garment_bulk_m
        if shape.lower_garment == "trousers":
            b.capsule("garment", grp, thigh_top, kn, r_th + gb + 0.003, r_kn + gb + 0.003, BLEND_GARMENT_M)
            b.capsule("garment", grp, kn, an + np.array([0, 0, 0.012 * H]), r_kn + gb + 0.003,
                      r_an + 0.6 * gb + 0.006, BLEND_GARMENT_M)
        else:
            hem_z = shape.hem_height * H
            f = np.clip((thigh_top[2] - hem_z) / (thigh_top[2] - kn[2]), 0.1, 1.0)
            end = thigh_top + f * (kn - thigh_top)
            r_end = r_th + f * (r_kn - r_th)
            b.capsule("garment", grp, thigh_top, end, r_th + gb + 0.004, r_end + gb + 0.004,
                      BLEND_GARMENT_M)


def _add_foot(b: _Solids, t: str, grp: str, an: np.ndarray, te: np.ndarray) -> None:
    """Wedge foot: a 2D tapered footprint from heel to toe, cut by the sole and a sloped instep."""
    H = b.H
    fl = b.shape.foot_length
    heel = an + np.array([-sk.HEEL_BACK * H * fl + 0.024 * H, 0.0, 0.0])
    tip = te + np.array([-0.026 * H, 0.0, 0.0])
    heel[2] = tip[2] = 0.0
    heel_h, toe_h = 0.062 * H, 0.022 * H
    r_heel, r_ball = 0.022 * H, 0.028 * H

    def foot(p):
        flat = p.copy()
        flat[:, 2] = 0.0
        d2 = tapered_capsule(flat, heel, tip, r_heel, r_ball)
        frac = np.clip((p[:, 0] - heel[0]) / (tip[0] - heel[0]), 0.0, 1.0)
        roof = heel_h + (toe_h - heel_h) * frac
        return smooth_max(smooth_max(d2, -p[:, 2], 0.008), p[:, 2] - roof, 0.02)

    lo = np.array([heel[0] - r_heel, min(heel[1], tip[1]) - r_ball, 0.0]) - 0.01
    hi = np.array([tip[0] + r_ball, max(heel[1], tip[1]) + r_ball, heel_h]) + 0.01
    b.add(f"foot_{t}", grp, foot, lo, hi, BLEND_LIMB_M)


def _add_top(b: _Solids, trunk: _Trunk) -> None:
    """The top: a shell over the trunk from the hem to the shoulders."""
    shape, H = b.shape, b.H
    top = shape.top_bulk_m
    hem_u = 0.0 if shape.lower_garment != "dress" else -0.13
    sel = trunk.u >= hem_u - 0.2
    zt, wt, ft, bt = trunk.zl[sel], trunk.width[sel] + top, trunk.front[sel] + top, trunk.back[sel] + top
    lo_z = trunk.hip_z + hem_u * trunk.span
    top_z = trunk.top_z
    t_lo2 = trunk.lo - top
    t_lo2[2] = lo_z - 0.02
    b.add("garment", "garment", lambda p: profile_solid(p, zt, wt, ft, bt, cap_blend=0.01,
                                                        z_cut=(lo_z, top_z - 0.01 * H)),
          t_lo2, trunk.hi + top, BLEND_GARMENT_M)


def _add_skirt(b: _Solids, trunk: _Trunk, leg_g: float) -> None:
    """Skirt or dress: one flared volume around both thighs."""
    shape, H, P = b.shape, b.H, b.P
    hip_z, span, zl, width, front, back = trunk.hip_z, trunk.span, trunk.zl, trunk.width, trunk.front, trunk.back
    waist_z = hip_z + 0.30 * span
    hem_z = min(shape.hem_height * H, hip_z - 0.04 * H)
    thigh_out = P("hip_l")[1] + 0.053 * H * leg_g
    z_s = np.array([hem_z, hip_z - 0.05 * span, hip_z + 0.05 * span, waist_z])
    flare = (0.01 + 0.09 * shape.skirt_flare) * H * np.clip((hip_z - hem_z) / (0.3 * H), 0.2, 1.0)
    ws = np.array([max(thigh_out, np.interp(hip_z, zl, width)) + 0.01 + flare,
                   np.interp(hip_z - 0.05 * span, zl, width) + 0.012,
                   np.interp(hip_z + 0.05 * span, zl, width) + 0.012,
                   np.interp(waist_z, zl, width) + 0.006]) + shape.garment_bulk_m * 0.5
    fs = np.array([np.interp(hip_z, zl, front) + 0.6 * flare + 0.02, np.interp(hip_z, zl, front) + 0.012,
                   np.interp(hip_z, zl, front) + 0.012, np.interp(waist_z, zl, front) + 0.006])
    bs = np.array([np.interp(hip_z, zl, back) + 0.6 * flare + 0.02, np.interp(hip_z, zl, back) + 0.015,
                   np.interp(hip_z, zl, back) + 0.015, np.interp(waist_z, zl, back) + 0.006])
    s_lo = np.array([-bs.max(), -ws.max(), hem_z]) - 0.02
    s_hi = np.array([fs.max(), ws.max(), waist_z]) + 0.02
    b.add("skirt", "garment", lambda p: profile_solid(p, z_s, ws, fs, bs, cap_blend=0.006,
                                                      z_cut=(hem_z, waist_z)), s_lo, s_hi, BLEND_GARMENT_M)


def _add_hair(b: _Solids, head: _Head) -> None:
    """Hair: a shell over the skull (not the face), long hair hanging at the back."""
    shape, H = b.shape, b.H
    hs = shape.head_scale
    cranium_c, cranium_r = head.cranium_c, head.cranium_r
    th = 0.004 + 0.03 * shape.hair_volume
    cr = cranium_r + np.array([th, th, th * 0.6])
    cc = cranium_c + np.array([-0.3 * th, 0.0, 0.0])
    brow_z = head.eye_z + 0.012 * H * hs
    face_x = cranium_c[0] + 0.35 * cranium_r[0]

    def hair(p):
        d = ellipsoid(p, cc, cr)
        # keep the face free: cut away the front below the brow
        face = np.minimum(p[:, 0] - face_x, brow_z - p[:, 2])
        return smooth_max(d, face, 0.012)

    lo = cc - cr - 0.01
    hi = cc + cr + 0.01
    b.add("hair", "hair", hair, lo, hi, 0.01)
    if shape.hair_length_m > 0.02:
        a = cranium_c + np.array([-0.6 * cranium_r[0], 0.0, -0.1 * cranium_r[2]])
        end = a + np.array([-0.01 * H - 0.02 * shape.hair_volume, 0.0, -shape.hair_length_m])
        ra = 0.7 * cranium_r[1] + th
        b.capsule("hair", "hair", a, end, ra, 0.55 * ra + 0.02 * shape.hair_volume, 0.02,
                  e1=(0.0, 1.0, 0.0), aspect=0.45)


# ------------------------------------------------------------ grid + mesh
SHOE_SOLE_M = 0.012
"""metres: sole thickness of a shoe or boot (the body is grounded on it)."""
BOOT_SHAFT_BULK_M = 0.006
"""metres: a boot shaft stands this far off the skin of the shin."""
TROUSER_FLARE_MAX = 0.035
"""fraction of stature: extra trouser radius at the ankle of full bell bottoms."""
KNEE_BULK_HALF_HEIGHT = 0.035
"""fraction of stature: half height of the fabric gathered around the knee."""


def _grown(prims: list[_Primitive], tag: str, group: str, amount) -> tuple[Callable, np.ndarray, np.ndarray]:
    """The union of the solids with ``tag`` and ``group`` grown by ``amount`` (metres, a number or a
    function of the points): its distance function and bounding box."""
    chosen = [p for p in prims if p.tag == tag and p.group == group]
    if not chosen:
        raise ValueError(f"no solid tagged {tag!r} in group {group!r} to grow")
    grow = amount if callable(amount) else (lambda p, a=float(amount): a)

    def sdf(p, chosen=chosen):
        return np.min([c.sdf(p) for c in chosen], axis=0) - grow(p)

    lo = np.min([c.lo for c in chosen], axis=0)
    hi = np.max([c.hi for c in chosen], axis=0)
    return sdf, lo, hi


def _variety_primitives(shape: BodyShape, skel: sk.Skeleton, prims: list[_Primitive]) -> list[_Primitive]:
    """Footwear and trouser shapes around the knee, built on the solids of :func:`_primitives`.

    - shoe / boot: the foot solid grown by ``shape.shoe_bulk_m`` plus a sole (tagged as the foot,
      so it is labelled foot and skinned to the ankle); a boot adds a shaft around the shin up to
      ``shape.boot_height`` of the ankle-to-knee distance (a garment shell: labels from the shin);
    - trousers: ``trouser_flare`` widens the lower trouser leg linearly from the knee to the ankle,
      ``knee_bulk_m`` gathers fabric around the knee (garment shells over the trouser leg).
    """
    H = shape.stature_m
    out: list[_Primitive] = []
    for t in ("l", "r"):
        grp = f"leg_{t}"
        kn, an = skel.position(f"knee_{t}"), skel.position(f"ankle_{t}")
        if shape.shoe != "none":
            bulk = shape.shoe_bulk_m

            def below_sole(p, bulk=bulk):
                # grow more under the foot: the sole
                return bulk + SHOE_SOLE_M * np.clip(-p[:, 2] / 0.02 + 1.0, 0.0, 1.0)

            sdf, lo, hi = _grown(prims, f"foot_{t}", grp, below_sole)
            out.append(_Primitive(f"foot_{t}", grp, sdf, lo - bulk - SHOE_SOLE_M, hi + bulk, BLEND_LIMB_M))
        if shape.shoe == "boot":
            top_z = an[2] + shape.boot_height * (kn[2] - an[2])
            shin_sdf, lo, hi = _grown(prims, f"shin_{t}", grp, BOOT_SHAFT_BULK_M + shape.shoe_bulk_m * 0.5)

            def shaft(p, shin_sdf=shin_sdf, top_z=top_z):
                return smooth_max(shin_sdf(p), p[:, 2] - top_z, 0.004)

            hi = hi.copy()
            hi[2] = top_z
            out.append(_Primitive("garment", grp, shaft, lo - 0.02, hi + 0.02, BLEND_GARMENT_M))
        trouser_legs = [p for p in prims if p.tag == "garment" and p.group == grp]
        if shape.lower_garment == "trousers" and trouser_legs:
            low = min(trouser_legs, key=lambda p: p.lo[2])  # the knee-to-ankle shell
            if shape.trouser_flare > 0:
                amount = shape.trouser_flare * TROUSER_FLARE_MAX * H

                def flare(p, amount=amount, kz=kn[2], az=an[2]):
                    return amount * np.clip((kz - p[:, 2]) / (kz - az), 0.0, 1.0)

                # the widened hem stays at the height of the straight one (not below the soles)
                cut = max(float(low.lo[2]), SHOE_SOLE_M)

                def flared(p, low=low, flare=flare, cut=cut):
                    return smooth_max(low.sdf(p) - flare(p), cut - p[:, 2], 0.004)

                lo = low.lo - amount
                lo[2] = cut
                out.append(_Primitive("garment", grp, flared, lo, low.hi + amount, BLEND_GARMENT_M))
            if shape.knee_bulk_m > 0:
                bulk = shape.knee_bulk_m
                half = KNEE_BULK_HALF_HEIGHT * H

                def gathered(p, bulk=bulk, kz=kn[2], half=half):
                    return bulk * np.exp(-(((p[:, 2] - kz) / half) ** 2))

                sdf, lo, hi = _grown(prims, "garment", grp, gathered)
                out.append(_Primitive("garment", grp, sdf, lo - bulk, hi + bulk, BLEND_GARMENT_M))
    return out


def _evaluate_grid(prims: list[_Primitive], origin: np.ndarray, shape3: tuple[int, int, int], h: float):
    """Narrow-band distance field on a grid: each solid only inside its box."""
    groups = {g: np.full(shape3, BAND_M, dtype=np.float64) for g in ("core", "leg_l", "leg_r", "garment", "hair")}
    axes = [origin[i] + h * np.arange(shape3[i]) for i in range(3)]
    for pr in prims:
        pad = pr.blend + 2 * h
        i0 = np.maximum(np.floor((pr.lo - pad - origin) / h).astype(int), 0)
        i1 = np.minimum(np.ceil((pr.hi + pad - origin) / h).astype(int) + 1, np.array(shape3))
        if np.any(i1 <= i0):
            continue
        X, Y, Z = np.meshgrid(axes[0][i0[0]:i1[0]], axes[1][i0[1]:i1[1]], axes[2][i0[2]:i1[2]], indexing="ij")
        pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        d = np.minimum(pr.sdf(pts).reshape(X.shape), BAND_M)
        block = groups[pr.group][i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]]
        block[...] = smooth_min(block, d, pr.blend)
    body = smooth_min(groups["core"], np.minimum(groups["leg_l"], groups["leg_r"]), BLEND_TRUNK_M)
    body = smooth_min(body, groups["hair"], 0.01)
    return smooth_min(body, groups["garment"], BLEND_GARMENT_M)


def _evaluate_points(prims: list[_Primitive], points: np.ndarray):
    """(n, len(prims)) float64, metres: distance of each point to every solid."""
    D = np.stack([pr.sdf(points) for pr in prims], axis=1)
    return D


def _taubin(vertices: np.ndarray, faces: np.ndarray, iterations: int, lam=0.5, mu=-0.53) -> np.ndarray:
    n = len(vertices)
    i = faces[:, [0, 1, 2, 1, 2, 0]].ravel()
    j = faces[:, [1, 2, 0, 0, 1, 2]].ravel()
    A = scipy.sparse.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    A.data[:] = 1.0
    deg = np.asarray(A.sum(axis=1)).ravel()
    L = scipy.sparse.diags(1.0 / np.maximum(deg, 1)) @ A
    v = vertices.copy()
    for _ in range(iterations):
        v = v + lam * (L @ v - v)
        v = v + mu * (L @ v - v)
    return v


def _marching_cubes(field: np.ndarray, origin: np.ndarray, h: float):
    from skimage.measure import marching_cubes

    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(h, h, h), allow_degenerate=False)
    verts = verts + origin
    faces = faces.astype(np.int64)  # skimage's default winding is outward for a negative-inside field
    # keep the largest connected piece (drops stray specks of hair/garment)
    n = len(verts)
    i = faces[:, [0, 1, 2]].ravel()
    j = faces[:, [1, 2, 0]].ravel()
    graph = scipy.sparse.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    ncomp, comp = scipy.sparse.csgraph.connected_components(graph, directed=False)
    if ncomp > 1:
        counts = np.bincount(comp[faces[:, 0]], minlength=ncomp)
        keep_v = comp == int(np.argmax(counts))
        remap = np.cumsum(keep_v) - 1
        faces = remap[faces[keep_v[faces[:, 0]]]]
        verts = verts[keep_v]
    return verts, faces


# --------------------------------------------------------------- labels
_CENTRAL = ("head", "neck", "torso")


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _label_points(points: np.ndarray, tags: np.ndarray, skel: sk.Skeleton, shape: BodyShape,
                  clothing: np.ndarray) -> np.ndarray:
    """Part id (1..24) of rest-pose surface points from their segment tag and the skeleton.

    ``clothing`` (n,) metres is how far each point lies outside the bare body
    (garment, skirt or hair thickness); the joint-sphere tests use the skin
    point underneath, so clothes take the part of the body they cover.
    """
    P = skel.position
    H = shape.stature_m
    z = points[:, 2]
    out = np.zeros(len(points), dtype=np.uint8)
    ids = PART_IDS
    left = points[:, 1] >= 0.0
    central = np.isin(tags, _CENTRAL)
    out[central & (z > skel.chin_z)] = ids["head"]
    out[central & (z <= skel.chin_z) & (z > skel.shoulder_top_z)] = ids["neck"]
    trunk = central & (z <= skel.shoulder_top_z)
    above = z > skel.navel_z
    out[trunk & above & left] = ids["chest_left"]
    out[trunk & above & ~left] = ids["chest_right"]
    out[trunk & ~above & left] = ids["hip_left"]
    out[trunk & ~above & ~left] = ids["hip_right"]
    g = np.sqrt(shape.bmi / 22.0)
    girth = float(np.clip(1.0 + 0.75 * (g - 1.0), 0.9, 1.4))
    for t, side in (("l", "left"), ("r", "right")):
        sh, el, wr = P(f"shoulder_{t}"), P(f"elbow_{t}"), P(f"wrist_{t}")
        d = (wr - el) / np.linalg.norm(wr - el)
        arm = np.isin(tags, [f"upperarm_{t}", f"forearm_{t}", f"hand_{t}"])
        te = (points - el) @ d
        tw = (points - wr) @ d
        out[arm & (te < 0)] = ids[f"upperarm_{side}"]
        out[arm & (te >= 0)] = ids[f"forearm_{side}"]
        out[arm & ((tw >= 0) | (tags == f"hand_{t}"))] = ids[f"hand_{side}"]
        near_el = np.linalg.norm(points - el, axis=1) - clothing < ELBOW_PART_RADIUS_M * girth
        sel = near_el & np.isin(out, [ids[f"upperarm_{side}"], ids[f"forearm_{side}"]])
        out[sel] = ids[f"elbow_{side}"]
        near_sh = np.linalg.norm(points - sh, axis=1) - clothing < SHOULDER_PART_RADIUS_M * girth
        sel = near_sh & np.isin(out, [ids[f"upperarm_{side}"], ids[f"chest_{side}"], ids[f"elbow_{side}"]])
        out[sel] = ids[f"shoulder_{side}"]
        kn, an = P(f"knee_{t}"), P(f"ankle_{t}")
        leg = np.isin(tags, [f"thigh_{t}", f"shin_{t}", f"foot_{t}"])
        out[leg & (z > kn[2])] = ids[f"thigh_{side}"]
        # the top of the thigh solid reaches into the pelvis: above the groin line it is hip
        out[leg & (z > P(f"hip_{t}")[2] - HIP_THIGH_BORDER * H)] = ids[f"hip_{side}"]
        out[leg & (z <= kn[2])] = ids[f"shin_{side}"]
        near_kn = np.linalg.norm(points - kn, axis=1) - clothing < KNEE_PART_RADIUS_M * girth
        out[leg & near_kn] = ids[f"knee_{side}"]
        foot = leg & ((z < an[2]) | ((tags == f"foot_{t}") & (points[:, 0] > an[0] + 0.02 * H)))
        out[foot] = ids[f"foot_{side}"]
    if np.any(out == 0):  # cannot happen with the tag set above; fail loudly if it does
        raise RuntimeError(f"{int(np.sum(out == 0))} surface points got no part")
    return out


# -------------------------------------------------------------- skinning
def _bones(skel: sk.Skeleton, shape: BodyShape) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    P = skel.position
    H = shape.stature_m
    b = {
        "pelvis": [(P("pelvis"), P("spine_lower")), (P("hip_l"), P("hip_r"))],
        "spine_lower": [(P("spine_lower"), P("spine_upper"))],
        "spine_upper": [(P("spine_upper"), P("chest"))],
        "chest": [(P("chest"), P("neck_base"))],
        "neck_base": [(P("neck_base"), P("head"))],
        "head": [(P("head"), P("head_top")), (P("head"), P("chin"))],
    }
    for t in ("l", "r"):
        heel = P(f"ankle_{t}") + np.array([-sk.HEEL_BACK * H, 0.0, -0.5 * sk.ANKLE_HEIGHT * H])
        b[f"clavicle_{t}"] = [(P(f"clavicle_{t}"), P(f"shoulder_{t}"))]
        b[f"shoulder_{t}"] = [(P(f"shoulder_{t}"), P(f"elbow_{t}"))]
        b[f"elbow_{t}"] = [(P(f"elbow_{t}"), P(f"wrist_{t}"))]
        b[f"wrist_{t}"] = [(P(f"wrist_{t}"), P(f"hand_end_{t}"))]
        b[f"hip_{t}"] = [(P(f"hip_{t}"), P(f"knee_{t}"))]
        b[f"knee_{t}"] = [(P(f"knee_{t}"), P(f"ankle_{t}"))]
        b[f"ankle_{t}"] = [(heel, P(f"toe_{t}")), (P(f"ankle_{t}"), P(f"toe_{t}"))]
        b[f"toe_{t}"] = [(P(f"toe_{t}"), P(f"toe_end_{t}"))]
    return b


def _candidates(part_name: str) -> list[str]:
    """Bones a vertex of a part may follow (its own, the neighbours)."""
    if part_name == "head":
        return ["head", "neck_base"]
    if part_name == "neck":
        return ["neck_base", "head", "chest"]
    side = "l" if part_name.endswith("_left") else "r"
    base = part_name.rsplit("_", 1)[0]
    table = {
        "chest": ["spine_lower", "spine_upper", "chest", "neck_base", "clavicle_l", "clavicle_r"],
        "hip": ["pelvis", "spine_lower", "spine_upper", "hip_l", "hip_r"],
        "shoulder": ["chest", f"clavicle_{side}", f"shoulder_{side}"],
        "upperarm": [f"clavicle_{side}", f"shoulder_{side}", f"elbow_{side}"],
        "elbow": [f"shoulder_{side}", f"elbow_{side}"],
        "forearm": [f"shoulder_{side}", f"elbow_{side}", f"wrist_{side}"],
        "hand": [f"elbow_{side}", f"wrist_{side}"],
        "thigh": ["pelvis", f"hip_{side}", f"knee_{side}"],
        "knee": [f"hip_{side}", f"knee_{side}"],
        "shin": [f"hip_{side}", f"knee_{side}", f"ankle_{side}"],
        "foot": [f"knee_{side}", f"ankle_{side}", f"toe_{side}"],
    }
    return table[base]


def _skin_weights(vertices, vertex_parts, garment_kind, skel, shape) -> scipy.sparse.csr_matrix:
    """(V, J) sparse LBS weights, rows summing to one."""
    from depthskel.parts import PART_NAMES

    bones = _bones(skel, shape)
    names = list(bones)
    J = sk.N_INTERNAL
    D = np.stack([np.min([_segment_distances(vertices, a, b) for a, b in bones[n]], axis=0) for n in names], axis=1)
    allowed = np.zeros((len(PART_NAMES), len(names)), dtype=bool)
    for pid in range(1, len(PART_NAMES)):
        for n in _candidates(PART_NAMES[pid]):
            allowed[pid, names.index(n)] = True
    D = np.where(allowed[vertex_parts], D, np.inf)
    tau = SKIN_FALLOFF * shape.stature_m
    rel = (D - D.min(axis=1, keepdims=True)) / tau
    W = np.exp(-rel * rel)
    # keep the strongest MAX_INFLUENCES bones
    if W.shape[1] > MAX_INFLUENCES:
        cut = np.partition(W, -MAX_INFLUENCES, axis=1)[:, -MAX_INFLUENCES][:, None]
        W = np.where(W >= cut, W, 0.0)
    W /= W.sum(axis=1, keepdims=True)
    cols = np.array([sk.INDEX[n] for n in names])
    full = np.zeros((len(vertices), J))
    full[:, cols] = W
    # skirt/dress: one volume that follows the pelvis and, less, both thighs
    skirt = garment_kind == 1
    if np.any(skirt):
        y = vertices[skirt, 1]
        s = np.clip(0.5 + y / (0.2 * shape.stature_m), 0.0, 1.0)
        drop = np.clip((skel.position("hip_l")[2] - vertices[skirt, 2]) / (0.25 * shape.stature_m), 0.0, 1.0)
        w_leg = 0.55 * drop
        full[skirt] = 0.0
        full[skirt, sk.INDEX["pelvis"]] = 1.0 - w_leg
        full[skirt, sk.INDEX["hip_l"]] = w_leg * s
        full[skirt, sk.INDEX["hip_r"]] = w_leg * (1.0 - s)
    hair = garment_kind == 2
    if np.any(hair):
        full[hair] = 0.0
        full[hair, sk.INDEX["head"]] = 1.0
    return scipy.sparse.csr_matrix(full)


# ----------------------------------------------------------------- model
@dataclass
class PosedBody:
    """A posed body ready to render.

    Attributes
    ----------
    vertices : (V, 3) float64, metres, world frame (z up, floor z = 0)
    faces : (F, 3) int64
    face_parts : (F,) uint8, part ids 1..24
    joints : (15, 3) float64, metres, world frame, spec joint order
    heading_rad : float, radians
        Direction the body's front faces (yaw about z, 0 = +x).
    shape : BodyShape
    pose_kind : str
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_parts: np.ndarray
    joints: np.ndarray
    heading_rad: float
    shape: BodyShape
    pose_kind: str

    def to_trimesh(self):
        """The posed mesh as a ``trimesh.Trimesh`` (no processing)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


class BodyModel:
    """A procedural body built once from a shape, posed many times.

    Parameters
    ----------
    shape : BodyShape
    voxel_m : float, metres
        Marching-cubes grid spacing (default :data:`VOXEL_M`).

    Attributes
    ----------
    shape : BodyShape
    skeleton : synth.skeleton.Skeleton
        Rest joint centres.
    rest_vertices : (V, 3) float64, metres, body frame
    faces : (F, 3) int64
    face_parts : (F,) uint8, 1..24
    vertex_parts : (V,) uint8, 1..24
        Part of each vertex (used to pick its skinning bones).
    face_kind : (F,) int8
        0 body or tight garment, 1 skirt/dress volume, 2 hair.
    weights : (V, J) scipy.sparse.csr_matrix
        Skinning weights on the internal joints.
    build_seconds : float
    """

    def __init__(self, shape: BodyShape, voxel_m: float = VOXEL_M):
        start = time.perf_counter()
        self.shape = shape
        self.skeleton = sk.rest_skeleton(shape)
        prims = _primitives(shape, self.skeleton)
        prims = prims + _variety_primitives(shape, self.skeleton, prims)
        lo = np.min([p.lo for p in prims], axis=0) - 3 * voxel_m
        hi = np.max([p.hi for p in prims], axis=0) + 3 * voxel_m
        dims = tuple(int(np.ceil((hi[i] - lo[i]) / voxel_m)) + 1 for i in range(3))
        field = _evaluate_grid(prims, lo, dims, voxel_m)
        verts, faces = _marching_cubes(field, lo, voxel_m)
        verts = _taubin(verts, faces, SMOOTH_ITERATIONS)
        # classify vertices and face centroids by the solid whose surface they lie on
        centroids = verts[faces].mean(axis=1)
        is_body = np.array([p.tag not in ("garment", "skirt", "hair") for p in prims])
        tags = np.array([p.tag for p in prims])
        kinds = []
        parts = []
        for pts in (verts, centroids):
            D = _evaluate_points(prims, pts)
            body_d = D[:, is_body].min(axis=1)
            tag = tags[is_body][np.argmin(D[:, is_body], axis=1)]
            kind = np.zeros(len(pts), dtype=np.int8)  # 0 body, 1 skirt/dress volume, 2 hair
            near = lambda m: (D[:, m].min(axis=1) < GARMENT_SURFACE_M) & (body_d > GARMENT_SURFACE_M)  # noqa
            hair = tags == "hair"
            if hair.any():
                kind[near(hair)] = 2
            skirt = tags == "skirt"
            if skirt.any():
                kind[near(skirt) & (kind == 0)] = 1
            part = _label_points(pts, tag, self.skeleton, shape, np.clip(body_d, 0.0, None))
            part[kind == 2] = PART_IDS["head"]
            kinds.append(kind)
            parts.append(part)
        self.rest_vertices = verts
        self.faces = faces
        self.face_parts = parts[1]
        self.vertex_parts = parts[0]
        self.face_kind = kinds[1]
        self.weights = _skin_weights(verts, parts[0], kinds[0], self.skeleton, shape)
        self._offsets = self.skeleton.offsets
        self._rest = self.skeleton.rest_positions
        self.build_seconds = time.perf_counter() - start

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def pose(self, pose: Pose) -> PosedBody:
        """Pose, rotate, place and (optionally) ground the body.

        Parameters
        ----------
        pose : Pose

        Returns
        -------
        PosedBody
            World-frame mesh and the 15 spec joints.
        """
        R = pose.local_rotations()
        root = self._rest[0].copy()
        root[0], root[1] = pose.position_xy
        G = sk.forward_kinematics(self._offsets, R, root_position=root, root_rotation=rot_z(pose.heading_rad))
        # skinning matrices: posed transform times the inverse of the rest transform
        M = G[:, :3, :].copy()
        M[:, :, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], self._rest)
        A = (self.weights @ M.reshape(len(M), 12)).reshape(-1, 3, 4)
        v = np.einsum("vab,vb->va", A[:, :, :3], self.rest_vertices) + A[:, :, 3]
        positions = G[:, :3, 3]
        joints = sk.spec_joints(positions)
        if pose.grounded:
            dz = -float(v[:, 2].min())
            v[:, 2] += dz
            joints[:, 2] += dz
        return PosedBody(
            vertices=v,
            faces=self.faces,
            face_parts=self.face_parts,
            joints=joints,
            heading_rad=float(pose.heading_rad),
            shape=self.shape,
            pose_kind=pose.kind,
        )


def posed_mesh_check(posed: PosedBody) -> dict:
    """Mesh health of a posed body: watertightness, Euler number, components.

    Returns
    -------
    dict with ``is_watertight`` (bool), ``euler_number`` (int), ``components`` (int)
    """
    check_shape("posed.vertices", posed.vertices, (None, 3))
    mesh = posed.to_trimesh()
    n = len(mesh.vertices)
    f = mesh.faces
    i = f[:, [0, 1, 2]].ravel()
    j = f[:, [1, 2, 0]].ravel()
    graph = scipy.sparse.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    ncomp, _ = scipy.sparse.csgraph.connected_components(graph, directed=False)
    return {"is_watertight": bool(mesh.is_watertight), "euler_number": int(mesh.euler_number),
            "components": int(ncomp)}


def winding_number(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Generalised winding number of points with respect to a triangle mesh.

    About 1 inside a closed outward-wound mesh, 0 outside; robust to small
    holes (the solid angle of every triangle is summed).

    Parameters
    ----------
    vertices : (V, 3) float64, metres
    faces : (F, 3) int64
    points : (n, 3) float64, metres

    Returns
    -------
    (n,) float64
    """
    check_shape("vertices", vertices, (None, 3))
    check_shape("faces", faces, (None, 3))
    check_shape("points", points, (None, 3))
    tri = vertices[faces]
    out = np.empty(len(points))
    for i, p in enumerate(np.asarray(points, dtype=np.float64)):
        a, b, c = tri[:, 0] - p, tri[:, 1] - p, tri[:, 2] - p
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
               + np.einsum("ij,ij->i", c, a) * lb)
        out[i] = np.arctan2(det, den).sum() / (2.0 * np.pi)
    return out
