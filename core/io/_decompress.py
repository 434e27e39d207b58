"""Inflate gzip/zlib/bzip2 voxel data straight into the one array that becomes the volume."""

from __future__ import annotations

import bz2
import zlib
from typing import BinaryIO

import numpy as np

from ..errors import VolumeFormatError

_CHUNK = 1 << 20


def inflate_into(path: object, fh: BinaryIO, need: int, method: str) -> np.ndarray:
    """Read exactly ``need`` decompressed bytes from ``fh`` ("zlib": zlib or gzip, several
    gzip members allowed; "bzip2"). Fewer bytes or a corrupt stream: VolumeFormatError."""
    out = bytearray(need)
    try:
        if method == "bzip2":
            filled = _fill(bz2.BZ2File(fh), memoryview(out))
        else:
            filled = _inflate(fh, memoryview(out))
    except (OSError, EOFError, zlib.error, ValueError) as exc:
        raise VolumeFormatError(path, f"corrupt {method} data: {exc}") from None
    if filled < need:
        raise VolumeFormatError(
            path, f"truncated: the {method} data inflates to {filled} bytes, {need} expected")
    return np.frombuffer(out, dtype=np.uint8)


def _fill(reader: BinaryIO, view: memoryview) -> int:
    filled = 0
    while filled < len(view):
        n = reader.readinto(view[filled:])
        if not n:
            break
        filled += n
    return filled


def _inflate(fh: BinaryIO, view: memoryview) -> int:
    need = len(view)
    filled = 0
    engine = zlib.decompressobj(47)  # 32 + 15: accept a zlib or a gzip header
    pending = b""
    while filled < need:
        if engine.unconsumed_tail:
            data = engine.unconsumed_tail
        elif pending:
            data, pending = pending, b""
        else:
            data = fh.read(_CHUNK)
            if not data:
                break
        piece = engine.decompress(data, need - filled)
        view[filled:filled + len(piece)] = piece
        filled += len(piece)
        if engine.eof:  # a gzip file may hold several members: go on with the next
            pending = engine.unused_data
            engine = zlib.decompressobj(47)
    return filled
