"""Body shape parameters: :class:`BodyShape`, their ranges and the sampler.

Kept apart from :mod:`synth.body` (the mesh) so that the skeleton, the pose
sampler and BVH retargeting, which need the proportions only, import this
module and nothing imports back up: shape <- skeleton <- pose <- body.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

LOWER_GARMENTS: tuple[str, ...] = ("trousers", "shorts", "skirt", "dress")
"""Kinds of lower garment; skirt and dress are one flared volume around both thighs."""

SHOES: tuple[str, ...] = ("none", "shoe", "boot")
"""Footwear: none (the bare wedge foot), a shoe (the foot grown by shoe_bulk_m, sole included)
or a boot (a shoe plus a shaft up the shin to boot_height)."""


@dataclass(frozen=True)
class BodyShape:
    """Parameters of one procedural body (see ``synth/BODY.md`` for ranges).

    Attributes
    ----------
    stature_m : float, metres, 1.45..2.00
        Height of the top of the skull above the soles (hair excluded).
    sex : float, 0..1
        0 = female proportions (narrower shoulders, wider hips, narrower
        waist, bust), 1 = male; values in between blend.
    bmi : float, kg/m^2, 16..40
        Body-mass index: girth of trunk and limbs, belly.
    shoulder_width, hip_width : float, ratio 0.88..1.12
        Joint spans relative to the anthropometric mean for the sex.
    arm_length, leg_length : float, ratio 0.93..1.07
        Limb lengths relative to stature (the trunk absorbs the leg change).
    torso_depth : float, ratio 0.85..1.20
        Front-back depth of the trunk.
    head_scale : float, ratio 0.92..1.08
        Head size (its top stays at the stature).
    bust : float, 0..1
        Bust volume (0 = none).
    top_bulk_m : float, metres, 0..0.05
        Loose top: extra thickness over trunk and sleeves.
    sleeve_length : float, 0..1
        Sleeve length as a fraction of the arm (0 sleeveless, 1 to the wrist).
    lower_garment : str
        One of :data:`LOWER_GARMENTS`.
    garment_bulk_m : float, metres, 0..0.03
        Looseness of trousers / shorts.
    hem_height : float, fraction of stature, 0.10..0.48
        Height of the shorts / skirt / dress hem above the soles.
    skirt_flare : float, 0..1
        How far a skirt or dress flares out at the hem.
    hair_volume : float, 0..1
        0 = bald, 1 = voluminous hair.
    hair_length_m : float, metres, 0..0.40
        Length of hair hanging below the back of the skull.
    foot_length : float, ratio 0.92..1.08
        Foot length relative to stature (shoes).
    shoe : str
        One of :data:`SHOES`.
    shoe_bulk_m : float, metres, 0..0.02
        How much a shoe / boot adds around the foot (and under the sole).
    boot_height : float, 0..1
        Boot shaft top as a fraction of the ankle-to-knee distance.
    trouser_flare : float, 0..1
        Trousers widening below the knee (0 straight, 1 wide bell bottoms).
    knee_bulk_m : float, metres, 0..0.03
        Loose trouser fabric gathered around the knee.
    """

    stature_m: float = 1.75
    sex: float = 1.0
    bmi: float = 23.0
    shoulder_width: float = 1.0
    hip_width: float = 1.0
    arm_length: float = 1.0
    leg_length: float = 1.0
    torso_depth: float = 1.0
    head_scale: float = 1.0
    bust: float = 0.0
    top_bulk_m: float = 0.01
    sleeve_length: float = 0.35
    lower_garment: str = "trousers"
    garment_bulk_m: float = 0.01
    hem_height: float = 0.40
    skirt_flare: float = 0.3
    hair_volume: float = 0.3
    hair_length_m: float = 0.03
    foot_length: float = 1.0
    shoe: str = "none"
    shoe_bulk_m: float = 0.008
    boot_height: float = 0.4
    trouser_flare: float = 0.0
    knee_bulk_m: float = 0.0

    def __post_init__(self):
        for name, (lo, hi) in SHAPE_RANGES.items():
            v = getattr(self, name)
            if not (lo <= v <= hi):
                raise ValueError(f"BodyShape: field '{name}' is {v!r}; expected a number in [{lo}, {hi}]")
        if self.lower_garment not in LOWER_GARMENTS:
            raise ValueError(
                f"BodyShape: field 'lower_garment' is {self.lower_garment!r}; expected one of {LOWER_GARMENTS}"
            )
        if self.shoe not in SHOES:
            raise ValueError(f"BodyShape: field 'shoe' is {self.shoe!r}; expected one of {SHOES}")

    def to_dict(self) -> dict:
        """The parameters as a plain JSON-able dict (for image metadata)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


SHAPE_RANGES: dict[str, tuple[float, float]] = {
    "stature_m": (1.45, 2.00),
    "sex": (0.0, 1.0),
    "bmi": (16.0, 40.0),
    "shoulder_width": (0.88, 1.12),
    "hip_width": (0.88, 1.12),
    "arm_length": (0.93, 1.07),
    "leg_length": (0.93, 1.07),
    "torso_depth": (0.85, 1.20),
    "head_scale": (0.92, 1.08),
    "bust": (0.0, 1.0),
    "top_bulk_m": (0.0, 0.05),
    "sleeve_length": (0.0, 1.0),
    "garment_bulk_m": (0.0, 0.03),
    "hem_height": (0.10, 0.48),
    "skirt_flare": (0.0, 1.0),
    "hair_volume": (0.0, 1.0),
    "hair_length_m": (0.0, 0.40),
    "foot_length": (0.92, 1.08),
    "shoe_bulk_m": (0.0, 0.02),
    "boot_height": (0.0, 1.0),
    "trouser_flare": (0.0, 1.0),
    "knee_bulk_m": (0.0, 0.03),
}
"""Allowed [lo, hi] of every numeric :class:`BodyShape` field."""


SHOE_PROBABILITIES = (0.3, 0.5, 0.2)
"""Chance of each entry of :data:`SHOES` (people seen indoors are mostly shod)."""
TROUSER_FLARE_SHARE = 0.35
"""Share of shapes whose trousers widen below the knee."""
KNEE_BULK_SHARE = 0.5
"""Share of shapes with loose fabric gathered around the knee."""


def _clipped_normal(rng, mean, sd, name):
    lo, hi = SHAPE_RANGES[name]
    return float(np.clip(rng.normal(mean, sd), lo, hi))


def sample_shape(rng: np.random.Generator) -> BodyShape:
    """A random, realistic body shape with correlated parameters.

    Sex is bimodal (mostly near 0 or 1); stature and widths follow it; BMI is
    log-normal around 25 and widens the hips; clothing and hair depend on sex
    the way they commonly do (skirts and long hair more often for female
    shapes) but every combination occurs.

    Parameters
    ----------
    rng : numpy.random.Generator

    Returns
    -------
    BodyShape
    """
    male = rng.random() < 0.5
    sex = float(np.clip((0.88 if male else 0.12) + rng.normal(0, 0.1), 0.0, 1.0))
    stature = _clipped_normal(rng, 1.63 + 0.13 * sex, 0.075, "stature_m")
    bmi = float(np.clip(np.exp(rng.normal(np.log(24.5), 0.17)), *SHAPE_RANGES["bmi"]))
    fat = (bmi - 24.0) / 10.0
    garments = ("trousers", "shorts", "skirt", "dress")
    p_garment = [0.75, 0.22, 0.015, 0.015] if male else [0.42, 0.13, 0.2, 0.25]
    lower = str(rng.choice(garments, p=p_garment))
    if lower == "shorts":
        hem = float(rng.uniform(0.33, 0.46))
    elif lower == "skirt":
        hem = float(rng.uniform(0.20, 0.45))
    elif lower == "dress":
        hem = float(rng.uniform(0.12, 0.40))
    else:
        hem = 0.40
    top_kind = rng.random()
    top_bulk = float(rng.uniform(0.0, 0.01) if top_kind < 0.35 else rng.uniform(0.01, 0.025)
                     if top_kind < 0.8 else rng.uniform(0.025, 0.05))
    sleeve = float(rng.choice([0.0, 0.3, 0.45, 1.0], p=[0.1, 0.3, 0.15, 0.45]))
    bald = rng.random() < (0.12 if male else 0.01)
    hair_volume = 0.0 if bald else float(rng.uniform(0.05, 0.6) if male else rng.uniform(0.3, 1.0))
    hair_length = 0.0 if bald else float(rng.uniform(0.0, 0.08) if male or rng.random() < 0.2
                                          else rng.uniform(0.05, 0.40))
    shape = BodyShape(
        stature_m=stature,
        sex=sex,
        bmi=bmi,
        shoulder_width=_clipped_normal(rng, 1.0, 0.04, "shoulder_width"),
        hip_width=_clipped_normal(rng, 1.0 + 0.1 * fat, 0.04, "hip_width"),
        arm_length=_clipped_normal(rng, 1.0, 0.025, "arm_length"),
        leg_length=_clipped_normal(rng, 1.0, 0.025, "leg_length"),
        torso_depth=_clipped_normal(rng, 1.0 + 0.08 * fat, 0.06, "torso_depth"),
        head_scale=_clipped_normal(rng, 1.0, 0.03, "head_scale"),
        bust=float(rng.uniform(0.2, 1.0)) if sex < 0.5 else 0.0,
        top_bulk_m=top_bulk,
        sleeve_length=sleeve,
        lower_garment=lower,
        garment_bulk_m=float(rng.uniform(0.0, 0.03)),
        hem_height=hem,
        skirt_flare=float(rng.uniform(0.0, 1.0)),
        hair_volume=hair_volume,
        hair_length_m=hair_length,
        foot_length=_clipped_normal(rng, 1.0, 0.03, "foot_length"),
    )
    # footwear and the trouser shape around the knee (drawn last: earlier draws keep their values);
    # the measured weak parts of the shipped forest are knees and feet (FOREST.md)
    shoe = str(rng.choice(SHOES, p=SHOE_PROBABILITIES))
    shoe_bulk = float(rng.uniform(0.004, 0.016))
    boot_height = float(rng.uniform(0.2, 0.75))
    trouser_flare = float(rng.uniform(0.0, 1.0)) if rng.random() < TROUSER_FLARE_SHARE else 0.0
    knee_bulk = float(rng.uniform(0.0, 0.025)) if rng.random() < KNEE_BULK_SHARE else 0.0
    return replace(shape, shoe=shoe, shoe_bulk_m=shoe_bulk, boot_height=boot_height, trouser_flare=trouser_flare,
                   knee_bulk_m=knee_bulk)
