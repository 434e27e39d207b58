"""Raw voxel files: explicit dims, dtype, byte order and spacing, memory-mapped."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import to_supported

DTYPES = {"uint8": np.uint8, "uint16": np.uint16, "float32": np.float32,
          "int8": np.int8, "int16": np.int16, "float64": np.float64}


def parse_dtype(path: str | os.PathLike, dtype: str, byte_order: str = "little") -> np.dtype:
    if dtype not in DTYPES:
        raise VolumeFormatError(path, f"unknown dtype {dtype!r}; expected one of {', '.join(DTYPES)}")
    if byte_order not in ("little", "big"):
        raise VolumeFormatError(path, f"byte order must be 'little' or 'big', got {byte_order!r}")
    return np.dtype(DTYPES[dtype]).newbyteorder("<" if byte_order == "little" else ">")


def read_raw(
    path: str | os.PathLike,
    dims: tuple[int, int, int],
    dtype: str = "uint8",
    byte_order: str = "little",
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
    offset: int = 0,
    window: tuple[float, float] | None = None,
) -> Volume:
    """Open a headerless file of W*H*D voxels, x fastest. Memory-mapped: no copy for native data."""
    path = Path(path)
    if not path.is_file():
        raise VolumeFormatError(path, "no such file")
    try:
        w, h, d = (int(v) for v in dims)
    except (TypeError, ValueError):
        raise VolumeFormatError(path, f"dims must be three integers W H D, got {dims!r}") from None
    if min(w, h, d) < 1 or max(w, h, d) > 65536:
        raise VolumeFormatError(path, f"absurd dims {w} x {h} x {d}")
    dt = parse_dtype(path, dtype, byte_order)
    need = w * h * d * dt.itemsize
    have = path.stat().st_size - offset
    if have < need:
        raise VolumeFormatError(
            path, f"truncated: {w}x{h}x{d} {dtype} needs {need} bytes, the file has {max(have, 0)}"
        )
    if have > need:
        raise VolumeFormatError(
            path, f"size mismatch: {w}x{h}x{d} {dtype} needs {need} bytes, the file has {have}; "
            "check dims and dtype"
        )
    data = np.memmap(path, dtype=dt, mode="r", offset=offset, shape=(d, h, w))
    data, extra = to_supported(path, data)
    return Volume(data, spacing=spacing, window=window, name=path.name,
                  metadata={"path": str(path), "format": "raw", **extra},
                  value_offset=float(extra.get("value_offset", 0)))
