"""The pipeline variants the evaluation compares, as ready-made trackers.

- ``multi-fused``: the paper's method, every camera detected, fused and
  frontalized (``frontalize=False`` and ``icp=True`` give its variants);
- ``single-detect``: the same chain on one camera alone;
- ``single-raw``: the single-view forest on the whole raw depth image of the
  reference camera (every valid pixel classified, no people detection);
- ``per_camera``: one ``single-detect`` tracker per camera, for a
  skeleton-level fusion baseline (fuse their skeletons afterwards).
"""

from __future__ import annotations

import dataclasses

from depthskel.config import load
from depthskel.rig import Rig
from runtime.classify import PartClassifierLike
from runtime.config import RuntimeConfig
from runtime.tracker import Tracker

METHODS = ("multi-fused", "multi-no-frontalize", "multi-icp", "single-detect", "single-raw")
"""Names accepted by :func:`make`."""


def _config(config: RuntimeConfig | None, **changes) -> RuntimeConfig:
    cfg = dataclasses.replace(config) if config is not None else load(RuntimeConfig, None)
    cfg = dataclasses.replace(cfg, **{k: v for k, v in changes.items() if k in ("method", "single_view", "cameras")})
    cfg.frontalize = dataclasses.replace(cfg.frontalize, enabled=changes.get("frontalize", cfg.frontalize.enabled))
    cfg.fuse = dataclasses.replace(cfg.fuse, icp=changes.get("icp", cfg.fuse.icp))
    return cfg


def multi_fused(rig: Rig, classifier: PartClassifierLike, config: RuntimeConfig | None = None,
                frontalize: bool = True, icp: bool = False) -> Tracker:
    """The paper's method on every camera of ``config.cameras`` (all by default)."""
    return Tracker(rig, classifier, _config(config, method="multi-fused", frontalize=frontalize, icp=icp))


def single_detect(rig: Rig, classifier: PartClassifierLike, camera: str,
                  config: RuntimeConfig | None = None, frontalize: bool = True) -> Tracker:
    """Detection, frontalization, virtual view and classification on one camera."""
    return Tracker(rig, classifier, _config(config, method="single-detect", single_view=camera, frontalize=frontalize))


def single_raw(rig: Rig, classifier: PartClassifierLike, config: RuntimeConfig | None = None) -> Tracker:
    """Every valid pixel of the reference camera classified directly, then the same joint extraction."""
    return Tracker(rig, classifier, _config(config, method="single-raw"))


def per_camera(rig: Rig, classifier: PartClassifierLike, config: RuntimeConfig | None = None) -> dict[str, Tracker]:
    """One single-view tracker per camera (skeleton-level fusion baseline)."""
    names = list(config.cameras) if config is not None and config.cameras else rig.names
    return {n: single_detect(rig, classifier, n, config) for n in names}


def make(name: str, rig: Rig, classifier: PartClassifierLike, config: RuntimeConfig | None = None,
         camera: str | None = None) -> Tracker:
    """A tracker for one of :data:`METHODS`."""
    if name == "multi-fused":
        return multi_fused(rig, classifier, config)
    if name == "multi-no-frontalize":
        return multi_fused(rig, classifier, config, frontalize=False)
    if name == "multi-icp":
        return multi_fused(rig, classifier, config, icp=True)
    if name == "single-detect":
        return single_detect(rig, classifier, camera or rig.reference, config)
    if name == "single-raw":
        return single_raw(rig, classifier, config)
    raise ValueError(f"method: {name!r} is not one of {', '.join(METHODS)}")
