"""Value windows far wider than the data, and the window's limit: every window the core
accepts renders finite pixels, lit or not; one beyond MAX_WINDOW is refused by name."""

from __future__ import annotations

import re

import numpy as np
import pytest

from core import Camera, RenderSettings, default_transfer_function, open_volume
from core.errors import SettingsError
from core.gradient import CUBIC_GAIN, gradient_texels, largest_change
from core.lighting import INVISIBLE_WEIGHT, Shading
from core.transfer import MAX_WINDOW
from core.volume import Volume

SIZE = (12, 12)


def _volumes() -> dict[str, Volume]:
    sphere = open_volume("builtin:sphere", dims=(8, 8, 8))
    return {"uint8": sphere, "float32": Volume(sphere.data.astype(np.float32) * 1000.0 - 300.0, name="float")}


def _camera(volume: Volume) -> Camera:
    return Camera.perspective(eye=(2.0, -1.5, 1.2), target=volume.extent / 2, up=(0, 0, 1), fov_y=35)


@pytest.mark.parametrize("filter", ["linear", "cubic"])
@pytest.mark.parametrize("dtype", ["uint8", "float32"])
def test_huge_windows_render_finite_and_as_unlit(gl, dtype, filter):
    """A window of +-1e20 leaves s at 0.5 over the data: the lit image (whose float32
    gradients there are too small to square) is the unlit one, with finite pixels."""
    volume = _volumes()[dtype]
    tf, camera = default_transfer_function(), _camera(volume)
    as_float32 = float(np.float32(MAX_WINDOW))  # 1.0000000150e30, as a Blender property holds the limit
    for window in ((-1e20, 1e20), (-MAX_WINDOW, MAX_WINDOW), (-as_float32, as_float32), (-1e12, 1e12)):
        images = {}
        for shading in ("none", "phong", "gooch"):
            settings = RenderSettings(samples=64, rays=1, shading=shading, filter=filter)
            images[shading] = gl.render(volume, tf, camera, SIZE, settings, window=window)
            assert np.isfinite(images[shading]).all(), (window, shading)
        assert images["none"][..., 3].max() > 0.05  # the haze at s = 0.5 shows
        for shading in ("phong", "gooch"):
            np.testing.assert_allclose(images[shading], images["none"], atol=1e-6, err_msg=f"{window} {shading}")


def test_huge_window_iso_surface_and_gradient_opacity_are_finite(gl):
    volume = _volumes()["float32"]
    camera = _camera(volume)
    iso = gl.render(volume, default_transfer_function(), camera, SIZE,
                    RenderSettings(samples=64, rays=1, shading="phong", compositing="iso", iso=0.5),
                    window=(-1e20, 1e20))
    assert np.isfinite(iso).all()
    faded = gl.render(volume, default_transfer_function(), camera, SIZE,
                      RenderSettings(samples=64, rays=1, shading="phong", gradient_opacity=0.5),
                      window=(-1e20, 1e20))
    assert np.isfinite(faded).all() and faded[..., 3].max() > 0


def test_ordinary_windows_stay_lit(gl):
    """The light model is left out only where it cannot show: an ordinary window still lights."""
    volume = _volumes()["uint8"]
    tf, camera = default_transfer_function(), _camera(volume)
    unlit, lit = (gl.render(volume, tf, camera, SIZE, RenderSettings(samples=64, rays=1, shading=shading))
                  for shading in ("none", "phong"))
    assert np.abs(lit - unlit).max() > 0.01


@pytest.mark.parametrize("window", [(-1e31, 0.0), (0.0, 2e30), (-3e38, 3e38), (-1e300, 0.0)])
def test_windows_beyond_the_limit_are_refused(gl, window):
    volume = _volumes()["uint8"]
    with pytest.raises(SettingsError, match=re.escape(f"beyond +-{MAX_WINDOW:g}")):
        gl.render(volume, default_transfer_function(), _camera(volume), SIZE, RenderSettings(samples=16),
                  window=window)


def test_largest_change_bounds_the_texels_gradients():
    data = _volumes()["float32"].data
    _, code = gradient_texels(data)
    width = 1e6
    bound = largest_change(code, 0.0, width)
    assert bound == pytest.approx(np.sqrt(3) * max(code.largest) / width)
    steepest = max(float(np.abs(np.diff(data.astype(np.float64), axis=a)).max()) for a in range(3))
    assert bound >= steepest / 2 / width  # a central difference is half of two steps
    span = float(np.ptp(data))
    assert largest_change(None, span, width) == pytest.approx(np.sqrt(3) * CUBIC_GAIN * span / width)


def test_an_invisible_lighting_gets_the_neutral_light_model():
    shading = Shading(model="phong")
    assert shading.shows(shading.fade) and not shading.shows(1e-12)
    assert float(shading.fade_weight(np.float64(1e-12), 1.0)) < INVISIBLE_WEIGHT
    lit, neutral = shading.uniforms(0.1), shading.uniforms(0.1, largest_change=1e-12)
    assert lit["u_lighting.diffuse"] == shading.diffuse
    assert (neutral["u_lighting.ambient"], neutral["u_lighting.diffuse"], neutral["u_lighting.specular"]) == (1, 0, 0)
    assert neutral["u_lighting.fade"] == lit["u_lighting.fade"]  # gradient opacity keeps its fade
    assert neutral["u_lighting.light"] == lit["u_lighting.light"]
