"""Fast decoding of the spec's depth PNGs (16-bit, one grey channel, not interlaced).

Decoding a 640 x 480 depth frame with OpenCV took 4.5-9 ms, most of it in
zlib's inflate (a depth image's noise compresses into many short matches);
Intel's ISA-L inflate (the ``isal`` package) does the same stream about five
times faster. :func:`decode_gray16` parses the PNG chunks (every CRC
checked), inflates the image data with ISA-L and undoes the five PNG row
filters (PNG specification, section 9) in a compiled loop. A PNG of any
other kind (another bit depth or colour type, interlaced), or with
``isal`` or numba missing, is left to OpenCV: :func:`decode_gray16`
returns None and :func:`depthskel.io.read_depth_png` reads it as before.
"""

from __future__ import annotations

import functools
import struct
import zlib

import numpy as np

from depthskel.errors import DataError

SIGNATURE = b"\x89PNG\r\n\x1a\n"
"""The eight bytes every PNG file starts with."""

GRAY16 = (16, 0, 0, 0, 0)
"""IHDR's bit depth, colour type (0: grey), compression, filter method and interlace (0: none) of the frames
this decoder takes."""

BYTES_PER_PIXEL = 2
"""One 16-bit grey sample: the distance to the byte a Sub, Average or Paeth filter refers to."""


@functools.cache
def _inflate():
    """ISA-L's zlib-compatible decompress, or None when the package is missing."""
    try:
        from isal import isal_zlib
    except ImportError:
        return None
    return isal_zlib.decompress


@functools.cache
def _unfilter_kernel():
    """:func:`depthskel._png_kernel.unfilter`, or None when numba is missing."""
    try:
        from depthskel import _png_kernel
    except ImportError:  # numba missing
        return None
    return _png_kernel.unfilter


def _chunks(data: bytes, name: str) -> tuple[tuple | None, list]:
    """IHDR's fields and the IDAT chunks' bytes of a PNG, every CRC checked; (None, []) for a PNG that is not
    16-bit grey without interlacing."""
    view = memoryview(data)
    pos, header, parts = len(SIGNATURE), None, []
    while True:
        if pos + 12 > len(data):
            raise DataError(f"{name}: not a readable PNG image (truncated: no IEND chunk)")
        length, kind = struct.unpack_from(">I4s", data, pos)
        end = pos + 8 + length
        if end + 4 > len(data):
            raise DataError(f"{name}: not a readable PNG image (truncated: chunk {kind!r} runs past the end of the "
                            "file)")
        (crc,) = struct.unpack_from(">I", data, end)
        if zlib.crc32(view[pos + 4:end]) != crc:
            raise DataError(f"{name}: not a readable PNG image (chunk {kind!r} fails its CRC check)")
        if kind == b"IHDR":
            if length != 13:
                raise DataError(f"{name}: not a readable PNG image (IHDR chunk of {length} bytes, expected 13)")
            header = struct.unpack_from(">IIBBBBB", data, pos + 8)
            if header[2:] != GRAY16:
                return None, []
        elif kind == b"IDAT":
            parts.append(view[pos + 8:end])
        elif kind == b"IEND":
            break
        pos = end + 4
    if header is None or not parts:
        raise DataError(f"{name}: not a readable PNG image (no {'IHDR' if header is None else 'IDAT'} chunk)")
    return header, parts


def decode_gray16(data: bytes, name: str = "PNG") -> np.ndarray | None:
    """The (h, w) uint16 image of a 16-bit single-channel, non-interlaced PNG; None for any other PNG.

    Parameters
    ----------
    data : bytes, the whole file
    name : str, how errors name the file

    Returns
    -------
    (h, w) uint16, or None (not such a PNG, or isal / numba not installed)

    Raises
    ------
    DataError
        "not a readable PNG image (...)", the wording :class:`depthskel.rig.Recording` counts as an unreadable
        frame: a PNG of this kind that is truncated, has a bad CRC or image data that does not inflate to its size.
    """
    inflate, unfilter = _inflate(), _unfilter_kernel()
    if inflate is None or unfilter is None or not data.startswith(SIGNATURE):
        return None
    header, parts = _chunks(data, name)
    if header is None:
        return None
    width, height = header[0], header[1]
    row = width * BYTES_PER_PIXEL + 1  # each scanline starts with its filter type
    try:
        raw = inflate(b"".join(parts))
    except Exception as exc:  # isal raises its own error class for a bad stream
        raise DataError(f"{name}: not a readable PNG image (its image data does not inflate: {exc})") from None
    if len(raw) != row * height:
        raise DataError(f"{name}: not a readable PNG image (its image data inflates to {len(raw)} bytes, expected "
                        f"{row * height} for {width}x{height} 16-bit grey)")
    rows = np.frombuffer(raw, np.uint8).reshape(height, row)
    out = np.empty((height, width * BYTES_PER_PIXEL), np.uint8)
    bad = unfilter(rows, BYTES_PER_PIXEL, out)
    if bad >= 0:
        raise DataError(f"{name}: not a readable PNG image (row {bad} has filter type {rows[bad, 0]}, expected 0-4)")
    # PNG samples are big-endian
    return out.view(">u2").astype(np.uint16)


def warm_up() -> np.ndarray | None:
    """Decode a tiny frame once: the first decode in a process loads the compiled row filters (numba, a few
    hundred ms with its own start), which a live source should not pay on its first frame. Returns the (5, 2)
    zero image (None without isal or numba)."""
    rows = b"".join(bytes([kind]) + bytes(4) for kind in range(5))  # 2 x 5 pixels, every filter type
    body = struct.pack(">IIBBBBB", 2, 5, *GRAY16)
    chunks = b""
    for kind, data in ((b"IHDR", body), (b"IDAT", zlib.compress(rows)), (b"IEND", b"")):
        chunks += struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    return decode_gray16(SIGNATURE + chunks, "warm-up frame")
