"""The one path from a header's description to voxels, shared by raw, NRRD, MetaImage and .dat.

A header says where its voxels are (a :class:`VoxelLayout`); :func:`read_voxels` checks the
claim against the memory budget before allocating anything, then memory-maps uncompressed
data, inflates gzip/zlib/bzip2 in a stream straight into the one array of the claimed size
(stopping there, failing as soon as the stream ends short), or parses ascii numbers chunk by
chunk. :func:`data_file` keeps the data file a header names beside that header.
"""

from __future__ import annotations

import bz2
import os
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim
from ._common import describe, one_line, regular_file

ENCODINGS = ("raw", "gzip", "bzip2", "ascii")  # "gzip" reads zlib streams as well
_CHUNK = 1 << 20  # bytes read, inflated or parsed per step: the only memory beside the volume
_ASCII_TOKEN = 64  # longest number an ascii encoding may hold, for the size checks


@dataclass(frozen=True)
class VoxelLayout:
    """Where a header says its W x H x D voxels are, and how they are stored."""

    source: Path  # the file holding the voxels
    dims: tuple[int, int, int]
    dtype: np.dtype  # with its byte order
    encoding: str = "raw"  # one of ENCODINGS
    offset: int = 0  # bytes of the file before the (encoded) data
    from_end: bool = False  # the voxels are the file's last bytes (NRRD byte skip -1, MHD HeaderSize -1)
    line_skip: int = 0  # text lines skipped after ``offset`` (NRRD 'line skip')
    byte_skip: int = 0  # bytes skipped after the lines: of the file when raw, else of the
    # decoded stream (NRRD 'byte skip')
    exact: bool = True  # raw data must end the file (a size that does not match is reported)

    @property
    def shape(self) -> tuple[int, int, int]:
        w, h, d = self.dims
        return d, h, w

    @property
    def nbytes(self) -> int:
        w, h, d = self.dims
        return w * h * d * self.dtype.itemsize


def read_voxels(layout: VoxelLayout) -> np.ndarray:
    """The (D, H, W) voxels ``layout`` describes, in its dtype (memory-mapped when raw)."""
    decoded = layout.nbytes + (layout.byte_skip if layout.encoding != "raw" else 0)
    check_claim(layout.source, decoded, describe(layout.shape, layout.dtype))
    if layout.encoding == "raw" and not layout.line_skip:
        return map_voxels(layout.source, layout.dtype, layout.shape,
                          layout.offset + layout.byte_skip,
                          exact=layout.exact, from_end=layout.from_end)
    try:
        with open(layout.source, "rb") as fh:
            fh.seek(layout.offset)
            for _ in range(layout.line_skip):
                if not fh.readline(_CHUNK).endswith(b"\n"):
                    raise VolumeFormatError(layout.source, "truncated: fewer lines than "
                                            "'line skip' says")
            if layout.encoding == "raw":
                if layout.from_end:
                    raise VolumeFormatError(layout.source, "'byte skip: -1' with 'line skip'")
                return map_voxels(layout.source, layout.dtype, layout.shape, fh.tell() +
                                  layout.byte_skip, exact=layout.exact)
            if layout.encoding == "ascii":
                return _parse_ascii(layout.source, fh, layout.dtype,
                                    layout.nbytes // layout.dtype.itemsize).reshape(layout.shape)
            raw = _inflate(layout.source, fh, layout.nbytes, layout.byte_skip, layout.encoding)
    except OSError as exc:
        raise VolumeFormatError(layout.source, f"cannot read: {exc.strerror or exc}") from None
    data = raw.view(layout.dtype).reshape(layout.shape)
    if not layout.dtype.isnative:  # the inflated buffer is ours: swap it in place
        data = data.byteswap(inplace=True).view(layout.dtype.newbyteorder("="))
    return data


def map_voxels(path: Path, dtype: np.dtype, shape: tuple[int, ...], offset: int = 0,
               exact: bool = True, from_end: bool = False) -> np.ndarray:
    """Memory-map ``shape`` voxels at ``offset`` (or ending the file, ``from_end``); the file
    must hold exactly that many bytes after ``offset`` (at least that many unless ``exact``)."""
    need = int(np.prod(shape)) * dtype.itemsize
    size = regular_file(path).st_size
    if from_end:
        if size - need < offset:
            raise VolumeFormatError(path, f"truncated: {describe(shape, dtype)} needs {need} "
                                    f"bytes at the end of the file, it has {max(size - offset, 0)}")
        offset, exact = size - need, False
    have = size - offset
    after = f" after its {offset}-byte header" if offset else ""
    if have < need:
        raise VolumeFormatError(path, f"truncated: {describe(shape, dtype)} needs {need} bytes, "
                                f"the file has {max(have, 0)}{after}")
    if exact and have > need:
        raise VolumeFormatError(path, f"size mismatch: {describe(shape, dtype)} needs {need} "
                                f"bytes, the file has {have}{after}; check dims and type")
    try:
        return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape)
    except (OSError, ValueError) as exc:
        raise VolumeFormatError(path, f"cannot map the voxels: {one_line(exc)}") from None


def _inflate(path: Path, fh: BinaryIO, need: int, skip: int, method: str) -> np.ndarray:
    """``need`` bytes after the first ``skip`` of a gzip/zlib (several gzip members allowed)
    or bzip2 stream, inflated chunk by chunk into one array of exactly that size."""
    out = np.empty(need, dtype=np.uint8)
    filled = 0
    try:
        for piece in _pieces(fh, method):
            view = memoryview(piece)
            if skip:
                drop = min(skip, len(view))
                view, skip = view[drop:], skip - drop
            take = min(len(view), need - filled)
            out[filled:filled + take] = np.frombuffer(view, dtype=np.uint8, count=take)
            filled += take
            if filled == need:
                break
    except (OSError, EOFError, zlib.error, ValueError) as exc:
        raise VolumeFormatError(path, f"corrupt {method} data: {one_line(exc)}") from None
    if filled < need:
        raise VolumeFormatError(path, f"truncated: the {method} data ends after {filled} "
                                f"bytes, {need} expected")
    return out


def _pieces(fh: BinaryIO, method: str) -> Iterator[bytes]:
    """The decoded stream in pieces of at most _CHUNK bytes; a new member after each end."""
    def engine() -> zlib._Decompress | bz2.BZ2Decompressor:
        return bz2.BZ2Decompressor() if method == "bzip2" else zlib.decompressobj(47)  # 47: zlib or gzip

    decoder, pending = engine(), b""
    while True:
        if isinstance(decoder, bz2.BZ2Decompressor):
            wants = decoder.needs_input
            data = b""
        else:
            data = decoder.unconsumed_tail
            wants = not data
        if wants:
            data, pending = pending or fh.read(_CHUNK), b""
        piece = decoder.decompress(data, _CHUNK)
        if piece:
            yield piece
        if decoder.eof:
            pending = decoder.unused_data + pending
            if not pending:
                pending = fh.read(_CHUNK)
                if not pending:
                    return
            decoder = engine()
        elif wants and not data and not piece:  # the input has ended and nothing is left
            return


def _parse_ascii(path: Path, fh: BinaryIO, dtype: np.dtype, count: int) -> np.ndarray:
    """``count`` whitespace-separated numbers, read in chunks; values that the voxel type
    cannot hold (nan, fractions or out of range for integers) are refused."""
    out = np.empty(count, dtype=dtype.newbyteorder("="))
    limits = np.iinfo(dtype) if dtype.kind in "iu" else None
    filled, carry = 0, b""
    while filled < count:
        chunk = fh.read(_CHUNK)
        text = carry + chunk
        tokens = text.split()
        if chunk and text and not text[-1:].isspace():
            carry = tokens.pop() if tokens else b""  # a number may go on in the next chunk
            if len(carry) > _ASCII_TOKEN:
                raise VolumeFormatError(path, f"bad number in the ascii data: {carry[:20]!r}...")
        else:
            carry = b""
        tokens = tokens[:count - filled]
        try:
            values = np.array(tokens, dtype=np.float64)
        except ValueError:
            bad = next((t for t in tokens if not _is_number(t)), tokens[0])
            raise VolumeFormatError(path, f"bad number in the ascii data: "
                                    f"{bad[:20].decode('latin-1')!r}") from None
        if limits is not None and values.size:
            if not np.isfinite(values).all() or (values != np.round(values)).any() or \
                    values.min() < limits.min or values.max() > limits.max:
                raise VolumeFormatError(
                    path, f"ascii values such as {_worst(values, limits)} do not fit the "
                    f"voxel type {dtype.newbyteorder('=').name}")
        out[filled:filled + values.size] = values
        filled += values.size
        if not chunk:
            break
    if filled < count:
        raise VolumeFormatError(path, f"truncated: {filled} ascii values, {count} expected")
    return out


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _worst(values: np.ndarray, limits: np.iinfo) -> str:
    bad = values[~np.isfinite(values) | (values != np.round(values)) |
                 (values < limits.min) | (values > limits.max)]
    return f"{bad[0]:g}"


def data_file(header: Path, name: str, allow_external: bool = False) -> Path:
    """The data file a header names, which must lie in the header's folder or below it:
    absolute paths, '..', '~' and symlinks out of that folder are refused unless
    ``allow_external``."""
    name = name.strip()
    if not name:
        raise VolumeFormatError(header, "the header names an empty data file")
    if "\0" in name:  # no file system takes it (os.lstat raises ValueError)
        raise VolumeFormatError(header, "the data file's name holds a NUL character")
    if allow_external:
        target = Path(os.path.expanduser(name))
        target = target if target.is_absolute() else header.parent / target
    else:
        relative = Path(name)
        if relative.is_absolute() or name.startswith("~") or ".." in relative.parts:
            raise VolumeFormatError(header, f"the data file {name!r} is outside the header's "
                                    "folder (allow external data to read it)")
        target = header.parent / relative
        try:
            inside = target.resolve().is_relative_to(header.parent.resolve())
        except (OSError, RuntimeError):  # a symlink loop
            inside = False
        if not inside:
            raise VolumeFormatError(header, f"the data file {name!r} links outside the "
                                    "header's folder (allow external data to read it)")
    if not target.exists():
        raise VolumeFormatError(target, f"the data file named by {header.name} is missing")
    regular_file(target)
    return target


def check_offset(header: Path, value: int, what: str, allow_external: bool = False) -> int:
    """A header's byte offset: -1 (the data ends the file) only with ``allow_external``, no
    other negative value; returns it."""
    if value == -1 and allow_external:
        return value
    if value < 0:
        raise VolumeFormatError(header, f"{what} {value} counts from the end of the file" +
                                (" (allow external data to read it)" if value == -1 else
                                 ": a negative offset"))
    return value
