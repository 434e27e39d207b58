"""CPU side of pre-integration: the integral functions of PAPER.md section 5, and a float64
version of the full table that tests compare the GPU build against."""

from __future__ import annotations

import numpy as np


def integral_functions(table: np.ndarray) -> np.ndarray:
    """K(s) (rgb) and T(s) (a) at the nodes s_i = i / (n - 1) of an (n, 4) table of L, tau.

    Between nodes L and tau are linear (as the GPU filters them), so each cell's integrals
    are exact: int tau = h (t0 + t1) / 2, int L tau = h (2 L0 t0 + L0 t1 + L1 t0 + 2 L1 t1) / 6.
    """
    t = np.asarray(table, dtype=np.float64)
    n = t.shape[0]
    h = 1.0 / (n - 1)
    emission, tau = t[:, :3], t[:, 3:4]
    cell_k = h * (2 * emission[:-1] * tau[:-1] + emission[:-1] * tau[1:] + emission[1:] * tau[:-1]
              + 2 * emission[1:] * tau[1:]) / 6.0
    cell_t = h * (tau[:-1] + tau[1:]) / 2.0
    out = np.zeros((n, 4))
    out[1:, :3] = np.cumsum(cell_k, axis=0)
    out[1:, 3:] = np.cumsum(cell_t, axis=0)
    return out


def preintegrated_table(table: np.ndarray, step: float, size: int, substeps: int = 512,
                        taylor: bool = False) -> np.ndarray:
    """Float64 full pre-integration table (size, size, 4) indexed [s_b, s_f] like the GPU's
    rows, by midpoint sub-steps on the linearly interpolated table."""
    t = np.asarray(table, dtype=np.float64)
    nodes = np.linspace(0.0, 1.0, t.shape[0])
    s = np.linspace(0.0, 1.0, size)
    sf, sb = np.meshgrid(s, s)  # row index = s_b, column = s_f
    h = step / substeps
    colour = np.zeros(sf.shape + (3,))
    transmittance = np.ones(sf.shape)
    depth = np.zeros(sf.shape)
    for i in range(substeps):
        x = sf + (sb - sf) * (i + 0.5) / substeps
        emission = np.stack([np.interp(x, nodes, t[:, c]) for c in range(3)], axis=-1)
        tau = np.interp(x, nodes, t[:, 3])
        if taylor:
            colour += emission * (tau * h)[..., None]
            depth += tau * h
        else:
            a = -np.expm1(-tau * h)
            colour += (transmittance * a)[..., None] * emission
            transmittance *= 1.0 - a
    if taylor:
        k = np.where(depth > 1.0, 1.0 / np.maximum(depth, 1e-300), 1.0)
        return np.concatenate([colour * k[..., None], (depth * k)[..., None]], axis=-1)
    return np.concatenate([colour, (1.0 - transmittance)[..., None]], axis=-1)


# Adaptive pre-integration: a segment whose value range meets a sharp part of the TF is split at
# its midpoint into two half steps. Pre-integration assumes s linear along a segment; trilinear
# data is cubic along a ray, and where the TF is steep that curvature is most of the error.
# a TF cell is sharp where a step's opacity or premultiplied colour changes with s at least
# this fraction of the TF's steepest cell's rate
SHARP_FRACTION = 0.1
# the value range tested, beyond [min(s_f, s_b), max(s_f, s_b)] on each side: this fraction of
# |s_b - s_f| (s overshoots its ends between them) plus SHARP_MARGIN_CELLS table cells
SHARP_MARGIN_FRACTION = 0.5
SHARP_MARGIN_CELLS = 1.0


def sharp_cells(table: np.ndarray, step: float) -> np.ndarray:
    """Per cell [s_i, s_i+1] of an (n, 4) table of L, tau (per box unit): whether the TF is
    sharp there for segments of ``step`` (SHARP_FRACTION), as a bool (n - 1,) array."""
    t = np.asarray(table, dtype=np.float64)
    alpha = -np.expm1(-t[:, 3] * step)
    per_step = np.column_stack([t[:, :3] * alpha[:, None], alpha])
    rate = np.abs(np.diff(per_step, axis=0)).max(axis=1)
    steepest = rate.max()
    if steepest <= 0.0:
        return np.zeros(rate.shape, dtype=bool)
    return rate >= SHARP_FRACTION * steepest


def sharp_prefix(sharp: np.ndarray) -> np.ndarray:
    """The running count of sharp cells (n,) for n - 1 cells: entry k counts cells 0 .. k - 1,
    so cells i .. j hold prefix[j + 1] - prefix[i] sharp ones (the GPU's range test)."""
    return np.concatenate([[0.0], np.cumsum(sharp, dtype=np.float64)])


def meets_sharp(prefix: np.ndarray, sf: np.ndarray, sb: np.ndarray) -> np.ndarray:
    """Whether segments from s_f to s_b split (adaptive.glsl's meets_sharp in float64): their
    value range with its margin meets a sharp cell of ``prefix`` (sharp_prefix)."""
    cells = prefix.shape[0] - 1
    lo, hi = np.minimum(sf, sb), np.maximum(sf, sb)
    margin = SHARP_MARGIN_FRACTION * (hi - lo) + SHARP_MARGIN_CELLS / cells
    first = np.clip(np.floor((lo - margin) * cells), 0, cells - 1).astype(np.int64)
    last = np.clip(np.floor((hi + margin) * cells), 0, cells - 1).astype(np.int64)
    return prefix[last + 1] - prefix[first] > 0.0
