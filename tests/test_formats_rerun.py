"""``runtime track --rerun`` (read back with rerun's own reader) and ``--video`` (H.264, every camera tiled)."""

from __future__ import annotations

import numpy as np
import pytest

from depthskel.config import load
from depthskel.skeletons import read_skeletons
from runtime.config import RuntimeConfig
from runtime.track import main as track_main
from runtime.video import PANEL_WIDTH, frame_size
from support.fixtures import SKEWED_KINECT
from support.mannequin import (
    Mannequin,
    Scene,
    SilhouetteClassifier,
    ring_rig,
    write_recording,
)

INTR = SKEWED_KINECT
N_FRAMES = 4


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    root = tmp_path_factory.mktemp("rr")
    rig = ring_rig(3, radius=3.2, intrinsics=INTR)
    scenes = [Scene(people=[Mannequin(x=0.1 * i, yaw_deg=40.0)]) for i in range(N_FRAMES)]
    rec = write_recording(root / "rec", rig, scenes, noise=True, random_state=5)
    (rec / "cam2" / "000001.png").unlink()  # cam2 dropped frame 1
    cfg = load(RuntimeConfig, None, {"recording": str(rec), "out": str(root / "out"), "video": True,
                                     "camera_threads": 1})
    result = track_main(cfg, classifier=SilhouetteClassifier(), rerun=str(root / "out" / "run.rrd"))
    return rig, root / "out", result


def _chunks(path):
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    assert reader.recordings() and reader.recordings()[0].application_id == "depthskel"
    return list(reader.stream())


def test_rrd_opens_with_rerun_and_holds_every_stage(tracked):
    rig, out, _ = tracked
    assert not list(out.glob(".*.tmp*"))
    chunks = _chunks(out / "run.rrd")
    paths = {c.entity_path for c in chunks}
    frames = read_skeletons(out / "skeletons.jsonl")
    ids = sorted({p.id for f in frames for p in f.persons})
    assert ids
    expected = {f"/world/cameras/{c}/cloud" for c in rig.names} | {f"/world/cameras/{c}/depth" for c in rig.names}
    expected |= {"/world/fused", f"/world/skeletons/{ids[0]}/joints", f"/world/skeletons/{ids[0]}/bones",
                 "/world/ground_truth/0/joints", f"/virtual/{ids[0]}/labels", f"/virtual/{ids[0]}/depth"}
    assert expected <= paths, sorted(expected - paths)
    # the logged joints of the last frame are the skeletons written to skeletons.jsonl
    last = frames[-1].persons[0]
    logged = None
    for c in chunks:
        if c.entity_path == f"/world/skeletons/{last.id}/joints":
            batch = c.to_record_batch()
            frame_col = batch.column("frame").to_pylist()
            pos_col = next(n for n in batch.schema.names if n.endswith("Points3D:positions"))
            for k, fr in enumerate(frame_col):
                if fr == frames[-1].frame:
                    logged = np.array(batch.column(pos_col)[k].as_py())
    assert logged is not None
    np.testing.assert_allclose(logged, last.joints[np.isfinite(last.joints).all(axis=1)], atol=1e-4)


def test_video_is_h264_with_every_camera(tracked):
    import av

    rig, out, _ = tracked
    with av.open(str(out / "video.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_tag == "avc1"  # what browsers need in an MP4
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(stream)]
    width, height = frame_size(rig)
    assert (stream.width, stream.height) == (width, height)
    assert len(frames) == N_FRAMES
    # three cameras: a 2 x 2 grid of 640x480 tiles, the panel of virtual views on the right
    assert (width, height) == (2 * 640 + PANEL_WIDTH, 2 * 480)
    # every camera's tile has depth in it; the fourth cell is empty
    f = frames[0].astype(int)
    for r, c in [(0, 0), (0, 1), (1, 0)]:
        assert f[r * 480 + 40:(r + 1) * 480 - 40, c * 640:(c + 1) * 640].mean() > 20
    assert f[480 + 40:960 - 40, 640:1280].mean() < 3
