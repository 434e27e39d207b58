"""Raw voxel files: a headerless W x H x D grid (x fastest) of one type, memory-mapped.

The one implementation of raw reading: ``read_raw`` for callers that know the layout, the
sidecar module (hints, .dat headers, telling file names) and the add-on's defaults use it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import MAX_CHANNELS, Channel, Volume
from ._common import DTYPE_NAMES, check_dims, check_spacing, regular_file, voxel_dtype
from .header import VolumeHeader, volume_from_header
from .voxels import VoxelLayout

DTYPES = ("uint8", "uint16", "float32", "int8", "int16", "float64")  # the types a user picks
DEFAULT_DTYPE = "uint8"  # what a raw file is read as when its type is not given
DEFAULT_BYTE_ORDER = "little"
BYTE_ORDERS = ("little", "big")


def raw_dtype(path: object, dtype: str | np.dtype = DEFAULT_DTYPE,
              byte_order: str = DEFAULT_BYTE_ORDER) -> np.dtype:
    """The voxel type for a raw file: a name (``DTYPES`` or any spelling in DTYPE_NAMES) or a
    NumPy dtype whose byte order wins."""
    if isinstance(dtype, np.dtype):
        return dtype
    if byte_order not in BYTE_ORDERS:
        raise VolumeFormatError(path, f"byte order must be 'little' or 'big', got {byte_order!r}")
    if str(dtype).lower() not in DTYPE_NAMES:
        raise VolumeFormatError(path, f"unknown dtype {dtype!r}; expected one of "
                                f"{', '.join(DTYPES)} (or uint32, int32)")
    return voxel_dtype(path, str(dtype), big_endian=byte_order == "big")


def read_raw_header(path: str | os.PathLike, dims: Any, dtype: str | np.dtype = DEFAULT_DTYPE,
                    byte_order: str = DEFAULT_BYTE_ORDER,
                    spacing: Any = (1.0, 1.0, 1.0), offset: int = 0, fmt: str = "raw",
                    header: Path | None = None, channels: int = 1, **metadata: Any) -> VolumeHeader:
    """The header of a raw file of ``dims`` voxels of ``dtype`` after ``offset`` bytes;
    ``channels``: values a voxel, interleaved (each voxel's channels together).

    ``header``: the file that described the layout (a .dat), named by errors about it and
    the path of the Volume; the raw file is then its data file.
    """
    path = Path(path)
    named = header or path
    dt = raw_dtype(named, dtype, byte_order)
    offset = int(offset)
    if offset < 0:
        raise VolumeFormatError(named, f"offset must not be negative, got {offset}")
    regular_file(path)
    w, h, d = check_dims(named, dims)
    if isinstance(channels, bool) or not isinstance(channels, (int, np.integer)) or not 1 <= channels <= MAX_CHANNELS:
        raise VolumeFormatError(named, f"channels must be an integer in 1..{MAX_CHANNELS}, got {channels!r}")
    layout = VoxelLayout(path, (w * channels, h, d), dt, offset=offset)
    meta = {**({"byte_offset": offset} if offset else {}),
            **({"data_file": str(path)} if header else {}), **metadata}
    named_channels = tuple(Channel(f"channel {i + 1}") for i in range(channels)) if channels > 1 else ()
    return VolumeHeader(named, fmt, (w, h, d), dt, check_spacing(named, spacing),
                        layout.nbytes, meta, (layout,), named_channels)


def read_raw(
    path: str | os.PathLike,
    dims: tuple[int, int, int],
    dtype: str = DEFAULT_DTYPE,
    byte_order: str = DEFAULT_BYTE_ORDER,
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
    offset: int = 0,
    window: tuple[float, float] | None = None,
) -> Volume:
    """Open a headerless file of W*H*D voxels, x fastest. Memory-mapped: no copy for native data."""
    header = read_raw_header(path, dims, dtype, byte_order, spacing, offset)
    return volume_from_header(header, {"window": window})
