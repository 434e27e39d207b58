"""PVM volumes (The Volume Library): PVM, PVM2, PVM3, plain or DDS-compressed (PVM.md)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from . import dds
from ._common import check_dims, make_volume

_HEADER_LIMIT = 1 << 16  # a PVM header is a few short lines (PVM v1 may add comment lines)
_STRINGS = ("description", "courtesy", "parameter", "comment")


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


def read_pvm(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a PVM file; uncompressed voxels are memory-mapped (16-bit ones byte-swapped once)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(8)
        if not magic:
            raise VolumeFormatError(path, "empty file")
        if magic in (dds.MAGIC_V3D, dds.MAGIC_V3E):
            source = dds.decode(np.fromfile(path, dtype=np.uint8), path)  # a fresh array
            compression = magic[:7].decode().lower()
        else:
            source = np.memmap(path, dtype=np.uint8, mode="r")
            compression = None
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    info = _parse_header(path, source[:_HEADER_LIMIT].tobytes())
    w, h, d = info["dims"]
    comps, offset = info["components"], info["offset"]
    need = w * h * d * comps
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
    meta: dict[str, Any] = {"pvm_version": info["version"], "compression": compression,
                            "components": comps}
    if comps == 3:
        meta["converted"] = "RGB to luminance"
    if info["comments"]:
        meta["header_comments"] = "\n".join(info["comments"])
    if info["version"] == 3:  # four NUL-terminated strings follow the data
        tail = source[offset + need:offset + need + _HEADER_LIMIT].tobytes().split(b"\0")
        for key, raw in zip(_STRINGS, tail, strict=False):  # missing strings stay empty
            meta[key] = raw.decode("utf-8", errors="replace")
        for key in _STRINGS:
            meta.setdefault(key, "")
    return make_volume(path, data, info["spacing"], "pvm", hints, **meta)


def write_pvm(path: str | os.PathLike, data: np.ndarray,
              spacing: tuple[float, float, float] = (1.0, 1.0, 1.0), version: int = 3,
              compress: bool | str = False, description: str = "", courtesy: str = "",
              parameter: str = "", comment: str = "", run_length: int | None = 32) -> None:
    """Write (nz, ny, nx) uint8 or uint16 voxels as PVM (``version`` 1, 2 or 3).

    ``compress``: False, True (v3e above 2^24 bytes, else v3d, as the reference writer does),
    "v3d" or "v3e". 16-bit voxels are stored big-endian. The compressor is
    :func:`dds.encode`, simpler than the reference one.
    """
    data = np.asarray(data)
    if data.ndim != 3 or data.dtype not in (np.uint8, np.uint16):
        raise ValueError("write_pvm takes a 3D uint8 or uint16 array (nz, ny, nx)")
    d, h, w = data.shape
    comps = data.dtype.itemsize
    if version == 1:
        header = f"PVM\n{w} {h} {d}\n{comps}\n"
    elif version in (2, 3):
        sx, sy, sz = (repr(float(v)) for v in spacing)
        header = f"PVM{version}\n{w} {h} {d}\n{sx} {sy} {sz}\n{comps}\n"
    else:
        raise ValueError("version must be 1, 2 or 3")
    body = np.ascontiguousarray(data, dtype=">u2" if comps == 2 else np.uint8)
    tail = b""
    if version == 3:
        tail = b"".join(s.encode("utf-8") + b"\0"
                        for s in (description, courtesy, parameter, comment))
    with open(path, "wb") as fh:
        if not compress:
            fh.write(header.encode("ascii"))
            fh.write(memoryview(body).cast("B"))
            fh.write(tail)
            return
        payload = np.concatenate([np.frombuffer(header.encode("ascii"), np.uint8),
                                  body.reshape(-1).view(np.uint8),
                                  np.frombuffer(tail, np.uint8)])
        v3e = None if compress is True else compress == "v3e"
        fh.write(dds.encode(payload, skip=comps, strip=w, run_length=run_length, v3e=v3e))
