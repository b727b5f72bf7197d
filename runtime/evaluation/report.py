"""Evaluation reports: Table-1-style Markdown, JSON with every figure, and plots.

:func:`write_report` writes one recording's report (``report.md``,
``report.json``, ``joint_error.png``, ``error_vs_yaw.png``,
``error_over_time.png``) from the :func:`runtime.evaluation.scoring.score` results of
several methods; :func:`write_summary` gathers reports of several recordings
into ``summary.md`` + ``summary.json`` (+ ``summary.png``), stating the git
commit and model they were made with.
"""

from __future__ import annotations

import io
import json
import os
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from depthskel.errors import DataError
from depthskel.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from depthskel.joints import JOINT_NAMES, TABLE1_GROUPS
from depthskel.provenance import git_commit

REPORT_MD = "report.md"
REPORT_JSON = "report.json"
SUMMARY_MD = "summary.md"
SUMMARY_JSON = "summary.json"
PLOT_DPI = 110
"""Resolution of the PNG plots, dots per inch."""

GROUPS = tuple(TABLE1_GROUPS)
"""Joint columns of the paper's Table 1, in its order."""

_NA = "–"


def _fmt(value, digits: int = 1) -> str:
    return _NA if value is None else f"{value:.{digits}f}"


def _pct(value) -> str:
    return _NA if value is None else f"{100.0 * value:.1f}%"


def _count(n, fraction) -> str:
    return f"{n} ({_pct(fraction)})" if fraction is not None else str(n)


def _table1_header(extra: list[str]) -> list[str]:
    cols = ["method"] + list(GROUPS) + ["overall", "mAP@0.1", "missing joints"] + extra
    return ["| " + " | ".join(cols) + " |", "|" + "|".join(["---"] + ["---:"] * (len(cols) - 1)) + "|"]


def _table1_cells(s: dict) -> list[str]:
    return (
        [_fmt(s["group_error_mm"].get(g)) for g in GROUPS]
        + [_fmt(s["overall_error_mm"]), _pct(s["map_0.1"]), _pct(s["missing_joint_fraction"])]
    )


def table1_markdown(scores_by_method: dict[str, dict]) -> str:
    """The paper's Table 1 layout: mean 3D error (mm) per joint group, one row per method."""
    lines = _table1_header(["missed", "spurious", "id switches", "facing > 90° off", "fps"])
    for method, s in scores_by_method.items():
        cells = _table1_cells(s) + [
            _count(s["missed"], s["missed_fraction"]),
            _count(s["spurious"], s["spurious_fraction"]),
            str(s["id_switches"]),
            _pct(s.get("facing_off_fraction")),
            _fmt(s.get("fps")),
        ]
        lines.append("| " + " | ".join([method] + cells) + " |")
    return "\n".join(lines)


def yaw_tables_markdown(scores_by_method: dict[str, dict]) -> str:
    """One Table-1 table per bin of |yaw relative to the reference camera|."""
    bins: list[str] = []
    for s in scores_by_method.values():
        for b in s.get("by_yaw", {}):
            if b not in bins:
                bins.append(b)
    parts = []
    for b in bins:
        lines = [f"### |yaw| {b} degrees", ""] + _table1_header(["ground-truth persons", "missed"])
        for method, s in scores_by_method.items():
            y = s.get("by_yaw", {}).get(b)
            if y is None:
                continue
            cells = _table1_cells(y) + [str(y["gt_persons"]), _count(y["missed"], y["missed_fraction"])]
            lines.append("| " + " | ".join([method] + cells) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


NOTES = """\
- Errors are the mean Euclidean distance in millimetres between estimated and true joint
  centres over the frames where the person was matched (equation 11); a column of two joints
  (shoulder ... ankle) pools left and right. `overall` is the mean of the 15 per-joint errors
  (equation 12).
- Persons are matched per frame by optimal assignment (scipy `linear_sum_assignment`) on the
  floor-plane torso distance, gated at {gate_m:g} m. An unmatched ground-truth person is
  *missed*, an unmatched prediction *spurious* (percentages are of ground-truth person-frames);
  an *id switch* is a ground-truth person whose matched predicted id differs from the one it
  was last matched to.
- `mAP@0.1`: fraction of estimated joints of matched persons within {within_m:g} m of the truth.
  `missing joints`: fraction of the matched persons' joints that the method left null; they are
  excluded from the errors and from mAP@0.1 (`map_0.1_all` in report.json counts them as misses).
- Yaw is the angle between the person's front (normal of the ground-truth shoulder line) and
  the direction to the reference camera, 0 = facing it.
- `facing > 90° off`: share of the matched persons whose front (normal of the shoulder line, else of
  the hip line) is more than 90 degrees from the ground truth's: skeletons facing backwards.
"""


def _meta_lines(meta: dict) -> list[str]:
    return [f"- {k}: {v}" for k, v in meta.items() if not isinstance(v, (dict, list))]


def _figure(width: float, height: float):
    # An explicit Agg canvas: no global pyplot state, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=PLOT_DPI)
    FigureCanvasAgg(fig)
    return fig


LOG_SCALE_RANGE = 10.0
"""A plot whose largest error is more than this many times its smallest gets a log error axis: single-raw's
metres-off skeletons otherwise flatten every other method's bars and lines to the axis."""


def _nan_for_none(values) -> list:
    """``values`` with None (no error measured) as NaN, which matplotlib leaves out."""
    return [np.nan if v is None else v for v in values]


def _error_axis(ax, values, label: str) -> None:
    """Label the error axis, in log scale when the finite positive ``values`` span more than LOG_SCALE_RANGE."""
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    v = v[np.isfinite(v) & (v > 0)]
    if len(v) and v.max() > LOG_SCALE_RANGE * v.min():
        ax.set_yscale("log")
        label += ", log scale"
    ax.set_ylabel(label)


def _save_png(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic_write_bytes(path, buf.getvalue())


def plot_joint_errors(scores_by_method: dict[str, dict], path: Path) -> Path:
    """Grouped bars: error per Table-1 joint column (and overall) per method."""
    fig = _figure(10, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    cols = list(GROUPS) + ["overall"]
    x = np.arange(len(cols))
    width = 0.8 / max(len(scores_by_method), 1)
    shown = []
    for k, (method, s) in enumerate(scores_by_method.items()):
        vals = [s["group_error_mm"].get(g) for g in GROUPS] + [s["overall_error_mm"]]
        ax.bar(x + (k - (len(scores_by_method) - 1) / 2) * width,
               _nan_for_none(vals), width, label=method)
        shown += vals
    ax.set_xticks(x, cols)
    _error_axis(ax, shown, "mean 3D error (mm)")
    ax.set_title("Error per joint")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    return _save_png(fig, path)


def plot_error_vs_yaw(scores_by_method: dict[str, dict], path: Path) -> Path:
    """Overall error against |yaw relative to the reference camera| per method."""
    fig = _figure(6.5, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    shown = []
    for method, s in scores_by_method.items():
        edges = s.get("settings", {}).get("yaw_bin_edges_deg")
        by_yaw = s.get("by_yaw", {})
        if not edges or not by_yaw:
            continue
        centres = 0.5 * (np.asarray(edges[:-1]) + np.asarray(edges[1:]))
        vals = [by_yaw[b]["overall_error_mm"] for b in by_yaw]
        ax.plot(centres, _nan_for_none(vals), marker="o", label=method)
        shown += vals
    ax.set_xlabel("|yaw| relative to the reference camera (degrees, bin centres)")
    _error_axis(ax, shown, "overall mean 3D error (mm)")
    ax.set_xlim(0, 180)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    return _save_png(fig, path)


def plot_error_over_time(scores_by_method: dict[str, dict], path: Path) -> Path:
    """Per-frame mean joint error of the matched persons, per method."""
    fig = _figure(10, 4)
    ax = fig.add_subplot(1, 1, 1)
    shown = []
    for method, s in scores_by_method.items():
        pf = s.get("per_frame", [])
        vals = [f["error_mm"] for f in pf]
        ax.plot([f["frame"] for f in pf], _nan_for_none(vals), label=method, linewidth=1.2)
        shown += vals
    ax.set_xlabel("frame")
    _error_axis(ax, shown, "mean 3D error of matched joints (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    return _save_png(fig, path)


def write_report(scores_by_method: dict[str, dict], out_dir: str | os.PathLike, meta: dict | None = None) -> Path:
    """Write one recording's evaluation report.

    Parameters
    ----------
    scores_by_method : dict
        Method name -> :func:`runtime.evaluation.scoring.score` result.
    out_dir : path
        Folder of ``report.md``, ``report.json`` and the PNG plots.
    meta : dict, optional
        Shown at the top of the report and stored in ``report.json``
        (e.g. recording, model, git commit, command).

    Returns
    -------
    Path of ``report.md``
    """
    if not scores_by_method:
        raise DataError(f"{out_dir}: no method results to report")
    out = Path(out_dir)
    meta = dict(meta or {})
    meta.setdefault("created", datetime.now(timezone.utc).isoformat(timespec="seconds"))
    meta.setdefault("git_commit", git_commit())
    plots = {
        "joint_error": plot_joint_errors(scores_by_method, out / "joint_error.png").name,
        "error_vs_yaw": plot_error_vs_yaw(scores_by_method, out / "error_vs_yaw.png").name,
        "error_over_time": plot_error_over_time(scores_by_method, out / "error_over_time.png").name,
    }
    any_scores = next(iter(scores_by_method.values()))
    settings = any_scores.get("settings", {})
    text = "\n".join(
        ["# Evaluation report", ""] + _meta_lines(meta)
        + ["", "## Mean 3D joint error (mm), Table 1 layout", "", table1_markdown(scores_by_method), ""]
        + ["## By yaw relative to the reference camera", "", yaw_tables_markdown(scores_by_method), ""]
        + ["## Per joint (mm)", "", per_joint_markdown(scores_by_method), ""]
        + ["## Plots", ""] + [f"![{k}]({v})" for k, v in plots.items()]
        + ["", "## Definitions", "", NOTES.format(gate_m=settings.get("gate_m", float("nan")),
                                                  within_m=settings.get("within_m", float("nan")))]
    )
    atomic_write_json(out / REPORT_JSON, {"meta": meta, "plots": plots, "methods": scores_by_method})
    return atomic_write_text(out / REPORT_MD, text)


def per_joint_markdown(scores_by_method: dict[str, dict]) -> str:
    """All 15 joints (not pooled left/right), one row per method."""
    lines = [
        "| method | " + " | ".join(JOINT_NAMES) + " |",
        "|" + "|".join(["---"] + ["---:"] * len(JOINT_NAMES)) + "|",
    ]
    for method, s in scores_by_method.items():
        lines.append("| " + " | ".join([method] + [_fmt(s["joint_error_mm"].get(j)) for j in JOINT_NAMES]) + " |")
    return "\n".join(lines)


def _load_report(item) -> dict:
    """A report given as its dict (``{"methods": ...}`` or the methods alone), folder or report.json path."""
    if isinstance(item, dict):
        return item["methods"] if "methods" in item else item
    path = Path(item)
    if path.is_dir():
        path = path / REPORT_JSON
    try:
        return json.loads(path.read_text())["methods"]
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        raise DataError(f"{path}: not a readable {REPORT_JSON} ({exc})") from None


def _pooled(reports: dict[str, dict]) -> dict[str, dict]:
    """Per method: errors averaged over recordings (each weighted equally), counts summed."""
    methods: dict[str, list[dict]] = {}
    for by_method in reports.values():
        for m, s in by_method.items():
            methods.setdefault(m, []).append(s)

    def mean(values):
        vals = [v for v in values if v is not None]
        return float(np.mean(vals)) if vals else None

    pooled = {}
    for m, ss in methods.items():
        gt = sum(s["gt_persons"] for s in ss)
        pooled[m] = {
            "recordings": len(ss),
            "group_error_mm": {g: mean([s["group_error_mm"].get(g) for s in ss]) for g in GROUPS},
            "joint_error_mm": {j: mean([s["joint_error_mm"].get(j) for s in ss]) for j in JOINT_NAMES},
            "overall_error_mm": mean([s["overall_error_mm"] for s in ss]),
            "map_0.1": mean([s["map_0.1"] for s in ss]),
            "missing_joint_fraction": mean([s["missing_joint_fraction"] for s in ss]),
            "gt_persons": gt,
            "missed": sum(s["missed"] for s in ss),
            "missed_fraction": sum(s["missed"] for s in ss) / gt if gt else None,
            "spurious": sum(s["spurious"] for s in ss),
            "spurious_fraction": sum(s["spurious"] for s in ss) / gt if gt else None,
            "id_switches": sum(s["id_switches"] for s in ss),
            "facing_off_fraction": mean([s.get("facing_off_fraction") for s in ss]),
            "facing_off_worst": max((s.get("facing_off_fraction") or 0.0 for s in ss), default=None),
            "fps": mean([s.get("fps") for s in ss]),
        }
    return pooled


def write_summary(reports, out_dir: str | os.PathLike, meta: dict | None = None) -> Path:
    """Summarise the reports of several recordings.

    Parameters
    ----------
    reports : dict
        Recording name -> its report: the ``scores_by_method`` dict given to
        :func:`write_report`, a loaded ``report.json``, or the path of one
        (or of its folder).
    out_dir : path
        Folder of ``summary.md``, ``summary.json`` and ``summary.png``
        (the suite uses ``reports/eval``).
    meta : dict, optional
        Should name the model (path and sha256); the git commit is added when missing.

    Returns
    -------
    Path of ``summary.md``
    """
    loaded = {name: _load_report(r) for name, r in reports.items()}
    if not loaded:
        raise DataError(f"{out_dir}: no reports to summarise")
    out = Path(out_dir)
    meta = dict(meta or {})
    meta.setdefault("created", datetime.now(timezone.utc).isoformat(timespec="seconds"))
    meta.setdefault("git_commit", git_commit())
    meta.setdefault("model", "unknown")
    pooled = _pooled(loaded)
    methods = list(pooled)

    rows = ["| recording | " + " | ".join(methods) + " |", "|" + "|".join(["---"] + ["---:"] * len(methods)) + "|"]
    for name, by_method in loaded.items():
        cells = []
        for m in methods:
            s = by_method.get(m)
            cells.append(_NA if s is None else f"{_fmt(s['overall_error_mm'])} / {_pct(s['map_0.1'])} / "
                         f"{_pct(s.get('facing_off_fraction'))}")
        rows.append("| " + " | ".join([name] + cells) + " |")

    fig = _figure(max(6.0, 1.2 * len(loaded) + 2), 4.5)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(loaded))
    width = 0.8 / max(len(methods), 1)
    shown = []
    for k, m in enumerate(methods):
        vals = [(loaded[r].get(m) or {}).get("overall_error_mm") for r in loaded]
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, _nan_for_none(vals), width, label=m)
        shown += vals
    ax.set_xticks(x, list(loaded), rotation=20, ha="right")
    _error_axis(ax, shown, "overall mean 3D error (mm)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    _save_png(fig, out / "summary.png")

    text = "\n".join(
        ["# Evaluation summary", ""] + _meta_lines(meta)
        + ["", "## All recordings (errors: mean over recordings; counts: sums)", "", table1_markdown(pooled), ""]
        + ["## Overall error (mm) / mAP@0.1 / facing more than 90 degrees off, per recording", ""] + rows
        + ["", "![summary](summary.png)", ""]
    )
    atomic_write_json(out / SUMMARY_JSON, {"meta": meta, "pooled": pooled, "recordings": loaded})
    return atomic_write_text(out / SUMMARY_MD, text)
