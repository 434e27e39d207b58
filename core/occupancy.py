"""Empty-space skipping: which bricks of the volume the transfer function leaves invisible.

A brick covers BRICK^3 voxels; its value range includes the one-voxel apron that trilinear
samples inside it read. A brick is empty when the tabulated extinction is zero at every table
node that the range touches (the GPU interpolates the table linearly), so every segment whose
two ends lie in the brick contributes exactly nothing, in all three classifications.
"""

from __future__ import annotations

import numpy as np

BRICK = 8


def _axis_range(a: np.ndarray, axis: int, brick: int) -> tuple[np.ndarray, np.ndarray]:
    n = a.shape[axis]
    starts = np.arange(0, n, brick)
    lo = np.minimum.reduceat(a, starts, axis=axis)
    hi = np.maximum.reduceat(a, starts, axis=axis)
    # the apron: voxel k*B - 1 before and (k+1)*B after each brick, clamped to the edge
    for idx in (np.maximum(starts - 1, 0), np.minimum(starts + brick, n - 1)):
        edge = np.take(a, idx, axis=axis)
        lo, hi = np.minimum(lo, edge), np.maximum(hi, edge)
    return lo, hi


def brick_ranges(data: np.ndarray, brick: int = BRICK) -> tuple[np.ndarray, np.ndarray]:
    """Min and max data value per brick, arrays of shape ceil(shape / brick) (z, y, x)."""
    lo = hi = np.asarray(data)
    for axis in (2, 1, 0):  # min/max over a box is separable
        lo, _ = _axis_range(lo, axis, brick)
        _, hi = _axis_range(hi, axis, brick)
    return lo.astype(np.float64), hi.astype(np.float64)


def occupancy(lo: np.ndarray, hi: np.ndarray, window: tuple[float, float], extinction: np.ndarray) -> np.ndarray:
    """uint8 (z, y, x): 255 where a brick can be visible, 0 where it is empty for this table."""
    n = extinction.shape[0]
    w0, w1 = window
    s_lo = np.clip((lo - w0) / (w1 - w0), 0.0, 1.0) * (n - 1)
    s_hi = np.clip((hi - w0) / (w1 - w0), 0.0, 1.0) * (n - 1)
    first = np.floor(s_lo).astype(np.int64)
    last = np.minimum(np.ceil(s_hi).astype(np.int64), n - 1)
    visible_before = np.concatenate([[0], np.cumsum(extinction > 0)])  # visible nodes below i
    visible = visible_before[last + 1] - visible_before[first] > 0
    return np.where(visible, 255, 0).astype(np.uint8)
