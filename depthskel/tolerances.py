"""Named numerical tolerances and physical constants used across stages."""

MIN_DEPTH = 1e-6
"""metres: a depth at or below this is "no measurement" / behind the camera."""

RIGID_TOLERANCE = 1e-4
"""Largest |R^T R - I| (and |det R - 1|) accepted for a rigid transform."""

BACKGROUND_DEPTH = 10.0
"""metres: depth read by a feature probe that lands off the image or on a
pixel with no person. Far beyond any depth the classifier is trained on, so
"off the body" is one unambiguous value (Shotton et al. use a large positive
constant the same way)."""

MM_PER_M = 1000.0

YAW_BIN_EDGES_DEG = (0.0, 30.0, 60.0, 90.0, 180.0)
"""degrees: edges of the |yaw relative to the camera| bins every report uses
(frontal 0-30, then oblique 30-60, 60-90, and from behind 90-180)."""
