"""OpenVDB grids, densified over their active bounding box (needs the ``openvdb`` module).

``openvdb`` comes with Blender's Python; outside Blender it is looked for as a pip/conda
module, then as the copy bundled inside the ``bpy`` wheel (found on disk, bpy not imported).
"""

from __future__ import annotations

import glob
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import check_dims, make_volume

# value type -> the array type copyToArray fills for it
_SCALAR_TYPES = {"float": np.float32, "double": np.float64, "int32": np.int32,
                 "int64": np.int64, "bool": np.bool_}
_SLAB = 16  # z-slices densified per copyToArray call: one slab is the only extra memory


def find_openvdb() -> ModuleType | None:
    """The openvdb module, or None when there is none."""
    for name in ("openvdb", "pyopenvdb"):
        try:
            return __import__(name)
        except ImportError:
            pass
    spec = importlib.util.find_spec("bpy")  # locates the wheel; does not import bpy
    if spec is None or not spec.origin:
        return None
    root = os.path.dirname(spec.origin)
    found = glob.glob(os.path.join(root, "*", "python", "lib", "python3*", "site-packages",
                                   "openvdb*.so")) + \
        glob.glob(os.path.join(root, "*", "python", "lib", "site-packages", "openvdb*.pyd"))
    for so in found:
        try:
            mod_spec = importlib.util.spec_from_file_location("openvdb", so)
            if mod_spec is None or mod_spec.loader is None:
                continue
            module = importlib.util.module_from_spec(mod_spec)
            mod_spec.loader.exec_module(module)
        except (ImportError, OSError):
            continue
        sys.modules["openvdb"] = module
        return module
    return None


def read_vdb(path: str | os.PathLike, grid: str | None = None, **hints: Any) -> Volume:
    """Open one scalar grid of a .vdb file ('density' if there is one, else the first)."""
    path = Path(path)
    vdb = find_openvdb()
    if vdb is None:
        raise VolumeFormatError(path, "reading OpenVDB needs the openvdb Python module "
                                "(it comes with Blender; elsewhere install openvdb)")
    try:
        infos = vdb.readAllGridMetadata(str(path))
        scalar = [g for g in infos if g.valueTypeName in _SCALAR_TYPES]
        if grid is None:
            names = [g.name for g in scalar]
            if not names:
                kinds = ", ".join(f"{g.name} ({g.valueTypeName})" for g in infos) or "none"
                raise VolumeFormatError(path, f"no scalar grid in the file (grids: {kinds})")
            grid = "density" if "density" in names else names[0]
        g = vdb.read(str(path), grid)
        if g.valueTypeName not in _SCALAR_TYPES:
            raise VolumeFormatError(path, f"grid {grid!r} holds {g.valueTypeName}, not scalars")
        if g.activeVoxelCount() == 0:
            raise VolumeFormatError(path, f"grid {grid!r} has no active voxels")
        lo, hi = (tuple(int(v) for v in c) for c in g.evalActiveVoxelBoundingBox())
        nx, ny, nz = check_dims(path, [h - lo_ + 1 for lo_, h in zip(lo, hi, strict=True)])
        kind = np.uint8 if g.valueTypeName == "bool" else np.float32
        data = np.empty((nz, ny, nx), dtype=kind)
        for z0 in range(0, nz, _SLAB):
            depth = min(_SLAB, nz - z0)
            # copyToArray fills array[i, j, k] = grid(lo + (i, j, k)), x first: C order only
            slab = np.full((nx, ny, depth), g.background,
                           dtype=_SCALAR_TYPES[g.valueTypeName])
            g.copyToArray(slab, ijk=(lo[0], lo[1], lo[2] + z0))
            data[z0:z0 + depth] = slab.transpose(2, 1, 0)
        spacing = tuple(abs(float(v)) for v in g.transform.voxelSize())
    except VolumeFormatError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise VolumeFormatError(path, f"cannot read the OpenVDB file: {exc}") from None
    return make_volume(path, data, spacing, "vdb", hints, grid=grid,
                       index_min=list(lo), background=float(g.background))
