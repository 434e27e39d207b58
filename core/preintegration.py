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
