"""VTK legacy image data (.vtk), parsed here (VTK itself is not a runtime dependency):
``DATASET STRUCTURED_POINTS``, and ``RECTILINEAR_GRID`` whose coordinates are evenly spaced;
ASCII or BINARY (big-endian, as the format prescribes).

The first one-component array of the point data, else of the cell data, is the volume unless
the hint ``array`` names one (core/io/vtk_arrays.py). Binary voxels are memory-mapped.
"""

from __future__ import annotations

import mmap
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import Volume
from ._common import check_dims, make_volume
from .voxels import map_voxels
from .vtk_arrays import VtkArray, channel_array, channels_of, grid_dims, map_file, no_array, pick_array

LEGACY_MAGIC = b"# vtk DataFile"
# legacy type names (VTK writes vtkIdType as 32-bit in legacy files)
LEGACY_TYPES = {
    "unsigned_char": "u1", "char": "i1", "signed_char": "i1", "unsigned_short": "u2", "short": "i2",
    "unsigned_int": "u4", "int": "i4", "vtkidtype": "i4", "unsigned_long": "u8", "long": "i8",
    "unsigned_long_long": "u8", "long_long": "i8", "float": "f4", "double": "f8",
    "vtktypeint8": "i1", "vtktypeuint8": "u1", "vtktypeint16": "i2", "vtktypeuint16": "u2",
    "vtktypeint32": "i4", "vtktypeuint32": "u4", "vtktypeint64": "i8", "vtktypeuint64": "u8",
    "vtktypefloat32": "f4", "vtktypefloat64": "f8",
}
_WORD = re.compile(rb"\s*(\S+)")
# relative deviation of a rectilinear grid's steps from their mean that still counts as uniform
# (float32 coordinates far from the origin)
UNIFORM_TOLERANCE = 1e-3


class _Legacy:
    """A cursor over a legacy file: words and lines of the header, then ascii or binary values."""

    def __init__(self, path: Path, buf: mmap.mmap, binary: bool) -> None:
        self.path, self.buf, self.pos, self.binary = path, buf, 0, binary

    def line(self) -> str:
        end = self.buf.find(b"\n", self.pos)
        if end < 0:
            raise VolumeFormatError(self.path, "truncated legacy VTK header")
        text, self.pos = self.buf[self.pos:end], end + 1
        return text.decode("latin-1").strip()

    def word(self) -> str | None:
        found = _WORD.match(self.buf, self.pos)
        if found is None:
            return None
        self.pos = found.end()
        return found.group(1).decode("latin-1")

    def need_word(self, what: str) -> str:
        word = self.word()
        if word is None:
            raise VolumeFormatError(self.path, f"truncated legacy VTK file: {what} expected")
        return word

    def numbers(self, kind: type, count: int, what: str) -> list:
        words = [self.need_word(what) for _ in range(count)]
        try:
            return [kind(w) for w in words]
        except ValueError:
            raise VolumeFormatError(self.path, f"bad {what}: {' '.join(words)[:60]!r}") from None

    def dtype(self, name: str) -> np.dtype:
        code = LEGACY_TYPES.get(name.lower())
        if code is None:
            raise VolumeFormatError(self.path, f"unsupported legacy VTK data type {name!r}")
        return np.dtype((">" if self.binary else "=") + code)

    def values(self, count: int, dtype: np.dtype, keep: bool) -> np.ndarray | None:
        """The next ``count`` values (memory-mapped when binary), or None after skipping them
        when not ``keep``."""
        if count < 0:  # a negative size would move the cursor backwards, for ever
            raise VolumeFormatError(self.path, f"negative value count {count}")
        if self.binary:
            start = self.buf.find(b"\n", self.pos) + 1  # the data follows its keyword's line
            if start == 0:
                raise VolumeFormatError(self.path, "truncated: binary data expected")
            need = count * dtype.itemsize
            self.pos = start + need
            if self.pos > len(self.buf):
                raise VolumeFormatError(self.path, f"truncated: {count} {dtype.name} values need {need} "
                                        f"bytes at byte {start}, the file has {len(self.buf) - start}")
            if not keep:
                return None
            return map_voxels(self.path, dtype, (count,), start, exact=False)
        if keep:
            check_claim(self.path, count * 8, "the ascii values")
        # numbers are short: read a bounded span, split off ``count`` of them
        span = self.buf[self.pos:self.pos + count * 40 + 4096]
        parts = span.split(None, count)
        if len(parts) < count:
            raise VolumeFormatError(self.path, f"truncated: {len(parts)} ascii values, {count} expected")
        rest = parts[count] if len(parts) > count else b""
        if not rest and self.pos + len(span) < len(self.buf) and not span[-1:].isspace():
            raise VolumeFormatError(self.path, "ascii values longer than 40 characters each")
        self.pos += len(span) - len(rest)
        if not keep:
            return None
        try:
            values = np.array(parts[:count], dtype=np.float64)
        except (ValueError, OverflowError):
            raise VolumeFormatError(self.path, "bad number in the ascii data") from None
        if dtype.kind in "iu":  # as the NRRD reader: a value the type cannot hold is refused
            limits = np.iinfo(dtype)
            if not (np.isfinite(values).all() and values.min(initial=0) >= limits.min
                    and values.max(initial=0) <= limits.max):
                raise VolumeFormatError(self.path, f"ascii values do not fit the voxel type {dtype.name}")
        return values.astype(dtype)


def read_vtk(path: str | os.PathLike, array: str | None = None, **hints: Any) -> Volume:
    """Open a legacy .vtk STRUCTURED_POINTS or uniform RECTILINEAR_GRID file."""
    path = Path(path)
    buf = map_file(path)
    try:
        return _read_legacy(path, buf, array, hints)
    finally:
        buf.close()


def _read_legacy(path: Path, buf: mmap.mmap, wanted: str | None, hints: dict[str, Any]) -> Volume:
    if not buf[:len(LEGACY_MAGIC)] == LEGACY_MAGIC:
        raise VolumeFormatError(path, "not a legacy VTK file: no '# vtk DataFile' line")
    cursor = _Legacy(path, buf, binary=False)
    version = (cursor.line().split() or ["?"])[-1]
    cursor.line()  # the title
    mode = cursor.line().upper()
    if mode not in ("ASCII", "BINARY"):
        raise VolumeFormatError(path, f"legacy VTK mode must be ASCII or BINARY, got {mode[:20]!r}")
    cursor.binary = mode == "BINARY"
    if cursor.need_word("DATASET").upper() != "DATASET":
        raise VolumeFormatError(path, "legacy VTK file without DATASET")
    dataset = cursor.need_word("the dataset type").upper()
    if dataset not in ("STRUCTURED_POINTS", "RECTILINEAR_GRID"):
        raise VolumeFormatError(path, f"legacy VTK {dataset} is not image data: STRUCTURED_POINTS or "
                                "RECTILINEAR_GRID expected")
    dims: list[int] | None = None
    spacing, origin = [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]
    arrays: list[VtkArray] = []
    cells = False
    count = 0
    while (keyword := cursor.word()) is not None:
        key = keyword.upper()
        if key == "DIMENSIONS":
            dims = cursor.numbers(int, 3, "DIMENSIONS")
            check_dims(path, dims)
        elif key in ("SPACING", "ASPECT_RATIO"):
            spacing = cursor.numbers(float, 3, key)
        elif key == "ORIGIN":
            origin = cursor.numbers(float, 3, "ORIGIN")
        elif key in ("X_COORDINATES", "Y_COORDINATES", "Z_COORDINATES"):
            axis = "XYZ".index(key[0])
            n = cursor.numbers(int, 1, key)[0]
            dtype = cursor.dtype(cursor.need_word(f"the type of {key}"))
            if dims is None or n != dims[axis]:
                raise VolumeFormatError(path, f"{key} lists {n} values for DIMENSIONS {dims}")
            coords = cursor.values(n, dtype, keep=True).astype(np.float64)
            origin[axis], spacing[axis] = _uniform_step(path, key, coords)
        elif key in ("POINT_DATA", "CELL_DATA"):
            if dims is None:
                raise VolumeFormatError(path, f"{key} before DIMENSIONS")
            cells = key == "CELL_DATA"
            count = cursor.numbers(int, 1, key)[0]
            w, h, d = grid_dims(path, dims, cells)
            if count != w * h * d:
                raise VolumeFormatError(path, f"{key} {count} does not match DIMENSIONS {dims}")
        elif key in ("SCALARS", "FIELD", "VECTORS", "NORMALS", "TENSORS", "TEXTURE_COORDINATES",
                     "COLOR_SCALARS", "LOOKUP_TABLE"):
            if not count:
                raise VolumeFormatError(path, f"{key} outside POINT_DATA or CELL_DATA")
            found = _legacy_attribute(cursor, key, count, cells, arrays, wanted)
            if found is not None:
                data, name = found
                array = arrays[-1]  # the one just read
                w, h, d = grid_dims(path, dims, cells)
                meta = {"origin": origin, "array": name, "cell_data": cells, "encoding": mode.lower(),
                        "dataset": dataset, "vtk_version": version}
                return make_volume(path, data.reshape(d, h, w, array.components), spacing, "vtk", hints,
                                   channels=channels_of(array), **meta)
        elif key == "METADATA":  # VTK 5.1 may follow an array with lines up to a blank one
            cursor.line()
            while cursor.line():
                pass
        else:
            raise VolumeFormatError(path, f"unexpected legacy VTK keyword {keyword[:30]!r}")
    if dims is None:
        raise VolumeFormatError(path, "legacy VTK file without DIMENSIONS")
    several = channel_array(arrays) if wanted is None else None
    if several is not None:  # no one-component array: the first of several components
        return _read_legacy(path, buf, several.name, hints)
    raise no_array(path, arrays, wanted)


def _legacy_attribute(cursor: _Legacy, key: str, count: int, cells: bool, arrays: list[VtkArray],
                      wanted: str | None) -> tuple[np.ndarray, str] | None:
    """Reads or skips one attribute block; (values, name) when it is the array to read."""
    path = cursor.path
    if key == "FIELD":
        cursor.need_word("the field's name")
        for _ in range(cursor.numbers(int, 1, "the field's array count")[0]):
            name = cursor.need_word("a field array's name")
            components, tuples = cursor.numbers(int, 2, f"the size of field array {name!r}")
            dtype = cursor.dtype(cursor.need_word(f"the type of field array {name!r}"))
            if components < 1 or tuples < 0:
                raise VolumeFormatError(path, f"bad size of field array {name!r}")
            candidate = VtkArray(name, components, cells) if tuples == count else None
            if candidate is not None:
                arrays.append(candidate)
            chosen = candidate is not None and pick_array(path, [candidate], wanted) is candidate
            values = cursor.values(components * tuples, dtype, keep=chosen)
            if chosen:
                return values, name
        return None
    name = cursor.need_word(f"the name of {key}")
    if key == "LOOKUP_TABLE":  # a table of RGBA entries: skip it
        size = cursor.numbers(int, 1, "LOOKUP_TABLE size")[0]
        cursor.values(size * 4, np.dtype("u1") if cursor.binary else np.dtype("f8"), keep=False)
        return None
    if key == "COLOR_SCALARS":
        width = cursor.numbers(int, 1, "COLOR_SCALARS size")[0]
        cursor.values(count * width, np.dtype("u1") if cursor.binary else np.dtype("f8"), keep=False)
        arrays.append(VtkArray(name, width, cells))
        return None
    if key == "TEXTURE_COORDINATES":
        components = cursor.numbers(int, 1, "TEXTURE_COORDINATES dimension")[0]
    else:
        components = {"VECTORS": 3, "NORMALS": 3, "TENSORS": 9}.get(key, 1)
    dtype = cursor.dtype(cursor.need_word(f"the type of {key} {name!r}"))
    if key == "SCALARS":
        # an optional component count, then an optional LOOKUP_TABLE line
        mark = cursor.pos
        word = cursor.word()
        if word is not None and word.isdigit():
            components = int(word)
            mark = cursor.pos
            word = cursor.word()
        if word is not None and word.upper() == "LOOKUP_TABLE":
            cursor.need_word("the lookup table's name")
        else:
            cursor.pos = mark
        if not 1 <= components <= 4:
            raise VolumeFormatError(path, f"SCALARS {name!r} with {components} components")
    array = VtkArray(name, components, cells)
    arrays.append(array)
    chosen = pick_array(path, [array], wanted) is array
    values = cursor.values(count * components, dtype, keep=chosen)
    return (values, name) if chosen else None


def _uniform_step(path: Path, key: str, coords: np.ndarray) -> tuple[float, float]:
    """(origin, spacing) of evenly spaced coordinates, or a VolumeFormatError."""
    if not np.isfinite(coords).all():
        raise VolumeFormatError(path, f"{key} holds a value that is not finite")
    if coords.size == 1:
        return float(coords[0]), 1.0
    steps = np.diff(coords)
    step = float(steps.mean())
    if step <= 0 or np.abs(steps - step).max() > UNIFORM_TOLERANCE * step:
        raise VolumeFormatError(path, f"{key} are not evenly spaced and increasing (steps "
                                f"{steps.min():g} to {steps.max():g}): VolRay needs a regular grid")
    return float(coords[0]), step


# ---------------------------------------------------------------------------------------------
