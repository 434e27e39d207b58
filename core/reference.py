"""A float64 NumPy renderer of the same model: slow, exact, the yardstick of every GPU mode.

Trilinear reconstruction identical to GL_LINEAR on texel centres with clamp to edge, the
continuous (not tabulated) transfer function, and midpoint steps with exact per-step
attenuation, refined by doubling until the image stops changing.
"""

from __future__ import annotations

import warnings

import numpy as np

from .camera import Camera
from .transfer import TransferFunction
from .volume import Volume


def box_intersection(origin: np.ndarray, direction: np.ndarray, extent: np.ndarray):
    """Entry and exit distances of rays against [0, extent] (t0 >= 0: rays start at origin)."""
    safe = np.where(np.abs(direction) < 1e-20, 1e-20, direction)
    ta, tb = -origin / safe, (extent - origin) / safe
    t0 = np.maximum(np.minimum(ta, tb).max(axis=-1), 0.0)
    t1 = np.maximum(ta, tb).min(axis=-1)
    return t0, t1


class TrilinearField:
    """s(p) for box-space points p, exactly as GL_LINEAR + clamp to edge + the window map."""

    def __init__(self, volume: Volume) -> None:
        self.values = np.asarray(volume.data, dtype=np.float64)
        self.shape = np.array(volume.dims)  # (nx, ny, nz)
        self.extent = volume.extent
        self.window = volume.stored_window
        self.flat = self.values.ravel()

    def __call__(self, p: np.ndarray) -> np.ndarray:
        x = np.clip(p / self.extent * self.shape - 0.5, 0.0, self.shape - 1)
        i0 = np.minimum(np.floor(x).astype(np.int64), self.shape - 1)
        f = x - i0
        i1 = np.minimum(i0 + 1, self.shape - 1)
        nx, ny = self.shape[0], self.shape[1]
        out = 0.0
        for cx, wx in ((i0[..., 0], 1 - f[..., 0]), (i1[..., 0], f[..., 0])):
            for cy, wy in ((i0[..., 1], 1 - f[..., 1]), (i1[..., 1], f[..., 1])):
                for cz, wz in ((i0[..., 2], 1 - f[..., 2]), (i1[..., 2], f[..., 2])):
                    out = out + wx * wy * wz * self.flat[cx + nx * (cy + ny * cz)]
        lo, hi = self.window
        return np.clip((out - lo) / (hi - lo), 0.0, 1.0)


def _integrate(field, tf, unit, origin, direction, t0, t1, steps, compositing, block=64):
    n = origin.shape[0]
    length = np.maximum(t1 - t0, 0.0)
    h = length / steps
    colour = np.zeros((n, 3))
    transmittance = np.ones(n)
    peak = field(origin + direction * t0[:, None]) if compositing == "mip" else None
    for start in range(0, steps, block):
        k = np.arange(start, min(start + block, steps)) + 0.5
        t = t0[:, None] + h[:, None] * k[None, :]
        s = field(origin[:, None, :] + direction[:, None, :] * t[..., None])
        if compositing == "mip":
            peak = np.maximum(peak, s.max(axis=1))
            continue
        e = tf.emission_extinction(s, unit)
        a = -np.expm1(-e[..., 3] * h[:, None])
        before = np.cumprod(np.concatenate([np.ones((n, 1)), 1.0 - a[:, :-1]], axis=1), axis=1)
        w = transmittance[:, None] * before * a
        colour += np.einsum("nk,nkc->nc", w, e[..., :3])
        transmittance = transmittance * before[:, -1] * (1.0 - a[:, -1])
    if compositing == "mip":
        peak = np.maximum(peak, field(origin + direction * t1[:, None]))
        rgba = tf.rgba(peak)
        out = np.concatenate([rgba[:, :3] * rgba[:, 3:], rgba[:, 3:]], axis=1)
        return np.where((length > 0)[:, None], out, 0.0)
    return np.concatenate([colour, (1.0 - transmittance)[:, None]], axis=1)


def render_reference(volume: Volume, tf: TransferFunction, camera: Camera, size: tuple[int, int],
                     compositing: str = "ftb", tolerance: float = 2e-4, min_steps: int = 256,
                     max_steps: int = 16384) -> np.ndarray:
    """Premultiplied RGBA (H, W, 4) float64 through pixel centres, row 0 at the top.

    Front-to-back and back-to-front are the same integral here; 'mip' takes the maximum.
    Steps per ray double from ``min_steps`` until no channel moves by more than ``tolerance``.
    """
    width, height = size
    origin, direction = camera.pixel_rays(width, height)
    origin, direction = origin.reshape(-1, 3), direction.reshape(-1, 3)
    t0, t1 = box_intersection(origin, direction, volume.extent)
    hit = t1 > t0
    field = TrilinearField(volume)
    unit = tf.resolve_unit(volume.default_unit)
    out = np.zeros((width * height, 4))
    if hit.any():
        args = (field, tf, unit, origin[hit], direction[hit], t0[hit], t1[hit])
        steps = min_steps
        image = _integrate(*args, steps, compositing)
        while steps < max_steps:
            steps *= 2
            finer = _integrate(*args, steps, compositing)
            change = np.abs(finer - image).max()
            image = finer
            if change < tolerance:
                break
        else:
            warnings.warn(f"reference not converged at {steps} steps per ray (change {change:.2e})",
                          stacklevel=2)
        out[hit] = image
    return out.reshape(height, width, 4)
