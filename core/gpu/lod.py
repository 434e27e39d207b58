"""Levels of detail of a volume for a GPU that cannot hold it whole: each level halves every
axis by a 2 x 2 x 2 box filter (an odd last voxel is averaged with itself), so level L has
ceil(n / 2^L) voxels per axis. The texture still spans the volume's box: its spacing grows by
n / ceil(n / 2^L) per axis."""

from __future__ import annotations

import numpy as np

from ..limits import check_claim


def level_dims(dims: tuple[int, ...], level: int) -> tuple[int, ...]:
    return tuple(-(-n // (1 << level)) for n in dims)


def level_spacing(spacing: tuple[float, ...], dims: tuple[int, ...], level: int) -> tuple[float, ...]:
    """The spacing that keeps the box of ``dims`` x ``spacing`` at ``level``."""
    return tuple(s * n / m for s, n, m in zip(spacing, dims, level_dims(dims, level), strict=True))


def texture_bytes(dims: tuple[int, ...], dtype: np.dtype) -> int:
    return int(np.prod(dims, dtype=np.int64)) * np.dtype(dtype).itemsize


def _halve(data: np.ndarray, axis: int) -> np.ndarray:
    n = data.shape[axis]
    even = np.take(data, np.arange(0, n, 2), axis=axis).astype(np.float32)
    odd = np.take(data, np.minimum(np.arange(1, n + 1, 2), n - 1), axis=axis)  # the last pairs itself
    even += odd
    even *= 0.5
    return even


def downsample(data: np.ndarray, level: int, name: object = "the volume") -> np.ndarray:
    """``data`` (z, y, x) box-filtered to ``level``, in its own dtype (integers rounded)."""
    check_claim(name, texture_bytes(level_dims(data.shape, 1), np.float32) * 2, "the level-of-detail copy")
    out = data
    for _ in range(level):
        for axis in range(3):
            if out.shape[axis] > 1:
                out = _halve(out, axis)
    if data.dtype.kind in "iu":
        info = np.iinfo(data.dtype)
        return np.clip(np.rint(out), info.min, info.max).astype(data.dtype)
    return np.asarray(out, dtype=data.dtype)
