"""The reader pool (runtime/reader.py): frames decoded ahead, in order, exactly as Recording.frame gives them."""

from __future__ import annotations

import numpy as np
import pytest

from depthskel.errors import ConfigError
from depthskel.rig import Recording, write_frame, write_rig
from runtime.reader import FrameReader
from support.mannequin import ring_rig


@pytest.fixture
def recording(tmp_path):
    """Two Kinect v1 cameras (640x480), 7 frames of depth 1-4 m; cam1 dropped frame 3."""
    rig = ring_rig(2, radius=3.0)
    write_rig(tmp_path, rig)
    rng = np.random.default_rng(0)
    for i in range(7):
        for cam in rig.cameras:
            if cam.name == "cam1" and i == 3:
                continue
            depth = rng.uniform(1.0, 4.0, (480, 640)).astype(np.float32)
            depth[:10] = 0.0  # no measurement
            write_frame(tmp_path, cam, i, depth)
    return Recording(tmp_path)


@pytest.mark.parametrize("workers", [0, 1, 2])
@pytest.mark.parametrize("ahead", [1, 3, 10])
def test_frames_come_in_order_and_equal_the_recording(recording, workers, ahead):
    with FrameReader(recording, workers=workers, ahead=ahead) as reader:
        got = list(reader)
    assert [i for i, _ in got] == list(range(7))
    for i, frame in got:
        expected = recording.frame(i)
        assert sorted(frame) == sorted(expected)
        for cam in expected:
            assert np.array_equal(frame[cam], expected[cam])
    assert sorted(got[3][1]) == ["cam0"]  # the dropped frame is absent, as Recording.frame has it


def test_a_subset_of_cameras_and_frames(recording):
    with FrameReader(recording, ["cam1"], frames=4) as reader:
        got = list(reader)
    assert [i for i, _ in got] == [0, 1, 2, 3]
    assert [sorted(f) for _, f in got] == [["cam1"], ["cam1"], ["cam1"], []]


def test_stopping_early_stops_the_pool(recording):
    reader = FrameReader(recording, workers=2, ahead=4)
    it = iter(reader)
    i, first = next(it)
    assert i == 0 and set(first) == {"cam0", "cam1"}
    reader.close()
    assert reader._pool is None
    reader.close()  # twice is harmless


def test_bad_settings_are_refused(recording):
    with pytest.raises(ConfigError, match="workers"):
        FrameReader(recording, workers=-1)
    with pytest.raises(ConfigError, match="ahead"):
        FrameReader(recording, ahead=0)
