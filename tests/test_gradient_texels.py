"""core/gradient.py: the lit texels hold each voxel's value exactly (integers) and central
differences whose trilinear interpolation is the central difference of the trilinear field."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import VolumeFormatError
from core.gradient import HALF_RANGE, gradient_texels
from core.limits import memory_budget_of
from core.reference import TrilinearField
from core.volume import Volume


def decoded(texels, code, k: int) -> np.ndarray:
    return (texels[..., k] / 65535.0 - code.zero_level()) * code.decode_scale(k)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_values_and_differences_round_trip(dtype):
    rng = np.random.default_rng(7)
    data = (rng.random((5, 6, 7)) * (200 if dtype == np.uint8 else 60000)).astype(dtype)
    texels, code = gradient_texels(data)
    value = code.value_offset + texels[..., 3] / 65535.0 * code.value_scale
    if dtype == np.float32:
        np.testing.assert_allclose(value, data, atol=np.ptp(data) / 65535)
    else:
        np.testing.assert_array_equal(np.rint(value), data)  # integers are held exactly
    d = data.astype(np.float64)
    x_diff = (d[:, :, np.minimum(np.arange(7) + 1, 6)] - d[:, :, np.maximum(np.arange(7) - 1, 0)]) / 2
    np.testing.assert_allclose(decoded(texels, code, 0), x_diff, atol=code.largest[0] / HALF_RANGE)
    z_diff = (d[np.minimum(np.arange(5) + 1, 4)] - d[np.maximum(np.arange(5) - 1, 0)]) / 2
    np.testing.assert_allclose(decoded(texels, code, 2), z_diff, atol=code.largest[2] / HALF_RANGE)


def test_a_zero_gradient_reads_back_as_zero():
    texels, code = gradient_texels(np.full((3, 3, 3), 0.25, dtype=np.float32))
    for k in range(3):
        assert np.all(decoded(texels, code, k) == 0.0)


def test_interpolated_differences_are_the_fields_central_differences():
    """The identity core/gradient.py rests on, away from window clamps, everywhere but the outer
    half voxel (between the first or last voxel centre and the face)."""
    rng = np.random.default_rng(11)
    volume = Volume(rng.random((6, 7, 8)).astype(np.float32), spacing=(1.0, 1.3, 0.7), window=(-1.0, 2.0))
    field = TrilinearField(volume)
    half = 0.5 * field.voxel
    points = half + (volume.extent - 2 * half) * np.concatenate([rng.uniform(0.0, 1.0, (40, 3)), [[0.0, 0.5, 1.0]]])
    six_fetches = np.stack([(field(points + step) - field(points - step)) / (2 * step[k])
                            for k, step in enumerate(np.diag(field.voxel))], axis=-1)
    np.testing.assert_allclose(field.gradient(points), six_fetches, atol=1e-12)


def test_where_the_window_clamps_the_gradient_is_zero():
    data = np.linspace(0.0, 1.0, 8 * 8 * 8, dtype=np.float32).reshape(8, 8, 8)
    field = TrilinearField(Volume(data, window=(0.2, 0.8)))
    extent = field.extent
    below, inside = extent * np.array([0.5, 0.5, 0.05]), extent * np.array([0.5, 0.5, 0.5])
    assert np.all(field.gradient(below) == 0.0) and field.gradient(inside)[2] > 0


def test_the_texels_are_charged_to_the_memory_budget():
    with memory_budget_of(1000), pytest.raises(VolumeFormatError, match="lit texture"):
        gradient_texels(np.zeros((10, 10, 10), dtype=np.uint8), "big.raw")
