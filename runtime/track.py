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
from runtime.reader import FrameReader
from runtime.tracker import Tracker, check_method
from runtime.video import PANEL_WIDTH, VideoWriter, compose

log = logging.getLogger(__name__)

SKELETONS = "skeletons.jsonl"
CONFIG = "config.toml"
VIDEO = "video.mp4"
BACKGROUND = "background.npz"


def main(config: RuntimeConfig, classifier: PartClassifierLike | None = None) -> dict:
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

    Returns
    -------
    dict with ``skeletons``, ``config``, ``video``, ``background`` (paths or None), ``frames``,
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
    ref = tracker.rig.reference_camera
    n = rec.n_frames if not config.max_frames else min(rec.n_frames, config.max_frames)
    video = None
    if config.video:
        video = VideoWriter(out / VIDEO, rec.rig.fps, (ref.intrinsics.width + PANEL_WIDTH, ref.intrinsics.height))
    written = 0
    try:
        with SkeletonWriter(out / SKELETONS) as writer, bar(n, "track", unit="frame") as progress, \
                FrameReader(rec, tracker.cameras, n, config.reader_threads) as reader:
            frames = iter(reader)
            for i in range(n):
                with tracker.times("read"):  # waiting for the reader pool: PNGs are decoded ahead
                    _, depth = next(frames)
                persons = tracker.process(depth, i, i / rec.rig.fps)
                if video is not None:
                    with tracker.times("video"):
                        video.write(compose(depth.get(ref.name), ref, persons, tracker.last_views))
                    tracker.times.fold_into_last()
                writer.write(Frame(frame=i, time=i / rec.rig.fps, persons=persons))
                written += len(persons)
                progress.update(1)
    except BaseException:
        if video is not None:
            video.abort()
        raise
    if video is not None:
        video.close()
    background = tracker.save_background(out / BACKGROUND)  # `--background` of a later run starts from it
    cfg_path = save(config, out / CONFIG)
    summary(f"runtime track: {n} frames, {written} person-frames -> {out / SKELETONS}; {tracker.times.summary()}")
    return {
        "skeletons": out / SKELETONS,
        "config": Path(cfg_path),
        "video": out / VIDEO if video is not None else None,
        "background": background,
        "frames": n,
        "persons": written,
        "times": tracker.times,
    }
