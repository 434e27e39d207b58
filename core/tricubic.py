"""Tricubic B-spline reconstruction (PAPER.md section 2; Sigg & Hadwiger, GPU Gems 2 ch. 20):
the weights, the interpolation prefilter, and float64 value and gradient that
addon/shaders/tricubic.glsl reproduces from 8 trilinear fetches (24 more for the gradient).

Why a prefilter: the cubic B-spline summed over raw samples is an approximation, not an
interpolation: it reproduces linear fields but smooths every other one (a quadratic f comes
back as f + h^2 f'' / 6 everywhere), and it blurs detail near the Nyquist rate (Marschner-Lobb)
more than trilinear does. The coefficients c of :func:`bspline_coefficients` (Unser's recursive
filter, pole sqrt(3) - 2) make the spline pass through every sample, so it reproduces
polynomials up to degree 3 exactly and beats trilinear on Marschner-Lobb (tests/test_tricubic.py).
The cost: the texture holds float coefficients (they overshoot the data range, so they cannot
stay uint8), 4 bytes a voxel. The boundary is half-sample symmetric (x[-1] = x[0]), the
extension that clamp-to-edge gives the coefficients, so the spline interpolates every sample,
edges included.

Coordinates: voxel-index space x = p / extent * dims - 0.5 (voxel centres on integers), as
GL_LINEAR with clamp to edge; coefficients beyond the edge repeat the edge one.
"""

from __future__ import annotations

import numpy as np

from .limits import check_claim

FILTERS = ("linear", "cubic")  # reconstruction: trilinear, or this module's B-spline
POLE = np.sqrt(3.0) - 2.0
GAIN = 6.0  # (1 - z)(1 - 1 / z) for the cubic B-spline
_TERMS = 40  # |z|^40 ~ 1e-23: the causal start sum is exact in float64 beyond this


def bspline_weights(f: np.ndarray) -> np.ndarray:
    """The four cubic B-spline weights (..., 4) of samples i - 1 .. i + 2 at fraction f in [0, 1)."""
    f = np.asarray(f, dtype=np.float64)
    g = 1.0 - f
    return np.stack([g ** 3, 3 * f ** 3 - 6 * f ** 2 + 4, -3 * f ** 3 + 3 * f ** 2 + 3 * f + 1, f ** 3],
                    axis=-1) / 6.0


def bspline_derivative_weights(f: np.ndarray) -> np.ndarray:
    """d/df of :func:`bspline_weights` (..., 4)."""
    f = np.asarray(f, dtype=np.float64)
    return np.stack([-(1.0 - f) ** 2, 3 * f ** 2 - 4 * f, -3 * f ** 2 + 2 * f + 1, f ** 2], axis=-1) / 2.0


def bspline_coefficients(data: np.ndarray, source: object = "volume") -> np.ndarray:
    """Float64 coefficients c, same shape as ``data``, whose cubic B-spline interpolates the
    samples (half-sample symmetric boundary): sum_k c[k] B(i - k) = data[i] along every axis.
    Claims its float64 working copies from the memory budget (VolumeFormatError naming
    ``source`` beyond it); upload ``c.astype(np.float32)``."""
    check_claim(source, 3 * 8 * int(np.size(data)), "tricubic coefficients")  # c, y and one pass
    c = np.array(data, dtype=np.float64)
    for axis in range(c.ndim):
        c = np.moveaxis(_prefilter_first_axis(np.moveaxis(c, axis, 0)), 0, axis)
    return c


def _prefilter_first_axis(x: np.ndarray) -> np.ndarray:
    n = x.shape[0]
    if n == 1:
        return x.copy()
    z = POLE
    y = GAIN * x
    # causal start: c+[-1] = sum_j z^j y[-1 - j] = sum_j z^j y[mirror(j)] (period 2n)
    j = np.arange(_TERMS)
    period = j % (2 * n)
    mirrored = np.where(period < n, period, 2 * n - 1 - period)
    before = np.tensordot(z ** j, y[mirrored], axes=1)
    causal = np.empty_like(y)
    causal[0] = y[0] + z * before
    for k in range(1, n):
        causal[k] = y[k] + z * causal[k - 1]
    # anticausal start from the symmetry c[n] = c[n - 1]: c[n-1] = z (c[n-1] - c+[n-1])
    out = np.empty_like(y)
    out[n - 1] = -z / (1.0 - z) * causal[n - 1]
    for k in range(n - 2, -1, -1):
        out[k] = z * (out[k + 1] - causal[k])
    return out


def tricubic(coefficients: np.ndarray, x: np.ndarray, gradient: bool = False):
    """The spline at voxel-index points x (..., 3) (x, y, z order) of ``coefficients``
    (nz, ny, nx), and with ``gradient`` also d/dx (..., 3) in voxel-index units."""
    shape = np.array(coefficients.shape[::-1])  # (nx, ny, nz)
    flat = coefficients.ravel()
    base = np.floor(x).astype(np.int64)
    f = x - base
    weights = bspline_weights(f)  # (..., 3, 4)
    derivs = bspline_derivative_weights(f) if gradient else None
    index = [np.clip(base[..., a, None] + np.arange(-1, 3), 0, shape[a] - 1) for a in range(3)]
    value = 0.0
    grad = [0.0, 0.0, 0.0]
    nx, ny = shape[0], shape[1]
    for k in range(4):
        for j in range(4):
            row = nx * (index[1][..., j] + ny * index[2][..., k])
            wyz = weights[..., 1, j] * weights[..., 2, k]
            for i in range(4):
                c = flat[index[0][..., i] + row]
                value = value + weights[..., 0, i] * wyz * c
                if gradient:
                    grad[0] = grad[0] + derivs[..., 0, i] * wyz * c
                    grad[1] = grad[1] + weights[..., 0, i] * derivs[..., 1, j] * weights[..., 2, k] * c
                    grad[2] = grad[2] + weights[..., 0, i] * weights[..., 1, j] * derivs[..., 2, k] * c
    if gradient:
        return value, np.stack(grad, axis=-1)
    return value
