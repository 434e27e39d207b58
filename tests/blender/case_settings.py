"""obj.volray's render settings are the core's schema of them (core.settings.SETTINGS): every
setting a property with the core's label, choices, limits and default, no value the panel can
hold that the core rejects, and a setting added to the schema reaches the properties, the api's
keywords and the panel without an edit there."""

import importlib
from types import SimpleNamespace

import pytest
from bpy_harness import RecordingLayout


@pytest.fixture
def core_settings(volray):
    return importlib.import_module(volray.core.__name__ + ".settings")


@pytest.fixture
def volume_object(volray):
    return volray.addon.api.add_builtin("marschner-lobb")


def _rna(volume_object):
    return volume_object.volray.bl_rna.properties


def test_every_field_is_a_property_with_the_cores_spec(core_settings, volume_object):
    rna = _rna(volume_object)
    for name, spec in core_settings.SETTINGS.items():
        prop, default = rna[name], spec.default
        assert prop.name == spec.label and prop.description.lower() == spec.help.lower()
        if spec.auto:
            auto = rna[name + "_auto"]
            assert auto.type == "BOOLEAN" and auto.default == (default is None)
            default = spec.fixed_default if default is None else default
        if spec.kind == "enum":
            assert prop.type == "ENUM"
            assert [(i.identifier, i.name, i.description) for i in prop.enum_items] == \
                [(c.value, c.label, c.description) for c in spec.choices]
        elif spec.kind == "bool":
            assert prop.type == "BOOLEAN"
        else:
            assert prop.type == ("INT" if spec.kind == "int" else "FLOAT")
            assert (prop.hard_min, prop.hard_max) == pytest.approx((spec.minimum, spec.maximum))
            if spec.soft_maximum is not None:
                assert prop.soft_max == spec.soft_maximum
        assert prop.default == pytest.approx(default) if spec.kind == "float" else prop.default == default


def test_a_fresh_object_has_the_cores_defaults(volray, core_settings, volume_object):
    assert volray.addon.api.settings_of(volume_object) == core_settings.RenderSettings()
    resolved = volray.addon.api.render_settings(volume_object)  # auto chosen for its volume and ramp
    assert resolved.table_size is not None and resolved.replace(table_size=None) == core_settings.RenderSettings()


def test_the_panel_cannot_hold_a_value_the_core_rejects(volray, core_settings, volume_object):
    s, rna = volume_object.volray, _rna(volume_object)
    for name, spec in core_settings.SETTINGS.items():
        if spec.maximum is None:
            continue
        for value in (spec.minimum - 1, spec.maximum * 2) if spec.kind == "int" else (spec.minimum / 2, spec.maximum * 2):
            setattr(s, name, value)  # Blender clamps to the property's limits, the core's
            assert rna[name].hard_min <= getattr(s, name) <= rna[name].hard_max
            volray.addon.api.render_settings(volume_object)  # no SettingsError
            assert volray.addon.api.problem(volume_object) is None
    s.rays, s.samples = 16, 1  # fewer samples than rays: valid, each ray steps one diagonal
    assert volray.addon.api.render_settings(volume_object).samples == 1


def test_typing_a_number_turns_auto_off(volray, volume_object):
    s = volume_object.volray
    assert s.table_size_auto and volray.addon.api.settings_of(volume_object).table_size is None
    s.table_size = 1024
    assert not s.table_size_auto and volray.addon.api.settings_of(volume_object).table_size == 1024
    s.samples_auto = True
    s.samples = 300
    assert not s.samples_auto and volray.addon.api.render_settings(volume_object).samples == 300


def test_configure_takes_the_cores_names_and_values(volray, core_settings, volume_object):
    api = volray.addon.api
    api.configure(volume_object, compositing="mip", samples="auto", termination=0.5)
    settings = api.settings_of(volume_object)
    assert (settings.compositing, settings.samples, settings.termination) == ("mip", None, 0.5)
    with pytest.raises(core_settings.SettingsError, match="rays"):
        api.configure(volume_object, compositing="btf", rays=99)
    assert api.settings_of(volume_object).compositing == "mip"  # nothing set
    with pytest.raises(core_settings.SettingsError, match="unknown render setting"):
        api.configure(volume_object, bogus=1)


def _advanced_panel_calls(volray, obj):
    calls = []
    layout = RecordingLayout(calls)
    me = SimpleNamespace(layout=layout, split_layout=lambda: layout)
    volray.addon.panels.AdvancedPanel.draw(me, SimpleNamespace(object=obj))
    return calls


def _advanced_panel_props(volray, obj):
    return [args[1] for name, args, _ in _advanced_panel_calls(volray, obj) if name == "prop" and args[0] == obj.volray]


THROWAWAY = ("throwaway_vector", "throwaway_object", "throwaway_list")


def test_a_vector_added_to_the_schema_reaches_properties_api_and_panel(volray, core_settings):
    """A new setting is one schema entry: the add-on's properties, configure's keywords and the
    panel pick it up when the add-on registers, with no edit of their files."""
    properties, spec = volray.addon.properties, core_settings.SettingSpec
    core_settings.SETTINGS.update({
        "throwaway_vector": spec("vector", (0.0, 0.5, 1.0), "Throwaway", "a vector no feature reads", size=3,
                                 minimum=-1.0, maximum=1.0),
        "throwaway_object": spec("object", None, "Throwaway Object", "an object no feature reads", id_type="Object"),
        "throwaway_list": spec("list", (), "Throwaway List", "points no feature reads", size=3, minimum=0.0,
                               maximum=1.0)})
    properties.unregister()
    properties.register()
    try:
        obj = volray.addon.api.add_builtin("marschner-lobb")
        prop = obj.volray.bl_rna.properties["throwaway_vector"]
        assert (prop.type, prop.array_length, prop.name) == ("FLOAT", 3, "Throwaway")
        assert (prop.hard_min, prop.hard_max) == (-1.0, 1.0)
        assert tuple(prop.default_array) == (0.0, 0.5, 1.0)
        assert volray.addon.api.settings_of(obj).throwaway_vector == (0.0, 0.5, 1.0)
        volray.addon.api.configure(obj, throwaway_vector=(0.25, -0.5, 1.0))
        assert volray.addon.api.settings_of(obj).throwaway_vector == (0.25, -0.5, 1.0)
        with pytest.raises(core_settings.SettingsError, match="throwaway_vector"):
            volray.addon.api.configure(obj, throwaway_vector=(2.0, 0.0, 0.0))
        assert {"throwaway_vector", "throwaway_object"} <= set(_advanced_panel_props(volray, obj))
        assert volray.addon.api.problem(obj) is None
        # an object reference and a list, the other kinds a feature may add
        rna = obj.volray.bl_rna.properties
        assert (rna["throwaway_object"].type, rna["throwaway_list"].type) == ("POINTER", "COLLECTION")
        assert volray.addon.api.settings_of(obj).throwaway_object is None
        volray.addon.api.configure(obj, throwaway_object="Cube", throwaway_list=[(0, 0, 1), (0.5, 0.5, 0.5)])
        settings = volray.addon.api.settings_of(obj)
        assert settings.throwaway_object == "Cube"
        assert settings.throwaway_list == ((0.0, 0.0, 1.0), (0.5, 0.5, 0.5))
        with pytest.raises(core_settings.SettingsError, match="throwaway_list"):
            volray.addon.api.configure(obj, throwaway_list=[(0, 0, 2)])
        items = [args[0] for name, args, _ in _advanced_panel_calls(volray, obj) if name == "prop"
                 and args[1] == "value"]
        assert items == list(obj.volray.throwaway_list)  # a list is drawn as its items
    finally:
        for name in THROWAWAY:
            del core_settings.SETTINGS[name]
        properties.unregister()
        properties.register()
    assert not set(THROWAWAY) & set(_advanced_panel_props(volray, volray.addon.api.add_builtin("tori")))
