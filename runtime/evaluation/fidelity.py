"""How faithful the virtual view is to the body: ``runtime fidelity``.

For a recording written by ``synth record`` the *ideal* virtual view is the
true posed body mesh rendered directly from the virtual camera the runtime
chose (pyrender, with its part labels: :class:`synth.render.DepthRenderer`).
The view the runtime built from the cameras is compared with it, per
person-frame:

- ``iou``: silhouette intersection over union;
- ``depth_err_mm``: mean absolute depth difference on the pixels both show;
- ``see_through``: share of the built view's person pixels that show a
  surface more than :data:`SEE_THROUGH_M` behind the one the ideal view shows
  there (the far side of the body seen through the near side);
- ``acc_built`` / ``acc_ideal``: the forest's per-pixel accuracy on the built
  view (against the ideal labels at the same pixels) and on the ideal view.

:func:`main` does this for every camera count 1..n of the recording (the
first k cameras, reference first) and each renderer asked for, and writes
``fidelity.json``, ``fidelity.md`` and side-by-side pictures (built depth |
ideal depth | built labels | ideal labels) of a few frames.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel import config as dconfig
from depthskel.camera import is_reflection
from depthskel.config import option
from depthskel.errors import ConfigError, bad_value
from depthskel.io import atomic_write_bytes, atomic_write_json, atomic_write_text, check_writable_dir
from depthskel.parts import colorize
from depthskel.progress import bar, summary
from depthskel.provenance import git_commit
from depthskel.rig import Recording
from runtime.classify import DEFAULT_MODEL, classify_pixels, foreground_pixels, load_classifier
from runtime.config import RuntimeConfig
from runtime.frontalize import MIRROR_X
from runtime.tracker import Tracker

SEE_THROUGH_M = 0.05
"""metres: a built pixel this far behind the ideal surface shows what the ideal view hides
(Kinect v1 noise at 3 m is about 1.5 cm, so 5 cm is well beyond a noisy copy of the same surface)."""

RENDERERS = ("points", "surfaces")

MIN_MATCH_IOU = 0.2
MAX_MATCH_DEPTH_M = 0.25
"""A built view whose silhouette overlaps no true body by :data:`MIN_MATCH_IOU`, or whose median depth on
the shared pixels is more than :data:`MAX_MATCH_DEPTH_M` off the body's (clutter taken for a person and seen
in front of or behind the true body), is counted as unmatched and left out of the means: its "ideal" view
would be another object's."""


@dataclass
class FidelityConfig:
    """``runtime fidelity``: the virtual view against the true body rendered from the same camera."""

    recording: str = option("", "a depth-rig/1 recording written by synth record (its config.toml rebuilds the bodies)")
    out: str = option("", "output folder: fidelity.json, fidelity.md, views_*.png")
    model: str = option("", "forest ONNX model; empty: models/forest.onnx of the repository")
    renderers: list[str] = option(list(RENDERERS), "virtual view renderers to compare", choices=RENDERERS)
    camera_counts: list[int] = option([], "numbers of cameras to try (the first k, reference first); empty: 1..n")
    max_frames: int = option(0, "only the first this many frames (0: all)", lo=0)
    pictures: int = option(3, "frames drawn side by side per renderer and camera count", lo=0, hi=50)
    runtime: RuntimeConfig = option(RuntimeConfig(), "settings of the multi-fused pipeline")


def view_fidelity(built: np.ndarray, ideal: np.ndarray, see_through_m: float = SEE_THROUGH_M) -> dict:
    """Compare a built virtual depth image with the ideal one of the same camera.

    Parameters
    ----------
    built : (h, w) float32, metres, 0 = empty
    ideal : (h, w) float32, metres, 0 = empty (the person's pixels only)
    see_through_m : float, metres

    Returns
    -------
    dict with ``iou``, ``depth_err_mm`` and ``median_depth_diff_m`` (nan when nothing is shared),
    ``see_through`` (share of built person pixels), ``built_px``, ``ideal_px``

    Examples
    --------
    >>> ideal = np.zeros((4, 4), np.float32); ideal[1:3, 1:3] = 2.0
    >>> built = ideal.copy(); built[1, 1] = 2.3; built[0, 0] = 2.0
    >>> f = view_fidelity(built, ideal)
    >>> round(f["iou"], 2), round(f["depth_err_mm"], 1), round(f["see_through"], 2)
    (0.8, 75.0, 0.2)
    """
    if built.shape != ideal.shape:
        raise ValueError(f"view_fidelity: built is {built.shape}, ideal is {ideal.shape}; expected the same shape")
    b, i = built > 0, ideal > 0
    both = b & i
    union = int((b | i).sum())
    diff = np.abs(built[both].astype(np.float64) - ideal[both])
    behind = built[both] > ideal[both] + see_through_m
    return {
        "median_depth_diff_m": float(np.median(diff)) if both.any() else float("nan"),
        "iou": float(both.sum() / union) if union else float("nan"),
        "depth_err_mm": float(diff.mean() * 1e3) if both.any() else float("nan"),
        "see_through": float(behind.sum() / max(int(b.sum()), 1)),
        "built_px": int(b.sum()),
        "ideal_px": int(i.sum()),
    }


def _accuracy(pred_img: np.ndarray, truth: np.ndarray) -> tuple[int, int]:
    """(correct, scored) over the pixels where both a prediction and a true part exist."""
    m = (pred_img > 0) & (truth > 0)
    return int((pred_img[m] == truth[m]).sum()), int(m.sum())


def _ideal(renderer, bodies, world_from_virtual, built_mask):
    """The ideal depth and labels of the body whose silhouette overlaps the built view most.

    A mirrored back view (``world_from_virtual`` a reflection, :mod:`runtime.frontalize`) is rendered
    from its unreflected camera and flipped (exact for the training intrinsics, cx = (width - 1) / 2).
    """
    if is_reflection(world_from_virtual):
        depth, labels, persons = renderer.render(bodies, world_from_virtual @ MIRROR_X, return_persons=True)
        depth, labels, persons = depth[:, ::-1], labels[:, ::-1], persons[:, ::-1]
    else:
        depth, labels, persons = renderer.render(bodies, world_from_virtual, return_persons=True)
    if persons.max() == 0:
        return np.zeros_like(depth), labels
    overlap = np.bincount(persons[built_mask].ravel(), minlength=int(persons.max()) + 1)
    overlap[0] = 0
    k = int(overlap.argmax()) if overlap.max() > 0 else int(np.bincount(persons.ravel())[1:].argmax()) + 1
    own = persons == k
    return np.where(own, depth, 0.0).astype(np.float32), np.where(own, labels, 0).astype(np.uint8)


def _picture(built, ideal, built_labels, ideal_labels) -> np.ndarray:
    from synth.preview import depth_colormap

    rows, cols = np.nonzero((built > 0) | (ideal > 0))
    if len(rows) == 0:
        return np.zeros((8, 8, 3), np.uint8)
    r0, r1 = max(rows.min() - 8, 0), rows.max() + 9
    c0, c1 = max(cols.min() - 8, 0), cols.max() + 9
    dense_built = built_labels.copy()
    # the built labels exist on the classification grid only: spread each to its grid cell for the picture
    import cv2

    dense_built = cv2.dilate(dense_built, np.ones((2, 2), np.uint8)) * (built > 0)
    panels = [depth_colormap(built), depth_colormap(ideal), colorize(dense_built.astype(np.uint8)),
              colorize(ideal_labels)]
    return np.concatenate([p[r0:r1, c0:c1] for p in panels], axis=1)


def run_one(rec: Recording, bodies_of_frame, classifier, config: RuntimeConfig, n_frames: int,
            picture_frames: set[int], desc: str, progress: bool = True) -> tuple[dict, list[np.ndarray]]:
    """Track ``n_frames`` of ``rec`` with ``config`` and score every emitted view; (row, pictures)."""
    from synth.render import DepthRenderer

    tracker = Tracker(rec.rig, classifier, config)
    rows, pictures, unmatched = [], [], 0
    correct_b = scored_b = correct_i = scored_i = 0
    progress_bar = bar(n_frames, desc, unit="frame", disable=not progress)
    with DepthRenderer(tracker.virtual_intrinsics) as renderer, progress_bar:
        for f in range(n_frames):
            progress_bar.update(1)
            tracker.process(rec.frame(f), f, f / rec.rig.fps)
            for vr in tracker.last_views:
                built = vr.view.depth
                ideal, ideal_labels = _ideal(renderer, bodies_of_frame(f), vr.view.world_from_virtual, built > 0)
                row = view_fidelity(built, ideal)
                if not (row["iou"] >= MIN_MATCH_IOU and row["median_depth_diff_m"] <= MAX_MATCH_DEPTH_M):
                    unmatched += 1
                    continue
                c, s = _accuracy(vr.labels, ideal_labels)
                correct_b, scored_b = correct_b + c, scored_b + s
                px = foreground_pixels(ideal, config.classify.stride)
                if len(px):
                    lab, probs = classify_pixels(classifier, ideal, px, vr.view.world_from_virtual,
                                                 vr.view.intrinsics)
                    # labelled as the tracker labels its built views
                    lab = tracker.view_labels(ideal, px, lab, probs, vr.view.intrinsics.fx, config.classify.stride)
                    truth = ideal_labels[px[:, 0], px[:, 1]]
                    correct_i += int((lab == truth).sum())
                    scored_i += len(px)
                rows.append(row)
                if f in picture_frames:
                    pictures.append(_picture(built, ideal, vr.labels, ideal_labels))

    def mean(key):
        vals = np.array([r[key] for r in rows], dtype=np.float64)
        vals = vals[np.isfinite(vals)]
        return float(vals.mean()) if len(vals) else float("nan")

    result = {
        "views": len(rows),
        "unmatched_views": unmatched,
        "iou": mean("iou"),
        "depth_err_mm": mean("depth_err_mm"),
        "see_through": mean("see_through"),
        "acc_built": correct_b / scored_b if scored_b else float("nan"),
        "acc_ideal": correct_i / scored_i if scored_i else float("nan"),
        "virtual_ms": tracker.times.median_ms().get("virtual", float("nan")),
    }
    return result, pictures


def _table(results: list[dict]) -> str:
    lines = [
        "| renderer | cameras | views (unmatched) | IoU | depth err (mm) | see-through | forest acc built "
        "| forest acc ideal "
        "| virtual ms |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        lines.append(f"| {r['renderer']} | {r['cameras']} | {r['views']} ({r['unmatched_views']}) | {r['iou']:.3f} "
                     f"| {r['depth_err_mm']:.1f} "
                     f"| {r['see_through']:.3f} | {r['acc_built']:.3f} | {r['acc_ideal']:.3f} | "
                     f"{r['virtual_ms']:.1f} |")
    return "\n".join(lines) + "\n"


def check_config(config: FidelityConfig, rec: Recording) -> list[int]:
    """The camera counts to run; ConfigError for a count the recording cannot give."""
    n = len(rec.rig.names)
    counts = list(config.camera_counts) or list(range(1, n + 1))
    for k in counts:
        if not 1 <= k <= n:
            raise ConfigError(bad_value("fidelity", "camera_counts", k, f"1..{n} (the recording has {n} cameras)"))
    return counts


def main(config: FidelityConfig, classifier=None, progress: bool = True) -> dict:
    """Measure the fidelity of the virtual view on one recording; write the report; return it."""
    from runtime.evaluation.oracle import SceneBodies

    if not config.recording:
        raise ConfigError("fidelity: 'recording' is empty; expected a synth record recording folder")
    if not config.out:
        raise ConfigError("fidelity: 'out' is empty; expected an output folder")
    rec = Recording(config.recording)
    counts = check_config(config, rec)
    bodies = SceneBodies(config.recording)
    out = check_writable_dir(config.out)
    model = config.model or str(DEFAULT_MODEL)
    classifier = classifier if classifier is not None else load_classifier(
        model, config.runtime.classify.threads, config.runtime.classify.backend)
    n_frames = rec.n_frames if config.max_frames == 0 else min(config.max_frames, rec.n_frames)
    picture_frames = set()
    if config.pictures:
        picture_frames = set(np.linspace(0, n_frames - 1, config.pictures).astype(int).tolist())
    order = [rec.rig.reference] + [n for n in rec.rig.names if n != rec.rig.reference]
    results = []
    for renderer in config.renderers:
        for k in counts:
            cfg = dataclasses.replace(config.runtime, method="multi-fused", cameras=order[:k])
            cfg.virtual = dataclasses.replace(cfg.virtual, renderer=renderer)
            row, pics = run_one(rec, bodies, classifier, cfg, n_frames, picture_frames,
                                f"fidelity {renderer} x{k}", progress)
            row.update(renderer=renderer, cameras=k)
            results.append(row)
            if pics:
                import cv2

                width = max(p.shape[1] for p in pics)
                sheet = np.concatenate([np.pad(p, ((0, 4), (0, width - p.shape[1]), (0, 0))) for p in pics])
                ok, png = cv2.imencode(".png", sheet[:, :, ::-1])
                if ok:
                    atomic_write_bytes(out / f"views_{renderer}_{k}cam.png", png.tobytes())
    report = {"recording": str(config.recording), "frames": n_frames, "model": model, "git_commit": git_commit(),
              "see_through_m": SEE_THROUGH_M, "results": results}
    atomic_write_json(out / "fidelity.json", report)
    atomic_write_text(out / "fidelity.md", f"# Virtual view fidelity: {Path(config.recording).name}\n\n"
                      f"- frames: {n_frames}; commit {report['git_commit']}\n- pictures: built depth | ideal depth "
                      f"| built labels | ideal labels\n\n" + _table(results))
    atomic_write_text(out / "config.toml", dconfig.dumps(config))
    best = min(results, key=lambda r: r["see_through"])
    summary(f"fidelity: {len(results)} runs on {n_frames} frames; lowest see-through {best['see_through']:.3f} "
            f"({best['renderer']}, {best['cameras']} cameras); report in {out}")
    return report
