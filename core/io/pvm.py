"""PVM volumes (The Volume Library): PVM, PVM2, PVM3, plain or DDS-compressed (PVM.md)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import Volume
from . import dds
from ._common import check_dims, check_spacing, make_volume, one_line, regular_file
from .header import VolumeHeader

_HEADER_LIMIT = 1 << 16  # a PVM header is a few short lines (PVM v1 may add comment lines)
_STRINGS = ("description", "courtesy", "parameter", "comment")
_DDS_HEAD = 4096  # payload bytes decoded for a compressed file's header


def _parse_header(path: Path, head: bytes) -> dict[str, Any]:
    """Version, dims, spacing, components and the data offset from the text header."""
    if head.startswith(b"PVM\n"):
        version, pos = 1, 4
    elif head.startswith(b"PVM2\n") or head.startswith(b"PVM3\n"):
        version, pos = int(head[3:4]), 5
    else:
        raise VolumeFormatError(
            path, f"not a PVM file: it starts with {head[:8]!r}, not PVM, PVM2 or PVM3 "
            "(nor a 'DDS v3d'/'DDS v3e' compressed one)")

    def line() -> str:
        nonlocal pos
        end = head.find(b"\n", pos)
        if end < 0:
            raise VolumeFormatError(path, "truncated PVM header")
        text = head[pos:end].decode("latin-1")
        pos = end + 1
        return text

    def numbers(text: str, kind: type, what: str) -> list:
        parts = text.split()
        try:
            if len(parts) != (3 if what != "components" else 1):
                raise ValueError
            return [kind(v) for v in parts]
        except ValueError:
            raise VolumeFormatError(
                path, f"bad PVM header: expected {what}, got {text[:40]!r}") from None

    comments = []
    text = line()
    while version == 1 and text.startswith("#"):
        comments.append(text[1:].strip())
        text = line()
    dims = check_dims(path, numbers(text, int, "dims 'W H D'"))
    spacing = (1.0, 1.0, 1.0)
    if version > 1:
        spacing = tuple(numbers(line(), float, "spacing 'sx sy sz'"))
        if not all(np.isfinite(spacing)) or min(spacing) <= 0:
            raise VolumeFormatError(path, f"bad PVM header: spacing {spacing} is not positive")
    (comps,) = numbers(line(), int, "components")
    if not 1 <= comps <= 3:
        raise VolumeFormatError(path, f"bad PVM header: {comps} bytes per voxel (expected 1-3)")
    return {"version": version, "dims": dims, "spacing": spacing, "components": comps,
            "offset": pos, "comments": comments}


def _head(path: Path) -> tuple[bytes, str | None]:
    """The first bytes of the (decoded) payload, cheaply, and the compression; None for the
    head when only decoding the whole stream can tell it (interleaved 16-bit DDS)."""
    regular_file(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEADER_LIMIT)
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    if not head:
        raise VolumeFormatError(path, "empty file")
    if head[:8] in (dds.MAGIC_V3D, dds.MAGIC_V3E):
        return dds.decode_head(head, _DDS_HEAD), head[:7].decode().lower()
    return head, None


def read_pvm_header(path: str | os.PathLike, **hints: Any) -> VolumeHeader:
    """The header of a PVM file: dims, spacing, components; its voxels are not read (a
    16-bit DDS stream interleaves its bytes, so its header needs the whole stream decoded)."""
    path = Path(path)
    head, compression = _head(path)
    if head is None:
        return _header(path, _decode(path), compression, hints)[0]
    try:
        header, info = _header(path, np.frombuffer(head, np.uint8), compression, hints)
    except VolumeFormatError:
        if compression is None or len(head) < _DDS_HEAD:
            raise
        return _header(path, _decode(path), compression, hints)[0]  # a very long header
    if info["version"] == 3 and compression is None:  # the strings after the voxels
        try:
            with open(path, "rb") as fh:
                fh.seek(info["offset"] + header.claimed_bytes)
                header.metadata.update(_strings(fh.read(_HEADER_LIMIT)))
        except OSError as exc:
            raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    return header


def _strings(tail: bytes) -> dict[str, str]:
    """The four NUL-terminated strings after a PVM3's voxels (missing ones are empty)."""
    parts = tail.split(b"\0")
    return {key: (parts[k].decode("utf-8", errors="replace") if k < len(parts) else "")
            for k, key in enumerate(_STRINGS)}


def _decode(path: Path) -> np.ndarray:
    dds.check_stream(path, regular_file(path).st_size)
    try:
        return dds.decode(np.fromfile(path, dtype=np.uint8), path)  # a fresh array
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None


def _header(path: Path, source: np.ndarray, compression: str | None,
            hints: dict[str, Any]) -> tuple[VolumeHeader, dict[str, Any]]:
    info = _parse_header(path, source[:_HEADER_LIMIT].tobytes())
    w, h, d = info["dims"]
    comps = info["components"]
    meta: dict[str, Any] = {"pvm_version": info["version"], "compression": compression,
                            "components": comps}
    if comps == 3:
        meta["converted"] = "RGB to luminance"
    if info["comments"]:
        meta["header_comments"] = "\n".join(info["comments"])
    spacing = check_spacing(path, hints["spacing"] if hints.get("spacing") is not None
                            else info["spacing"])
    dtype = np.dtype(">u2" if comps == 2 else np.uint8)
    header = VolumeHeader(path, "pvm", (w, h, d), dtype, spacing, w * h * d * comps, meta)
    return header, info


def read_pvm(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a PVM file; uncompressed voxels are memory-mapped (16-bit ones byte-swapped once)."""
    path = Path(path)
    head, compression = _head(path)
    if compression:
        source = _decode(path)
    else:
        try:
            source = np.memmap(path, dtype=np.uint8, mode="r")
        except (OSError, ValueError) as exc:
            raise VolumeFormatError(path, f"cannot read: {one_line(exc)}") from None
    header, info = _header(path, source, compression, hints)
    w, h, d = header.dims
    comps, offset, need = info["components"], info["offset"], header.claimed_bytes
    check_claim(path, need * (2 if comps == 3 else 1), "the voxels")
    have = source.size - offset
    if have < need:
        what = "the DDS stream ends before the data is complete" if compression else "truncated"
        raise VolumeFormatError(
            path, f"{what}: {w}x{h}x{d} with {comps} byte(s) per voxel needs {need} bytes, "
            f"it holds {max(have, 0)}")
    voxels = source[offset:offset + need]
    if comps == 1:
        data = voxels.reshape(d, h, w)
    elif comps == 2:  # unsigned 16-bit, most significant byte first
        big = voxels.view(">u2").reshape(d, h, w)
        if compression and offset % 2 == 0:
            big.byteswap(inplace=True)  # the decoded buffer is ours: swap it without a copy
            data = big.view(np.uint16)
        else:
            data = big.astype(np.uint16)  # the one copy (and it is aligned)
    else:  # RGB: the renderer takes scalars, so use the luminance
        rgb = voxels.reshape(d, h, w, 3)
        data = (rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32)).round()
        data = data.astype(np.uint8)
    meta = dict(header.metadata)
    if info["version"] == 3:  # four NUL-terminated strings follow the data
        meta.update(_strings(source[offset + need:offset + need + _HEADER_LIMIT].tobytes()))
    return make_volume(path, data, header.spacing, "pvm", hints, **meta)
