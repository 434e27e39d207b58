"""VTK XML image data (.vti), parsed here (VTK itself is not a runtime dependency):
``ImageData`` with one piece; DataArrays inline (ascii, or base64 "binary") or appended (raw or
base64), uncompressed or compressed by vtkZLibDataCompressor or vtkLZMADataCompressor, UInt32 or
UInt64 block headers, either byte order.

The first one-component array of the point data, else of the cell data, is the volume unless
the hint ``array`` names one (core/io/vtk_arrays.py). Uncompressed binary voxels are
memory-mapped; compressed blocks are inflated into one array whose size is checked against the
memory budget first.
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
from .vtk_arrays import VtkArray, channel_array, channels_of, grid_dims, map_file, no_array, pick_array

XML_TYPES = {"Int8": "i1", "UInt8": "u1", "Int16": "i2", "UInt16": "u2", "Int32": "i4", "UInt32": "u4",
             "Int64": "i8", "UInt64": "u8", "Float32": "f4", "Float64": "f8"}
_BASE64_SPACE = re.compile(rb"\s+")


@dataclass
class _Layout:
    """How binary DataArrays of a .vti are framed."""

    big_endian: bool
    header: np.dtype  # of the block header's integers
    compressor: str | None  # "zlib", "lzma" or None


def read_vti(path: str | os.PathLike, array: str | None = None, **hints: Any) -> Volume:
    """Open a VTK XML ImageData (.vti) file."""
    path = Path(path)
    buf = map_file(path)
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
    arrays: list[tuple[VtkArray, ElementTree.Element]] = []
    for section in (e for e in elements if e.tag in ("PointData", "CellData")):
        for element in section.iter("DataArray"):
            try:
                components = int(element.get("NumberOfComponents", "1"))
            except ValueError:
                raise VolumeFormatError(path, "bad NumberOfComponents") from None
            arrays.append((VtkArray(element.get("Name", ""), components, section.tag == "CellData"), element))
    chosen = pick_array(path, [a for a, _ in arrays], wanted)
    if chosen is None and wanted is None:
        chosen = channel_array([a for a, _ in arrays])
    if chosen is None:
        raise no_array(path, [a for a, _ in arrays], wanted)
    element = next(e for a, e in arrays if a is chosen)
    w, h, d = grid_dims(path, dims, chosen.cells)
    kind = XML_TYPES.get(element.get("type", ""))
    if kind is None:
        raise VolumeFormatError(path, f"unsupported DataArray type {element.get('type')!r}")
    dtype = np.dtype((">" if layout.big_endian else "<") + kind)
    count = w * h * d * chosen.components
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
    return make_volume(path, data.reshape(d, h, w, chosen.components), spacing, "vti", hints,
                       channels=channels_of(chosen), **meta)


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
