"""OpenVDB grids, densified over their active bounding box (needs the ``openvdb`` module).

``openvdb`` comes with Blender's Python; outside Blender it is looked for as a pip/conda
module, then as the copy bundled inside the ``bpy`` wheel (found on disk, bpy not imported).
"""

from __future__ import annotations

import os
import struct
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any, BinaryIO

import numpy as np

from ..bundled import import_bundled
from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import Volume
from ._common import check_dims, check_spacing, make_volume, one_line, regular_file
from .header import VolumeHeader

# value type -> the array type copyToArray fills for it
_SCALAR_TYPES = {"float": np.float32, "double": np.float64, "int32": np.int32,
                 "int64": np.int64, "bool": np.bool_}
_SLAB = 16  # z-slices densified per copyToArray call: one slab is the only extra memory
# address space openvdb may take beyond the claim while it reads (its own buffers, a thread)
_READ_SLACK = 512 << 20


_MIN_VERSION = 222  # OpenVDB 3 and later (per-grid compression): older files are not checked


class _Fields:
    """Reads the fixed-layout parts of a .vdb file with every length checked against the
    file's size first."""

    def __init__(self, path: Path, fh: BinaryIO, size: int) -> None:
        self.path, self.fh, self.size = path, fh, size

    def take(self, n: int) -> bytes:
        if n < 0 or self.fh.tell() + n > self.size:
            raise VolumeFormatError(self.path, "damaged OpenVDB file: a field runs past its end")
        return self.fh.read(n)

    def number(self, code: str) -> int:
        return struct.unpack("<" + code, self.take(struct.calcsize(code)))[0]

    def text(self) -> str:
        raw = self.take(self.number("I"))
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise VolumeFormatError(self.path, "damaged OpenVDB file: a name that is not "
                                    "UTF-8 text") from None

    def metadata(self) -> None:
        count = self.number("i")
        if not 0 <= count <= self.size:
            raise VolumeFormatError(self.path, f"damaged OpenVDB file: {count} metadata entries")
        for _ in range(count):
            self.text()
            kind = self.text()
            value = self.take(self.number("I"))
            if kind == "string":
                try:
                    value.decode("utf-8")
                except UnicodeDecodeError:
                    raise VolumeFormatError(self.path, "damaged OpenVDB file: metadata text "
                                            "that is not UTF-8") from None


def _check_layout(path: Path, size: int) -> None:
    """Walk the file's header, grid descriptors, grid metadata and transform names as
    openvdb will, checking every length and text first: openvdb allocates what a length
    says, and its Python binding aborts the process on text that is not UTF-8."""
    with open(path, "rb") as fh:
        fields = _Fields(path, fh, size)
        if fields.take(8) != b" BDV\0\0\0\0":
            raise VolumeFormatError(path, "not an OpenVDB file")
        version = fields.number("I")
        if version < _MIN_VERSION:
            raise VolumeFormatError(path, f"OpenVDB file version {version} is older than "
                                    f"{_MIN_VERSION}: not read")
        fields.take(8)  # library major, minor
        offsets = fields.take(1) != b"\0"
        fields.take(36)  # the uuid, as text
        fields.metadata()  # the file's own
        if not offsets:
            raise VolumeFormatError(path, "OpenVDB file without grid offsets: not read")
        grids = fields.number("i")
        if not 0 <= grids <= size:
            raise VolumeFormatError(path, f"damaged OpenVDB file: {grids} grids")
        for _ in range(grids):
            fields.text(), fields.text(), fields.text()  # name, type, instance parent
            start, _, end = fields.number("q"), fields.number("q"), fields.number("q")
            if not fh.tell() <= start <= end <= size:
                raise VolumeFormatError(path, "damaged OpenVDB file: a grid lies outside it")
            fh.seek(start)
            fields.take(4)  # compression flags
            fields.metadata()
            fields.text()  # the transform's map type
            fh.seek(end)


def _address_space() -> int | None:
    """Bytes of address space this process maps now (Linux's VmSize), or None."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


@contextmanager
def _allocation_cap(path: Path, nbytes: int) -> Iterator[None]:
    """openvdb trusts the sizes in a file: a 2 KB file can make it allocate gigabytes (a
    string or a compressed chunk claiming them). While it reads, cap this process's address
    space at what it maps now plus ``nbytes``, so such an allocation fails at once (Linux;
    elsewhere there is no cap). The cap is raised again when the read ends. Not inside
    Blender: the cap is process-wide, and Blender's other threads must not meet it (there the
    header walk before this read is the guard)."""
    try:
        import resource
    except ImportError:  # not POSIX
        yield
        return
    if "bpy" in sys.modules:
        yield
        return
    used = _address_space()
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = None if used is None else used + nbytes
    if cap is not None and hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    if cap is None or (soft != resource.RLIM_INFINITY and soft <= cap):
        yield
        return
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    except MemoryError:
        raise VolumeFormatError(path, "openvdb ran past the memory this file may take: a "
                                "size in it is damaged or hostile") from None
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def find_openvdb() -> ModuleType | None:
    """The openvdb module (core.bundled: Blender's, or a pip/conda one), or None when there is none."""
    for name in ("openvdb", "pyopenvdb"):
        try:
            return import_bundled(name)
        except ImportError:
            pass
    return None


def _grid_metadata(path: Path, grid: str | None) -> Any:
    """The metadata of the grid to read ('density' if there is one, else the first scalar
    grid), read without its tree."""
    vdb = find_openvdb()
    if vdb is None:
        raise VolumeFormatError(path, "reading OpenVDB needs the openvdb Python module "
                                "(it comes with Blender; elsewhere install openvdb)")
    size = regular_file(path).st_size
    _check_layout(path, size)
    with _allocation_cap(path, _READ_SLACK + 16 * size):
        infos = vdb.readAllGridMetadata(str(path))
    scalar = {g.name: g for g in infos if g.valueTypeName in _SCALAR_TYPES}
    if grid is None:
        if not scalar:
            kinds = ", ".join(f"{g.name} ({g.valueTypeName})" for g in infos) or "none"
            raise VolumeFormatError(path, f"no scalar grid in the file (grids: {kinds})")
        grid = "density" if "density" in scalar else next(iter(scalar))
    found = next((g for g in infos if g.name == grid), None)
    if found is None:
        raise VolumeFormatError(path, f"no grid named {grid!r} in the file")
    if found.valueTypeName not in _SCALAR_TYPES:
        raise VolumeFormatError(path, f"grid {grid!r} holds {found.valueTypeName}, not scalars")
    return found


def read_vdb_header(path: str | os.PathLike, grid: str | None = None, index_box: Any = None,
                    **hints: Any) -> VolumeHeader:
    """The header of one scalar grid: its active box and type from the file's grid metadata
    (file_bbox_min/max, file_mem_bytes); its tree is not read. ``index_box`` ((x0, y0, z0),
    (x1, y1, z1), inclusive index coordinates) replaces the active box: the frames of a
    sequence densified over one box (core.series)."""
    path = Path(path)
    try:
        info = _grid_metadata(path, grid)
        meta = dict(info.metadata)
        lo, hi = meta.get("file_bbox_min"), meta.get("file_bbox_max")
        tree = meta.get("file_mem_bytes")
        if lo is None or hi is None or tree is None:
            raise VolumeFormatError(path, f"grid {info.name!r} does not state its size "
                                    "(file_bbox_min/max, file_mem_bytes): not read blind")
        lo, hi = tuple(int(v) for v in lo), tuple(int(v) for v in hi)
        tree = int(tree)
        try:
            spacing = tuple(abs(float(v)) for v in info.transform.voxelSize())
        except (AttributeError, RuntimeError, ValueError, TypeError):
            spacing = (1.0, 1.0, 1.0)
    except VolumeFormatError:
        raise
    except (OSError, LookupError, RuntimeError, ValueError, TypeError) as exc:
        raise VolumeFormatError(path, f"cannot read the OpenVDB file: {one_line(exc)}") from None
    if index_box is not None:
        try:
            lo, hi = (tuple(int(v) for v in corner) for corner in index_box)
        except (TypeError, ValueError):
            raise VolumeFormatError(path, f"index_box must be two corners (x, y, z), got {index_box!r}") from None
    if any(h < lo_ for lo_, h in zip(lo, hi, strict=True)):
        raise VolumeFormatError(path, f"grid {info.name!r} has no active voxels")
    dims = check_dims(path, [h - lo_ + 1 for lo_, h in zip(lo, hi, strict=True)])
    dtype = np.dtype(np.uint8 if info.valueTypeName == "bool" else np.float32)
    spacing = check_spacing(path, hints["spacing"] if hints.get("spacing") is not None
                            else spacing)
    claimed = dims[0] * dims[1] * dims[2] * dtype.itemsize + tree
    return VolumeHeader(path, "vdb", dims, dtype, spacing, claimed,
                        {"grid": info.name, "index_min": list(lo), "tree_bytes": tree})


def read_vdb(path: str | os.PathLike, grid: str | None = None, index_box: Any = None, **hints: Any) -> Volume:
    """Open one scalar grid of a .vdb file ('density' if there is one, else the first),
    densified over its active box (or ``index_box``: see read_vdb_header). The box and the
    tree's size are checked against the memory budget from the grid's metadata before
    openvdb reads the tree."""
    path = Path(path)
    header = read_vdb_header(path, grid, index_box, **hints)
    check_claim(path, header.claimed_bytes, "the OpenVDB grid, densified")
    grid = header.metadata["grid"]
    vdb = find_openvdb()
    try:
        with _allocation_cap(path, _READ_SLACK + header.claimed_bytes):
            g = vdb.read(str(path), grid)
        if g.activeVoxelCount() == 0:
            raise VolumeFormatError(path, f"grid {grid!r} has no active voxels")
        lo, hi = (tuple(int(v) for v in c) for c in g.evalActiveVoxelBoundingBox())
        nx, ny, nz = check_dims(path, [h - lo_ + 1 for lo_, h in zip(lo, hi, strict=True)])
        if index_box is not None:  # the box asked for, whatever the grid's own
            lo, (nx, ny, nz) = tuple(header.metadata["index_min"]), header.dims
        elif nx * ny * nz > header.dims[0] * header.dims[1] * header.dims[2]:
            raise VolumeFormatError(path, f"grid {grid!r} is larger than its metadata says")
        data = np.empty((nz, ny, nx), dtype=header.dtype)
        for z0 in range(0, nz, _SLAB):
            depth = min(_SLAB, nz - z0)
            # copyToArray fills array[i, j, k] = grid(lo + (i, j, k)), x first: C order only
            slab = np.full((nx, ny, depth), g.background,
                           dtype=_SCALAR_TYPES[g.valueTypeName])
            g.copyToArray(slab, ijk=(lo[0], lo[1], lo[2] + z0))
            data[z0:z0 + depth] = slab.transpose(2, 1, 0)
    except VolumeFormatError:
        raise
    except (OSError, LookupError, RuntimeError, ValueError, TypeError) as exc:
        raise VolumeFormatError(path, f"cannot read the OpenVDB file: {one_line(exc)}") from None
    return make_volume(path, data, header.spacing, "vdb", hints, grid=grid,
                       index_min=list(lo), background=float(g.background))
