"""One colour pipeline: the viewport overlay shows its scene-linear volumes through the scene's
view transform (display device, view, look, exposure, gamma) exactly as final frames do.

A 3D view's draw handlers draw in display space, after Blender's own colour management, and
Python has no OpenColorIO. So Blender itself transforms a lattice of scene-linear colours (an
image saved as a render with the scene's settings, as F12 saves its frames), and the overlay
looks its pixels up in that table: trilinear, on a log2 shaper that spans what AgX and Filmic
take in. The table is made once per colour setting, never while a view draws (Blender allows
no data changes there).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import bpy
import numpy as np

LUT_SIZE = 49                 # lattice points per channel: a third of a stop apart
LOG2_RANGE = (-10.0, 6.0)     # scene-linear 2^-10 .. 2^6 (AgX takes in up to 2^4); 1 is a lattice point
_OFFSET = 2.0 ** LOG2_RANGE[0]
_cache: dict[tuple, ViewTransform] = {}


@dataclass(frozen=True, eq=False)
class ViewTransform:
    """The scene's view transform as a table: ``table[r, g, b]`` (display RGB) at the lattice
    of shaped scene-linear colours."""

    key: tuple
    table: np.ndarray

    def apply(self, image: np.ndarray) -> np.ndarray:
        """Premultiplied scene-linear RGBA (H, W, 4) to premultiplied display RGBA: as Blender
        does, the colour is divided by alpha, transformed, multiplied back."""
        out = np.zeros_like(image, dtype=np.float32)
        seen = image[..., 3] > 1e-6  # volumes cover part of a view: look up only there
        alpha = image[seen][:, 3:4]
        out[seen, :3] = _lookup(self.table, _shape(image[seen][:, :3] / alpha)) * alpha
        out[..., 3] = image[..., 3]
        return out


def _shape(linear: np.ndarray) -> np.ndarray:
    lo, hi = LOG2_RANGE
    return np.clip((np.log2(np.maximum(linear, 0.0) + _OFFSET) - lo) / (hi - lo), 0.0, 1.0)


def _lattice() -> np.ndarray:
    lo, hi = LOG2_RANGE
    return 2.0 ** (lo + np.linspace(0.0, 1.0, LUT_SIZE) * (hi - lo)) - _OFFSET  # 0 at the first point


def _lookup(table: np.ndarray, shaped: np.ndarray) -> np.ndarray:
    n = table.shape[0]
    position = shaped * (n - 1)
    low = np.clip(np.floor(position).astype(np.int64), 0, n - 2)
    fraction = position - low
    out = np.zeros(shaped.shape, np.float64)
    for corner in range(8):
        bits = [(corner >> axis) & 1 for axis in range(3)]
        weight = np.ones(shaped.shape[:-1], np.float64)
        for axis, bit in enumerate(bits):
            weight = weight * (fraction[..., axis] if bit else 1.0 - fraction[..., axis])
        out += weight[..., None] * table[low[..., 0] + bits[0], low[..., 1] + bits[1], low[..., 2] + bits[2]]
    return out


def key_of(scene: bpy.types.Scene) -> tuple:
    """Everything the scene's transform depends on (the one its 3D views and render window
    show; an output's own colour override is for files)."""
    view, display = scene.view_settings, scene.display_settings
    curve = view.curve_mapping if view.use_curve_mapping else None
    curve_points = () if curve is None else tuple(tuple(p.location) for c in curve.curves for p in c.points)
    return (display.display_device, view.view_transform, view.look, round(view.exposure, 6),
            round(view.gamma, 6), curve_points)


def cached(scene: bpy.types.Scene) -> ViewTransform | None:
    """The scene's transform if it was made already (for draw callbacks), else None."""
    return _cache.get(key_of(scene))


def view_transform(scene: bpy.types.Scene) -> ViewTransform:
    """The scene's view transform, made now if needed (not from a draw callback)."""
    key = key_of(scene)
    if key not in _cache:
        _cache[key] = ViewTransform(key, _measure(scene))
    return _cache[key]


def _measure(scene: bpy.types.Scene) -> np.ndarray:
    """Has Blender save the lattice as a 16-bit PNG render of ``scene`` and reads it back."""
    n = LUT_SIZE
    values = _lattice()
    r, g, b = np.meshgrid(values, values, values, indexing="ij")
    lattice = np.stack([r, g, b, np.ones_like(r)], axis=-1).reshape(n * n * n, 4)  # b fastest
    image = bpy.data.images.new(".VolRay view transform", n * n, n, alpha=True, float_buffer=True)
    settings = scene.render.image_settings
    saved = {name: getattr(settings, name) for name in ("file_format", "color_depth", "color_mode", "color_management")}
    folder = tempfile.mkdtemp(prefix="volray-view-")
    path = os.path.join(folder, "lattice.png")
    try:
        image.pixels.foreach_set(lattice.astype(np.float32).ravel())
        settings.file_format, settings.color_mode, settings.color_depth = "PNG", "RGBA", "16"
        settings.color_management = "FOLLOW_SCENE"
        image.save_render(path, scene=scene)
        loaded = bpy.data.images.load(path)
        try:
            loaded.colorspace_settings.is_data = True  # the display values as they are
            pixels = np.empty(len(loaded.pixels), np.float32)
            loaded.pixels.foreach_get(pixels)
        finally:
            bpy.data.images.remove(loaded)
    finally:
        for name, value in saved.items():
            setattr(settings, name, value)
        bpy.data.images.remove(image)
        if os.path.exists(path):
            os.remove(path)
        os.rmdir(folder)
    return pixels.reshape(n, n, n, 4)[..., :3].astype(np.float64)
