"""One schema of render settings (core.settings.SETTINGS): RenderSettings' validation and the
CLI's options are made from it (the add-on's properties, api keywords and panels:
tests/blender/case_settings.py), and a setting added to it reaches them all."""

from __future__ import annotations

import argparse

import pytest

from core.cli import build_parser, settings_from_arguments
from core.errors import SettingsError
from core.settings import (
    AUTO,
    GROUPS,
    KINDS,
    SETTINGS,
    ClassificationMode,
    CompositingMode,
    OpacityMode,
    RenderSettings,
    SettingSpec,
    When,
    mode_of,
)

FIELDS = list(SETTINGS)


def parse(*args: str) -> argparse.Namespace:
    return build_parser().parse_args(["render", *args])


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def test_the_settings_are_the_schemas():
    assert list(RenderSettings().to_dict()) == FIELDS
    with pytest.raises(SettingsError, match="unknown render setting 'bogus'"):
        RenderSettings(bogus=1)
    with pytest.raises(AttributeError):
        RenderSettings().rays = 2  # immutable
    assert RenderSettings(rays=2) == RenderSettings().replace(rays=2) != RenderSettings()
    assert len({RenderSettings(), RenderSettings(), RenderSettings(rays=2)}) == 2  # hashable by value


@pytest.mark.parametrize("name", FIELDS)
def test_spec_is_whole(name):
    spec = SETTINGS[name]
    assert spec.kind in KINDS and spec.group in GROUPS
    assert getattr(RenderSettings(), name) == spec.default
    assert (spec.fixed_default is not None) == (spec.default is None)  # what a UI offers when auto is off
    assert spec.optional or spec.default is not None  # None means auto, and only where it is described
    if spec.kind == "enum":
        assert spec.default in spec.values
    elif spec.kind in ("int", "float"):
        assert spec.minimum is not None and spec.maximum is not None and spec.minimum < spec.maximum
    for when in spec.applies:  # a capability every value of that mode setting's choices records
        assert all(hasattr(c.mode, when.capability) for c in SETTINGS[when.setting].choices)


@pytest.mark.parametrize("name", FIELDS)
def test_cli_option_per_field_with_the_cores_default_and_choices(name, capsys):
    spec = SETTINGS[name]
    assert getattr(parse(), name) == getattr(RenderSettings(), name)
    if spec.kind == "bool":
        assert getattr(parse(flag(name)), name) is True
        assert getattr(parse("--no-" + flag(name)[2:]), name) is False
    elif spec.kind == "enum":
        assert [getattr(parse(flag(name), v), name) for v in spec.values] == list(spec.values)
        with pytest.raises(SystemExit):
            parse(flag(name), "nonsense")
    else:
        assert getattr(parse(flag(name), str(spec.maximum)), name) == spec.maximum
    if spec.auto:
        assert getattr(parse(flag(name), AUTO), name) is None
    with pytest.raises(SystemExit):
        parse("--help")
    assert spec.help in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("name", [n for n in FIELDS if SETTINGS[n].maximum is not None])
def test_limits_are_the_validations(name):
    spec = SETTINGS[name]
    for value in (spec.minimum, spec.maximum):
        assert getattr(RenderSettings(**{name: getattr(parse(flag(name), str(value)), name)}), name) == value
    below = spec.minimum / 2 if spec.minimum > 0 else spec.minimum - 1  # a float limit of 0 has no half
    outside = (spec.minimum - 1, spec.maximum + 1) if spec.kind == "int" else (below, spec.maximum * 2)
    for value in outside:
        with pytest.raises(SettingsError, match=name):
            RenderSettings(**{name: getattr(parse(flag(name), str(value)), name)})


def test_cli_builds_the_settings_by_field_name():
    args = parse("--classification", "post", "--rays", "2", "--samples", "auto", "--no-jitter",
                 "--table-size", "512", "--termination", "1e-1")
    assert settings_from_arguments(args) == RenderSettings(classification="post", rays=2, samples=None,
                                                           jitter=False, table_size=512, termination=0.1)
    assert settings_from_arguments(parse()) == RenderSettings()


def test_the_shading_and_filter_choices_are_the_cores():
    from core.lighting import MODELS
    from core.tricubic import FILTERS

    assert SETTINGS["shading"].values == MODELS and SETTINGS["filter"].values == FILTERS
    assert RenderSettings().shading == "phong"  # lit by a headlight unless told otherwise


def test_every_mode_has_its_capability_record():
    for setting, record in (("compositing", CompositingMode), ("classification", ClassificationMode),
                            ("opacity", OpacityMode)):
        assert all(isinstance(c.mode, record) for c in SETTINGS[setting].choices), setting
    assert not mode_of("compositing", "mip").lit and mode_of("compositing", "ftb").lit
    assert mode_of("compositing", "iso").surface and not mode_of("compositing", "iso").classified
    assert RenderSettings(compositing="btf").compositing_mode == mode_of("compositing", "btf")
    with pytest.raises(SettingsError, match="nonsense"):
        mode_of("compositing", "nonsense")


def test_when_a_setting_applies_is_read_from_the_modes():
    values = RenderSettings(compositing="mip").to_dict()
    active = {name for name, spec in SETTINGS.items() if spec.is_active(values.__getitem__)}
    assert {"shading", "gradient_opacity", "iso", "coherence", "empty_skipping", "termination"}.isdisjoint(active)
    assert {"classification", "rays", "samples", "filter"} <= active
    values = RenderSettings(compositing="iso").to_dict()
    assert SETTINGS["iso"].is_active(values.__getitem__) and SETTINGS["shading"].is_active(values.__getitem__)


THROWAWAY = SettingSpec("vector", (0.0, 0.5, 1.0), "Throwaway", "a vector no feature reads", size=3,
                        minimum=-1.0, maximum=1.0, metavar=("X", "Y", "Z"), group="advanced",
                        applies=(When("compositing", "lit"),))


@pytest.fixture
def throwaway(monkeypatch):
    """SETTINGS with one more setting, a vector, as a new feature would add it."""
    monkeypatch.setitem(SETTINGS, "throwaway_vector", THROWAWAY)
    return "throwaway_vector"


def test_a_vector_added_to_the_schema_reaches_the_settings_and_the_cli(throwaway, capsys):
    assert RenderSettings().throwaway_vector == (0.0, 0.5, 1.0)
    assert RenderSettings(throwaway_vector=[1, 0, -1]).throwaway_vector == (1, 0, -1)  # held as a tuple
    for bad in ((0.0, 2.0, 0.0), (0.0, 0.0), (0.0, float("nan"), 0.0), "abc"):
        with pytest.raises(SettingsError, match="throwaway_vector must be 3 numbers in"):
            RenderSettings(throwaway_vector=bad)
    args = parse("--throwaway-vector", "0.25", "-0.5", "1")
    assert settings_from_arguments(args).throwaway_vector == (0.25, -0.5, 1.0)
    assert settings_from_arguments(parse()).throwaway_vector == THROWAWAY.default
    with pytest.raises(SystemExit):
        parse("--throwaway-vector", "1", "2")
    with pytest.raises(SystemExit):
        parse("--help")
    assert "a vector no feature reads" in " ".join(capsys.readouterr().out.split())


def test_the_schema_holds_object_references_and_lists(monkeypatch):
    monkeypatch.setitem(SETTINGS, "throwaway_object", SettingSpec(
        "object", None, "Throwaway Object", "an object no feature reads", id_type="Object"))
    monkeypatch.setitem(SETTINGS, "throwaway_list", SettingSpec(
        "list", (), "Throwaway List", "points no feature reads", size=3, minimum=0.0, maximum=1.0))
    settings = settings_from_arguments(parse("--throwaway-object", "Cube", "--throwaway-list", "0", "0", "1",
                                             "--throwaway-list", "1", "1", "1"))
    assert settings.throwaway_object == "Cube"
    assert settings.throwaway_list == ((0.0, 0.0, 1.0), (1.0, 1.0, 1.0))
    assert settings_from_arguments(parse()).throwaway_list == () and RenderSettings().throwaway_object is None
    with pytest.raises(SettingsError, match="throwaway_list"):
        RenderSettings(throwaway_list=((0.0, 2.0, 0.0),))
    with pytest.raises(SettingsError, match="throwaway_object"):
        RenderSettings(throwaway_object=3)
