"""Writers of VTK image files for the tests, framed as VTK's own writers frame them (checked
against files from vtkStructuredPointsWriter, vtkRectilinearGridWriter and
vtkXMLImageDataWriter where ``vtk`` is installed: tests/test_formats_nifti_vtk.py)."""

from __future__ import annotations

import base64
import lzma
import zlib
from pathlib import Path

import numpy as np

LEGACY_NAMES = {"u1": "unsigned_char", "i1": "char", "u2": "unsigned_short", "i2": "short",
                "u4": "unsigned_int", "i4": "int", "f4": "float", "f8": "double"}
XML_NAMES = {"u1": "UInt8", "i1": "Int8", "u2": "UInt16", "i2": "Int16", "u4": "UInt32", "i4": "Int32",
             "f4": "Float32", "f8": "Float64"}


def _code(data: np.ndarray) -> str:
    return data.dtype.kind + str(data.dtype.itemsize)


def write_legacy(path: Path, arrays: dict[str, np.ndarray], spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0),
                 binary: bool = False, rectilinear: bool = False, cells: bool = False,
                 coordinates: list[np.ndarray] | None = None) -> None:
    """Arrays of shape (D, H, W) (or (D, H, W, C)) as SCALARS; point data unless ``cells``
    (then the grid has one more point per axis)."""
    first = next(iter(arrays.values()))
    d, h, w = first.shape[:3]
    dims = (w + 1, h + 1, d + 1) if cells else (w, h, d)
    out = [b"# vtk DataFile Version 3.0\n", b"written by the VolRay tests\n",
           b"BINARY\n" if binary else b"ASCII\n",
           f"DATASET {'RECTILINEAR_GRID' if rectilinear else 'STRUCTURED_POINTS'}\n".encode(),
           f"DIMENSIONS {dims[0]} {dims[1]} {dims[2]}\n".encode()]

    def values(data: np.ndarray) -> bytes:
        if binary:
            return np.ascontiguousarray(data, data.dtype.newbyteorder(">")).tobytes() + b"\n"
        return (" ".join(repr(v) for v in data.ravel().tolist()) + "\n").encode()

    if rectilinear:
        coordinates = coordinates or [o + s * np.arange(n, dtype=np.float32)
                                      for o, s, n in zip(origin, spacing, dims, strict=True)]
        for axis, coords in zip("XYZ", coordinates, strict=True):
            out.append(f"{axis}_COORDINATES {coords.size} float\n".encode())
            out.append(values(coords.astype(np.float32)))
    else:
        out.append(("SPACING " + " ".join(repr(float(v)) for v in spacing) + "\n").encode())
        out.append(("ORIGIN " + " ".join(repr(float(v)) for v in origin) + "\n").encode())
    out.append(f"{'CELL_DATA' if cells else 'POINT_DATA'} {w * h * d}\n".encode())
    for name, data in arrays.items():
        components = data.shape[3] if data.ndim == 4 else 1
        out.append(f"SCALARS {name} {LEGACY_NAMES[_code(data)]} {components}\n".encode())
        out.append(b"LOOKUP_TABLE default\n")
        out.append(values(data))
    Path(path).write_bytes(b"".join(out))


def _blocks(raw: bytes, compressor: str, block_size: int) -> tuple[list[int], list[bytes]]:
    chunks = [raw[i:i + block_size] for i in range(0, len(raw), block_size)] or [b""]
    pack = zlib.compress if compressor == "zlib" else lzma.compress
    packed = [pack(c) for c in chunks]
    last = len(chunks[-1]) if len(chunks[-1]) != block_size else 0
    return [len(chunks), block_size, last] + [len(p) for p in packed], packed


def _binary(data: np.ndarray, big: bool, header: str, compressor: str | None, encode: bool,
            block_size: int) -> bytes:
    """One DataArray's bytes (or base64 text) as vtkXMLWriter frames it."""
    order = ">" if big else "<"
    raw = np.ascontiguousarray(data, data.dtype.newbyteorder(order)).tobytes()
    head_type = np.dtype(order + ("u4" if header == "UInt32" else "u8"))
    if compressor is None:
        framed = np.array([len(raw)], head_type).tobytes() + raw
        return base64.b64encode(framed) if encode else framed
    head, packed = _blocks(raw, compressor, block_size)
    head_bytes = np.array(head, head_type).tobytes()
    if encode:  # the header and the blocks are encoded apart
        return base64.b64encode(head_bytes) + base64.b64encode(b"".join(packed))
    return head_bytes + b"".join(packed)


def write_vti(path: Path, arrays: dict[str, np.ndarray], spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0),
              mode: str = "appended", encode: bool = False, compressor: str | None = None,
              header: str = "UInt32", big: bool = False, block_size: int = 1 << 15,
              extent_start=(0, 0, 0), cells: bool = False) -> None:
    """mode: 'ascii', 'binary' (inline base64) or 'appended' (raw, or base64 with ``encode``)."""
    first = next(iter(arrays.values()))
    d, h, w = first.shape[:3]
    points = (w + 1, h + 1, d + 1) if cells else (w, h, d)
    extent = " ".join(f"{s} {s + n - 1}" for s, n in zip(extent_start, points, strict=True))
    attrs = (f'type="ImageData" version="1.0" byte_order="{"BigEndian" if big else "LittleEndian"}" '
             f'header_type="{header}"')
    if compressor:
        attrs += f' compressor="{ {"zlib": "vtkZLibDataCompressor", "lzma": "vtkLZMADataCompressor"}[compressor]}"'
    section = "CellData" if cells else "PointData"
    lines = ['<?xml version="1.0"?>', f"<VTKFile {attrs}>",
             f'  <ImageData WholeExtent="{extent}" Origin="{" ".join(map(str, origin))}" '
             f'Spacing="{" ".join(map(str, spacing))}">', f'    <Piece Extent="{extent}">', f"      <{section}>"]
    appended = b""
    for name, data in arrays.items():
        components = data.shape[3] if data.ndim == 4 else 1
        tag = (f'        <DataArray type="{XML_NAMES[_code(data)]}" Name="{name}" '
               f'NumberOfComponents="{components}" format="{mode}"')
        if mode == "ascii":
            lines += [tag + ">", " ".join(repr(v) for v in data.ravel().tolist()), "        </DataArray>"]
        elif mode == "binary":
            lines += [tag + ">", _binary(data, big, header, compressor, True, block_size).decode(),
                      "        </DataArray>"]
        else:
            lines.append(tag + f' offset="{len(appended)}"/>')
            appended += _binary(data, big, header, compressor, encode, block_size)
    lines += [f"      </{section}>", "    </Piece>", "  </ImageData>"]
    text = ("\n".join(lines) + "\n").encode()
    if mode == "appended":
        text += f'  <AppendedData encoding="{"base64" if encode else "raw"}">\n   _'.encode() + appended
        text += b"\n  </AppendedData>\n"
    Path(path).write_bytes(text + b"</VTKFile>\n")
