"""``runtime track``: a recording in, ``skeletons/1`` (and optionally a video) out."""

from __future__ import annotations

import logging
from pathlib import Path

from depthskel.config import save
from depthskel.errors import ConfigError
from depthskel.io import check_writable_dir
from depthskel.progress import bar, summary
from depthskel.rig import Recording
from depthskel.skeletons import Frame, SkeletonWriter
from runtime.classify import PartClassifierLike, load_classifier
from runtime.config import RuntimeConfig
from runtime.tracker import Tracker, check_method
from runtime.video import VideoWriter, compose, frame_size

log = logging.getLogger(__name__)

SKELETONS = "skeletons.jsonl"
CONFIG = "config.toml"
VIDEO = "video.mp4"


def main(config: RuntimeConfig, classifier: PartClassifierLike | None = None, rerun: str | None = None) -> dict:
    """Track every person of a recording.

    Everything is checked (recording, cameras, first frames, model) before
    anything is written; the skeletons and video are written under temporary
    names and renamed when complete, and ``config.toml`` is saved beside
    them at the end, so a failed run never replaces a previous output.

    Parameters
    ----------
    config : RuntimeConfig
    classifier : PartClassifierLike, optional
        Use this instead of loading ``config.model``.
    rerun : path, optional
        Also log every frame to this rerun ``.rrd`` file (:mod:`runtime.formats.rerun_log`).

    Returns
    -------
    dict with ``skeletons``, ``config``, ``video`` (paths or None), ``frames``,
    ``persons`` (person-frames written) and ``times`` (StageTimes)
    """
    if not config.recording:
        raise ConfigError("recording: no recording folder given")
    if not config.out:
        raise ConfigError("out: no output folder given")
    rec = Recording(config.recording)
    check_method(config, rec.rig, "command line")
    names = list(config.cameras) or rec.rig.names
    for name in names:  # a folder of wrong-sized or 8-bit frames fails here, before any output
        for i in range(min(rec.n_frames, 1)):
            rec.depth(name, i)
    if classifier is None:
        classifier = load_classifier(config.model or None, config.classify.threads)
    out = check_writable_dir(config.out)
    tracker = Tracker(rec.rig, classifier, config)
    n = rec.n_frames if not config.max_frames else min(rec.n_frames, config.max_frames)
    video = None
    if config.video:
        video = VideoWriter(out / VIDEO, rec.rig.fps, frame_size(tracker.rig))
    if rerun:
        from runtime.formats.rerun_log import RerunLogger

        rerun = RerunLogger(rerun, rec, tracker)
    written = 0
    try:
        with SkeletonWriter(out / SKELETONS) as writer, bar(n, "track", unit="frame") as progress:
            for i in range(n):
                with tracker.times("read"):
                    depth = rec.frame(i, tracker.cameras)
                persons = tracker.process(depth, i, i / rec.rig.fps)
                if video is not None:
                    with tracker.times("video"):
                        video.write(compose(depth, tracker.rig, persons, tracker.last_views, i))
                    tracker.times.fold_into_last()
                writer.write(Frame(frame=i, time=i / rec.rig.fps, persons=persons))
                if rerun:
                    rerun.log_frame(i, depth, persons)
                written += len(persons)
                progress.update(1)
    except BaseException:
        if video is not None:
            video.abort()
        if rerun:
            rerun.abort()
        raise
    if video is not None:
        video.close()
    if rerun:
        rerun.close()
    cfg_path = save(config, out / CONFIG)
    summary(f"runtime track: {n} frames, {written} person-frames -> {out / SKELETONS}; {tracker.times.summary()}")
    return {
        "skeletons": out / SKELETONS,
        "config": Path(cfg_path),
        "video": out / VIDEO if video is not None else None,
        "frames": n,
        "persons": written,
        "times": tracker.times,
    }
