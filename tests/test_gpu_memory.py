"""GPU memory and GL errors (issue 12): a volume beyond the budget renders at a coarser level of
detail with one warning, or raises GpuError; framebuffers beyond the budget or the GL limits
raise naming the size and the limit; non-finite pixels raise instead of being returned; a
ray caster that owns its context releases it when collected."""

from __future__ import annotations

import gc
import types
import warnings
import weakref

import numpy as np
import pytest

from core import Camera, ControlPoint, RenderSettings, TransferFunction, Volume
from core.errors import GpuError, SettingsError, VolRayError, VolRayWarning
from core.gpu import Raycaster
from core.gpu.gl import check_gl
from core.gpu.lod import downsample, level_dims, level_spacing
from core.gpu.memory import GPU_BUDGET_ENV

SIZE = (32, 32)
SETTINGS = RenderSettings(shading="none", rays=1, samples=128, jitter=False, table_size=64)
KIB = 1 << 10


def blob() -> Volume:
    """A smooth 64^3 uint8 field (256 KiB): coarser levels stay close to it."""
    z, y, x = np.mgrid[0:64, 0:64, 0:64] / 63.0
    field = np.exp(-((x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.55) ** 2) / 0.08)
    return Volume((field * 255).astype(np.uint8), name="blob")


def scene():
    tf = TransferFunction([ControlPoint(0.0, (0.2, 0.4, 1.0), 0.0), ControlPoint(1.0, (1.0, 0.6, 0.2), 0.8)])
    camera = Camera.perspective((1.9, -1.2, 1.5), (0.5, 0.5, 0.5), (0, 0, 1), 35)
    return tf, camera


@pytest.fixture
def small(gl_context):
    """A ray caster on the session context with a budget of 200 KiB: the blob's 256 KiB does not
    fit, its 32 KiB level 1 does (beside ~80 KiB of tables and target)."""
    rc = Raycaster(gl_context, gpu_memory_budget=200 * KIB)
    yield rc
    rc.release()
    assert gl_context.error == "GL_NO_ERROR"


# -- levels of detail ---------------------------------------------------------------------------
def test_levels_halve_each_axis_and_keep_the_box():
    data = np.arange(5 * 4 * 3, dtype=np.float32).reshape(5, 4, 3)
    half = downsample(data, 1)
    assert half.shape == (3, 2, 2) == level_dims(data.shape, 1)
    assert half[0, 0, 0] == data[0:2, 0:2, 0:2].mean()
    assert half[2, 1, 1] == data[4, 2:4, 2].mean()  # odd edges average with themselves
    np.testing.assert_allclose(np.array(level_spacing((1.0, 2.0, 0.5), (5, 4, 3), 1)) * level_dims((5, 4, 3), 1),
                               np.array((1.0, 2.0, 0.5)) * (5, 4, 3))
    ints = downsample(np.array([[[0, 255]]], np.uint8).repeat(2, 0).repeat(2, 1), 1)
    assert ints.dtype == np.uint8 and ints.item() == 128  # the mean 127.5, rounded half to even
    assert downsample(data, 2).shape == level_dims(data.shape, 2) == (2, 1, 1)


def test_a_volume_beyond_the_budget_renders_at_a_coarser_level(gl, small):
    volume = blob()
    tf, camera = scene()
    full = gl.render(volume, tf, camera, SIZE, SETTINGS)
    with pytest.warns(VolRayWarning, match=r"blob: 64 x 64 x 64 uint8 .* rendering level of detail 1, "
                                           r"32 x 32 x 32 uint8") as caught:
        coarse = small.render(volume, tf, camera, SIZE, SETTINGS)
    assert len([w for w in caught if issubclass(w.category, VolRayWarning)]) == 1
    assert small.stats["downsampled_uploads"] == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the level is kept with the texture: warned once
        again = small.render(volume, tf, camera, SIZE, SETTINGS)
    np.testing.assert_array_equal(again, coarse)
    assert full[..., 3].max() > 0.3
    assert not np.array_equal(coarse, full)  # the coarse level really was drawn
    assert np.abs(coarse - full).max() < 0.03 and np.sqrt(np.mean((coarse - full) ** 2)) < 5e-3


def test_a_lit_frame_charges_its_8_bytes_a_voxel(gl_context):
    """The lit texture (value and gradient, core/gradient.py) goes through the same budget: 600 KiB
    holds the blob's 256 KiB unlit at full resolution, and lit (2 MiB) only at level 1 (256 KiB)."""
    volume = blob()
    tf, camera = scene()
    rc = Raycaster(gl_context, gpu_memory_budget=600 * KIB)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            rc.render(volume, tf, camera, SIZE, SETTINGS)  # unlit: no level of detail
        with pytest.warns(VolRayWarning, match=r"blob: 64 x 64 x 64 4 x uint16 \(2.00 MiB\) values and gradients .* level "
                                               r"of detail 1, 32 x 32 x 32 4 x uint16"):  # the texture's size
            lit = rc.render(volume, tf, camera, SIZE, SETTINGS.replace(shading="phong"))
        assert lit[..., 3].max() > 0.3 and rc.stats["gradient_uploads"] == 1
    finally:
        rc.release()


def test_skipping_reads_the_bricks_of_the_level_it_draws(gl, small):
    volume = blob()
    tf, camera = scene()
    with pytest.warns(VolRayWarning):
        images = [small.render(volume, tf, camera, SIZE, SETTINGS.replace(empty_skipping=skip)) for skip in (False, True)]
    assert np.abs(images[0] - images[1]).max() < 1e-5


def test_without_downsampling_a_volume_beyond_the_budget_raises(gl_context):
    tf, camera = scene()
    rc = Raycaster(gl_context, gpu_memory_budget=200 * KIB, downsample=False)
    try:
        with pytest.raises(GpuError, match=r"blob: 64 x 64 x 64 uint8 \(256.00 KiB\) does not fit the GPU: "
                                           r".*200.00 KiB \(gpu_memory_budget\).*downsampling is off"):
            rc.render(blob(), tf, camera, SIZE, SETTINGS)
    finally:
        rc.release()
    assert gl_context.error == "GL_NO_ERROR"


def test_the_3d_texture_size_limit_picks_a_level_too(gl):
    limit = gl.ctx.info["GL_MAX_3D_TEXTURE_SIZE"]
    wide = Volume(np.full((2, 2, limit + 2), 200, np.uint8), name="wide")
    tf, camera = scene()
    with pytest.warns(VolRayWarning, match=rf"rendering level of detail 1, {limit // 2 + 1} x 1 x 1"):
        gl.render(wide, tf, camera, (8, 8), SETTINGS)
    strict = Raycaster(gl.ctx, downsample=False)
    try:
        with pytest.raises(GpuError, match=rf"{limit + 2} x 2 x 2 .*3D textures up to {limit} per side"):
            strict.render(wide, tf, camera, (8, 8), SETTINGS)
    finally:
        strict.release()


def test_the_budget_comes_from_the_environment(gl_context, monkeypatch):
    tf, camera = scene()
    monkeypatch.setenv(GPU_BUDGET_ENV, "200K")
    rc = Raycaster(gl_context)
    try:
        with pytest.warns(VolRayWarning, match=rf"level of detail 1.*{GPU_BUDGET_ENV}|{GPU_BUDGET_ENV}.*level"):
            rc.render(blob(), tf, camera, SIZE, SETTINGS)
        monkeypatch.setenv(GPU_BUDGET_ENV, "lots")
        with pytest.raises(SettingsError, match=GPU_BUDGET_ENV):
            rc.render(Volume(np.zeros((4, 4, 4), np.uint8)), tf, camera, SIZE, SETTINGS)
    finally:
        rc.release()
    with pytest.raises(SettingsError, match="gpu_memory_budget"):
        Raycaster(gl_context, gpu_memory_budget=0)


def test_a_table_beyond_the_budget_raises(gl_context):
    tf, camera = scene()
    rc = Raycaster(gl_context, gpu_memory_budget=200 * KIB)
    try:
        with pytest.raises(GpuError, match=r"1024 x 1024 pre-integration table \(16.0\d MiB\) does not fit"):
            rc.render(Volume(np.zeros((4, 4, 4), np.uint8)), tf, camera, (8, 8), SETTINGS.replace(table_size=1024))
    finally:
        rc.release()
    assert gl_context.error == "GL_NO_ERROR"


# -- framebuffers -------------------------------------------------------------------------------
def test_the_largest_image_beyond_the_budget_raises_naming_size_and_limit(gl_context):
    tf, camera = scene()
    rc = Raycaster(gl_context, gpu_memory_budget=64 << 20)
    try:
        with pytest.raises(GpuError, match=r"16384 x 16384 RGBA32F render target \(4.00 GiB\) does not fit "
                                           r"the GPU memory budget of 64.00 MiB"):
            rc.render(blob(), tf, camera, (16384, 16384), SETTINGS)
        with pytest.raises(SettingsError, match="1..16384 per side"):
            rc.target((16385, 16))
    finally:
        rc.release()
    assert gl_context.error == "GL_NO_ERROR"


def test_gl_errors_become_gpu_errors_naming_what_failed():
    check_gl(types.SimpleNamespace(error="GL_NO_ERROR"), "nothing")
    with pytest.raises(GpuError, match="uploading x failed on the GPU: GL_OUT_OF_MEMORY"):
        check_gl(types.SimpleNamespace(error="GL_OUT_OF_MEMORY"), "uploading x")


# -- results ------------------------------------------------------------------------------------
def test_non_finite_pixels_raise_naming_the_settings(gl):
    class Glaring(TransferFunction):
        """Validation refuses colours that overflow; this backstop must still catch a table
        that does (a future bug, a driver's)."""

        def table(self, size: int, unit: float) -> np.ndarray:
            return np.full((size, 4), 3e38, np.float32)

    volume = Volume(np.full((8, 8, 8), 100, np.uint8))
    glaring = Glaring([ControlPoint(0.0, (1.0, 1.0, 1.0), 1.0)], name="glaring")
    camera = Camera.orthographic((0.5, 0.5, 2), (0.5, 0.5, 0.5), (0, 1, 0), 1.2)
    with pytest.raises(VolRayError, match=r"non-finite pixel.*'glaring'.*'classification': 'post'.*'rays': 4"):
        gl.render(volume, glaring, camera, (8, 8), RenderSettings(shading="none", classification="post", rays=4, samples=64))


# -- lifetime -----------------------------------------------------------------------------------
def test_dropped_ray_casters_release_their_own_contexts(gl_context):
    import moderngl

    refs, contexts = [], []
    for _ in range(3):
        rc = Raycaster()
        rc.target((8, 8))
        refs.append(weakref.ref(rc))
        contexts.append(rc.ctx)
    del rc
    gc.collect()
    assert all(ref() is None for ref in refs)
    assert all(isinstance(ctx.mglo, moderngl.InvalidObject) for ctx in contexts)
    borrowed = Raycaster(gl_context)  # a borrowed context stays the caller's
    borrowed.release()
    borrowed.release()  # twice is harmless
    assert not isinstance(gl_context.mglo, moderngl.InvalidObject)
