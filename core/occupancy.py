"""Empty-space skipping: which bricks of the volume the transfer function leaves invisible.

A brick covers BRICK^3 voxels; its value range includes the one-voxel apron that trilinear
samples inside it read. A brick is empty when the tabulated extinction is zero at every table
node that the range touches (the GPU interpolates the table linearly), so every segment whose
two ends lie in the brick contributes exactly nothing, in all three classifications.

A brick is free when the range over it and its 26 neighbours is empty too: a segment that starts
(or, back to front, ends) in it and is no longer than a brick ends in a neighbour, so it adds
nothing either, and the ray caster jumps free bricks without fetching a sample in them.

Adaptive steps (pre-integration): a visible brick whose neighbourhood range (over it and its 26
neighbours, as for free bricks) meets only a flat part of the classified TF -- extinction tau
and emission L tau the same, within FLAT_TOLERANCE, at every table node it touches -- gets the
step multiplier MAX_MULTIPLIER. A segment that starts in it and is shorter than a brick ends in
the neighbourhood, and every step of it reads the same table entry c, so a segment of k base
steps is k one-step segments: 1 - (1 - alpha)^k, the colour scaled alike (raycast.glsl).
Bricks flat over their own range only would confine long segments to themselves; on Daisy the
steps taken to align to k and back cost more than they save (llvmpipe), so they take none.
"""

from __future__ import annotations

import numpy as np

BRICK = 8
# skip_levels(): what the ray caster's occupancy texture holds per brick (raycast.glsl reads
# these as 1.0, 0.5 and 0.0)
VISIBLE, EMPTY, FREE = 255, 128, 0
# step_multipliers(): the multiplier of a brick on a flat part of the TF; the others march base
# steps. A power of two, so that the long segments' boundaries of any multiplier up to it are
# boundaries of every coarser one as well (raycast.glsl aligns them to multiples of k).
MAX_MULTIPLIER = 16
# a column of the classified TF (L tau per channel, tau) is flat over a brick's nodes where it
# varies by at most this fraction of its largest value there: each long segment's optical depth
# and emission are then within this fraction of those of the base segments it replaces
FLAT_TOLERANCE = 1e-3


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


def _node_extrema(values: np.ndarray, first: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of ``values`` (n, c) over the rows first..last (inclusive, first <= last) of
    each entry of the index arrays: ufunc.reduceat over the interleaved bounds, every other
    result (a row is appended, as reduceat's bounds must index a row)."""
    padded = np.concatenate([values, values[-1:]])
    bounds = np.stack([first.ravel(), last.ravel() + 1], axis=1).ravel()
    shape = (*first.shape, values.shape[1])
    return (np.minimum.reduceat(padded, bounds)[::2].reshape(shape),
            np.maximum.reduceat(padded, bounds)[::2].reshape(shape))


def _flat(lo: np.ndarray, hi: np.ndarray, window: tuple[float, float], table: np.ndarray,
          preint_size: int) -> np.ndarray:
    """bool per brick: the classified TF is flat over every table node the range lo..hi touches.

    A pre-integration table node (i, j) integrates the TF between s_i and s_j, and the GPU
    interpolates between its nodes, so the range is widened to the pre-integration nodes around
    it and then to the TF nodes around those (exact integer arithmetic)."""
    n = table.shape[0]
    w0, w1 = window
    nodes = preint_size - 1
    first_preint = np.floor(np.clip((lo - w0) / (w1 - w0), 0.0, 1.0) * nodes).astype(np.int64)
    last_preint = np.ceil(np.clip((hi - w0) / (w1 - w0), 0.0, 1.0) * nodes).astype(np.int64)
    first = first_preint * (n - 1) // nodes
    last = np.minimum(-(-last_preint * (n - 1) // nodes), n - 1)
    classified = np.concatenate([table[:, :3] * table[:, 3:], table[:, 3:]], axis=1).astype(np.float64)
    low, high = _node_extrema(classified, first, last)
    return np.all(high - low <= FLAT_TOLERANCE * high, axis=-1)


def step_multipliers(lo: np.ndarray, hi: np.ndarray, window: tuple[float, float], table: np.ndarray,
                     preint_size: int) -> np.ndarray:
    """uint8 (z, y, x): MAX_MULTIPLIER where a visible brick's neighbourhood range meets a flat
    part of the classified TF, 1 elsewhere (empty and free bricks included). table: the (n, 4)
    TF table (rgb = L, a = tau) that the preint_size^2 pre-integration table integrates."""
    visible = occupancy(lo, hi, window, table[:, 3]) > 0
    flat = _flat(_neighbourhood(lo, np.minimum), _neighbourhood(hi, np.maximum), window, table, preint_size)
    return np.where(visible & flat, MAX_MULTIPLIER, 1).astype(np.uint8)
