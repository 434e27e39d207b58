"""Shading, tricubic and iso-surfaces in the float64 reference (core/reference.py)."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scenes import ortho_top, rmse, scene, sharp_tf

from core import Camera, ControlPoint, TransferFunction, Volume
from core.builtin import builtin_volume
from core.errors import SettingsError
from core.lighting import Light, Shading
from core.reference import render_isosurface, render_reference, render_segments

SIZE = (16, 16)
PHONG = Shading(model="phong")
LAMBERT = Shading(model="phong", ambient=0.0, diffuse=1.0, specular=0.0)


@cache
def shaded_reference(name: str, model: str = "phong") -> np.ndarray:
    volume, tf, camera = scene(name)
    return render_reference(volume, tf, camera, SIZE, shading=Shading(model=model))


def segments(name: str, samples: int, classification: str, model: str = "phong", **kw) -> np.ndarray:
    volume, tf, camera = scene(name)
    return render_segments(volume, tf, camera, SIZE, samples, classification, shading=Shading(model=model), **kw)


def test_no_shading_is_the_unshaded_image():
    volume, tf, camera = scene("ml-smooth-perspective")
    plain = render_reference(volume, tf, camera, (8, 8))
    np.testing.assert_array_equal(render_reference(volume, tf, camera, (8, 8), shading=Shading()), plain)
    assert not np.array_equal(render_reference(volume, tf, camera, (8, 8), shading=PHONG), plain)


@pytest.mark.parametrize("classification", ["post", "preint"])
def test_shaded_segments_converge_to_the_shaded_integral(classification):
    ref = shaded_reference("ml-smooth-perspective")
    errors = [rmse(segments("ml-smooth-perspective", n, classification), ref) for n in (32, 128, 512)]
    assert errors[0] > errors[1] > errors[2] and errors[2] < 2e-3, errors


@pytest.mark.parametrize("model", ["phong", "gooch"])
def test_shaded_preintegration_beats_post_on_a_sharp_tf(model):
    ref = shaded_reference("sphere-sharp-ortho", model)
    for samples in (32, 64):
        post = rmse(segments("sphere-sharp-ortho", samples, "post", model), ref)
        preint = rmse(segments("sphere-sharp-ortho", samples, "preint", model), ref)
        assert preint * 2.0 <= post, (samples, preint, post)


def test_shading_the_ends_costs_little_accuracy_against_the_midpoint():
    """The measurement behind shading trilinear pre-integrated segments by their two ends
    (module docstring): at most 25% more error than at the midpoint, and still below post."""
    for name in ("ml-smooth-perspective", "sphere-sharp-ortho"):
        ref = shaded_reference(name)
        for samples in (32, 64):
            mid = rmse(segments(name, samples, "preint", preint_at="mid"), ref)
            ends = rmse(segments(name, samples, "preint"), ref)
            post = rmse(segments(name, samples, "post"), ref)
            assert mid <= ends * 1.05 and ends < 1.25 * mid and ends < post, (name, samples, mid, ends, post)


def sphere_disc(n: int, size: int):
    """The builtin sphere: the iso surface s = 0.5 is a sphere of radius R about the box centre."""
    volume = builtin_volume("sphere", dims=(n, n, n))
    radius = (n - 1) / (4.0 * n)  # 0.5 of the builtin's [-1, 1] cube, whose corners are voxel centres
    camera = ortho_top()  # looks down -z from z = 3, 1.2 box units high
    centres = (np.arange(size) + 0.5) / size * 1.2 - 0.6
    rho = np.hypot(*np.meshgrid(centres, centres))
    return volume, camera, radius, rho


def test_iso_depth_of_a_sphere_is_its_radius():
    n, size = 48, 40
    volume, camera, radius, rho = sphere_disc(n, size)
    image, depth = render_isosurface(volume, camera, (size, size), 0.5)
    inside = rho < 0.9 * radius
    expected = 3.0 - (0.5 + np.sqrt(np.maximum(radius ** 2 - rho ** 2, 0.0)))
    assert inside.sum() > 100
    assert np.abs(depth[inside] - expected[inside]).max() < 0.1 / n
    assert np.all(np.isinf(depth[rho > 1.05 * radius])) and np.all(image[rho > 1.05 * radius] == 0.0)
    assert np.all(image[inside] == [1.0, 1.0, 1.0, 1.0])  # unlit: the plain colour


def test_iso_diffuse_follows_lamberts_cosine_across_the_disc():
    n, size = 48, 40
    volume, camera, radius, rho = sphere_disc(n, size)
    image, _ = render_isosurface(volume, camera, (size, size), 0.5, color=(1.0, 0.5, 0.25), shading=LAMBERT)
    inside = rho < 0.9 * radius
    cosine = np.sqrt(1.0 - (rho[inside] / radius) ** 2)
    for channel, colour in enumerate((1.0, 0.5, 0.25)):
        np.testing.assert_allclose(image[inside, channel], colour * cosine, atol=0.01)


def test_volume_diffuse_follows_lamberts_cosine_across_the_disc():
    """An opaque thin shell lit by the headlight: its colour over its opacity is the cosine."""
    n, size = 32, 24
    volume, camera, radius, rho = sphere_disc(n, size)
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(0.46, (1, 1, 1), 0.0),
                           ControlPoint(0.5, (1, 1, 1), 1.0), ControlPoint(1.0, (1, 1, 1), 1.0)])
    image = render_reference(volume, tf, camera, (size, size), shading=LAMBERT)
    inside = rho < 0.8 * radius
    cosine = np.sqrt(1.0 - (rho[inside] / radius) ** 2)
    assert image[inside, 3].min() > 0.99
    np.testing.assert_allclose(image[inside, 0] / image[inside, 3], cosine, atol=0.03)


def constant_volume() -> Volume:
    return Volume(np.full((6, 6, 6), 0.5, dtype=np.float32), window=(0.0, 1.0))


@pytest.mark.parametrize("model", ["phong", "gooch"])
@pytest.mark.parametrize("filter", ["linear", "cubic"])
def test_no_nan_in_constant_volumes_and_zero_gradients(model, filter):
    camera = Camera.perspective((1.8, -1.1, 1.4), (0.5, 0.5, 0.5), (0, 0, 1), 40.0)
    tf = sharp_tf()
    shading = Shading(model=model, gradient_opacity=0.5,
                      lights=(Light(), Light("point", (0.5, 0.5, 0.5)), Light("directional", (1, 0, 0))))
    unshaded = render_reference(constant_volume(), tf, camera, (8, 8), filter=filter)
    for volume in (constant_volume(), builtin_volume("sphere", dims=(12, 12, 12))):
        images = [render_reference(volume, tf, camera, (8, 8), shading=shading, filter=filter),
                  *(render_segments(volume, tf, camera, (8, 8), 64, c, shading, filter) for c in ("post", "preint")),
                  *render_isosurface(volume, camera, (8, 8), 0.4, shading=shading, filter=filter)]
        for image in images:
            assert not np.isnan(image).any()
        assert np.isfinite(images[0]).all() and images[0][..., 3].max() > 0
    # without a gradient shading changes nothing but the (gradient-faded) opacity
    shaded = render_reference(constant_volume(), tf, camera, (8, 8), shading=Shading(model=model), filter=filter)
    np.testing.assert_allclose(shaded, unshaded, atol=1e-12)


def test_cubic_filter_renders_close_to_linear_on_smooth_data():
    volume, tf, camera = scene("ml-smooth-perspective")
    linear = render_reference(volume, tf, camera, (8, 8))
    cubic = render_reference(volume, tf, camera, (8, 8), filter="cubic")
    assert 1e-4 < rmse(cubic, linear) < 0.05


def test_bad_arguments_raise_settings_errors():
    volume, tf, camera = scene("ml-smooth-perspective")
    with pytest.raises(SettingsError, match="mip"):
        render_reference(volume, tf, camera, (4, 4), "mip", shading=PHONG)
    with pytest.raises(SettingsError, match="filter"):
        render_reference(volume, tf, camera, (4, 4), filter="nearest")
    with pytest.raises(SettingsError, match="iso"):
        render_isosurface(volume, camera, (4, 4), 1.5)
    with pytest.raises(SettingsError, match="classification"):
        render_segments(volume, tf, camera, (4, 4), 16, "preint-approx")
