"""Lighting, tricubic reconstruction and iso-surfaces on the GPU (core/gpu, addon/shaders/lit.glsl,
iso.glsl, reconstruct.glsl) against the float64 reference (core/reference.py)."""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest
from scenes import ortho_top, rmse, scene, settings, sharp_tf

from core import Camera, ControlPoint, RenderSettings, TransferFunction, Volume
from core.bench.instrumentation import work_counts
from core.builtin import builtin_volume
from core.errors import GpuError, SettingsError, VolRayWarning
from core.lighting import Light, Shading, load_lights
from core.reference import render_isosurface, render_reference, render_segments
from core.request import make_request

SIZE = (16, 16)
LAMBERT = Shading(model="phong", ambient=0.0, diffuse=1.0, specular=0.0)
FINE_TF = dict(table_size=4096)  # post-classification reads the TF table: make it fine


@cache
def shaded_reference(name: str, model: str) -> np.ndarray:
    volume, tf, camera = scene(name)
    return render_reference(volume, tf, camera, SIZE, shading=Shading(model=model))


def gpu(gl, name, samples, classification, model="phong", filter="linear", size=SIZE, **kw):
    volume, tf, camera = scene(name)
    return gl.render(volume, tf, camera, size, settings(classification=classification, samples=samples, **FINE_TF),
                     shading=Shading(model=model, **kw), filter=filter)


# -- volume rendering ---------------------------------------------------------------------------
def test_unlit_shading_is_the_unlit_image_bit_for_bit(gl):
    volume, tf, camera = scene("ml-smooth-perspective")
    plain = gl.render(volume, tf, camera, SIZE, settings(samples=64))
    assert np.array_equal(gl.render(volume, tf, camera, SIZE, settings(samples=64), shading=Shading()), plain)
    assert not np.array_equal(gl.render(volume, tf, camera, SIZE, settings(samples=64),
                                        shading=Shading(model="phong")), plain)
    # gradient-magnitude opacity alone (model none) is lit too: it lowers tau where s is flat
    faded = gl.render(volume, tf, camera, SIZE, settings(samples=64), shading=Shading(gradient_opacity=1.0))
    assert faded[..., 3].sum() < plain[..., 3].sum()


@pytest.mark.parametrize("model", ["phong", "gooch"])
@pytest.mark.parametrize("classification", ["post", "preint"])
def test_shaded_gpu_is_the_shaders_scheme_and_converges(gl, classification, model):
    volume, tf, camera = scene("ml-smooth-perspective")
    shading = Shading(model=model)
    ref = shaded_reference("ml-smooth-perspective", model)
    errors = []
    for samples in (32, 128, 512):
        image = gpu(gl, "ml-smooth-perspective", samples, classification, model)
        if samples <= 128:  # the same fixed-step scheme in float64: float32 and the table's resolution
            assert rmse(image, render_segments(volume, tf, camera, SIZE, samples, classification, shading)) < 5e-4
        errors.append(rmse(image, ref))
    assert errors[0] > errors[1] > errors[2] and errors[2] < 1.5e-3, errors


@pytest.mark.parametrize("model", ["phong", "gooch"])
def test_shaded_preintegration_beats_post_on_a_sharp_tf(gl, model):
    ref = shaded_reference("sphere-sharp-ortho", model)
    for samples in (32, 128):
        post = rmse(gpu(gl, "sphere-sharp-ortho", samples, "post", model), ref)
        preint = rmse(gpu(gl, "sphere-sharp-ortho", samples, "preint", model), ref)
        assert preint * 2.0 <= post, (samples, preint, post)


@pytest.mark.parametrize("classification", ["post", "preint", "preint-approx"])
@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_every_lit_variant_is_finite_on_constant_volumes_and_zero_gradients(gl, classification, compositing):
    camera = Camera.perspective((1.8, -1.1, 1.4), (0.5, 0.5, 0.5), (0, 0, 1), 40.0)
    lights = (Light(), Light("point", (0.5, 0.5, 0.5)), Light("directional", (1, 0, 0)))
    constant = Volume(np.full((6, 6, 6), 0.5, dtype=np.float32), window=(0.0, 1.0))
    for model in ("phong", "gooch"):
        shading = Shading(model=model, gradient_opacity=0.5, lights=lights)
        for filter in ("linear", "cubic"):
            for volume in (constant, builtin_volume("sphere", dims=(12, 12, 12))):
                image = gl.render(volume, sharp_tf(), camera, (8, 8),
                                  settings(classification=classification, compositing=compositing, samples=64),
                                  shading=shading, filter=filter)
                assert np.isfinite(image).all() and image[..., 3].max() > 0
        # no gradient, no normal: the plain emission (no black speckle, no NaN)
        shaded = gl.render(constant, sharp_tf(), camera, (8, 8), settings(classification=classification),
                           shading=Shading(model=model))
        plain = gl.render(constant, sharp_tf(), camera, (8, 8), settings(classification=classification))
        np.testing.assert_allclose(shaded, plain, atol=1e-6)


def sphere_disc(n: int, size: int):
    """The builtin sphere: s = 0.5 is a sphere of radius R about the box centre."""
    volume = builtin_volume("sphere", dims=(n, n, n))
    radius = (n - 1) / (4.0 * n)
    centres = (np.arange(size) + 0.5) / size * 1.2 - 0.6  # ortho_top: 1.2 box units high
    rho = np.hypot(*np.meshgrid(centres, centres))
    return volume, ortho_top(), radius, rho


def test_volume_diffuse_follows_lamberts_cosine_across_the_disc(gl):
    """An opaque thin shell lit by the headlight: its colour over its opacity is the cosine."""
    n, size = 32, 24
    volume, camera, radius, rho = sphere_disc(n, size)
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(0.46, (1, 1, 1), 0.0),
                           ControlPoint(0.5, (1, 1, 1), 1.0), ControlPoint(1.0, (1, 1, 1), 1.0)])
    image = gl.render(volume, tf, camera, (size, size), settings(samples=512), shading=LAMBERT)
    inside = rho < 0.8 * radius
    cosine = np.sqrt(1.0 - (rho[inside] / radius) ** 2)
    assert image[inside, 3].min() > 0.99
    np.testing.assert_allclose(image[inside, 0] / image[inside, 3], cosine, atol=0.03)


def test_lights_from_a_file_match_the_reference(gl, tmp_path):
    path = tmp_path / "lights.json"
    path.write_text(json.dumps({"lights": [
        {"type": "directional", "direction": [1, -0.5, -1], "color": [1, 0.8, 0.6], "strength": 1.2},
        {"type": "point", "position": [-0.5, 1.5, 1.5], "color": [0.2, 0.4, 1.0]}]}))
    shading = Shading(model="phong", lights=load_lights(path))
    volume, tf, camera = scene("ml-smooth-perspective")
    image = gl.render(volume, tf, camera, SIZE, settings(samples=128, **FINE_TF), shading=shading)
    expected = render_segments(volume, tf, camera, SIZE, 128, "preint", shading)
    assert rmse(image, expected) < 5e-4
    headlight = gpu(gl, "ml-smooth-perspective", 128, "preint")
    assert rmse(image, headlight) > 10 * rmse(image, expected)  # the lights did something


def test_anisotropic_spacing_shades_like_the_reference(gl):
    base = builtin_volume("marschner-lobb", dims=(20, 14, 10))
    volume = Volume(base.data, spacing=(1.0, 1.5, 2.5), window=(0.0, 1.0))
    tf = scene("ml-smooth-perspective")[1]
    camera = Camera.perspective((2.2, -1.6, 1.8), volume.extent / 2, (0, 0, 1), 40.0)
    shading = Shading(model="gooch")
    image = gl.render(volume, tf, camera, (12, 12), settings(samples=64, **FINE_TF), shading=shading)
    assert rmse(image, render_segments(volume, tf, camera, (12, 12), 64, "preint", shading)) < 5e-4


@pytest.mark.parametrize("classification", ["post", "preint"])
@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_lit_trilinear_frames_fetch_no_more_than_unlit_ones(gl, classification, compositing):
    """The gradient comes with the value in one texel (core/gradient.py): lighting adds no fetch
    (it added 6 per visible segment), in every march order, with and without skipping."""
    volume, tf, camera = scene("sphere-sharp-ortho")
    uploads = gl.stats["gradient_uploads"]
    for skipping in (False, True):
        exact = settings(samples=64, classification=classification, compositing=compositing,
                         empty_skipping=skipping)
        plain = work_counts(gl, make_request(volume, tf, camera, exact), SIZE)
        lit = work_counts(gl, make_request(volume, tf, camera, exact, shading=Shading(model="phong")), SIZE)
        np.testing.assert_array_equal(lit, plain)  # same fetches, segments and jumps
        assert plain[..., 2].sum() > 0
    # the lit texture, uploaded once (by this case or an earlier one on the same scene)
    assert 1 <= gl.stats["gradient_uploads"] <= uploads + 1


def test_shading_with_mip_is_refused(gl):
    volume, tf, camera = scene("ml-smooth-perspective")
    with pytest.raises(SettingsError, match="mip"):
        gl.render(volume, tf, camera, (4, 4), settings(compositing="mip"), shading=Shading(model="phong"))
    gl.render(volume, tf, camera, (4, 4), settings(compositing="mip"), shading=Shading())  # unlit: fine
    with pytest.raises(SettingsError, match="filter"):
        gl.render(volume, tf, camera, (4, 4), settings(), filter="nearest")
    with pytest.raises(SettingsError, match="Shading"):
        gl.render(volume, tf, camera, (4, 4), settings(), shading="phong")


# -- tricubic -----------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["none", "phong"])
def test_tricubic_matches_the_reference_cubic_filter(gl, model):
    volume, tf, camera = scene("ml-smooth-perspective")
    shading = Shading(model=model)
    image = gl.render(volume, tf, camera, SIZE, settings(samples=128, **FINE_TF), shading=shading, filter="cubic")
    expected = render_segments(volume, tf, camera, SIZE, 128, "preint", shading, filter="cubic")
    linear = render_segments(volume, tf, camera, SIZE, 128, "preint", shading)
    assert rmse(image, expected) < 5e-4
    assert rmse(image, linear) > 5 * rmse(image, expected)  # it is not the trilinear image


def test_tricubic_coefficients_are_charged_to_the_gpu_budget(gl):
    from core.gpu import Raycaster
    from core.gpu.tables import Classification
    from core.gpu.target import target_bytes
    from core.sampling import resolve

    base, tf, camera = scene("ml-smooth-perspective")
    volume = Volume(np.round(base.data * 255).astype(np.uint8), window=(0.0, 255.0))  # 1 byte a voxel
    frame = resolve(settings(samples=32), volume, tf)  # the table size the render will use
    tables = Classification(tf, tf.resolve_unit(volume.default_unit), frame.step(volume.diagonal), frame)
    # room for the uint8 texture beside the tables and target, not for 4-byte coefficients
    budget = 2 * int(np.prod(volume.dims)) + tables.table_bytes(32) + target_bytes(8, 8)
    with Raycaster(gl.ctx, gpu_memory_budget=budget, downsample=False) as small:
        small.render(volume, tf, camera, (8, 8), frame)
        with pytest.raises(GpuError, match="does not fit"):
            small.render(volume, tf, camera, (8, 8), frame, filter="cubic")
    with Raycaster(gl.ctx, gpu_memory_budget=budget) as coarse:
        with pytest.warns(VolRayWarning, match="level of detail 1"):
            coarse.render(volume, tf, camera, (8, 8), frame, filter="cubic")
        assert coarse.stats["coefficient_uploads"] == 1


# -- iso-surfaces -------------------------------------------------------------------------------
@pytest.mark.parametrize("filter", ["linear", "cubic"])
def test_iso_depth_of_a_sphere_is_its_radius_and_the_reference(gl, filter):
    n, size = 48, 40
    volume, camera, radius, rho = sphere_disc(n, size)
    image, depth = gl.render_isosurface(make_request(volume, None, camera, settings(iso=0.5), filter=filter),
                                        (size, size))
    inside = rho < 0.9 * radius
    expected = 3.0 - (0.5 + np.sqrt(np.maximum(radius ** 2 - rho ** 2, 0.0)))
    assert inside.sum() > 100
    assert np.abs(depth[inside] - expected[inside]).max() < 0.1 / n
    outside = rho > 1.05 * radius
    assert np.all(np.isinf(depth[outside])) and np.all(image[outside] == 0.0)
    assert np.all(image[inside] == [1.0, 1.0, 1.0, 1.0])  # unlit: the plain colour
    ref_image, ref_depth = render_isosurface(volume, camera, (size, size), 0.5, filter=filter)
    hit = np.isfinite(ref_depth)
    np.testing.assert_array_equal(np.isfinite(depth), hit)
    assert np.abs(depth[hit] - ref_depth[hit]).max() < 0.01 / n


def test_iso_diffuse_follows_lamberts_cosine_and_the_reference(gl):
    n, size = 48, 40
    volume, camera, radius, rho = sphere_disc(n, size)
    colour = (1.0, 0.5, 0.25)
    image, _ = gl.render_isosurface(make_request(volume, None, camera, settings(), shading=LAMBERT), (size, size),
                                    colour)
    inside = rho < 0.9 * radius
    cosine = np.sqrt(1.0 - (rho[inside] / radius) ** 2)
    for channel, c in enumerate(colour):
        np.testing.assert_allclose(image[inside, channel], c * cosine, atol=0.01)
    gooch = Shading(model="gooch")
    image, _ = gl.render_isosurface(make_request(volume, None, camera, settings(), shading=gooch), (size, size),
                                    colour)
    expected, _ = render_isosurface(volume, camera, (size, size), 0.5, colour, shading=gooch)
    assert np.abs(image - expected).max() < 2e-3


def test_iso_surface_stops_at_opaque_geometry_and_checks_its_arguments(gl):
    n, size = 24, 16
    volume, camera, radius, rho = sphere_disc(n, size)
    near = np.zeros((size, size), dtype=np.float32)  # geometry on the near plane hides everything
    request = make_request(volume, None, camera)
    image, depth = gl.render_isosurface(request, (size, size), depth=near)
    assert np.all(image == 0.0) and np.all(np.isinf(depth))
    for bad in (0.0, 1.0, "half", True):  # the iso value is the settings': they refuse one outside (0, 1)
        with pytest.raises(SettingsError, match="iso must be a number"):
            RenderSettings(iso=bad)
    with pytest.raises(SettingsError, match="color"):
        gl.render_isosurface(request, (size, size), color=(1, 0))


# -- the settings' shading, filter and iso (issue 10) ---------------------------------------------
def test_without_a_shading_the_settings_light_the_frame_by_the_headlight(gl):
    volume, tf, camera = scene("sphere-sharp-ortho")
    lit = settings(samples=64, shading="phong")
    image = gl.render(volume, tf, camera, SIZE, lit)
    np.testing.assert_array_equal(image, gl.render(volume, tf, camera, SIZE, lit, shading=Shading(model="phong")))
    unlit = gl.render(volume, tf, camera, SIZE, settings(samples=64))
    assert np.abs(image - unlit).max() > 0.05  # shading "none" (scenes.settings) is the unlit shader
    np.testing.assert_array_equal(unlit, gl.render(volume, tf, camera, SIZE, lit, shading=Shading()))
    faded = settings(samples=64, gradient_opacity=1.0)  # gradient opacity alone, unlit
    np.testing.assert_array_equal(gl.render(volume, tf, camera, SIZE, faded),
                                  gl.render(volume, tf, camera, SIZE, faded, shading=Shading(gradient_opacity=1.0)))
    cubic = settings(samples=64, filter="cubic")
    np.testing.assert_array_equal(gl.render(volume, tf, camera, SIZE, cubic),
                                  gl.render(volume, tf, camera, SIZE, settings(samples=64), filter="cubic"))
    # mip shows the maximum only: the settings' shading leaves it unlit (an explicit one raises, above)
    mip = settings(samples=64, compositing="mip")
    np.testing.assert_array_equal(gl.render(volume, tf, camera, SIZE, mip.replace(shading="phong")),
                                  gl.render(volume, tf, camera, SIZE, mip))


def test_compositing_iso_renders_the_iso_surface_in_the_tfs_colour(gl):
    from core.gpu.raycaster import iso_colour

    n, size = 24, 16
    volume, camera, radius, rho = sphere_disc(n, size)
    tf = TransferFunction([ControlPoint(0.0, (0.2, 0.4, 1.0), 0.0), ControlPoint(1.0, (1.0, 0.6, 0.2), 0.5)])
    iso = settings(compositing="iso", iso=0.4, shading="phong")
    image = gl.render(volume, tf, camera, (size, size), iso)
    assert iso_colour(tf, 0.4) == pytest.approx((0.52, 0.48, 0.68))
    expected, _ = gl.render_isosurface(make_request(volume, None, camera, iso, shading=Shading(model="phong")),
                                       (size, size), iso_colour(tf, 0.4))
    np.testing.assert_array_equal(image, expected)
    assert (image[..., 3] == 1.0).sum() > 50 and image[..., 3].min() == 0.0
