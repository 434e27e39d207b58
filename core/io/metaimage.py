"""MetaImage volumes (ITK/VTK): .mhd header + data file, or .mha with the data inside."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import check_dims, check_spacing, regular_file, voxel_dtype
from .header import VolumeHeader, volume_from_header
from .voxels import VoxelLayout, check_offset, data_file

_HEADER_LIMIT = 1 << 16


def parse_header(path: Path) -> tuple[dict[str, str], int]:
    """The ``Key = Value`` fields (keys lower-cased) and the header's byte length.

    ElementDataFile is the last field: the data of a .mha starts on the next line.
    """
    regular_file(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEADER_LIMIT)
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    fields: dict[str, str] = {}
    pos = 0
    while "elementdatafile" not in fields:
        end = head.find(b"\n", pos)
        if end < 0:
            end = len(head)
            if pos >= end:
                break
        text = head[pos:end].decode("latin-1").strip()
        pos = end + 1
        if not text:
            continue
        key, sep, value = text.partition("=")
        if not sep or not key.strip() or " " in key.strip():
            raise VolumeFormatError(path, f"not a MetaImage header: bad line {text[:60]!r}")
        fields[key.strip().lower()] = value.strip()
    if "elementdatafile" not in fields:
        raise VolumeFormatError(path, "MetaImage header lacks ElementDataFile")
    return fields, min(pos, len(head))


def _numbers(path: Path, fields: dict[str, str], key: str, kind: type, n: int) -> list | None:
    if key not in fields:
        return None
    parts = fields[key].split()
    try:
        values = [kind(v) for v in parts]
    except ValueError:
        raise VolumeFormatError(path, f"bad MetaImage {key}: {fields[key][:40]!r}") from None
    if len(values) < n:
        raise VolumeFormatError(path, f"MetaImage {key} gives {len(values)} values, {n} needed")
    return values[:n]


def _flag(fields: dict[str, str], *keys: str) -> bool:
    return any(fields.get(k, "").lower() in ("true", "1", "yes") for k in keys)


def read_metaimage_header(path: str | os.PathLike, allow_external_data: bool = False,
                          **hints: Any) -> VolumeHeader:
    """The header of a .mhd/.mha volume; its voxels are not read."""
    path = Path(path)
    fields, header_len = parse_header(path)
    (ndim,) = _numbers(path, fields, "ndims", int, 1) or [0]
    if ndim not in (2, 3):
        raise VolumeFormatError(path, f"MetaImage NDims must be 2 or 3, got {ndim}")
    dims = _numbers(path, fields, "dimsize", int, ndim)
    if dims is None:
        raise VolumeFormatError(path, "MetaImage header lacks DimSize")
    dims = check_dims(path, dims + [1] * (3 - ndim))
    if "elementtype" not in fields:
        raise VolumeFormatError(path, "MetaImage header lacks ElementType")
    channels = (_numbers(path, fields, "elementnumberofchannels", int, 1) or [1])[0]
    if channels != 1:
        raise VolumeFormatError(path, f"{channels}-channel MetaImage is not a scalar volume")
    big = _flag(fields, "binarydatabyteordermsb", "elementbyteordermsb")
    dtype = voxel_dtype(path, fields["elementtype"], big_endian=big)
    spacing = (_numbers(path, fields, "elementspacing", float, ndim)
               or _numbers(path, fields, "elementsize", float, ndim) or [1.0] * ndim)
    spacing = [abs(v) for v in spacing] + [1.0] * (3 - ndim)
    spacing = check_spacing(path, hints["spacing"] if hints.get("spacing") is not None
                            else spacing)
    try:
        skip = int(fields.get("headersize", "0"))
    except ValueError:
        raise VolumeFormatError(path, "bad MetaImage HeaderSize") from None
    skip = check_offset(path, skip, "MetaImage HeaderSize", allow_external_data)
    compressed = _flag(fields, "compresseddata")
    if compressed and skip == -1:
        raise VolumeFormatError(path, "MetaImage HeaderSize -1 with compressed data")
    name = fields["elementdatafile"]
    if name.upper() == "LOCAL":
        source, base = path, header_len
    elif name.upper().startswith("LIST") or "%" in name:
        raise VolumeFormatError(path, "multi-file MetaImage data is not supported")
    else:
        source, base = data_file(path, name, allow_external_data), 0
    layout = VoxelLayout(source, dims, dtype, "gzip" if compressed else "raw",
                         offset=base + max(skip, 0), from_end=skip == -1)
    meta = {"compressed": compressed, **({"data_file": str(source)} if source != path else {})}
    for key in ("offset", "origin", "position", "transformmatrix", "anatomicalorientation"):
        if key in fields:
            meta[key] = fields[key]
    return VolumeHeader(path, "metaimage", dims, dtype, spacing, layout.nbytes, meta, (layout,))


def read_metaimage(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a .mhd/.mha volume; uncompressed voxels are memory-mapped."""
    return volume_from_header(read_metaimage_header(path, **hints), hints)
