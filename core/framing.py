"""A default camera that frames what the transfer function shows, not the whole box: a small
object in a big empty volume (Daisy's pollen grain) fills the image instead of a corner of it.

The visible part: voxels whose windowed value the TF gives at least VISIBLE_SHARE of its
largest opacity, on a strided subset of at most MAX_VOXELS voxels; per axis its bounds are the
OUTLIER_SHARE and 1 - OUTLIER_SHARE quantiles of those voxels' indices, so a few stray noisy
voxels do not widen the frame. The camera is core.camera.default_camera's three-quarter view of
that box, moved onto it.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import Camera, default_camera
from .transfer import TransferFunction
from .volume import Volume

MAX_VOXELS = 2_000_000
VISIBLE_SHARE = 0.05
OUTLIER_SHARE = 1e-3


def visible_bounds(volume: Volume, tf: TransferFunction,
                   window: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Box-space corners (lo, hi) of the part of the volume ``tf`` makes visible under
    ``window`` (data units; the volume's own by default); the whole box if nothing is."""
    lo_value, hi_value = window if window is not None else volume.window
    data = np.asarray(volume.data)
    stride = max(1, math.ceil((data.size / MAX_VOXELS) ** (1.0 / 3.0)))
    subset = data[::stride, ::stride, ::stride].astype(np.float32) - np.float32(volume.value_offset)
    s = np.clip((subset - lo_value) / (hi_value - lo_value), 0.0, 1.0)
    s = np.nan_to_num(s, nan=0.0)
    alpha = tf.rgba(np.linspace(0.0, 1.0, 1025))[:, 3]
    extent = volume.extent
    if alpha.max() <= 0:
        return np.zeros(3), extent.copy()
    visible = np.interp(s, np.linspace(0.0, 1.0, 1025), alpha) >= VISIBLE_SHARE * alpha.max()
    if not visible.any():
        return np.zeros(3), extent.copy()
    dims = np.array(volume.dims)
    index = np.nonzero(visible)  # (z, y, x) indices into the subset
    lo = np.array([np.quantile(index[a], OUTLIER_SHARE, method="lower") for a in (2, 1, 0)]) * stride
    hi = np.array([np.quantile(index[a], 1 - OUTLIER_SHARE, method="higher") for a in (2, 1, 0)]) * stride
    hi = np.minimum(hi + stride, dims)  # the far face of the last visible voxel (and those skipped)
    return lo / dims * extent, hi / dims * extent


def framing_camera(volume: Volume, tf: TransferFunction, window: tuple[float, float] | None = None,
                   fov_y: float = 30.0) -> Camera:
    """default_camera's view of :func:`visible_bounds` instead of the whole box."""
    lo, hi = visible_bounds(volume, tf, window)
    view = default_camera(hi - lo, fov_y)
    return Camera.perspective(view.eye + lo, view.target + lo, view.up, fov_y)
