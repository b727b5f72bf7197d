"""The fast decoder of the spec's depth PNGs (depthskel.png) against OpenCV's (libpng) on files written here
with every PNG row filter, and its errors."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from depthskel.errors import DataError
from depthskel.io import read_depth_png
from depthskel.png import SIGNATURE, decode_gray16


def chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def filtered(image: np.ndarray, kinds: list[int]) -> bytes:
    """The scanlines of a (h, w) uint16 image, row r filtered with kinds[r % len(kinds)] (PNG spec 9.2)."""
    raw = image.astype(">u2").view(np.uint8).reshape(image.shape[0], -1).astype(np.int32)
    out = []
    for r, line in enumerate(raw):
        kind = kinds[r % len(kinds)]
        left = np.r_[0, 0, line[:-2]]
        up = raw[r - 1] if r else np.zeros_like(line)
        upleft = np.r_[0, 0, up[:-2]]
        if kind == 0:
            pred = np.zeros_like(line)
        elif kind == 1:
            pred = left
        elif kind == 2:
            pred = up
        elif kind == 3:
            pred = (left + up) // 2
        else:
            p = left + up - upleft
            pa, pb, pc = np.abs(p - left), np.abs(p - up), np.abs(p - upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, up, upleft))
        out.append(bytes([kind]) + ((line - pred) % 256).astype(np.uint8).tobytes())
    return b"".join(out)


def png_bytes(image: np.ndarray, kinds=(0, 1, 2, 3, 4), header=None, pieces: int = 3) -> bytes:
    h, w = image.shape
    data = zlib.compress(filtered(image, list(kinds)), 6)
    cut = np.linspace(0, len(data), pieces + 1).astype(int)
    idat = b"".join(chunk(b"IDAT", data[a:b]) for a, b in zip(cut[:-1], cut[1:], strict=True))
    ihdr = struct.pack(">IIBBBBB", w, h, *(header or (16, 0, 0, 0, 0)))
    return SIGNATURE + chunk(b"IHDR", ihdr) + idat + chunk(b"IEND", b"")


def depth_frame(seed: int = 0, shape=(48, 64)) -> np.ndarray:
    # millimetres as a Kinect v1 gives them: a slanted floor 1-4.5 m, a person-sized box nearer, holes of 0
    rng = np.random.default_rng(seed)
    rows = np.linspace(4500, 1000, shape[0])[:, None] + np.zeros(shape)
    rows[10:40, 20:36] = 2200 + 5 * rng.standard_normal((30, 16))
    rows[rng.random(shape) < 0.05] = 0
    return rows.astype(np.uint16)


@pytest.mark.parametrize("kinds", [(0,), (1,), (2,), (3,), (4,), (0, 1, 2, 3, 4), (4, 3, 1)])
def test_every_row_filter_decodes_as_libpng_decodes_it(kinds):
    image = depth_frame(len(kinds))
    data = png_bytes(image, kinds)
    ours = decode_gray16(data, "frame.png")
    assert ours.dtype == np.uint16 and ours.shape == image.shape
    assert np.array_equal(ours, image)
    assert np.array_equal(ours, cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED))


def test_opencv_written_frames_decode_the_same():
    image = depth_frame(3, (120, 160))
    ok, encoded = cv2.imencode(".png", image)
    assert ok
    assert np.array_equal(decode_gray16(encoded.tobytes()), image)


def test_other_pngs_are_left_to_opencv(tmp_path):
    image = depth_frame()
    assert decode_gray16(png_bytes(image, header=(16, 0, 0, 0, 1))) is None  # interlaced
    ok, eight_bit = cv2.imencode(".png", (image // 256).astype(np.uint8))
    assert decode_gray16(eight_bit.tobytes()) is None
    assert decode_gray16(b"not a png at all") is None
    path = tmp_path / "eight.png"
    path.write_bytes(eight_bit.tobytes())
    with pytest.raises(DataError, match="eight.png: expected a 16-bit single-channel depth PNG"):
        read_depth_png(path)


def test_damaged_files_name_the_file_and_what_is_wrong(tmp_path):
    image = depth_frame()
    good = png_bytes(image)
    bad_crc = bytearray(good)
    bad_crc[60] ^= 0xFF  # inside the first IDAT chunk
    path = tmp_path / "000007.png"
    path.write_bytes(bytes(bad_crc))
    with pytest.raises(DataError, match=r"000007.png: not a readable PNG image \(chunk b'IDAT' fails its CRC check\)"):
        read_depth_png(path)
    with pytest.raises(DataError, match="f.png: not a readable PNG image \\(truncated"):
        decode_gray16(good[: len(good) // 2], "f.png")
    rows = bytearray(filtered(image, [1]))
    rows[5 * (image.shape[1] * 2 + 1)] = 7  # row 5: no such filter
    data = SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", 64, 48, 16, 0, 0, 0, 0)) + chunk(
        b"IDAT", zlib.compress(bytes(rows))) + chunk(b"IEND", b"")
    with pytest.raises(DataError, match="f.png: not a readable PNG image \\(row 5 has filter type 7, expected 0-4\\)"):
        decode_gray16(data, "f.png")
    short = SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", 64, 49, 16, 0, 0, 0, 0)) + chunk(
        b"IDAT", zlib.compress(filtered(image, [0]))) + chunk(b"IEND", b"")
    with pytest.raises(DataError, match="inflates to 6192 bytes, expected 6321 for 64x49 16-bit grey"):
        decode_gray16(short, "f.png")


def test_read_depth_png_checks_the_size_on_the_fast_path(tmp_path):
    path = tmp_path / "d.png"
    path.write_bytes(png_bytes(depth_frame()))
    assert read_depth_png(path, (48, 64)).shape == (48, 64)
    with pytest.raises(DataError, match="expected a 640x480 image"):
        read_depth_png(path, (480, 640))


def test_warm_up_decodes_its_own_frame():
    from depthskel import png

    image = png.warm_up()  # its hand-made frame is a valid 16-bit grey PNG of every filter type
    assert image.shape == (5, 2) and image.dtype == np.uint16 and not image.any()
