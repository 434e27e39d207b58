"""VTK image data, parsed here (VTK itself is not a runtime dependency).

- legacy .vtk: ``DATASET STRUCTURED_POINTS``, and ``RECTILINEAR_GRID`` whose coordinates are
  evenly spaced; ASCII or BINARY (big-endian, as the format prescribes);
- XML .vti: ``ImageData`` with one piece; DataArrays inline (ascii, or base64 "binary") or
  appended (raw or base64), uncompressed or compressed by vtkZLibDataCompressor or
  vtkLZMADataCompressor, UInt32 or UInt64 block headers, either byte order.

The first one-component array of the point data, else of the cell data, is the volume unless
the hint ``array`` names one. Uncompressed binary voxels are memory-mapped; compressed blocks
are inflated into one array whose size is checked against the memory budget first.
"""

from __future__ import annotations

import base64
import binascii
import lzma
import math
import mmap
import os
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import Volume
from ._common import check_dims, make_volume
from .voxels import map_voxels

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
XML_TYPES = {"Int8": "i1", "UInt8": "u1", "Int16": "i2", "UInt16": "u2", "Int32": "i4", "UInt32": "u4",
             "Int64": "i8", "UInt64": "u8", "Float32": "f4", "Float64": "f8"}
_WORD = re.compile(rb"\s*(\S+)")
_BASE64_SPACE = re.compile(rb"\s+")
# relative deviation of a rectilinear grid's steps from their mean that still counts as uniform
# (float32 coordinates far from the origin)
UNIFORM_TOLERANCE = 1e-3


def is_vti_head(head: bytes) -> bool:
    """Whether the first bytes of a file are a VTK XML ImageData file's."""
    start = head.lstrip()
    return start.startswith((b"<?xml", b"<VTKFile")) and b"<VTKFile" in head and b"ImageData" in head


def _map_file(path: Path) -> mmap.mmap:
    try:
        with open(path, "rb") as fh:
            return mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except ValueError:
        raise VolumeFormatError(path, "empty file") from None
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None


def _grid_dims(path: Path, dims: list[int], cells: bool) -> tuple[int, int, int]:
    """(W, H, D) of the point or cell array over a grid of ``dims`` points."""
    return check_dims(path, [max(n - 1, 1) for n in dims] if cells else dims)


@dataclass
class _Array:
    name: str
    components: int
    cells: bool


def _pick(path: Path, arrays: list[_Array], wanted: str | None) -> _Array | None:
    """The array to read among those seen so far, or None to keep looking."""
    for array in arrays:
        if wanted is not None and array.name == wanted:
            if array.components != 1:
                raise VolumeFormatError(path, f"array {wanted!r} has {array.components} components, "
                                        "not one scalar per voxel")
            return array
        if wanted is None and array.components == 1:
            return array
    return None


def _no_array(path: Path, arrays: list[_Array], wanted: str | None) -> VolumeFormatError:
    seen = ", ".join(f"{a.name!r} ({a.components} components)" for a in arrays) or "none"
    if wanted is not None:
        return VolumeFormatError(path, f"no array named {wanted!r}; the arrays are: {seen}")
    return VolumeFormatError(path, f"no one-component (scalar) array; the arrays are: {seen}")


# ---------------------------------------------------------------------------------------------
# legacy .vtk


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
    buf = _map_file(path)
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
    arrays: list[_Array] = []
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
            w, h, d = _grid_dims(path, dims, cells)
            if count != w * h * d:
                raise VolumeFormatError(path, f"{key} {count} does not match DIMENSIONS {dims}")
        elif key in ("SCALARS", "FIELD", "VECTORS", "NORMALS", "TENSORS", "TEXTURE_COORDINATES",
                     "COLOR_SCALARS", "LOOKUP_TABLE"):
            if not count:
                raise VolumeFormatError(path, f"{key} outside POINT_DATA or CELL_DATA")
            found = _legacy_attribute(cursor, key, count, cells, arrays, wanted)
            if found is not None:
                data, name = found
                w, h, d = _grid_dims(path, dims, cells)
                meta = {"origin": origin, "array": name, "cell_data": cells, "encoding": mode.lower(),
                        "dataset": dataset, "vtk_version": version}
                return make_volume(path, data.reshape(d, h, w), spacing, "vtk", hints, **meta)
        elif key == "METADATA":  # VTK 5.1 may follow an array with lines up to a blank one
            cursor.line()
            while cursor.line():
                pass
        else:
            raise VolumeFormatError(path, f"unexpected legacy VTK keyword {keyword[:30]!r}")
    if dims is None:
        raise VolumeFormatError(path, "legacy VTK file without DIMENSIONS")
    raise _no_array(path, arrays, wanted)


def _legacy_attribute(cursor: _Legacy, key: str, count: int, cells: bool, arrays: list[_Array],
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
            candidate = _Array(name, components, cells) if tuples == count else None
            if candidate is not None:
                arrays.append(candidate)
            chosen = candidate is not None and _pick(path, [candidate], wanted) is candidate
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
        arrays.append(_Array(name, width, cells))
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
    array = _Array(name, components, cells)
    arrays.append(array)
    chosen = _pick(path, [array], wanted) is array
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
# XML .vti


@dataclass
class _Layout:
    """How binary DataArrays of a .vti are framed."""

    big_endian: bool
    header: np.dtype  # of the block header's integers
    compressor: str | None  # "zlib", "lzma" or None


def read_vti(path: str | os.PathLike, array: str | None = None, **hints: Any) -> Volume:
    """Open a VTK XML ImageData (.vti) file."""
    path = Path(path)
    buf = _map_file(path)
    try:
        return _read_xml(path, buf, array, hints)
    finally:
        buf.close()


def _parse_xml(path: Path, text: bytes, complete: bool) -> list[ElementTree.Element]:
    """The elements of the XML part of a .vti (before any appended data), in document order."""
    if b"<!DOCTYPE" in text or b"<!ENTITY" in text:
        raise VolumeFormatError(path, "a .vti file with a DOCTYPE or entities is not accepted")
    parser = ElementTree.XMLPullParser(events=("start",))
    elements = []
    try:
        parser.feed(text)
        if complete:
            parser.close()
        elements = [element for _, element in parser.read_events()]
    except ElementTree.ParseError as exc:
        raise VolumeFormatError(path, f"bad XML in the .vti file: {exc}") from None
    return elements


def _read_xml(path: Path, buf: mmap.mmap, wanted: str | None, hints: dict[str, Any]) -> Volume:
    appended_at = buf.find(b"<AppendedData")
    xml = buf[:appended_at] if appended_at >= 0 else buf[:]
    elements = _parse_xml(path, xml, complete=appended_at < 0)
    if not elements or elements[0].tag != "VTKFile":
        raise VolumeFormatError(path, "not a VTK XML file: no <VTKFile> element")
    root = elements[0]
    if root.get("type") != "ImageData":
        raise VolumeFormatError(path, f"VTK XML type {root.get('type')!r} is not ImageData")
    layout = _layout(path, root)
    images = [e for e in elements if e.tag == "ImageData"]
    pieces = [e for e in elements if e.tag == "Piece"]
    if len(images) != 1 or len(pieces) != 1:
        raise VolumeFormatError(path, f"a .vti with {len(pieces)} pieces: exactly one is supported")
    image = images[0]
    extent = _ints(path, image.get("WholeExtent"), 6, "WholeExtent")
    if _ints(path, pieces[0].get("Extent") or image.get("WholeExtent"), 6, "Extent") != extent:
        raise VolumeFormatError(path, "the piece does not cover the WholeExtent")
    dims = [extent[1] - extent[0] + 1, extent[3] - extent[2] + 1, extent[5] - extent[4] + 1]
    check_dims(path, dims)
    spacing = _floats(path, image.get("Spacing", "1 1 1"), 3, "Spacing")
    origin = _floats(path, image.get("Origin", "0 0 0"), 3, "Origin")
    arrays: list[tuple[_Array, ElementTree.Element]] = []
    for section in (e for e in elements if e.tag in ("PointData", "CellData")):
        for element in section.iter("DataArray"):
            try:
                components = int(element.get("NumberOfComponents", "1"))
            except ValueError:
                raise VolumeFormatError(path, "bad NumberOfComponents") from None
            arrays.append((_Array(element.get("Name", ""), components, section.tag == "CellData"), element))
    chosen = _pick(path, [a for a, _ in arrays], wanted)
    if chosen is None:
        raise _no_array(path, [a for a, _ in arrays], wanted)
    element = next(e for a, e in arrays if a is chosen)
    w, h, d = _grid_dims(path, dims, chosen.cells)
    kind = XML_TYPES.get(element.get("type", ""))
    if kind is None:
        raise VolumeFormatError(path, f"unsupported DataArray type {element.get('type')!r}")
    dtype = np.dtype((">" if layout.big_endian else "<") + kind)
    count = w * h * d
    encoding = element.get("format", "ascii")
    if encoding == "ascii":
        data = _ascii(path, element.text or "", count, dtype)
    elif encoding == "binary":
        text = _BASE64_SPACE.sub(b"", (element.text or "").encode("latin-1"))
        data = _base64_array(path, text, 0, count, dtype, layout)
    elif encoding == "appended":
        data = _appended(path, buf, appended_at, element, count, dtype, layout)
    else:
        raise VolumeFormatError(path, f"unknown DataArray format {encoding!r}")
    # VTK's extent may start anywhere: the box's corner is at origin + start * spacing
    corner = [o + e * s for o, e, s in zip(origin, extent[::2], spacing, strict=True)]
    meta: dict[str, Any] = {"origin": corner, "array": chosen.name, "cell_data": chosen.cells,
                            "encoding": encoding, "compressor": layout.compressor or "none"}
    if image.get("Direction"):
        meta["direction"] = _floats(path, image.get("Direction"), 9, "Direction")
    return make_volume(path, data.reshape(d, h, w), spacing, "vti", hints, **meta)


def _layout(path: Path, root: ElementTree.Element) -> _Layout:
    order = root.get("byte_order", "LittleEndian")
    if order not in ("LittleEndian", "BigEndian"):
        raise VolumeFormatError(path, f"bad byte_order {order!r}")
    header = {"UInt32": "u4", "UInt64": "u8"}.get(root.get("header_type", "UInt32"))
    if header is None:
        raise VolumeFormatError(path, f"bad header_type {root.get('header_type')!r}")
    compressor = root.get("compressor")
    names = {None: None, "": None, "vtkZLibDataCompressor": "zlib", "vtkLZMADataCompressor": "lzma"}
    if compressor not in names:
        raise VolumeFormatError(path, f"unsupported compressor {compressor!r}: zlib or lzma (or none) "
                                "are read; write the file with another vtkXMLImageDataWriter compressor")
    big = order == "BigEndian"
    return _Layout(big, np.dtype((">" if big else "<") + header), names[compressor])


def _ints(path: Path, text: str | None, n: int, what: str) -> list[int]:
    values = _floats(path, text, n, what)
    if any(v != int(v) for v in values):
        raise VolumeFormatError(path, f"bad {what} {text!r}")
    return [int(v) for v in values]


def _floats(path: Path, text: str | None, n: int, what: str) -> list[float]:
    try:
        values = [float(v) for v in (text or "").split()]
    except ValueError:
        raise VolumeFormatError(path, f"bad {what} {text!r}") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise VolumeFormatError(path, f"{what} must be {n} finite numbers, got {text!r}")
    return values


def _ascii(path: Path, text: str, count: int, dtype: np.dtype) -> np.ndarray:
    check_claim(path, count * 8, "the ascii values")
    words = text.split()
    if len(words) < count:
        raise VolumeFormatError(path, f"truncated: {len(words)} ascii values, {count} expected")
    try:
        return np.array(words[:count], dtype=np.float64).astype(dtype.newbyteorder("="))
    except (ValueError, OverflowError):
        raise VolumeFormatError(path, "bad number in the ascii data") from None


def _appended(path: Path, buf: mmap.mmap, appended_at: int, element: ElementTree.Element, count: int,
              dtype: np.dtype, layout: _Layout) -> np.ndarray:
    if appended_at < 0:
        raise VolumeFormatError(path, "an appended DataArray but no <AppendedData>")
    close = buf.find(b">", appended_at)
    marker = buf.find(b"_", close)
    if close < 0 or marker < 0:
        raise VolumeFormatError(path, "truncated <AppendedData>: no '_' before the data")
    tag = buf[appended_at:close].decode("latin-1")
    raw = 'encoding="base64"' not in tag.replace("'", '"')
    try:
        offset = int(element.get("offset", "0"))
    except ValueError:
        raise VolumeFormatError(path, f"bad DataArray offset {element.get('offset')!r}") from None
    start = marker + 1 + offset
    if offset < 0 or start >= len(buf):
        raise VolumeFormatError(path, f"DataArray offset {offset} lies beyond the end of the file")
    if not raw:
        return _base64_array(path, buf, start, count, dtype, layout)
    hsize = layout.header.itemsize
    if layout.compressor is None:
        (nbytes,) = _header_values(path, buf[start:start + hsize], 1, layout)
        if nbytes != count * dtype.itemsize:
            raise VolumeFormatError(path, f"the array holds {nbytes} bytes, {count} {dtype.name} values "
                                    f"need {count * dtype.itemsize}")
        return map_voxels(path, dtype, (count,), start + hsize, exact=False)
    head = _header_values(path, buf[start:start + 3 * hsize], 3, layout)
    sizes_at = start + 3 * hsize
    sizes = _header_values(path, buf[sizes_at:sizes_at + head[0] * hsize], head[0], layout)
    blocks_at = sizes_at + head[0] * hsize
    return _inflate_blocks(path, head, sizes, lambda: buf[blocks_at:blocks_at + sum(sizes)], count,
                           dtype, layout)


def _header_values(path: Path, raw: bytes, n: int, layout: _Layout) -> list[int]:
    if len(raw) < n * layout.header.itemsize:
        raise VolumeFormatError(path, "truncated binary DataArray header")
    return [int(v) for v in np.frombuffer(raw, layout.header, n)]


def _decode(path: Path, text: bytes | mmap.mmap, start: int, nbytes: int) -> tuple[bytes, int]:
    """``nbytes`` decoded from the base64 at ``start`` (a whole number of quads), and where the
    next encoded part starts."""
    chars = 4 * math.ceil(nbytes / 3)
    chunk = bytes(text[start:start + chars])
    try:
        return base64.b64decode(chunk, validate=True)[:nbytes], start + chars
    except (binascii.Error, ValueError):
        raise VolumeFormatError(path, "bad or truncated base64 data") from None


def _base64_array(path: Path, text: bytes | mmap.mmap, start: int, count: int, dtype: np.dtype,
                  layout: _Layout) -> np.ndarray:
    """A base64 DataArray: header and data in one stream when uncompressed; the header, then
    the compressed blocks, each encoded on its own when compressed (as vtkXMLWriter does)."""
    hsize = layout.header.itemsize
    need = count * dtype.itemsize
    if layout.compressor is None:
        check_claim(path, need, "the base64 data")
        decoded, _ = _decode(path, text, start, hsize + need)
        (nbytes,) = _header_values(path, decoded[:hsize], 1, layout)
        if nbytes != need or len(decoded) < hsize + need:
            raise VolumeFormatError(path, f"the array holds {nbytes} bytes ({len(decoded) - hsize} "
                                    f"decoded), {count} {dtype.name} values need {need}")
        return _native(np.frombuffer(decoded, dtype, count, hsize).copy())
    first, _ = _decode(path, text, start, hsize)
    (blocks,) = _header_values(path, first, 1, layout)
    if blocks > need + 1:  # more blocks than bytes: a corrupt header
        raise VolumeFormatError(path, f"bad block count {blocks}")
    header, data_at = _decode(path, text, start, (3 + blocks) * hsize)
    values = _header_values(path, header, 3 + blocks, layout)
    sizes = values[3:]
    check_claim(path, sum(sizes), "the compressed blocks")
    return _inflate_blocks(path, values[:3], sizes, lambda: _decode(path, text, data_at, sum(sizes))[0],
                           count, dtype, layout)


def _inflate_blocks(path: Path, head: list[int], sizes: list[int], read: Any, count: int,
                    dtype: np.dtype, layout: _Layout) -> np.ndarray:
    """The voxels of vtkXMLWriter's compressed blocks: head = (blocks, block size, size of the
    last block or 0 when full), ``read()`` gives the concatenated compressed blocks."""
    blocks, block_size, last = head
    if blocks and (block_size <= 0 or last < 0 or len(sizes) != blocks):
        # a zero block size would make zlib's max_length 0, which means "no limit"
        raise VolumeFormatError(path, f"bad compressed-block header: {blocks} blocks of {block_size} "
                                f"bytes, last {last}, {len(sizes)} sizes")
    need = count * dtype.itemsize
    total = block_size * (blocks - 1) + (last or block_size) if blocks else 0
    if total != need:
        raise VolumeFormatError(path, f"the compressed array inflates to {total} bytes, {count} "
                                f"{dtype.name} values need {need}")
    check_claim(path, need, "the inflated array")
    compressed = read()
    if len(compressed) < sum(sizes):
        raise VolumeFormatError(path, "truncated compressed DataArray")
    out = np.empty(need, np.uint8)
    at = filled = 0
    for k, size in enumerate(sizes):
        want = last if k == blocks - 1 and last else block_size
        engine = zlib.decompressobj() if layout.compressor == "zlib" else lzma.LZMADecompressor()
        try:
            block = engine.decompress(compressed[at:at + size], want)  # at most want: no bombs
        except (zlib.error, lzma.LZMAError) as exc:
            raise VolumeFormatError(path, f"corrupt {layout.compressor} block {k}: {exc}") from None
        if len(block) != want:
            raise VolumeFormatError(path, f"{layout.compressor} block {k} inflates to {len(block)} "
                                    f"bytes, {want} expected")
        out[filled:filled + want] = np.frombuffer(block, np.uint8)
        at += size
        filled += want
    return _native(out.view(dtype))


def _native(data: np.ndarray) -> np.ndarray:
    """Our own buffer in native byte order (swapped in place)."""
    if data.dtype.isnative:
        return data
    return data.byteswap(inplace=True).view(data.dtype.newbyteorder("="))
