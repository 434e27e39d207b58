"""Tricubic B-spline reconstruction (core/tricubic.py, filter='cubic' in the reference)."""

from __future__ import annotations

import numpy as np
import pytest

from core.builtin import marschner_lobb
from core.errors import VolumeFormatError
from core.limits import memory_budget_of
from core.reference import TricubicField, TrilinearField, make_field
from core.tricubic import bspline_coefficients, bspline_weights, tricubic
from core.volume import Volume

N = 24


def voxel_grid(n: int = N):
    z, y, x = np.meshgrid(*(np.arange(n, dtype=np.float64),) * 3, indexing="ij")
    return x, y, z


def quadratic(x, y, z):
    """A quadratic in voxel coordinates with values inside (0, 1)."""
    return 0.3 + 0.001 * (x - 11.0) ** 2 + 0.0005 * (y - 9.0) * (z - 13.0) + 0.005 * z


def quadratic_gradient(x, y, z):
    return np.stack([0.002 * (x - 11.0), 0.0005 * (z - 13.0), 0.0005 * (y - 9.0) + 0.005], axis=-1)


def interior_points(rng, count=200, n=N):
    """Box points at least 8 voxels from every face: the boundary (half-sample symmetric, not
    the quadratic continued) disturbs the coefficients by a factor |sqrt(3) - 2|^d at d voxels."""
    index = rng.uniform(8.0, n - 9.0, (count, 3))
    return (index + 0.5) / n, index


def test_prefiltered_spline_interpolates_every_sample():
    data = np.random.default_rng(0).random((5, 6, 7))
    x, y, z = np.meshgrid(np.arange(7.0), np.arange(6.0), np.arange(5.0), indexing="xy")
    index = np.stack([x, y, z], axis=-1).transpose(2, 0, 1, 3)  # (nz, ny, nx, 3) like data
    np.testing.assert_allclose(tricubic(bspline_coefficients(data), index), data, atol=1e-12)


def test_weights_sum_to_one():
    f = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(bspline_weights(f).sum(axis=-1), 1.0)


def test_quadratic_field_is_exact_inside():
    x, y, z = voxel_grid()
    volume = Volume(quadratic(x, y, z).astype(np.float32), window=(0.0, 1.0))
    points, index = interior_points(np.random.default_rng(1))
    expected = quadratic(*index.T)
    cubic = TricubicField(volume)
    np.testing.assert_allclose(cubic(points), expected, atol=1e-6)
    np.testing.assert_allclose(cubic.gradient(points) / N, quadratic_gradient(*index.T), atol=1e-6)
    # neither trilinear nor the spline of the raw samples is exact: the test can fail
    assert np.abs(TrilinearField(volume)(points) - expected).max() > 1e-4
    raw = tricubic(np.asarray(volume.data, np.float64), index)
    np.testing.assert_allclose(raw - expected, 0.001 * 2 / 6, atol=1e-6)  # the h^2 f'' / 6 smoothing


def analytic_marschner_lobb(u: np.ndarray, fm: float = 6.0, alpha: float = 0.25) -> np.ndarray:
    """The signal of core.builtin.marschner_lobb at points u (..., 3) in its [-1, 1] cube."""
    r = np.hypot(u[..., 0], u[..., 1])
    rho_r = np.cos(2.0 * np.pi * fm * np.cos(np.pi * r / 2.0))
    return (1.0 - np.sin(np.pi * u[..., 2] / 2.0) + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha))


def test_tricubic_lowers_the_marschner_lobb_error():
    n = 41
    data = marschner_lobb((n, n, n))
    x, y, z = voxel_grid(n)
    grid = np.stack([x, y, z], axis=-1) * 2.0 / (n - 1) - 1.0
    np.testing.assert_allclose(analytic_marschner_lobb(grid), data, atol=1e-6)  # the same signal
    volume = Volume(data, window=(0.0, 1.0))
    index = np.random.default_rng(2).uniform(3.0, n - 4.0, (4000, 3))
    points = (index + 0.5) / n
    truth = analytic_marschner_lobb(index * 2.0 / (n - 1) - 1.0)
    errors = {f: np.sqrt(np.mean((make_field(volume, f)(points) - truth) ** 2)) for f in ("linear", "cubic")}
    assert errors["cubic"] < 0.8 * errors["linear"], errors


def test_gradient_is_zero_where_the_window_clamps():
    x, y, z = voxel_grid(8)
    volume = Volume((x / 7.0).astype(np.float32), window=(0.2, 0.6))
    field = TricubicField(volume)
    inside, outside = np.array([[0.5, 0.5, 0.5]]), np.array([[0.9, 0.5, 0.5]])
    assert field.gradient(inside)[0, 0] > 0 and np.all(field.gradient(outside) == 0.0)


def test_coefficients_claim_their_memory():
    volume = Volume(np.zeros((16, 16, 16), np.float32), name="big.raw")
    with memory_budget_of(10_000), pytest.raises(VolumeFormatError, match="big.raw"):
        TricubicField(volume)
