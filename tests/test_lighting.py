"""The lighting model of core/lighting.py: its parameters, its files and its maths."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.errors import SettingsError
from core.lighting import MAX_LIGHTS, Light, Shading, lights_from_dict, load_lights

DOWN = np.array([0.0, 0.0, -1.0])  # a ray looking down -z
VOXEL = 0.01  # box units: a 100-voxel volume


def normals_at(angles: np.ndarray) -> np.ndarray:
    """Gradients (of a dense object: pointing inward) whose outward normals tilt by angles from +z."""
    return -np.stack([np.sin(angles), np.zeros_like(angles), np.cos(angles)], axis=-1) * 10.0


def test_headlight_diffuse_is_lamberts_cosine():
    angles = np.linspace(0.0, 1.4, 9)
    shading = Shading(model="phong", ambient=0.0, diffuse=1.0, specular=0.0)
    scale, offset, factor = shading.affine(normals_at(angles), DOWN, np.zeros((9, 3)), VOXEL)
    np.testing.assert_allclose(scale, np.cos(angles)[:, None].repeat(3, axis=1), atol=1e-12)
    np.testing.assert_array_equal(offset, 0.0)
    np.testing.assert_array_equal(factor, 1.0)


def test_lighting_is_two_sided():
    shading = Shading(model="phong")
    front = shading.affine(normals_at(np.array([0.3])), DOWN, np.zeros((1, 3)), VOXEL)
    back = shading.affine(-normals_at(np.array([0.3])), DOWN, np.zeros((1, 3)), VOXEL)
    for a, b in zip(front, back, strict=True):
        np.testing.assert_allclose(a, b)


def test_specular_peaks_on_the_mirror_direction():
    shading = Shading(model="phong", specular=1.0, shininess=50.0)
    _, offset, _ = shading.affine(normals_at(np.array([0.0, 0.3])), DOWN, np.zeros((2, 3)), VOXEL)
    assert offset[0, 0] == pytest.approx(1.0) and offset[1, 0] < 0.5


def test_gooch_is_warm_towards_the_light_and_cool_away():
    light = Light("directional", (-1.0, 0.0, 0.0))  # travels along -x: lights surfaces facing +x
    shading = Shading(model="gooch", ambient=0.0, specular=0.0, lights=(light,))
    facing = np.array([[-10.0, 0.0, 0.0], [10.0, 0.0, 0.0]])  # outward normals +x, -x
    view = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # each seen from its outside
    scale, offset, _ = shading.affine(facing, view, np.zeros((2, 3)), VOXEL)
    np.testing.assert_allclose(offset[0], 0.8 * np.array(shading.warm))
    np.testing.assert_allclose(offset[1], 0.8 * np.array(shading.cool))
    np.testing.assert_allclose(scale[:, 0], [0.8 * shading.warm_mix, 0.8 * shading.cool_mix])


def test_point_light_direction_depends_on_the_position():
    shading = Shading(model="phong", ambient=0.0, diffuse=1.0, specular=0.0,
                      lights=(Light("point", (0.0, 0.0, 2.0)),))
    points = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    scale, _, _ = shading.affine(normals_at(np.zeros(2)), DOWN, points, VOXEL)
    np.testing.assert_allclose(scale[:, 0], [1.0, 1.0 / np.sqrt(2.0)])


def test_no_gradient_gives_plain_emission_and_no_nan():
    for model in ("phong", "gooch"):
        shading = Shading(model=model, gradient_opacity=1.0, lights=(Light(), Light("point", (0, 0, 0))))
        scale, offset, factor = shading.affine(np.zeros((3, 3)), DOWN, np.zeros((3, 3)), VOXEL)
        np.testing.assert_array_equal(scale, 1.0)
        np.testing.assert_array_equal(offset, 0.0)
        np.testing.assert_array_equal(factor, 0.0)


def test_the_fade_is_smooth_and_full_beyond_its_threshold():
    shading = Shading(model="phong", ambient=0.0, diffuse=0.5, fade=0.02)  # 2 per box unit here
    w = shading.fade_weight(np.array([0.0, 0.5, 1.0, 2.0, 5.0]), VOXEL)
    np.testing.assert_allclose(w, [0.0, 0.15625, 0.5, 1.0, 1.0])
    # a small gradient is mostly unshaded, a large one fully shaded
    small, _, _ = shading.affine(np.array([[0.0, 0.0, -0.2]]), DOWN, np.zeros((1, 3)), VOXEL)
    big, _, _ = shading.affine(np.array([[0.0, 0.0, -20.0]]), DOWN, np.zeros((1, 3)), VOXEL)
    assert 0.95 < small[0, 0] < 1.0 and big[0, 0] == pytest.approx(0.5)
    # the fade is per voxel: the same gradient at a coarser resolution is shaded more
    coarse, _, _ = shading.affine(np.array([[0.0, 0.0, -0.2]]), DOWN, np.zeros((1, 3)), 10 * VOXEL)
    assert coarse[0, 0] < small[0, 0] - 0.05


def test_gradient_opacity_is_off_by_default():
    assert Shading(model="phong").affine(np.zeros((1, 3)), DOWN, np.zeros((1, 3)), VOXEL)[2][0] == 1.0
    assert not Shading().active and Shading(gradient_opacity=0.5).active


def test_lights_from_json(tmp_path):
    path = tmp_path / "lights.json"
    path.write_text(json.dumps({"lights": [{"type": "headlight", "strength": 0.5},
                                           {"type": "directional", "direction": [0, 1, -1], "color": [1, 0.5, 0]},
                                           {"type": "point", "position": [0.5, 0.5, 2]}]}))
    lights = load_lights(path)
    assert [light.kind for light in lights] == ["headlight", "directional", "point"]
    assert lights[0].strength == 0.5 and lights[1].color == (1.0, 0.5, 0.0)
    assert lights_from_dict([{"type": "headlight"}]) == (Light(),)


@pytest.mark.parametrize("content, words", [
    ("{", "not a readable JSON"),
    ('{"lights": []}', "at least one light"),
    ('{"lights": [{"type": "spot"}]}', "light type"),
    ('{"lights": [{"type": "directional"}]}', "needs 'direction'"),
    ('{"lights": [{"type": "directional", "direction": [0, 0, 0]}]}', "must not be zero"),
    ('{"lights": [{"type": "point", "position": [0, "a", 0]}]}', "three numbers"),
    ('{"lights": [{"strength": -1}]}', "strength"),
    ('{"lights": [{"color": [1, -1, 0]}]}', "non-negative"),
    ('[' + ', '.join(['{"type": "headlight"}'] * (MAX_LIGHTS + 1)) + ']', "at most"),
])
def test_bad_light_files_name_the_file_and_the_problem(tmp_path, content, words):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(SettingsError, match=words) as caught:
        load_lights(path)
    assert str(path) in str(caught.value)


@pytest.mark.parametrize("changes", [{"model": "toon"}, {"fade": 0.0}, {"shininess": 0.5},
                                     {"ambient": -0.1}, {"gradient_opacity": 2.0}, {"cool": (1, 2)},
                                     {"lights": (Light(),) * (MAX_LIGHTS + 1)}, {"specular": float("nan")}])
def test_bad_shading_settings_raise(changes):
    with pytest.raises(SettingsError):
        Shading(**changes)


def test_uniforms_fill_the_shader_light_array():
    values = Shading(model="gooch", lights=(Light(), Light("point", (1, 2, 3), strength=2.0))).uniforms(VOXEL)
    assert values["u_lighting.fade"] == pytest.approx(0.02 / VOXEL)
    assert "u_lighting.model" not in values and "u_lighting.count" not in values  # compiled in
    assert len(values["u_lighting.light"]) == MAX_LIGHTS
    assert values["u_lighting.light"][1] == (1.0, 2.0, 3.0, 1.0)
    assert values["u_lighting.radiance"][1] == (2.0, 2.0, 2.0)


def test_defines_compile_in_the_model_and_the_light_kinds():
    lights = (Light(), Light("point", (1, 2, 3)), Light("directional", (0, 0, -1)), Light("point", (0, 1, 0)))
    assert Shading(model="gooch", lights=lights).defines() == ("SHADE_GOOCH", "LIGHT_COUNT 4", "POINT_LIGHTS 10")
    assert Shading(model="none", gradient_opacity=0.5).defines() == ("LIGHT_COUNT 1", "POINT_LIGHTS 0",
                                                                      "GRADIENT_OPACITY")
