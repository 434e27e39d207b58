"""obj.volray's render settings are the core's table of them (core.settings.SETTINGS): every
field a property with the core's label, choices, limits and default, and no value the panel
can hold that the core rejects."""

import dataclasses
import importlib

import pytest


@pytest.fixture
def core_settings(volray):
    return importlib.import_module(volray.core.__name__ + ".settings")


@pytest.fixture
def volume_object(volray):
    return volray.addon.api.add_builtin("marschner-lobb")


def _rna(volume_object):
    return volume_object.volray.bl_rna.properties


def test_every_field_is_a_property_with_the_cores_spec(core_settings, volume_object):
    rna, defaults = _rna(volume_object), core_settings.RenderSettings()
    for field in dataclasses.fields(core_settings.RenderSettings):
        spec, prop = core_settings.SETTINGS[field.name], rna[field.name]
        kind, _ = core_settings.setting_type(field.name)
        default = getattr(defaults, field.name)
        assert prop.name == spec.label and prop.description.lower() == spec.help.lower()
        if spec.auto:
            auto = rna[field.name + "_auto"]
            assert auto.type == "BOOLEAN" and auto.default == (default is None)
            default = spec.fixed_default if default is None else default
        if spec.choices:
            assert prop.type == "ENUM"
            assert [(i.identifier, i.name, i.description) for i in prop.enum_items] == \
                [(c.value, c.label, c.description) for c in spec.choices]
        elif kind is bool:
            assert prop.type == "BOOLEAN"
        else:
            assert prop.type == ("INT" if kind is int else "FLOAT")
            assert (prop.hard_min, prop.hard_max) == pytest.approx((spec.minimum, spec.maximum))
            if spec.soft_maximum is not None:
                assert prop.soft_max == spec.soft_maximum
        assert prop.default == pytest.approx(default) if kind is float else prop.default == default


def test_a_fresh_object_has_the_cores_defaults(volray, core_settings, volume_object):
    assert volray.addon.api.render_settings(volume_object) == core_settings.RenderSettings()


def test_the_panel_cannot_hold_a_value_the_core_rejects(volray, core_settings, volume_object):
    s, rna = volume_object.volray, _rna(volume_object)
    for name, spec in core_settings.SETTINGS.items():
        if spec.maximum is None:
            continue
        kind, _ = core_settings.setting_type(name)
        for value in (spec.minimum - 1, spec.maximum * 2) if kind is int else (spec.minimum / 2, spec.maximum * 2):
            setattr(s, name, value)  # Blender clamps to the property's limits, the core's
            assert rna[name].hard_min <= getattr(s, name) <= rna[name].hard_max
            volray.addon.api.render_settings(volume_object)  # no SettingsError
            assert volray.addon.api.problem(volume_object) is None
    s.rays, s.samples = 16, 1  # fewer samples than rays: valid, each ray steps one diagonal
    assert volray.addon.api.render_settings(volume_object).samples == 1


def test_typing_a_number_turns_auto_off(volray, volume_object):
    s = volume_object.volray
    assert s.table_size_auto and volray.addon.api.render_settings(volume_object).table_size is None
    s.table_size = 1024
    assert not s.table_size_auto and volray.addon.api.render_settings(volume_object).table_size == 1024
    s.samples_auto = True
    s.samples = 300
    assert not s.samples_auto and volray.addon.api.render_settings(volume_object).samples == 300
