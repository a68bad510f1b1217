# SPDX-License-Identifier: GPL-3.0-or-later
"""A tiny PNG writer and reader (8-bit RGBA, no filters) in pure Python: plots without matplotlib or bpy."""

from __future__ import annotations

import struct
import zlib

import numpy as np

from .errors import ViewselError

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, payload: bytes) -> bytes:
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload) & 0xFFFFFFFF)


def encode_png(rgba: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 4) uint8 image, row 0 at the top."""
    image = np.ascontiguousarray(rgba, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 4:
        raise ViewselError(f"expected an (H, W, 4) RGBA image, got shape {image.shape}")
    height, width = image.shape[:2]
    # Filter type 0 (none) on every row: a zero byte before each scanline.
    raw = np.zeros((height, width * 4 + 1), dtype=np.uint8)
    raw[:, 1:] = image.reshape(height, width * 4)
    header = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return (
        _SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)) + _chunk(b"IEND", b"")
    )


def write_png(path, rgba: np.ndarray) -> None:
    try:
        with open(path, "wb") as handle:
            handle.write(encode_png(rgba))
    except OSError as error:
        raise ViewselError(f"cannot write PNG ({error.strerror})", path) from None


def decode_png(data: bytes) -> np.ndarray:
    """Read back what ``encode_png`` writes (8-bit RGBA, filter 0); for tests and previews."""
    if not data.startswith(_SIGNATURE):
        raise ViewselError("not a PNG file")
    pos, idat, width = len(_SIGNATURE), b"", 0
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, payload = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", payload)
            if (depth, colour, interlace) != (8, 6, 0):
                raise ViewselError("only 8-bit RGBA, non-interlaced PNGs are read here")
        elif kind == b"IDAT":
            idat += payload
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(height, width * 4 + 1)
    if np.any(raw[:, 0] != 0):
        raise ViewselError("only unfiltered PNG rows are read here")
    return raw[:, 1:].reshape(height, width, 4).copy()
