"""NRRD volumes (.nrrd with attached data, .nhdr with a detached data file).

The header is parsed here rather than with pynrrd so that the byte offset of raw data is
known exactly and the voxels can be memory-mapped; pynrrd writes the files the tests read.
Encodings: raw (memory-mapped), gzip, bzip2, ascii.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import MAX_BYTES, check_dims, make_volume, map_exact, resolve, voxel_dtype
from ._decompress import inflate_into

_HEADER_LIMIT = 1 << 20
_ENCODINGS = {"raw": "raw", "gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2",
              "ascii": "ascii", "text": "ascii", "txt": "ascii"}
_VECTOR = re.compile(r"\(([^()]*)\)|none", re.IGNORECASE)


def parse_header(path: Path) -> tuple[dict[str, str], dict[str, str], int]:
    """(fields, key/value pairs, byte length of the header) of a NRRD file."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEADER_LIMIT)
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    if not re.match(rb"NRRD000\d\r?\n", head):
        raise VolumeFormatError(path, f"not a NRRD file: it starts with {head[:8]!r}")
    fields: dict[str, str] = {}
    pairs: dict[str, str] = {}
    pos = head.index(b"\n") + 1
    while True:
        end = head.find(b"\n", pos)
        if end < 0:  # the header runs to the end of the file: data must be detached
            line, pos = head[pos:], len(head)
            if len(head) == _HEADER_LIMIT:
                raise VolumeFormatError(path, "NRRD header too long (no blank line)")
        else:
            line, pos = head[pos:end], end + 1
        text = line.decode("latin-1").rstrip("\r")
        if not text.strip():
            break
        if text.startswith("#"):
            continue
        if ":=" in text and (": " not in text or text.index(":=") < text.index(": ")):
            key, value = text.split(":=", 1)
            pairs[key] = value
        elif ":" in text:
            key, value = text.split(":", 1)
            fields[key.strip().lower()] = value.strip()
        else:
            raise VolumeFormatError(path, f"bad NRRD header line {text[:60]!r}")
        if end < 0:
            break
    return fields, pairs, pos


def _field(path: Path, fields: dict[str, str], *names: str, default: str | None = None) -> str:
    for name in names:
        if name in fields:
            return fields[name]
    if default is None:
        raise VolumeFormatError(path, f"NRRD header lacks the required field {names[0]!r}")
    return default


def _spacing(path: Path, fields: dict[str, str], axes: list[int], ndim: int) -> list[float]:
    """Voxel spacing along the kept axes: from 'space directions' or 'spacings', else 1."""
    if "space directions" in fields:
        vectors = _VECTOR.findall(fields["space directions"])
        if len(vectors) != ndim:
            raise VolumeFormatError(path, "NRRD 'space directions' does not list one vector "
                                    "(or none) per axis")
        out = []
        for a in axes:
            if not vectors[a].strip():
                raise VolumeFormatError(path, f"NRRD axis {a} is not spatial ('none')")
            try:
                norm = math.hypot(*(float(v) for v in vectors[a].split(",")))
            except ValueError:
                raise VolumeFormatError(path, "bad NRRD 'space directions'") from None
            out.append(norm)
        return out
    if "spacings" in fields:
        parts = fields["spacings"].split()
        if len(parts) != ndim:
            raise VolumeFormatError(path, "NRRD 'spacings' does not give one value per axis")
        try:
            values = [float(parts[a]) for a in axes]
        except ValueError:
            raise VolumeFormatError(path, "bad NRRD 'spacings'") from None
        return [abs(v) if math.isfinite(v) and v != 0 else 1.0 for v in values]
    return [1.0, 1.0, 1.0][: len(axes)]


def _skip_lines(path: Path, fh: Any, lines: int) -> None:
    for _ in range(lines):
        if not fh.readline():
            raise VolumeFormatError(path, "truncated: fewer lines than 'line skip' says")


def read_nrrd(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a NRRD volume; raw-encoded voxels are memory-mapped."""
    path = Path(path)
    fields, pairs, header_len = parse_header(path)
    dtype = voxel_dtype(path, _field(path, fields, "type"))
    try:
        ndim = int(_field(path, fields, "dimension"))
        sizes = [int(v) for v in _field(path, fields, "sizes").split()]
    except ValueError:
        raise VolumeFormatError(path, "bad NRRD 'dimension' or 'sizes'") from None
    if len(sizes) != ndim or not 1 <= ndim <= 4 or min(sizes, default=0) < 1:
        raise VolumeFormatError(path, f"bad NRRD sizes {sizes} for dimension {ndim}")
    # Keep the spatial axes: a 4D file is accepted when its extra axis has size 1.
    axes = list(range(ndim))
    if ndim == 4:
        extra = [a for a in axes if sizes[a] == 1]
        if not extra:
            raise VolumeFormatError(path, f"a 4D NRRD (sizes {sizes}) is not a scalar volume")
        axes.remove(extra[0])
    spacing = _spacing(path, fields, axes, ndim)
    dims = [sizes[a] for a in axes] + [1] * (3 - len(axes))
    spacing = spacing + [1.0] * (3 - len(spacing))
    w, h, d = check_dims(path, dims)
    encoding = _field(path, fields, "encoding").lower()
    if encoding not in _ENCODINGS:
        raise VolumeFormatError(path, f"unsupported NRRD encoding {encoding!r}")
    encoding = _ENCODINGS[encoding]
    endian = _field(path, fields, "endian", default="little").lower()
    if endian not in ("little", "big"):
        raise VolumeFormatError(path, f"bad NRRD endian {endian!r}")
    dtype = dtype.newbyteorder(">" if endian == "big" else "<")
    try:
        line_skip = int(_field(path, fields, "line skip", "lineskip", default="0"))
        byte_skip = int(_field(path, fields, "byte skip", "byteskip", default="0"))
    except ValueError:
        raise VolumeFormatError(path, "bad NRRD 'line skip' or 'byte skip'") from None
    if line_skip < 0 or byte_skip < -1 or (byte_skip == -1 and encoding != "raw"):
        raise VolumeFormatError(path, "bad NRRD 'line skip' or 'byte skip'")
    data_file = _field(path, fields, "data file", "datafile", default="")
    if data_file:
        if data_file.split()[0].upper() == "LIST" or len(data_file.split()) > 1 \
                and "%" in data_file:
            raise VolumeFormatError(path, "multi-file NRRD data is not supported")
        source, base = resolve(path, data_file), 0
        if not source.is_file():
            raise VolumeFormatError(source, f"the data file named by {path.name} is missing")
    elif path.suffix.lower() == ".nhdr":
        raise VolumeFormatError(path, "the .nhdr header names no 'data file'")
    else:
        source, base = path, header_len
    shape = (d, h, w)
    need = w * h * d * dtype.itemsize
    if need > MAX_BYTES:
        raise VolumeFormatError(path, f"absurd size: {need} bytes of voxels")
    try:
        if encoding == "raw" and line_skip == 0:
            if byte_skip == -1:
                offset = source.stat().st_size - need
                if offset < base:
                    raise VolumeFormatError(source, f"truncated: {need} bytes of voxels "
                                            "expected at the end of the file")
            else:
                offset = base + byte_skip
            data = map_exact(source, dtype, shape, offset)
        else:
            with open(source, "rb") as fh:
                fh.seek(base)
                _skip_lines(source, fh, line_skip)
                if encoding == "ascii":
                    data = _read_ascii(source, fh, dtype, need // dtype.itemsize).reshape(shape)
                elif encoding == "raw":
                    if byte_skip == -1:
                        raise VolumeFormatError(path, "'byte skip: -1' with 'line skip'")
                    fh.seek(byte_skip, 1)
                    offset = fh.tell()
                    data = map_exact(source, dtype, shape, offset)
                else:
                    raw = inflate_into(source, fh, need + byte_skip, encoding)
                    data = raw[byte_skip:].view(dtype).reshape(shape)
                    if not dtype.isnative:  # the inflated buffer is ours: swap in place
                        data = data.byteswap(inplace=True).view(dtype.newbyteorder("="))
    except OSError as exc:
        raise VolumeFormatError(source, f"cannot read: {exc.strerror or exc}") from None
    meta = {"encoding": encoding, **({"data_file": str(source)} if source != path else {})}
    for key in ("content", "space", "space origin", "kinds", "units", "space units"):
        if key in fields:
            meta[key.replace(" ", "_")] = fields[key]
    if pairs:
        meta["key_values"] = dict(pairs)
    return make_volume(path, data, spacing, "nrrd", hints, **meta)


def _read_ascii(path: Path, fh: Any, dtype: np.dtype, count: int) -> np.ndarray:
    text = fh.read(count * 64 + 4096).decode("latin-1")  # numbers are short: not all of it
    try:
        values = np.array(text.split()[:count], dtype=np.float64)
    except ValueError:
        raise VolumeFormatError(path, "bad number in NRRD ascii data") from None
    if values.size < count:
        raise VolumeFormatError(path, f"truncated: {values.size} ascii values, {count} expected")
    return values.astype(dtype.newbyteorder("="))
