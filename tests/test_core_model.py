"""The CPU side of core: volumes, transfer functions, cameras, settings, shader templates."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import (
    Camera,
    ControlPoint,
    RenderSettings,
    SettingsError,
    TransferFunction,
    Volume,
    VolumeFormatError,
)
from core.camera import default_camera
from core.io import read_raw
from core.preintegration import integral_functions
from core.reference import TrilinearField
from core.sampling import resolve
from core.shaders import SHADER_DIR, raycast_defines, shader_source
from core.transfer import default_transfer_function

ROOT = Path(__file__).resolve().parents[1]


# -- volume -------------------------------------------------------------------------------------
def test_volume_extent_and_default_window():
    v = Volume(np.zeros((16, 32, 64), np.uint16) + np.arange(64, dtype=np.uint16), spacing=(1, 2, 0.5))
    assert v.dims == (64, 32, 16)
    np.testing.assert_allclose(v.extent, [1.0, 1.0, 0.125])  # 64*1, 32*2, 16*0.5 over 64
    assert v.window == (0.0, 63.0)  # uint16: the data's range
    assert Volume(np.zeros((2, 2, 2), np.uint8)).window == (0.0, 255.0)
    assert v.default_unit == pytest.approx(1 / 64)


@pytest.mark.parametrize("data, message", [
    (np.zeros((4, 4)), "3D"), (np.zeros((4, 4, 4), np.complex64), "dtype"), (np.zeros((0, 4, 4)), "empty")])
def test_volume_rejects_bad_arrays(data, message):
    with pytest.raises(VolumeFormatError, match=message):
        Volume(data)


@pytest.mark.parametrize("kw", [{"spacing": (1, 0, 1)}, {"spacing": (1, 1)}, {"window": (5, 5)},
                                {"spacing": (1e308, 1e308, 1e308)}, {"spacing": (1e-300, 1, 1)},
                                {"window": (-1e308, 1e308)}, {"window": (float("nan"), 1)}])
def test_volume_rejects_bad_spacing_and_window(kw):
    with pytest.raises(VolumeFormatError):
        Volume(np.zeros((2, 2, 2), np.uint8), **kw)


# -- raw loader ---------------------------------------------------------------------------------
def test_raw_is_memory_mapped_and_ordered_x_fastest(tmp_path):
    data = np.arange(4 * 3 * 2, dtype=np.uint16).reshape(2, 3, 4)
    path = tmp_path / "v.raw"
    data.astype("<u2").tofile(path)
    v = read_raw(path, (4, 3, 2), "uint16", "little", spacing=(1, 1, 2))
    assert isinstance(v.data, np.memmap)
    np.testing.assert_array_equal(v.data, data)
    assert v.data[1, 2, 3] == 3 + 4 * (2 + 3 * 1)  # index = x + W (y + H z)
    big = tmp_path / "b.raw"
    data.astype(">u2").tofile(big)
    np.testing.assert_array_equal(read_raw(big, (4, 3, 2), "uint16", "big").data, data)


@pytest.mark.parametrize("dims, dtype, message", [
    ((4, 3, 3), "uint16", "truncated"), ((4, 3, 1), "uint16", "size mismatch"),
    ((4, 3, 2), "uint12", "unknown dtype"), ((0, 3, 2), "uint8", "absurd")])
def test_raw_errors_name_the_file(tmp_path, dims, dtype, message):
    path = tmp_path / "v.raw"
    np.zeros(24, np.uint16).tofile(path)
    with pytest.raises(VolumeFormatError, match=message) as e:
        read_raw(path, dims, dtype)
    assert str(path) in str(e.value)


def test_raw_missing_file(tmp_path):
    with pytest.raises(VolumeFormatError, match="no such file"):
        read_raw(tmp_path / "nope.raw", (1, 1, 1))


# -- transfer function --------------------------------------------------------------------------
def test_tf_table_is_piecewise_linear_and_clamped():
    tf = TransferFunction([ControlPoint(0.25, (1, 0, 0), 0.0), ControlPoint(0.75, (0, 0, 1), 0.5)])
    rgba = tf.rgba(np.array([0.0, 0.25, 0.5, 0.75, 1.0]))
    np.testing.assert_allclose(rgba[:, 0], [1, 1, 0.5, 0, 0])
    np.testing.assert_allclose(rgba[:, 3], [0, 0, 0.25, 0.5, 0.5])
    table = tf.table(5, unit=0.1)
    assert table.dtype == np.float32
    np.testing.assert_allclose(table[4, 3], -np.log(0.5) / 0.1, rtol=1e-6)  # tau = -ln(1 - a) / unit


def test_tf_alpha_one_gives_finite_extinction():
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 1.0)])
    assert np.isfinite(tf.table(2, 0.01)).all()


def test_tf_json_round_trip(tmp_path):
    tf = TransferFunction([ControlPoint(0.3, (0.1, 0.2, 0.3), 0.6), ControlPoint(0.9, (1, 1, 1), 1)], unit=0.05)
    path = tmp_path / "tf.json"
    path.write_text(json.dumps(tf.to_dict()))
    assert TransferFunction.load(path) == tf


@pytest.mark.parametrize("text, message", [
    ("{", "JSON"), ('{"points": []}', "at least one"), ('{"points": [{"s": 2, "color": [1,1,1], "alpha": 1}]}', "in \\[0, 1\\]"),
    ('{"points": [{"s": 0.5, "color": [1,1], "alpha": 1}]}', "color"), ('{"nope": 1}', "points"),
    ('{"points": [{"s": 0.5, "color": [1,1,1], "alpha": 1}], "unit": -1}', "unit"),
    # NaN from float32 tables: a tiny unit overflows tau, huge colours overflow the integrals
    ('{"points": [{"s": 0.5, "color": [1,1,1], "alpha": 0.5}], "unit": 1e-40}', "unit must be a length"),
    ('{"points": [{"s": 0.5, "color": [1,1,1], "alpha": 0.5}], "unit": true}', "unit"),
    ('{"points": [{"s": 0.1, "color": [1,1,1], "alpha": 0}, {"s": 0.5, "color": [1e37,1,1], "alpha": 0.5}]}',
     "point 1 \\(s=0.5\\): color"),
    ('{"points": [{"s": 0.5, "color": [1,1,1], "alpha": NaN}]}', "alpha"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply")])
def test_tf_file_errors(tmp_path, text, message):
    path = tmp_path / "tf.json"
    path.write_text(text)
    with pytest.raises(SettingsError, match=message):
        TransferFunction.load(path)


def test_extreme_accepted_tfs_give_finite_tables():
    for unit, color in ((1e-6, 1e4), (1e6, 0.0)):
        tf = TransferFunction([ControlPoint(0.2, (color,) * 3, 0.0), ControlPoint(0.5, (color,) * 3, 1.0)], unit=unit)
        table = tf.table(4096, tf.resolve_unit(0.01))
        assert np.isfinite(table).all() and np.isfinite(integral_functions(table)).all()


# -- table size from the transfer function -------------------------------------------------------
def test_default_tf_keeps_the_default_table():
    from core.transfer import DEFAULT_TABLE_SIZE, default_transfer_function

    tf = default_transfer_function()
    assert tf.needed_table_size() == DEFAULT_TABLE_SIZE == 256
    assert RenderSettings().table_size is None
    assert resolve(RenderSettings(), None, tf).table_size == 256


def test_a_narrow_peak_gets_a_table_that_resolves_it():
    from core.transfer import ENTRIES_PER_FEATURE, peak

    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), *peak(0.5003, 1e-3, (1, 1, 1), 0.9)])
    assert tf.narrowest_feature() == pytest.approx((1e-3, 0.4993))
    size = resolve(RenderSettings(), None, tf).table_size
    assert (size - 1) * 1e-3 >= ENTRIES_PER_FEATURE
    # the table's nodes land on the peak: it does not vanish between two entries as at 256
    assert tf.table(size, 0.01)[:, 3].max() > 0.8 * tf.table(4096, 0.01)[:, 3].max()
    assert tf.table(256, 0.01)[:, 3].max() == 0.0
    # an explicit size is kept
    assert resolve(RenderSettings(table_size=256), None, tf).table_size == 256


def test_flat_stretches_and_steps_are_no_features():
    flat = TransferFunction([ControlPoint(0.5, (1, 1, 1), 0.3), ControlPoint(0.5001, (1, 1, 1), 0.3)])
    step = TransferFunction([ControlPoint(0.5, (1, 1, 1), 0.0), ControlPoint(0.5, (1, 1, 1), 0.9),
                             ControlPoint(1.0, (1, 1, 1), 0.9)])
    invisible = TransferFunction([ControlPoint(0.5, (1, 0, 0), 0.0), ControlPoint(0.5001, (0, 1, 0), 0.0)])
    for tf in (flat, step, invisible):
        assert tf.needed_table_size() == 256


def test_a_feature_beyond_the_largest_table_warns():
    from core.errors import VolRayWarning
    from core.transfer import MAX_TABLE_SIZE, peak

    tf = TransferFunction(peak(0.5, 1e-5, (1, 1, 1), 0.9), name="spike.json")
    with pytest.warns(VolRayWarning, match="spike.json: the feature at s = 0.5"):
        assert resolve(RenderSettings(), None, tf).table_size == MAX_TABLE_SIZE


def test_integral_functions_are_exact_for_linear_cells():
    table = np.array([[1, 0, 0, 0.0], [0, 1, 0, 2.0], [0, 0, 1, 2.0]])
    k = integral_functions(table)
    np.testing.assert_allclose(k[:, 3], [0, 0.5, 1.5])  # int tau: trapezoids of width 1/2
    # int over [0, 1/2] of L tau with L_r = 1 - 2s, tau = 4s: int 4s - 8s^2 = 1/2 - 1/3
    assert k[1, 0] == pytest.approx(0.5 - 1 / 3)


# -- cameras ------------------------------------------------------------------------------------
def test_orthographic_rays_are_parallel_and_oriented():
    cam = Camera.orthographic((0.5, 0.5, 3), (0.5, 0.5, 0.5), (0, 1, 0), 2.0)
    origin, direction = cam.pixel_rays(4, 2)
    np.testing.assert_allclose(direction, np.broadcast_to([0, 0, -1], direction.shape), atol=1e-12)
    # width spans height * W / H; row 0 at the top; pixel centres
    np.testing.assert_allclose(origin[0, 0, :2], [0.5 - 2.0 + 0.5, 0.5 + 0.5])
    np.testing.assert_allclose(origin[1, 3, :2], [0.5 + 2.0 - 0.5, 0.5 - 0.5])


def test_perspective_centre_ray_hits_the_target():
    cam = Camera.perspective((3, 1, 2), (0.5, 0.25, 0.5), (0, 0, 1), 40)
    origin, direction = cam.pixel_rays(3, 3)
    expected = np.array([0.5, 0.25, 0.5]) - np.array([3, 1, 2])
    np.testing.assert_allclose(direction[1, 1], expected / np.linalg.norm(expected), atol=1e-9)


def test_matrix_camera_equals_look_at_camera():
    cam = Camera.perspective((3, 1, 2), (0.5, 0.25, 0.5), (0, 0, 1), 40)
    raw = Camera.from_dict({"view": cam.view.tolist(), "projection": cam.projection(2.0).tolist()})
    for a, b in zip(cam.pixel_rays(8, 4), raw.pixel_rays(8, 4), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("d, message", [
    ({"type": "fisheye", "eye": [0, 0, 1], "target": [0, 0, 0]}, "type"),
    ({"type": "perspective", "eye": [0, 0, 1], "target": [0, 0, 1]}, "coincide"),
    ({"type": "perspective", "eye": [0, 0, 1], "target": [0, 0, 0], "up": [0, 0, 1]}, "parallel"),
    ({"type": "perspective", "eye": [0, 0], "target": [0, 0, 0]}, "three"),
    ({"type": "perspective", "eye": [0, 0, 1], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y": 180}, "fov_y"),
    ({"type": "orthographic", "eye": [0, 0, 1], "target": [0, 0, 0], "up": [0, 1, 0], "height": 0}, "height"),
    ({"view": [[1, 0], [0, 1]], "projection": np.eye(4).tolist()}, "4x4"),
    ({"view": np.zeros((4, 4)).tolist(), "projection": np.eye(4).tolist()}, "singular"),
    # an eye beyond the far plane: float64 cannot invert the matrix (1e16), or overflows (1e300)
    ({"eye": [1e16, 1e16, 1e16], "target": [0.5, 0.5, 0.5]}, "eye lies 1.73e"),
    ({"eye": [1e300, 0, 0], "target": [0.5, 0.5, 0.5]}, "eye lies inf"),
    ({"eye": [3, 3, 3], "target": [0, 0, -1e300]}, "target lies"),
    ({"eye": [3, 3, 3], "target": [0, 0, 0], "up": [1e300, 1e300, 1e300]}, "parallel"),
    ({"eye": [3, 3, 3], "target": [0, 0, 0], "fov_y": 1e-300}, "fov_y"),
    ({"type": "orthographic", "eye": [3, 3, 3], "target": [0, 0, 0], "height": 1e300}, "height"),
    ({"view": np.diag([1e300, 1, 1, 1]).tolist(), "projection": np.diag([1e300, 1, 1, 1]).tolist()}, "inverted"),
    ({"view": np.diag([1e-200, 1, 1, 1]).tolist(), "projection": np.diag([1e-200, 1, 1, 1]).tolist()}, "inverted")])
def test_camera_errors(d, message):
    with pytest.raises(SettingsError, match=message), np.errstate(all="raise"):
        Camera.from_dict(d, name="cam.json")
    with pytest.raises(SettingsError, match="^cam.json: "):  # the file is named once
        Camera.from_dict(d, name="cam.json")


def test_accepted_cameras_give_finite_rays():
    for camera in (Camera.perspective((400, 1, 2), (0.5, 0.5, 0.5), fov_y=0.01),
                   Camera.orthographic((0.5, 0.5, 300), (0.5, 0.5, 0.5), (0, 1, 0), 1e-5),
                   Camera.perspective((3, 1, 2), (0.5, 0.5, 0.5), fov_y=179)):
        origin, direction = camera.pixel_rays(4, 3)
        assert np.isfinite(origin).all() and np.isfinite(direction).all()


def test_default_camera_sees_the_whole_box():
    extent = np.array([1.0, 0.5, 0.25])
    cam = default_camera(extent)
    corners = np.array([[x, y, z, 1] for x in (0, extent[0]) for y in (0, extent[1]) for z in (0, extent[2])])
    clip = corners @ (cam.projection(1.0) @ cam.view).T
    ndc = clip[:, :3] / clip[:, 3:]
    assert np.abs(ndc[:, :2]).max() < 1.0


# -- settings and shader templates (no GPU) -----------------------------------------------------
@pytest.mark.parametrize("kw, message", [
    ({"classification": "pre"}, "classification"), ({"compositing": "over"}, "compositing"),
    ({"rays": 0}, "rays"), ({"rays": 17}, "rays"), ({"samples": 0}, "samples"),
    ({"samples": 10**9}, "samples"), ({"samples": 16385}, "samples"), ({"samples": True}, "samples"),
    ({"termination": 0}, "termination"), ({"termination": float("nan")}, "termination"),
    ({"termination": float("inf")}, "termination"), ({"jitter": 1}, "jitter"),
    ({"table_size": 1}, "table_size"), ({"table_size": 8192}, "table_size"), ({"opacity": "linear"}, "opacity"),
    ({"rays": 2.5}, "rays")])
def test_settings_reject_absurd_values(kw, message):
    with pytest.raises(SettingsError, match=message):
        RenderSettings(**kw)


def test_step_is_shared_by_the_rays():
    s = RenderSettings(rays=5, samples=600)
    assert s.step(np.sqrt(3)) == pytest.approx(5 * np.sqrt(3) / 600)


def test_samples_limits_do_not_depend_on_rays():
    # fewer samples than rays: each ray still takes one sample per diagonal (the step is capped)
    few = RenderSettings(rays=16, samples=1)
    assert few.step(2.0) == 2.0
    assert RenderSettings(rays=1, samples=16384).step(1.0) == pytest.approx(1 / 16384)


def test_shader_variants_are_selected_by_defines():
    defines = raycast_defines(RenderSettings(classification="preint-approx", compositing="btf", opacity="taylor"))
    # coherence (several rays) and empty skipping are on by default: their code is compiled in
    assert defines == ("CLASSIFICATION_PREINT_APPROX", "COMPOSITING_BTF", "OPACITY_TAYLOR", "COHERENCE",
                       "EMPTY_SKIPPING")
    assert raycast_defines(RenderSettings(classification="preint-approx", compositing="btf", opacity="taylor",
                                          coherence=False, empty_skipping=False)) == defines[:3]
    assert "COHERENCE" not in raycast_defines(RenderSettings(rays=1))
    source = shader_source("raycast", "fragment", defines)
    assert source.startswith("#version 330 core\n#define FRAGMENT_SHADER\n#define CLASSIFICATION_PREINT_APPROX")
    assert "#line 1\n" in source
    # every variant the settings can ask for is spelled in the source
    text = (SHADER_DIR / "raycast.glsl").read_text()
    for c in ("POST", "PREINT", "PREINT_APPROX"):
        assert f"defined(CLASSIFICATION_{c})" in text
    for c in ("FTB", "MIP"):
        assert f"defined(COMPOSITING_{c})" in text
    with pytest.raises(SettingsError):
        shader_source("nonexistent", "fragment")


def test_trilinear_matches_gl_linear_on_texel_centres_and_clamps():
    data = np.random.default_rng(1).random((3, 4, 5)).astype(np.float32)
    v = Volume(data, window=(0.0, 1.0))
    field = TrilinearField(v)
    n = np.array(v.dims)
    i, j, k = 3, 2, 1
    centre = (np.array([i, j, k]) + 0.5) / n * v.extent
    assert field(centre[None])[0] == pytest.approx(data[k, j, i])
    assert field(np.array([[-1.0, -1.0, -1.0]]))[0] == pytest.approx(data[0, 0, 0])
    mid = (np.array([i + 1.0, j + 0.5, k + 0.5])) / n * v.extent  # halfway between two x centres
    assert field(mid[None])[0] == pytest.approx((data[k, j, i] + data[k, j, i + 1]) / 2)


# -- no bpy in core -----------------------------------------------------------------------------
def test_core_never_imports_bpy():
    for path in (ROOT / "core").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            assert not any(n.split(".")[0] in ("bpy", "gpu", "mathutils", "bmesh") for n in names), path
    code = "import sys, core, core.cli, core.gpu, core.reference; assert 'bpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_signed_data_keeps_its_own_units(tmp_path):
    hu = np.array([-1024, -500, 0, 400, 1500, 3071] * 4, dtype=np.int16).reshape(2, 3, 4)
    hu.astype("<i2").tofile(tmp_path / "ct.raw")
    v = read_raw(tmp_path / "ct.raw", (4, 3, 2), "int16")
    assert v.data.dtype == np.uint16 and v.value_offset == 32768
    assert v.value_range() == (-1024.0, 3071.0) and v.window == (-1024.0, 3071.0)
    windowed = Volume(v.data, window=(-1000, 400), value_offset=v.value_offset)
    field = TrilinearField(windowed)
    centre = (np.array([2, 0, 0]) + 0.5) / np.array(v.dims) * v.extent
    assert field(centre[None])[0] == pytest.approx((0 + 1000) / 1400)  # 0 HU in a -1000..400 window


def test_a_request_estimates_samples_for_the_window_in_force():
    import dataclasses

    from core.builtin import builtin_volume
    from core.request import make_request

    volume, tf = builtin_volume("marschner-lobb"), default_transfer_function()
    camera, window, auto = default_camera(volume.extent), (0.3, 0.5), RenderSettings(samples=None)
    passed = make_request(volume, tf, camera, auto, window=window)
    on_the_volume = make_request(dataclasses.replace(volume, window=window), tf, camera, auto)
    assert passed.window == on_the_volume.window == window
    assert passed.settings.samples == on_the_volume.settings.samples
    assert passed.settings.samples != make_request(volume, tf, camera, auto).settings.samples
    assert passed.settings.table_size is not None and passed.stored_window == window


def test_the_estimate_reads_the_window_in_stored_units():
    from core.sampling import estimate_samples

    rng = np.random.default_rng(3)
    data = rng.integers(0, 4000, (12, 12, 12)).astype(np.uint16)
    tf = default_transfer_function()
    offset = Volume(data, window=(-1000.0, 1000.0), value_offset=1000.0)
    plain = Volume(data, window=(0.0, 2000.0))
    assert estimate_samples(offset, tf) == estimate_samples(plain, tf)


def test_a_request_derives_the_shading_once_and_mip_stays_unlit():
    from core.builtin import builtin_volume
    from core.lighting import Shading
    from core.request import make_request

    volume, tf = builtin_volume("marschner-lobb"), default_transfer_function()
    camera = default_camera(volume.extent)
    assert make_request(volume, tf, camera).shading.model == "phong"
    assert make_request(volume, tf, camera, RenderSettings(compositing="mip")).shading is None
    assert make_request(volume, tf, camera, RenderSettings(shading="none")).shading is None
    with pytest.raises(SettingsError, match="mip"):
        make_request(volume, tf, camera, RenderSettings(compositing="mip"), shading=Shading(model="phong"))
    with pytest.raises(SettingsError, match="value window"):
        make_request(volume, tf, camera, window=(1.0, 1.0))
    assert make_request(volume, tf, camera, filter="cubic").settings.filter == "cubic"
    assert not make_request(volume, tf, camera).cuts
