"""The texels of lit trilinear frames: each voxel's value and its central differences in one
four-channel texel, so that a lit sample costs one fetch (addon/shaders/reconstruct.glsl).

The differences are of one voxel per axis, clamped at the faces: D[i] = (v[i+1] - v[i-1]) / 2.
Trilinear interpolation of D is exactly the central difference of the trilinear field with a
one-voxel step (in 1D, f(x+1) - f(x-1) interpolates v[i+1] - v[i-1] with the weights of f(x)),
the gradient a shader would take with six more fetches. It differs in the outer half voxel
(between the last voxel centre and the face, where the field's own difference shrinks as
clamp-to-edge flattens it, and D keeps the edge voxel's) and where the value window clamps s:
there grad s is zero, and the shader and core/reference.py mask it by the sample's unclamped s.

Channels are 16-bit unsigned normalised: a = the value (uint8 and uint16 exactly, as their own
textures hold it; float32 over its finite range), rgb = ZERO + D / m * HALF_RANGE levels per axis,
m the largest |D| on that axis, so every axis keeps 16 bits for the gradients it has; ZERO is a
level of its own, so a zero gradient reads back as zero (no shading where there is no normal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .limits import check_claim

TEXEL_DTYPE = np.dtype(np.uint16)
CHANNELS = 4
TEXEL_BYTES = CHANNELS * TEXEL_DTYPE.itemsize
FULL = float(np.iinfo(TEXEL_DTYPE).max)
HALF_RANGE = 32767.0  # levels from ZERO to either end of a gradient channel
ZERO = HALF_RANGE  # the level of a zero gradient
SLICES = 16  # z slices per pass: bounds the float32 temporaries
SLAB_TEMPORARIES = 4  # float32 slabs of SLICES a pass holds at once
# the tricubic gradient's bound over the data's span: it is a difference of B-spline
# coefficients, and the prefilter's impulse response has an L1 norm of 3 per axis
CUBIC_GAIN = 27.0


@dataclass(frozen=True)
class GradientCode:
    """How a lit texel reads back, its channels in [0, 1] as the GPU reads unsigned normalised
    texels: stored value = value_offset + a * value_scale; the gradient on axis k (x, y, z) in
    stored units per voxel = (rgb[k] - zero_level()) * decode_scale(k)."""

    value_offset: float
    value_scale: float
    largest: tuple[float, float, float]  # m per axis

    @staticmethod
    def zero_level() -> float:
        return ZERO / FULL

    def decode_scale(self, k: int) -> float:
        return self.largest[k] * FULL / HALF_RANGE


def central_differences(data: np.ndarray, axis: int, start: int = 0, stop: int | None = None,
                        dtype: type = np.float32) -> np.ndarray:
    """D on ``axis`` (0 z, 1 y, 2 x) of data (z, y, x) in ``dtype``, for z slices start..stop."""
    nz = data.shape[0]
    stop = nz if stop is None else stop
    n = data.shape[axis]
    if axis == 0:
        ahead = data[np.minimum(np.arange(start, stop) + 1, nz - 1)]
        behind = data[np.maximum(np.arange(start, stop) - 1, 0)]
    else:
        block = data[start:stop]
        ahead = np.take(block, np.minimum(np.arange(n) + 1, n - 1), axis=axis)
        behind = np.take(block, np.maximum(np.arange(n) - 1, 0), axis=axis)
    out = ahead.astype(dtype)
    out -= behind
    out *= 0.5
    return out


def gradient_texels(data: np.ndarray, name: object = "the volume") -> tuple[np.ndarray, GradientCode]:
    """The lit texels (z, y, x, 4) uint16 of ``data`` (z, y, x) of finite values (the caller
    replaces NaN), and how they read back."""
    data = np.asarray(data)
    nz = data.shape[0]
    temporaries = data[:SLICES].size * np.dtype(np.float32).itemsize * SLAB_TEMPORARIES
    check_claim(name, data.size * TEXEL_BYTES + temporaries, "the lit texture (value and gradient)")
    largest = [0.0, 0.0, 0.0]  # x, y, z
    for start in range(0, nz, SLICES):
        stop = min(start + SLICES, nz)
        for k, axis in enumerate((2, 1, 0)):
            largest[k] = max(largest[k], float(np.abs(central_differences(data, axis, start, stop)).max(initial=0.0)))
    largest = [m if m > 0 else 1.0 for m in largest]
    offset = 0.0
    if data.dtype.kind == "u":  # as the scalar textures hold integers: 1.0 is the dtype's maximum
        scale = float(np.iinfo(data.dtype).max)
    else:
        offset, top = (float(data.min()), float(data.max())) if data.size else (0.0, 1.0)
        scale = top - offset if top > offset else 1.0
    texels = np.empty((*data.shape, CHANNELS), dtype=TEXEL_DTYPE)
    for start in range(0, nz, SLICES):
        stop = min(start + SLICES, nz)
        for k, axis in enumerate((2, 1, 0)):
            encoded = central_differences(data, axis, start, stop)
            encoded *= HALF_RANGE / largest[k]
            encoded += ZERO
            texels[start:stop, ..., k] = np.rint(np.clip(encoded, 0.0, FULL))
        value = data[start:stop].astype(np.float64)
        texels[start:stop, ..., 3] = np.rint(np.clip((value - offset) / scale * FULL, 0.0, FULL))
    return texels, GradientCode(offset, scale, tuple(largest))


def largest_change(code: GradientCode | None, span: float, width: float) -> float:
    """An upper bound of |grad s| h over a volume (h: its finest voxel; s: the value windowed
    over ``width`` stored units), what the shading's fade is measured in.

    code: the lit texels' (their largest central differences per axis, exactly what the
    shader's interpolated gradients stay within); None: a tricubic B-spline of data spanning
    ``span`` stored units. Each axis' difference per voxel of its own is at most that of the
    finest voxel, so the length is at most sqrt(3) times the largest."""
    per_axis = max(code.largest) if code is not None else CUBIC_GAIN * span
    return math.sqrt(3.0) * per_axis / width
