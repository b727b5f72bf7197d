"""``forest eval``: score an exported model on every foreground pixel of a dataset.

Runs the ONNX model itself (through :class:`forest.classifier.PartClassifier`)
on all pixels with a part label 1..24 and depth > 0 (or, if
``eval.max_pixels_per_image`` is set, a uniform sample of that many per
image) and reports overall and per-part pixel accuracy, mean per-class
accuracy, the row-normalised confusion matrix, and accuracy binned by the
person's |yaw| relative to the camera and by distance; as JSON, Markdown and
PNG plots.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from depthskel.io import atomic_write_bytes, atomic_write_json, atomic_write_text, check_writable_dir
from depthskel.parts import N_PARTS, PART_NAMES
from depthskel.progress import bar, stopwatch, summary
from depthskel.tolerances import YAW_BIN_EDGES_DEG
from forest import sampling
from forest.classifier import PartClassifier
from forest.config import ForestConfig
from forest.smoothing import DEPTH_TOLERANCE_M, smoothed_labels

YAW_BINS = tuple(zip(YAW_BIN_EDGES_DEG[:-1], YAW_BIN_EDGES_DEG[1:], strict=True))
"""|yaw| bins, degrees: 0 = facing the camera, 180 = back to it."""

DISTANCE_BINS = ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 4.0), (4.0, 5.0), (5.0, float("inf")))
"""Horizontal camera-to-person distance bins, metres (empty bins are not reported)."""

FRONTAL_TARGET = 0.75
"""Required pixel accuracy on frontal views (|yaw| < 30 degrees), held-out data."""


def _bin_label(lo: float, hi: float, unit: str) -> str:
    return f"{lo:g}+ {unit}" if not np.isfinite(hi) else f"{lo:g}-{hi:g} {unit}"


def _bin_index(value: float, bins) -> int:
    for k, (lo, hi) in enumerate(bins):
        if lo <= value < hi or (k == len(bins) - 1 and value == hi):
            return k
    return -1


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """(24, 24) int64 counts: row = true part 1..24, column = predicted part.

    Parameters
    ----------
    y_true, y_pred : (n,) int, part ids 1..24
    """
    return np.bincount(
        (np.asarray(y_true).astype(np.int64) - 1) * N_PARTS + (np.asarray(y_pred).astype(np.int64) - 1),
        minlength=N_PARTS * N_PARTS,
    ).reshape(N_PARTS, N_PARTS)


def confusion_figures(confusion: np.ndarray) -> dict:
    """Accuracy figures of a (24, 24) confusion matrix (rows true part 1..24, columns predicted).

    Three head pixels (two right), one neck pixel (wrong): pixel accuracy 2/4, mean
    class accuracy (2/3 + 0) / 2; parts without pixels are None.

    >>> f = confusion_figures(confusion_matrix([1, 1, 1, 2], [1, 1, 2, 1]))
    >>> f["pixels"], f["pixel_accuracy"], round(f["mean_class_accuracy"], 4)
    (4, 0.5, 0.3333)
    >>> f["per_part"]["neck"], f["per_part"]["hand_left"]
    (0.0, None)
    """
    total = confusion.sum()
    rows = confusion.sum(axis=1)
    per_part = {
        PART_NAMES[p + 1]: (float(confusion[p, p] / rows[p]) if rows[p] else None) for p in range(N_PARTS)
    }
    present = [v for v in per_part.values() if v is not None]
    return {
        "pixels": int(total),
        "pixel_accuracy": float(np.trace(confusion) / total) if total else None,
        "mean_class_accuracy": float(np.mean(present)) if present else None,
        "per_part": per_part,
    }


def _yaw_figures(confusions: np.ndarray, images: np.ndarray) -> list[dict]:
    """The "by_yaw" rows of a result: each |yaw| bin's label, bounds, images and :func:`confusion_figures`."""
    return [{"bin": _bin_label(lo, hi, "deg"), "lo": lo, "hi": hi, "images": int(images[k]),
             **confusion_figures(confusions[k])} for k, (lo, hi) in enumerate(YAW_BINS)]


def forest_alone(result: dict) -> dict:
    """The figures of the forest's own labels in an :func:`evaluate` result ("overall", "by_yaw"): its
    "forest_alone" with smoothing, the result itself without."""
    return result.get("forest_alone", result)


def evaluate(classifier: PartClassifier, data: list[str | Path], max_pixels_per_image: int = 0,
             seed: int = 0, progress: bool = True, smooth_radius_m: float = 0.0,
             smooth_depth_tolerance_m: float = DEPTH_TOLERANCE_M) -> dict:
    """Score a classifier on datasets.

    Parameters
    ----------
    classifier : PartClassifier
    data : list of dataset folders
    max_pixels_per_image : int
        0 scores every foreground pixel; otherwise a uniform sample of at most that many.
    seed : int
        Seed of that sample.
    smooth_radius_m, smooth_depth_tolerance_m : float, metres
        With a radius > 0 every foreground pixel is classified and its probabilities averaged over its
        neighbours (:func:`forest.smoothing.smooth_probabilities`) before the sample is scored.

    Returns
    -------
    dict with "overall", "by_yaw", "by_distance" (figures per bin), "confusion"
    ((24, 24) counts as nested lists), images and time; with smoothing, these
    are the smoothed labels' and "forest_alone" has the overall and by-yaw
    figures of the forest's own labels.
    """
    datasets = sampling.open_datasets(list(data))
    rng = np.random.default_rng(seed)
    overall = np.zeros((N_PARTS, N_PARTS), dtype=np.int64)
    by_yaw = np.zeros((len(YAW_BINS), N_PARTS, N_PARTS), dtype=np.int64)
    alone, alone_by_yaw = np.zeros_like(overall), np.zeros_like(by_yaw)
    by_dist = np.zeros((len(DISTANCE_BINS), N_PARTS, N_PARTS), dtype=np.int64)
    images_yaw = np.zeros(len(YAW_BINS), dtype=np.int64)
    images_dist = np.zeros(len(DISTANCE_BINS), dtype=np.int64)
    n_images = 0
    with stopwatch() as elapsed, bar(sum(d.n_images for d in datasets), "evaluating", unit="img",
                                     disable=not progress) as pbar:
        for ds in datasets:
            for _path, arrays in ds.iter_shards():
                for i in range(len(arrays["depth"])):
                    pbar.update(1)
                    units, labels = arrays["depth"][i], arrays["labels"][i]
                    fg = sampling.foreground(labels, units)
                    pixels = np.argwhere(fg).astype(np.int64)
                    if len(pixels) == 0:
                        continue
                    chosen = slice(None)
                    if max_pixels_per_image and len(pixels) > max_pixels_per_image:
                        chosen = np.sort(rng.choice(len(pixels), max_pixels_per_image, replace=False))
                    depth = sampling.depth_metres(units, ds.depth_scale)
                    if smooth_radius_m > 0:
                        # the neighbours are every foreground pixel, as the runtime's are every classified one
                        pred_alone, probs = classifier.predict(depth, pixels)
                        pred = smoothed_labels(depth, pixels, probs, float(arrays["intrinsics"][i, 0]),
                                               smooth_radius_m, smooth_depth_tolerance_m)[chosen]
                        pred_alone, pixels = pred_alone[chosen], pixels[chosen]
                    else:
                        pixels = pixels[chosen]
                        pred_alone = pred = classifier.predict(depth, pixels)[0]
                    true = labels[pixels[:, 0], pixels[:, 1]]
                    conf = confusion_matrix(true, pred)
                    conf_alone = conf if pred_alone is pred else confusion_matrix(true, pred_alone)
                    overall += conf
                    alone += conf_alone
                    n_images += 1
                    yaw = abs(float(arrays["yaw_deg"][i]))
                    k = _bin_index(yaw, YAW_BINS)
                    if k >= 0:
                        by_yaw[k] += conf
                        alone_by_yaw[k] += conf_alone
                        images_yaw[k] += 1
                    k = _bin_index(float(arrays["distance_m"][i]), DISTANCE_BINS)
                    if k >= 0:
                        by_dist[k] += conf
                        images_dist[k] += 1
        seconds = elapsed()
    result = {
        "format": "depthskel-forest-eval/1",
        "model": str(classifier.path),
        "datasets": [{"folder": str(d.folder), "fingerprint": d.fingerprint(), "images": d.n_images} for d in datasets],
        "images": n_images,
        "pixels_scored": "all foreground" if not max_pixels_per_image else f"at most {max_pixels_per_image} per image",
        "overall": confusion_figures(overall),
        "by_yaw": _yaw_figures(by_yaw, images_yaw),
        "by_distance": [
            {"bin": _bin_label(lo, hi, "m"), "lo": lo, "hi": hi if np.isfinite(hi) else None,
             "images": int(images_dist[k]), **confusion_figures(by_dist[k])}
            for k, (lo, hi) in enumerate(DISTANCE_BINS)
            if images_dist[k] > 0
        ],
        "confusion": overall.tolist(),
        "time_s": round(seconds, 2),
    }
    if smooth_radius_m > 0:
        result["smoothing"] = {"radius_m": smooth_radius_m, "depth_tolerance_m": smooth_depth_tolerance_m}
        result["forest_alone"] = {"overall": confusion_figures(alone), "by_yaw": _yaw_figures(alone_by_yaw, images_yaw)}
    frontal = result["by_yaw"][0]["pixel_accuracy"]
    result["frontal_target"] = {
        "target": FRONTAL_TARGET,
        "frontal_pixel_accuracy": frontal,
        "met": bool(frontal is not None and frontal >= FRONTAL_TARGET),
    }
    return result


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def _smoothing_lines(result: dict) -> list[str]:
    """The report's lines on the smoothing and the forest's own figures (none without smoothing)."""
    if "smoothing" not in result:
        return ["- labels: the forest's own (no smoothing)"]
    sm, alone = result["smoothing"], forest_alone(result)
    return [f"- labels: the forest's probabilities averaged within {sm['radius_m']:g} m on the body and "
            f"{sm['depth_tolerance_m']:g} m in depth (forest.smoothing, as the runtime classifies)",
            f"- the forest alone: pixel accuracy {_fmt(alone['overall']['pixel_accuracy'])}, mean per-class "
            f"{_fmt(alone['overall']['mean_class_accuracy'])}, frontal {_fmt(alone['by_yaw'][0]['pixel_accuracy'])}"]


def markdown(result: dict, files: dict[str, str]) -> str:
    """The Markdown report of an evaluation result."""
    o = result["overall"]
    lines = [
        f"# Forest evaluation: {Path(result['model']).name}",
        "",
        f"Data: {', '.join(d['folder'] for d in result['datasets'])} ({result['images']} images, "
        f"{o['pixels']:,} pixels scored: {result['pixels_scored']}).",
        "",
        f"- pixel accuracy: **{_fmt(o['pixel_accuracy'])}**",
        f"- mean per-class accuracy: **{_fmt(o['mean_class_accuracy'])}**",
        f"- frontal (|yaw| < 30 deg) pixel accuracy: **{_fmt(result['frontal_target']['frontal_pixel_accuracy'])}** "
        f"(target {result['frontal_target']['target']}: {'met' if result['frontal_target']['met'] else 'NOT met'})",
        *_smoothing_lines(result),
        "",
        "## Accuracy by |yaw| relative to the camera",
        "",
        "| abs(yaw) | images | pixels | pixel accuracy | mean class accuracy |",
        "|---|---|---|---|---|",
    ]
    for b in result["by_yaw"]:
        lines.append(f"| {b['bin']} | {b['images']} | {b['pixels']:,} | {_fmt(b['pixel_accuracy'])} | "
                     f"{_fmt(b['mean_class_accuracy'])} |")
    lines += ["", f"![accuracy by yaw]({files['yaw']})", "", "## Accuracy by distance", "",
              "| distance | images | pixels | pixel accuracy | mean class accuracy |", "|---|---|---|---|---|"]
    for b in result["by_distance"]:
        lines.append(f"| {b['bin']} | {b['images']} | {b['pixels']:,} | {_fmt(b['pixel_accuracy'])} | "
                     f"{_fmt(b['mean_class_accuracy'])} |")
    lines += ["", f"![accuracy by distance]({files['distance']})", "", "## Per part", "",
              "| part | accuracy | frontal (abs yaw < 30 deg) | frontal, the forest alone |", "|---|---|---|---|"]
    frontal_parts = result["by_yaw"][0]["per_part"]
    alone_parts = forest_alone(result)["by_yaw"][0]["per_part"]
    for name, v in o["per_part"].items():
        lines.append(f"| {name} | {_fmt(v)} | {_fmt(frontal_parts.get(name))} | {_fmt(alone_parts.get(name))} |")
    lines += ["", f"![per-part accuracy]({files['parts']})", "", "## Confusion matrix (rows normalised)", "",
              f"![confusion]({files['confusion']})", ""]
    return "\n".join(lines)


def _save_figure(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def plots(result: dict, out_dir: Path, prefix: str) -> dict[str, str]:
    """Write the PNG plots; return {kind: file name}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = {
        "confusion": f"{prefix}confusion.png",
        "yaw": f"{prefix}accuracy_by_yaw.png",
        "distance": f"{prefix}accuracy_by_distance.png",
        "parts": f"{prefix}accuracy_by_part.png",
    }
    conf = np.asarray(result["confusion"], dtype=np.float64)
    rows = conf.sum(axis=1, keepdims=True)
    norm = np.divide(conf, rows, out=np.zeros_like(conf), where=rows > 0)
    names = list(PART_NAMES[1:])
    fig, ax = plt.subplots(figsize=(10, 9))
    im = ax.imshow(norm, vmin=0, vmax=1, cmap="viridis")
    ax.set_xticks(range(N_PARTS), names, rotation=90, fontsize=8)
    ax.set_yticks(range(N_PARTS), names, fontsize=8)
    ax.set_xlabel("predicted part")
    ax.set_ylabel("true part")
    ax.set_title("confusion matrix (rows normalised)")
    fig.colorbar(im, ax=ax, fraction=0.046)
    _save_figure(fig, out_dir / files["confusion"])
    plt.close(fig)
    for kind, key, xlabel in (
        ("yaw", "by_yaw", "|yaw| relative to the camera"),
        ("distance", "by_distance", "distance"),
    ):
        bins = result[key]
        fig, ax = plt.subplots(figsize=(6, 4))
        x = np.arange(len(bins))
        acc = [b["pixel_accuracy"] or 0.0 for b in bins]
        mca = [b["mean_class_accuracy"] or 0.0 for b in bins]
        ax.bar(x - 0.2, acc, 0.4, label="pixel accuracy")
        ax.bar(x + 0.2, mca, 0.4, label="mean class accuracy")
        ax.set_xticks(x, [f"{b['bin']}\n({b['images']} img)" for b in bins])
        ax.set_ylim(0, 1)
        ax.set_xlabel(xlabel)
        ax.axhline(FRONTAL_TARGET, color="grey", lw=0.8, ls="--")
        ax.legend(loc="lower left")
        ax.set_title(f"accuracy by {kind}")
        _save_figure(fig, out_dir / files[kind])
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 4))
    per = [result["overall"]["per_part"][n] or 0.0 for n in names]
    ax.bar(range(N_PARTS), per)
    ax.set_xticks(range(N_PARTS), names, rotation=90, fontsize=8)
    ax.set_ylim(0, 1)
    ax.set_ylabel("accuracy")
    ax.set_title("per-part pixel accuracy")
    _save_figure(fig, out_dir / files["parts"])
    plt.close(fig)
    return files


def write_report(result: dict, out_dir: str | Path, prefix: str = "") -> dict[str, Path]:
    """Write ``{prefix}eval.json``, ``{prefix}report.md`` and the PNGs into ``out_dir``."""
    out_dir = check_writable_dir(out_dir, "report folder")
    files = plots(result, out_dir, prefix)
    json_path = atomic_write_json(out_dir / f"{prefix}eval.json", result)
    md_path = atomic_write_text(out_dir / f"{prefix}report.md", markdown(result, files))
    return {"json": json_path, "markdown": md_path, **{k: out_dir / v for k, v in files.items()}}


def main(config: ForestConfig, model: str | Path, data: list[str | Path], out: str | Path,
         prefix: str = "", progress: bool = True) -> dict:
    """Evaluate ``model`` on ``data`` and write the report into ``out``; return the result."""
    check_writable_dir(out, "report folder")
    classifier = PartClassifier(model, threads=config.eval.threads)
    result = evaluate(classifier, data, config.eval.max_pixels_per_image, seed=config.sampling.seed,
                      progress=progress, smooth_radius_m=config.eval.smooth_radius_m,
                      smooth_depth_tolerance_m=config.eval.smooth_depth_tolerance_m)
    paths = write_report(result, out, prefix)
    o = result["overall"]
    yaw = ", ".join(f"{b['bin']} {_fmt(b['pixel_accuracy'])}" for b in result["by_yaw"])
    summary(
        f"forest eval: {result['images']} images, {o['pixels']:,} pixels in {result['time_s']:.0f} s: "
        f"pixel accuracy {_fmt(o['pixel_accuracy'])}, mean class {_fmt(o['mean_class_accuracy'])}; "
        f"by |yaw|: {yaw}"
        + (f" (the forest alone: frontal {_fmt(forest_alone(result)['by_yaw'][0]['pixel_accuracy'])})"
           if "smoothing" in result else "")
        + f"; report {paths['markdown']}"
    )
    return result
