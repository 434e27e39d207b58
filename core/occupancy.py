"""Empty-space skipping: which bricks of the volume the transfer function leaves invisible.

A brick covers BRICK^3 voxels; its value range includes the one-voxel apron that trilinear
samples inside it read. A brick is empty when the tabulated extinction is zero at every table
node that the range touches (the GPU interpolates the table linearly), so every segment whose
two ends lie in the brick contributes exactly nothing, in all three classifications.

A brick is free when the range over it and its 26 neighbours is empty too: a segment that starts
(or, back to front, ends) in it and is no longer than a brick ends in a neighbour, so it adds
nothing either, and the ray caster jumps free bricks without fetching a sample in them.
"""

from __future__ import annotations

import numpy as np

BRICK = 8
# skip_levels(): what the ray caster's occupancy texture holds per brick (raycast.glsl reads
# these as 1.0, 0.5 and 0.0)
VISIBLE, EMPTY, FREE = 255, 128, 0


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


def _neighbourhood(a: np.ndarray, reduce: np.ufunc) -> np.ndarray:
    """reduce (np.minimum or np.maximum) over each brick's 3 x 3 x 3 neighbourhood, clamped at
    the edges (separable, as brick_ranges)."""
    for axis in range(3):
        padded = np.moveaxis(np.pad(a, [(1, 1) if i == axis else (0, 0) for i in range(3)], mode="edge"), axis, 0)
        a = np.moveaxis(reduce(reduce(padded[:-2], padded[1:-1]), padded[2:]), 0, axis)
    return a


def skip_levels(lo: np.ndarray, hi: np.ndarray, window: tuple[float, float], extinction: np.ndarray) -> np.ndarray:
    """uint8 (z, y, x): VISIBLE where occupancy() says a brick can be seen, FREE where its
    neighbourhood's range is empty as well, EMPTY elsewhere."""
    visible = occupancy(lo, hi, window, extinction) > 0
    near = occupancy(_neighbourhood(lo, np.minimum), _neighbourhood(hi, np.maximum), window, extinction) > 0
    return np.where(visible, VISIBLE, np.where(near, EMPTY, FREE)).astype(np.uint8)
