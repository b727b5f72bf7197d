"""Scoring of skeleton outputs against ground truth (the scorer of ``runtime eval``).

Figures (all in millimetres unless said otherwise):

- per-joint mean 3D error (equation 11 of Carraro et al. 2018): for joint j,
  the mean over the frames where a predicted person is matched to a ground
  truth person of ``|| p_j - g_j ||``;
- the overall error (equation 12): the mean of the 15 per-joint errors;
- ``map_0.1``: the fraction of estimated joints of matched persons that lie
  within 0.1 m of the truth (``map_0.1_all`` counts missing joints as misses);
- missed ground-truth persons, spurious predicted persons and identity
  switches, from a per-frame assignment (Hungarian method) on the floor-plane
  distance between torsos, with a gate;
- everything again per bin of the person's yaw relative to the reference
  camera, computed from the ground-truth skeleton (so any recording with
  ``gt.jsonl`` can be binned).

A matched person's ``null`` joints are *missing joints*: they are counted
(``missing_joint_fraction``) and left out of the mean errors, which are means
over the joints that were estimated. A ground-truth person with no match is
missed; all of its joints are left out of the errors too.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel import tolerances
from depthskel.config import option
from depthskel.errors import ConfigError, DataError, bad_value, check_shape
from depthskel.joints import JOINT_IDS, JOINT_NAMES, MIN_LINE_M, N_JOINTS, TABLE1_GROUPS, facing_direction
from depthskel.rig import Rig, read_rig
from depthskel.skeletons import Frame, Person, read_skeletons
from depthskel.tolerances import YAW_BIN_EDGES_DEG
from runtime.assignment import gated_assignment

MATCH_GATE_M = 0.5
"""metres: largest floor-plane torso distance at which a prediction can match a ground-truth person."""

RAW_MATCH_GATE_M = 10.0
"""metres: the same for single-raw, whose skeleton comes from the whole image (room size: always matched)."""

WITHIN_M = 0.1
"""metres: a joint closer than this to the truth counts as correct for ``map_0.1``."""



TRUE_RIG_FILE = "rig_true.json"
"""Side file of ``synth record`` with the un-perturbed camera poses (used for yaw when present)."""

_TORSO = JOINT_IDS["torso"]


@dataclass
class ScoreConfig:
    """Settings of the scorer."""

    gate_m: float = option(MATCH_GATE_M, "largest floor-plane torso distance of a match, metres", lo=0.01, hi=5.0)
    raw_gate_m: float = option(
        RAW_MATCH_GATE_M,
        "gate of the single-raw method, metres: its one skeleton per frame is built from every pixel of the image "
        "(floor and walls too) and often lands off the person, so it is matched this far to score how far off it is",
        lo=0.01, hi=20.0,
    )
    within_m: float = option(WITHIN_M, "distance under which a joint counts as correct (mAP), metres", lo=0.001, hi=1.0)
    yaw_bin_edges_deg: list[float] = option(
        list(YAW_BIN_EDGES_DEG), "edges of the |relative yaw| bins, degrees, increasing from 0 to 180", lo=0.0, hi=180.0
    )

    def validate(self, where: str = "<config>"):
        e = list(self.yaw_bin_edges_deg)
        if len(e) < 2 or e[0] != 0.0 or e[-1] != 180.0 or any(b <= a for a, b in zip(e, e[1:], strict=False)):
            raise ConfigError(bad_value(where, "yaw_bin_edges_deg", e, "increasing numbers from 0 to 180"))


def yaw_bin_labels(edges) -> list[str]:
    """Names of the yaw bins, e.g. ``"0-30"``."""
    return [f"{a:g}-{b:g}" for a, b in zip(edges, edges[1:], strict=False)]


def person_floor_position(joints: np.ndarray) -> np.ndarray:
    """Floor-plane position of a skeleton: its torso, else its neck, else the mean of its joints.

    Used to match people (scoring, skeleton-level fusion) and to measure
    their yaw to a camera.

    Parameters
    ----------
    joints : (15, 3) float64, metres, world frame; NaN rows are missing joints

    Returns
    -------
    (2,) float64, metres, world x and y; NaN if no joint is finite
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    for j in (_TORSO, JOINT_IDS["neck"]):
        if np.all(np.isfinite(joints[j])):
            return joints[j, :2].astype(np.float64)
    ok = np.isfinite(joints).all(axis=1)
    if not ok.any():
        return np.full(2, np.nan)
    return joints[ok, :2].mean(axis=0)


FACING_OFF_DEG = 90.0
"""degrees: a matched person whose front is farther than this from the truth's faces the wrong way
(``facing_off_fraction``)."""


def relative_yaw_deg(joints: np.ndarray, camera_position: np.ndarray) -> float:
    """Yaw of a person relative to a camera, degrees in (-180, 180]; 0 = facing it.

    Signed angle about world z from the body's front direction to the direction
    from the person to the camera (positive when the camera is to the person's
    left of their front), as in ``yaw_deg`` of the training datasets.

    Parameters
    ----------
    joints : (15, 3) float64, metres, world frame
    camera_position : (3,) float64, metres, world frame

    Returns
    -------
    float, degrees; NaN when the front direction or position is unknown
    """
    check_shape("camera_position", camera_position, (3,))
    front = facing_direction(joints)
    to_cam = np.asarray(camera_position, dtype=np.float64)[:2] - person_floor_position(joints)
    if not (np.all(np.isfinite(front)) and np.all(np.isfinite(to_cam))) or np.linalg.norm(to_cam) < MIN_LINE_M:
        return float("nan")
    cross = front[0] * to_cam[1] - front[1] * to_cam[0]
    yaw = float(np.degrees(np.arctan2(cross, float(front @ to_cam))))
    return 180.0 if yaw == -180.0 else yaw


def match_persons(pred: list[Person], gt: list[Person], gate_m: float) -> list[tuple[int, int]]:
    """One frame's optimal assignment of predicted to ground-truth persons.

    Cost is the floor-plane distance between the persons' positions
    (:func:`person_floor_position`); pairs farther apart than ``gate_m`` never
    match. Predicted persons with no finite joint match nothing.

    Returns
    -------
    list of (pred index, gt index)
    """
    if not pred or not gt:
        return []
    p = np.array([person_floor_position(x.joints) for x in pred])
    g = np.array([person_floor_position(x.joints) for x in gt])
    return gated_assignment(np.linalg.norm(p[:, None, :] - g[None, :, :], axis=2), gate_m)


class _Tally:
    """Joint errors and counts of one population of matched persons (all, or one yaw bin)."""

    def __init__(self):
        self.sum_m = np.zeros(N_JOINTS)
        self.estimated = np.zeros(N_JOINTS, dtype=np.int64)
        self.missing = np.zeros(N_JOINTS, dtype=np.int64)
        self.within = np.zeros(N_JOINTS, dtype=np.int64)
        self.matched = 0
        self.missed = 0
        self.facing_known = 0
        self.facing_off = 0

    def add_facing(self, pred_joints: np.ndarray, gt_joints: np.ndarray) -> None:
        """Count one matched person's front: known on both sides, and more than :data:`FACING_OFF_DEG` off."""
        a, b = facing_direction(pred_joints), facing_direction(gt_joints)
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
            self.facing_known += 1
            self.facing_off += bool(a @ b < np.cos(np.radians(FACING_OFF_DEG)))

    def add(self, err_m: np.ndarray, gt_ok: np.ndarray, within_m: float):
        est = gt_ok & np.isfinite(err_m)
        self.sum_m[est] += err_m[est]
        self.estimated += est
        self.missing += gt_ok & ~np.isfinite(err_m)
        self.within += est & (np.nan_to_num(err_m, nan=np.inf) <= within_m)
        self.matched += 1

    def figures(self) -> dict:
        with np.errstate(invalid="ignore", divide="ignore"):
            per_joint_mm = np.where(self.estimated > 0, self.sum_m / self.estimated, np.nan) * tolerances.MM_PER_M
        groups = {}
        for name, idx in TABLE1_GROUPS.items():
            idx = list(idx)
            n = int(self.estimated[idx].sum())
            groups[name] = _num(self.sum_m[idx].sum() / n * tolerances.MM_PER_M) if n else None
        known = np.isfinite(per_joint_mm)
        n_est = int(self.estimated.sum())
        n_gt = n_est + int(self.missing.sum())
        n_persons = self.matched + self.missed
        return {
            "joint_error_mm": {n: _num(v) for n, v in zip(JOINT_NAMES, per_joint_mm, strict=True)},
            "group_error_mm": groups,
            # Equation 12: the mean over joints of the per-joint mean errors.
            "overall_error_mm": _num(per_joint_mm[known].mean()) if known.any() else None,
            "map_0.1": _num(self.within.sum() / n_est) if n_est else None,
            "map_0.1_all": _num(self.within.sum() / n_gt) if n_gt else None,
            "estimated_joints": n_est,
            "missing_joints": int(self.missing.sum()),
            "missing_joint_fraction": _num(self.missing.sum() / n_gt) if n_gt else None,
            "gt_persons": n_persons,
            "matched": self.matched,
            "missed": self.missed,
            "missed_fraction": _num(self.missed / n_persons) if n_persons else None,
            # the front (shoulder line, else hip line) more than FACING_OFF_DEG from the truth's: facing backwards
            "facing_off_fraction": _num(self.facing_off / self.facing_known) if self.facing_known else None,
        }


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def score(
    pred_frames: list[Frame],
    gt_frames: list[Frame],
    rig: Rig | None,
    fps: float | None = None,
    config: ScoreConfig | None = None,
) -> dict:
    """Score predicted skeletons against ground truth.

    Parameters
    ----------
    pred_frames : list of Frame
        The method's output (``skeletons/1``). A ground-truth frame with no
        predicted frame of the same index counts as a frame with no person.
    gt_frames : list of Frame
        Ground truth: every person in the scene, every frame.
    rig : Rig or None
        Gives the reference camera's position for the yaw bins (None: no bins).
    fps : float, optional
        The method's processing rate, frames per second (measured by the caller).
    config : ScoreConfig, optional

    Returns
    -------
    dict
        JSON-ready figures: see the module docstring. Keys ``joint_error_mm``,
        ``group_error_mm``, ``overall_error_mm``, ``map_0.1``, ``map_0.1_all``,
        ``missing_joint_fraction``, ``missed``, ``spurious``, ``id_switches``,
        ``fps``, ``by_yaw`` (bin name -> the same joint figures), ``per_frame``
        (frame, time, error_mm, matched, missed, spurious) and ``settings``.
    """
    cfg = config or ScoreConfig()
    edges = np.asarray(cfg.yaw_bin_edges_deg, dtype=np.float64)
    bins = yaw_bin_labels(cfg.yaw_bin_edges_deg)
    cam_pos = None if rig is None else np.asarray(rig.reference_camera.world_from_camera[:3, 3], dtype=np.float64)

    pred_by_frame = {f.frame: f for f in pred_frames}
    gt_indices = {f.frame for f in gt_frames}
    total = _Tally()
    by_yaw = {b: _Tally() for b in bins}
    spurious = 0
    n_pred = 0
    id_switches = 0
    last_pred_id: dict[int, int] = {}
    per_frame = []

    for gtf in gt_frames:
        predf = pred_by_frame.get(gtf.frame)
        preds = predf.persons if predf is not None else []
        n_pred += len(preds)
        pairs = match_persons(preds, gtf.persons, cfg.gate_m)
        matched_gt = {g: p for p, g in pairs}
        spurious_here = len(preds) - len(pairs)
        spurious += spurious_here
        frame_sum, frame_n = 0.0, 0
        for gi, g in enumerate(gtf.persons):
            yaw_bin = None
            if cam_pos is not None:
                yaw = abs(relative_yaw_deg(g.joints, cam_pos))
                if np.isfinite(yaw):
                    k = int(np.clip(np.searchsorted(edges, yaw, side="right") - 1, 0, len(bins) - 1))
                    yaw_bin = bins[k]
            tallies = [total] + ([by_yaw[yaw_bin]] if yaw_bin is not None else [])
            if gi not in matched_gt:
                for t in tallies:
                    t.missed += 1
                continue
            p = preds[matched_gt[gi]]
            if g.id in last_pred_id and last_pred_id[g.id] != p.id:
                id_switches += 1
            last_pred_id[g.id] = p.id
            gt_ok = np.isfinite(g.joints).all(axis=1)
            err = np.linalg.norm(p.joints - g.joints, axis=1)  # NaN where either side is null
            for t in tallies:
                t.add(err, gt_ok, cfg.within_m)
                t.add_facing(p.joints, g.joints)
            ok = gt_ok & np.isfinite(err)
            frame_sum += float(err[ok].sum())
            frame_n += int(ok.sum())
        per_frame.append(
            {
                "frame": gtf.frame,
                "time": gtf.time,
                "error_mm": _num(frame_sum / frame_n * tolerances.MM_PER_M) if frame_n else None,
                "matched": len(pairs),
                "missed": len(gtf.persons) - len(pairs),
                "spurious": spurious_here,
            }
        )

    out = total.figures()
    n_gt = out["gt_persons"]
    out.update(
        {
            "frames": len(gt_frames),
            "pred_persons": n_pred,
            "spurious": spurious,
            "spurious_fraction": _num(spurious / n_gt) if n_gt else None,
            "id_switches": id_switches,
            "pred_frames_without_gt": sum(1 for f in pred_frames if f.frame not in gt_indices),
            "fps": _num(fps) if fps is not None else None,
            "by_yaw": {b: t.figures() for b, t in by_yaw.items()} if cam_pos is not None else {},
            "per_frame": per_frame,
            "settings": {
                "gate_m": cfg.gate_m,
                "within_m": cfg.within_m,
                "yaw_bin_edges_deg": list(cfg.yaw_bin_edges_deg),
                "yaw_reference": None if rig is None else rig.reference,
                "match": "Hungarian assignment on the floor-plane torso distance, gated",
                "missing_joints": "null joints of matched persons are counted and excluded from the errors",
            },
        }
    )
    return out


def yaw_rig(folder: str | os.PathLike, rig: Rig | None = None) -> Rig:
    """The rig whose reference camera defines the yaw bins of a recording.

    The un-perturbed rig (``rig_true.json``, written when the calibration was
    made noisy) when there is one, else ``rig`` (the recording's own, already
    read) or ``rig.json``.
    """
    true_rig = Path(folder) / TRUE_RIG_FILE
    if true_rig.is_file():
        return read_rig(true_rig)
    return rig if rig is not None else read_rig(Path(folder) / "rig.json")


def score_files(
    pred_path: str | os.PathLike,
    recording_dir: str | os.PathLike,
    fps: float | None = None,
    config: ScoreConfig | None = None,
) -> dict:
    """Score a ``skeletons/1`` file against a recording's ``gt.jsonl``.

    The reference camera's position comes from ``rig_true.json`` when the
    recording has one (``synth record`` writes it beside the possibly perturbed
    ``rig.json``), else from ``rig.json``.

    Parameters
    ----------
    pred_path : path of the predicted ``skeletons/1`` file
    recording_dir : path of a ``depth-rig/1`` recording with ``gt.jsonl``
    fps : float, optional
    config : ScoreConfig, optional

    Returns
    -------
    dict, as :func:`score`, plus ``pred_path`` and ``recording``
    """
    recording_dir = Path(recording_dir)
    gt_path = recording_dir / "gt.jsonl"
    if not gt_path.is_file():
        raise DataError(f"{recording_dir}: recording has no gt.jsonl; cannot score without ground truth")
    result = score(read_skeletons(pred_path), read_skeletons(gt_path), yaw_rig(recording_dir), fps=fps, config=config)
    result["pred_path"] = str(pred_path)
    result["recording"] = str(recording_dir)
    return result
