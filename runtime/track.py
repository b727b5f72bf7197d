"""``runtime track``: a recording in, ``skeletons/1`` (and optionally a video) out.

:func:`main` is :func:`check_inputs` (everything that can be wrong with the
recording, the cameras, the frames' headers and the model, before anything
is written) then :func:`run` (the frames, into an :class:`~depthskel.outputs.OutputFolder`
that replaces the command's earlier outputs whole). SIGINT or SIGTERM stop
the run after the current frame with valid, complete files of the frames
done (:class:`~depthskel.errors.Interrupted`, exit status 130 / 143).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from time import perf_counter

from depthskel.config import save
from depthskel.errors import ConfigError
from depthskel.interrupt import StopRequest
from depthskel.outputs import OutputFolder, check_out_folder
from depthskel.progress import bar, summary
from depthskel.rig import Recording, read_rig
from depthskel.skeletons import Frame, SkeletonWriter
from runtime.camera_process import InlineCameraStages
from runtime.classify import PartClassifierLike, load_classifier
from runtime.config import RuntimeConfig
from runtime.reader import FrameReader
from runtime.tracker import Tracker, check_method
from runtime.video import VideoWriter, compose, frame_size

log = logging.getLogger(__name__)

COMMAND = "runtime track"
SKELETONS = "skeletons.jsonl"
CONFIG = "config.toml"
VIDEO = "video.mp4"
BACKGROUND = "background.npz"
OUTPUTS = (SKELETONS, CONFIG, VIDEO, BACKGROUND)
"""Every file ``runtime track`` writes in its output folder (a re-run replaces them all)."""


@dataclass
class TrackInputs:
    """What :func:`check_inputs` found valid, ready for :func:`run`."""

    recording: Recording
    tracker: Tracker
    frames: int
    """Frames to track (the recording's, or ``max_frames``)."""


def check_inputs(config: RuntimeConfig, classifier: PartClassifierLike | None = None) -> TrackInputs:
    """Check everything a run needs, writing nothing.

    The arguments, ``rig.json``, the camera selection, the model, the frame
    listing (gaps) and the PNG header of every frame to be tracked.

    Raises
    ------
    ConfigError, DataError
        Naming the file, key or value and what was expected.
    """
    if not config.recording:
        raise ConfigError("recording: no recording folder given")
    if not config.out:
        raise ConfigError("out: no output folder given")
    check_out_folder(config.out, config.recording)
    check_method(config, read_rig(config.recording), "command line")
    # the frames first (cheap: listings and headers), the model (seconds to load) after
    rec = Recording(config.recording, list(config.cameras) or None, max_gap=config.max_frame_gap,
                    frames=config.max_frames or None)
    if classifier is None:
        classifier = load_classifier(config.model or None, config.classify.threads, config.classify.backend)
    tracker = Tracker(rec.rig, classifier, config)
    n = rec.n_frames if not config.max_frames else min(rec.n_frames, config.max_frames)
    return TrackInputs(recording=rec, tracker=tracker, frames=n)


def uses_camera_process(config: RuntimeConfig, frames: int) -> bool:
    """Whether ``runtime track`` runs the camera stages of ``frames`` frames in a second process."""
    return config.camera_process and config.method != "single-raw" and frames >= config.camera_process_min_frames


def _track_frames(inputs: TrackInputs, writer: SkeletonWriter, video: VideoWriter | None,
                  stop: StopRequest, rerun=None) -> tuple[int, int]:
    """Track frames until the last one or a stop request; returns (frames done, person-frames written)."""
    rec, tracker = inputs.recording, inputs.tracker
    done = written = 0
    depths: dict[int, dict] = {}  # frames in flight: a frame's camera stages run beside the last one's person stages

    def source(frames):
        for i in range(inputs.frames):
            if stop.requested:
                break
            with tracker.times("read"):  # waiting for the reader pool: PNGs are decoded ahead
                _, depths[i] = next(frames)
            yield i, i / rec.rig.fps, depths[i]

    with bar(inputs.frames, "track", unit="frame") as progress, \
            FrameReader(rec, tracker.cameras, inputs.frames, tracker.config.reader_threads) as reader:
        # process_stream starts the worker itself; a short recording does not win the worker's start back
        stages = None if uses_camera_process(tracker.config, inputs.frames) else InlineCameraStages(tracker)
        for i, persons in tracker.process_stream(source(iter(reader)), stages, stop=lambda: stop.requested):
            depth = depths.pop(i)
            if video is not None:
                with tracker.times("video"):
                    video.write(compose(depth, tracker.rig, persons, tracker.last_views, i))
                tracker.times.fold_into_last()
            writer.write(Frame(frame=i, time=i / rec.rig.fps, persons=persons))
            if rerun is not None:
                rerun.log_frame(i, depth, persons)
            written += len(persons)
            done += 1
            progress.update(1)
    return done, written


def run(config: RuntimeConfig, inputs: TrackInputs, stop: StopRequest, rerun: str | None = None) -> dict:
    """Track the checked inputs into ``config.out``; see :func:`main` for what is returned."""
    rec, tracker = inputs.recording, inputs.tracker
    out = OutputFolder(config.out, COMMAND, OUTPUTS)
    video = logger = None
    try:
        if config.video:
            video = VideoWriter(out.path(VIDEO), rec.rig.fps, frame_size(tracker.rig))
        if rerun:
            from runtime.formats.rerun_log import RerunLogger

            logger = RerunLogger(rerun, rec, tracker)
        with SkeletonWriter(out.path(SKELETONS)) as writer:
            start = perf_counter()
            done, written = _track_frames(inputs, writer, video, stop, logger)
            wall_s = perf_counter() - start
            if done == 0:
                raise stop.interrupted("stopped before the first frame; nothing written (earlier outputs kept)")
        if video is not None:
            video.close()
        if logger is not None:
            logger.close()
        background = tracker.save_background(out.path(BACKGROUND))  # `--background` of a later run starts from it
        # an interrupted run's config says how many frames its outputs hold
        save(config if done == inputs.frames else dataclasses.replace(config, max_frames=done), out.path(CONFIG))
        out.commit()
    except BaseException:
        if video is not None:
            video.abort()
        if logger is not None:
            logger.abort()
        out.abort()
        raise
    folder = Path(config.out)
    result = {
        "skeletons": folder / SKELETONS,
        "config": folder / CONFIG,
        "video": folder / VIDEO if video is not None else None,
        "background": folder / BACKGROUND if background is not None else None,
        "frames": done,
        "persons": written,
        "times": tracker.times,
        "frame_counts": rec.frame_counts(done),
        "fps": done / wall_s if wall_s > 0 else float("nan"),
    }
    if done < inputs.frames:
        raise stop.interrupted(
            f"stopped after frame {done - 1}: {folder / SKELETONS} is a complete skeletons/1 file of the {done} of "
            f"{inputs.frames} frames done" + (f", {folder / VIDEO} a complete video of them" if video else "")
            + f"; {CONFIG} says max_frames = {done}", result)
    summary(f"runtime track: {done} frames, {written} person-frames -> {folder / SKELETONS}; "
            f"{rec.frame_report(done)}; {tracker.times.summary()}; end to end {result['fps']:.1f} fps"
            + (" (the camera stages ran in a second process, beside the others: their ms overlap)"
               if uses_camera_process(config, inputs.frames) else ""))
    return result


def main(config: RuntimeConfig, classifier: PartClassifierLike | None = None, rerun: str | None = None) -> dict:
    """Track every person of a recording.

    Everything is checked (recording, cameras, every frame's PNG header,
    model) before anything is written; the outputs are written into a
    staging folder and replace the command's earlier outputs only when the
    run ends, so a failed run leaves the earlier outputs as they were and a
    re-run never leaves a mix of old and new files.

    Parameters
    ----------
    config : RuntimeConfig
    classifier : PartClassifierLike, optional
        Use this instead of loading ``config.model``.
    rerun : path, optional
        Also log every frame to this rerun ``.rrd`` file (:mod:`runtime.formats.rerun_log`).

    Returns
    -------
    dict with ``skeletons``, ``config``, ``video``, ``background`` (paths or None), ``frames``,
    ``persons`` (person-frames written), ``times`` (StageTimes),
    ``fps`` (frames over the wall time of the frames' loop) and
    ``frame_counts`` (camera -> dropped / unreadable frames)

    Raises
    ------
    Interrupted
        SIGINT or SIGTERM: the outputs hold the frames done (its ``result``).
    """
    with StopRequest() as stop:
        inputs = check_inputs(config, classifier)
        return run(config, inputs, stop, rerun)
