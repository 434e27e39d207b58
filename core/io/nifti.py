"""NIfTI-1 and NIfTI-2 volumes (.nii, .nii.gz), the header parsed by nibabel.

The voxels of an uncompressed .nii are memory-mapped at the header's vox_offset; a .nii.gz is
inflated one time point at a time into one array. The storage axes are mapped onto the box
with nibabel's ``io_orientation`` of the qform/sform: box x, y, z run along R, A, S as closely
as an axis-aligned box can (axis flips and permutations; a rotation is recorded in the
metadata, not resampled); a file with neither sform_code nor qform_code states no orientation
and keeps its storage order. Spacing is pixdim in millimetres (xyzt_units converted),
scl_slope/scl_inter are applied (the result is then float32), and a 4D file is read at one
time point (hint ``time_index``, default 0).
"""

from __future__ import annotations

import gzip
import io
import math
import os
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import MAX_CHANNELS, Volume
from ._common import check_dims, make_volume, time_point
from ._modules import require
from .voxels import map_voxels

# millimetres per spatial unit of xyzt_units, as nibabel names them
MM_PER_UNIT = {"meter": 1000.0, "mm": 1.0, "micron": 1e-3, "unknown": 1.0}
GZIP_MAGIC = b"\x1f\x8b"


def is_nifti_header(head: bytes) -> bool:
    """Whether the first bytes of a (decompressed) file are a NIfTI-1 or NIfTI-2 header."""
    return head[344:348] == b"n+1\0" or head[4:12] == b"n+2\0\r\n\x1a\n"


def sniff(path: Path, head: bytes) -> bool:
    """Whether ``path``, whose first bytes are ``head``, is a NIfTI file (gzipped or not)."""
    return is_nifti_header(head) or (head.startswith(GZIP_MAGIC) and sniff_gzip(path))


def sniff_gzip(path: Path) -> bool:
    """Whether ``path`` is a gzip file holding a NIfTI header."""
    try:
        with gzip.open(path, "rb") as fh:
            return is_nifti_header(fh.read(348))
    except (OSError, EOFError, zlib.error):
        return False


def read_nifti(path: str | os.PathLike, time_index: int = 0, **hints: Any) -> Volume:
    """Open a .nii or .nii.gz volume at time point ``time_index``; see the module's docstring."""
    path = Path(path)
    nib = require("nibabel", path, "NIfTI")
    try:
        with open(path, "rb") as fh:
            compressed = fh.read(2) == GZIP_MAGIC
        header = _load_header(nib, path, compressed)
        shape = tuple(int(v) for v in header.get_data_shape())
        dtype = np.dtype(header.get_data_dtype())
        offset = int(header.get_data_offset())
        slope, intercept = header.get_slope_inter()
        xyz_unit, _ = header.get_xyzt_units()
        zooms = [float(v) for v in header.get_zooms()[:3]]
        # with neither code set the file states no orientation (NIfTI's "method 1"); nibabel would
        # then give Analyze's x-flipped affine
        oriented = int(header["sform_code"]) > 0 or int(header["qform_code"]) > 0
        affine = np.asarray(header.get_best_affine(), dtype=np.float64) if oriented else None
        version = 2 if isinstance(header, nib.Nifti2Header) else 1
        description = header["descrip"].tobytes().split(b"\0")[0].decode("latin-1").strip()
    except VolumeFormatError:
        raise
    except Exception as exc:  # nibabel's many ways to refuse a header
        raise VolumeFormatError(path, f"not a readable NIfTI header ({type(exc).__name__}: {exc})") from None
    # a fifth axis (NIfTI's vector dimension) of 2..MAX_CHANNELS values is the volume's channels
    vector = shape[4] if len(shape) > 4 else 1
    if (len(shape) > 5 and any(v != 1 for v in shape[5:])) or vector > MAX_CHANNELS:
        raise VolumeFormatError(path, f"a NIfTI image of shape {shape} is not a volume of 1..{MAX_CHANNELS} channels")
    spatial = list(shape[:3]) + [1] * (3 - min(len(shape), 3))
    w, h, d = check_dims(path, spatial)
    frames = shape[3] if len(shape) > 3 else 1
    t = time_point(path, time_index, frames)
    if dtype.fields is not None or dtype.kind not in "iuf" or dtype.itemsize > 8:
        raise VolumeFormatError(path, f"NIfTI voxel type {dtype} is not a scalar type VolRay reads")
    scaled = slope is not None and (slope, intercept or 0.0) != (1.0, 0.0)
    if scaled and not (math.isfinite(slope) and math.isfinite(intercept or 0.0)):
        raise VolumeFormatError(path, f"bad NIfTI scl_slope/scl_inter {slope}, {intercept}")
    count = w * h * d
    check_claim(path, vector * count * max(dtype.itemsize, 4 if scaled else 1), "one NIfTI time point")
    if offset < 0:
        raise VolumeFormatError(path, f"bad NIfTI vox_offset {offset}")
    if compressed:
        data = np.stack([_inflate_frame(path, offset + (c * frames + t) * count * dtype.itemsize, count,
                                        dtype).reshape(d, h, w) for c in range(vector)], axis=-1)
    else:
        data = np.moveaxis(map_voxels(path, dtype, (vector, frames, d, h, w), offset, exact=False)[:, t], 0, -1)
    if vector == 1:
        data = data[..., 0]
    if scaled:
        values = np.empty(data.shape, np.float32)
        np.multiply(data, np.float32(slope), out=values, casting="unsafe")
        values += np.float32(intercept or 0.0)
        data = values
    unit = xyz_unit if xyz_unit in MM_PER_UNIT else "unknown"
    # an axis of one voxel (a 2D image) may leave its pixdim 0; any other must be positive
    spacing = [abs(z) * MM_PER_UNIT[unit] if z or n > 1 else 1.0
               for z, n in zip(zooms + [1.0] * (3 - len(zooms)), (w, h, d), strict=True)]
    if not all(math.isfinite(v) and v > 0 for v in spacing):
        raise VolumeFormatError(path, f"bad NIfTI pixdim {zooms}: the voxel sizes must be positive")
    meta: dict[str, Any] = {"nifti_version": version, "unit": "mm", "file_unit": unit, "compressed": compressed,
                            "box_axes": "storage", "time_index": t, "time_points": frames}
    if affine is not None:
        data, spacing, meta["box_axes"] = _to_box(nib, data, spacing, affine)
        meta.update(storage_axes="".join(_axis_codes(nib, affine)), affine=affine.tolist())
    if scaled:
        meta["rescale_slope"], meta["rescale_intercept"] = float(slope), float(intercept or 0.0)
    if description:
        meta["description"] = description
    return make_volume(path, data, spacing, "nifti", hints, **meta)


def _load_header(nib: Any, path: Path, compressed: bool) -> Any:
    """The Nifti1Header or Nifti2Header of the file (nibabel picks the version by sizeof_hdr)."""
    opener = gzip.open if compressed else open
    with opener(path, "rb") as fh:
        head = fh.read(540)
    if not is_nifti_header(head):
        raise VolumeFormatError(path, "not a NIfTI file: no 'n+1' or 'n+2' magic (a .hdr/.img pair "
                                "is not supported)")
    kind = nib.Nifti2Header if head[4:8] == b"n+2\0" else nib.Nifti1Header
    size = kind.sizeof_hdr
    if len(head) < size:
        raise VolumeFormatError(path, f"truncated: a NIfTI header needs {size} bytes, the file has {len(head)}")
    # check=False: nibabel would repair a bad header (pixdim 0 becomes 1) and log about it;
    # the reader refuses what it cannot trust instead
    return kind.from_fileobj(io.BytesIO(head[:size]), check=False)


def time_points(path: str | os.PathLike) -> int:
    """The time points of a NIfTI file (1 for a 3D one), from its header alone."""
    path = Path(path)
    nib = require("nibabel", path, "NIfTI")
    with open(path, "rb") as fh:
        compressed = fh.read(2) == GZIP_MAGIC
    try:
        shape = tuple(int(v) for v in _load_header(nib, path, compressed).get_data_shape())
    except VolumeFormatError:
        raise
    except Exception as exc:  # nibabel's many ways to refuse a header
        raise VolumeFormatError(path, f"not a readable NIfTI header ({type(exc).__name__}: {exc})") from None
    return shape[3] if len(shape) > 3 else 1


def _inflate_frame(path: Path, start: int, count: int, dtype: np.dtype) -> np.ndarray:
    """``count`` voxels at byte ``start`` of the decompressed stream, in one new array."""
    out = np.empty(count, dtype)
    view = memoryview(out.view(np.uint8))
    filled = 0
    try:
        with gzip.open(path, "rb") as fh:
            fh.seek(start)
            while filled < len(view):
                got = fh.readinto(view[filled:])
                if not got:
                    break
                filled += got
    except (OSError, EOFError, zlib.error) as exc:
        raise VolumeFormatError(path, f"corrupt gzip data: {exc}") from None
    if filled < len(view):
        raise VolumeFormatError(path, f"truncated: the gzip data holds {filled} of the {len(view)} "
                                "bytes of voxels the header states")
    return out if dtype.isnative else out.byteswap(inplace=True).view(dtype.newbyteorder("="))


def _axis_codes(nib: Any, affine: np.ndarray) -> tuple[str, ...]:
    try:
        return tuple(c or "?" for c in nib.orientations.aff2axcodes(affine))
    except Exception:  # a degenerate affine has no axis codes
        return ("?", "?", "?")


def _to_box(nib: Any, data: np.ndarray, spacing: list[float],
            affine: np.ndarray) -> tuple[np.ndarray, list[float], str]:
    """(D, H, W) data, spacing and axis names with box x, y, z along R, A, S where the affine
    says so; storage order where it is degenerate. Flips and transposes only: views."""
    try:
        ornt = nib.orientations.io_orientation(affine)
    except Exception:
        ornt = np.full((3, 2), np.nan)
    if not np.isfinite(ornt).all():
        return data, spacing, "storage"
    channels = tuple(range(3, data.ndim))  # a channel axis stays last
    storage = data.transpose(2, 1, 0, *channels)  # (i, j, k): the file's axes, x first
    ras = nib.orientations.apply_orientation(storage, ornt)
    box_spacing = [0.0, 0.0, 0.0]
    for axis, (target, _) in enumerate(ornt):
        box_spacing[int(target)] = spacing[axis]
    return ras.transpose(2, 1, 0, *channels), box_spacing, "RAS"
