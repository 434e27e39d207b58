"""The transfer function as a Color Ramp, and the render settings on obj.volray."""

import bpy
import numpy as np
import pytest
from bpy_harness import core_camera, view_matrices

SIZE = (48, 48)


@pytest.fixture
def volume_object(volray):
    return volray.addon.api.add_builtin("marschner-lobb")


def _render(volray, obj):
    view, projection = view_matrices(volray)
    return volray.addon.api.render(obj, view, projection, SIZE)


def _core(volray, core_render, obj, tf, settings=None):
    view, projection = view_matrices(volray)
    volume = volray.addon.api.volume_of(obj)
    return core_render(volume, tf, core_camera(volray, obj, view, projection), SIZE, settings)


def _float32(volray, tf):
    """The same transfer function in numbers a ramp holds exactly (Blender stores float32)."""
    f = lambda v: float(np.float32(v))  # noqa: E731
    return volray.core.TransferFunction([volray.core.ControlPoint(f(p.s), tuple(map(f, p.color)), f(p.alpha))
                                         for p in tf.points], unit=tf.unit)


def _flat(tf):
    return [v for p in tf.points for v in (p.s, *p.color, p.alpha)]


def test_a_ramp_set_like_a_core_tf_gives_the_core_image(volray, core_render, volume_object):
    tf = _float32(volray, volray.core.default_transfer_function())
    ramp = volume_object.volray.transfer_ramp
    # by hand, through Blender's own ramp API: positions s, colours the emission, alpha per unit
    while len(ramp.elements) > 1:
        ramp.elements.remove(ramp.elements[-1])
    ramp.elements[0].position, ramp.elements[0].color = tf.points[0].s, (*tf.points[0].color, tf.points[0].alpha)
    for p in tf.points[1:]:
        ramp.elements.new(p.s).color = (*p.color, p.alpha)
    image = _render(volray, volume_object)
    assert image[..., 3].max() > 0.5  # something to compare
    np.testing.assert_allclose(image, _core(volray, core_render, volume_object, tf), atol=2e-5)


def test_the_ramp_reads_back_as_the_core_tf(volray, volume_object):
    api = volray.addon.api
    tf = volray.core.TransferFunction.from_dict({"points": [
        {"s": 0.0, "color": [0, 0, 0], "alpha": 0}, {"s": 0.25, "color": [0.2, 0.4, 1.0], "alpha": 0.05},
        {"s": 0.6, "color": [3.0, 1.5, 0.5], "alpha": 0.9}, {"s": 1.0, "color": [1, 1, 1], "alpha": 0.2}],
        "unit": 0.02})
    api.set_transfer_function(volume_object, tf)
    back = api.transfer_function(volume_object)
    assert back.unit == pytest.approx(0.02) and volume_object.volray.opacity_unit == pytest.approx(0.02)
    for p, q in zip(tf.points, back.points, strict=True):
        assert (q.s, *q.color, q.alpha) == pytest.approx((p.s, *p.color, p.alpha), abs=1e-6)


def test_editing_one_stop_changes_the_image_and_rebuilds_only_tables(volray, volume_object):
    before = _render(volray, volume_object)
    stats = volray.addon.worker.stats()
    volume_object.volray.transfer_ramp.elements[4].color = (0.1, 1.0, 0.2, 0.9)
    after = _render(volray, volume_object)
    assert np.abs(after - before).max() > 0.05
    new = volray.addon.worker.stats()
    assert new["volume_uploads"] == stats["volume_uploads"]  # the voxels stay on the GPU
    assert new["tf_uploads"] == stats["tf_uploads"] + 1
    assert new["preint_builds"] == stats["preint_builds"] + 1


def test_settings_are_the_cli_settings(volray, core_render, volume_object):
    s = volume_object.volray
    s.classification, s.compositing, s.rays, s.samples, s.jitter, s.coherence = "post", "btf", 2, 200, False, False
    s.opacity, s.termination, s.table_size, s.empty_skipping = "taylor", 0.75, 128, False
    settings = volray.addon.api.render_settings(volume_object)
    assert settings == volray.core.RenderSettings(classification="post", compositing="btf", rays=2, samples=200,
                                                  jitter=False, coherence=False, opacity="taylor",
                                                  termination=0.75, table_size=128, empty_skipping=False)
    tf = volray.addon.api.transfer_function(volume_object)
    np.testing.assert_allclose(_render(volray, volume_object),
                               _core(volray, core_render, volume_object, tf, settings), atol=2e-5)
    s.samples = 0  # below the core's limit: the property holds the core's minimum (case_settings.py)
    assert s.samples == 1 and volray.addon.api.problem(volume_object) is None


def test_auto_samples_are_the_core_estimate(volray, volume_object):
    import importlib

    estimate_samples = importlib.import_module(volray.core.__name__ + ".sampling").estimate_samples
    api, s = volray.addon.api, volume_object.volray
    s.classification, s.rays, s.samples = "post", 3, 99
    s.samples_auto = True
    settings = api.render_settings(volume_object)
    expected = estimate_samples(api.volume_of(volume_object), api.transfer_function(volume_object), settings)
    assert settings.samples == expected != 99 and expected % 3 == 0
    s.classification = "preint"  # pre-integration needs fewer
    assert api.render_settings(volume_object).samples < expected


def test_opacity_unit_and_window(volray, core_render, volume_object):
    s = volume_object.volray
    base = _render(volray, volume_object)
    s.opacity_unit = 0.01  # the ramp's alphas over a shorter length: denser
    tf = volray.addon.api.transfer_function(volume_object)
    assert tf.unit == pytest.approx(0.01)
    thicker = _render(volray, volume_object)
    assert thicker[..., 3].mean() > base[..., 3].mean()
    np.testing.assert_allclose(thicker, _core(volray, core_render, volume_object, tf), atol=2e-5)
    uploads = volray.addon.worker.stats()["volume_uploads"]
    s.window = (0.2, 0.8)
    assert np.abs(_render(volray, volume_object) - thicker).max() > 0.05
    assert volray.addon.worker.stats()["volume_uploads"] == uploads  # the window is a uniform
    s.window = (0.5, 0.5)
    assert "low < high" in volray.addon.api.problem(volume_object)


@pytest.mark.parametrize("preset", ["default", "ct_bone", "ct_soft_tissue", "mri", "neutral"])
def test_presets(volray, volume_object, preset):
    bpy.context.view_layer.objects.active = volume_object
    assert bpy.ops.volray.apply_preset(preset=preset) == {"FINISHED"}
    expected = volray.addon.presets.preset(preset)
    got = volray.addon.api.transfer_function(volume_object)
    assert _flat(got) == pytest.approx(_flat(expected), abs=1e-6)


def test_other_interpolations_follow_blender(volray, volume_object):
    ramp = volume_object.volray.transfer_ramp
    ramp.interpolation = "CONSTANT"
    tf = volray.addon.api.transfer_function(volume_object)
    for s in (0.1, 0.37, 0.55, 0.9):
        assert tf.rgba(np.array(s)) == pytest.approx(ramp.evaluate(s), abs=2e-2)


def test_a_deleted_ramp_node_is_a_problem_and_a_preset_restores_it(volray, volume_object):
    mat = volume_object.volray.transfer_material
    mat.node_tree.nodes.remove(mat.node_tree.nodes["VolRay Transfer Function"])
    assert volume_object.volray.transfer_ramp is None
    assert "missing" in volray.addon.api.problem(volume_object)
    bpy.context.view_layer.objects.active = volume_object
    bpy.ops.volray.apply_preset(preset="neutral")
    assert volray.addon.api.problem(volume_object) is None
