"""MetaImage volumes (ITK/VTK): .mhd header + data file, or .mha with the data inside."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import MAX_BYTES, check_dims, make_volume, map_exact, resolve, voxel_dtype
from ._decompress import inflate_into

_HEADER_LIMIT = 1 << 16


def parse_header(path: Path) -> tuple[dict[str, str], int]:
    """The ``Key = Value`` fields (keys lower-cased) and the header's byte length.

    ElementDataFile is the last field: the data of a .mha starts on the next line.
    """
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


def read_metaimage(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a .mhd/.mha volume; uncompressed voxels are memory-mapped."""
    path = Path(path)
    fields, header_len = parse_header(path)
    (ndim,) = _numbers(path, fields, "ndims", int, 1) or [0]
    if ndim not in (2, 3):
        raise VolumeFormatError(path, f"MetaImage NDims must be 2 or 3, got {ndim}")
    dims = _numbers(path, fields, "dimsize", int, ndim)
    if dims is None:
        raise VolumeFormatError(path, "MetaImage header lacks DimSize")
    w, h, d = check_dims(path, dims + [1] * (3 - ndim))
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
    name = fields["elementdatafile"]
    if name.upper() == "LOCAL":
        source, base = path, header_len
    elif name.upper().startswith("LIST") or "%" in name:
        raise VolumeFormatError(path, "multi-file MetaImage data is not supported")
    else:
        source, base = resolve(path, name), 0
        if not source.is_file():
            raise VolumeFormatError(source, f"the data file named by {path.name} is missing")
    try:
        skip = int(fields.get("headersize", "0"))
    except ValueError:
        raise VolumeFormatError(path, "bad MetaImage HeaderSize") from None
    shape = (d, h, w)
    need = w * h * d * dtype.itemsize
    if need > MAX_BYTES:
        raise VolumeFormatError(path, f"absurd size: {need} bytes of voxels")
    compressed = _flag(fields, "compresseddata")
    try:
        if not compressed:
            if skip == -1:  # the data is at the end of the file
                offset = source.stat().st_size - need
                if offset < base:
                    raise VolumeFormatError(source, f"truncated: {need} bytes of voxels needed")
            elif skip < 0:
                raise VolumeFormatError(path, f"bad MetaImage HeaderSize {skip}")
            else:
                offset = base + skip
            data = map_exact(source, dtype, shape, offset)
        else:
            with open(source, "rb") as fh:
                fh.seek(base + max(skip, 0))
                raw = inflate_into(source, fh, need, "zlib")
            data = raw.view(dtype).reshape(shape)
            if not dtype.isnative:  # the inflated buffer is ours: swap it in place
                data = data.byteswap(inplace=True).view(dtype.newbyteorder("="))
    except OSError as exc:
        raise VolumeFormatError(source, f"cannot read: {exc.strerror or exc}") from None
    meta = {"compressed": compressed, **({"data_file": str(source)} if source != path else {})}
    for key in ("offset", "origin", "position", "transformmatrix", "anatomicalorientation"):
        if key in fields:
            meta[key] = fields[key]
    return make_volume(path, data, spacing, "metaimage", hints, **meta)


def write_metaimage(path: str | os.PathLike, data: np.ndarray,
                    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
                    big_endian: bool = False, header_size: int = 0,
                    compressed: bool = False) -> None:
    """Write (nz, ny, nx) voxels as .mha (data inside) or .mhd + .raw, for tests and tools."""
    import zlib

    path = Path(path)
    data = np.asarray(data)
    names = {"u1": "MET_UCHAR", "i1": "MET_CHAR", "u2": "MET_USHORT", "i2": "MET_SHORT",
             "u4": "MET_UINT", "i4": "MET_INT", "f4": "MET_FLOAT", "f8": "MET_DOUBLE"}
    key = data.dtype.kind + str(data.dtype.itemsize)
    if key not in names or data.ndim != 3:
        raise ValueError(f"cannot write {data.dtype} {data.shape} as MetaImage")
    d, h, w = data.shape
    body = np.ascontiguousarray(data, dtype=data.dtype.newbyteorder(">" if big_endian else "<"))
    blob = zlib.compress(body.tobytes()) if compressed else body.tobytes()
    local = path.suffix.lower() == ".mha"
    raw_name = path.with_suffix(".raw").name
    lines = ["ObjectType = Image", "NDims = 3", f"DimSize = {w} {h} {d}",
             f"ElementType = {names[key]}",
             "ElementSpacing = " + " ".join(repr(float(v)) for v in spacing),
             f"BinaryDataByteOrderMSB = {big_endian}"]
    if compressed:
        lines += ["CompressedData = True", f"CompressedDataSize = {len(blob)}"]
    if header_size:
        lines.append(f"HeaderSize = {header_size}")
    lines.append(f"ElementDataFile = {'LOCAL' if local else raw_name}")
    header = ("\n".join(lines) + "\n").encode("ascii")
    pad = b"\0" * max(header_size, 0)
    if local:
        path.write_bytes(header + pad + blob)
    else:
        path.write_bytes(header)
        path.with_suffix(".raw").write_bytes(pad + blob)
