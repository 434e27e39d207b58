"""One table of render settings (core.settings.SETTINGS): RenderSettings' validation and the
CLI's flags are made from it (the add-on's properties: tests/blender/case_settings.py)."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from core.cli import build_parser
from core.errors import SettingsError
from core.settings import AUTO, SETTINGS, RenderSettings, setting_type

FIELDS = [f.name for f in dataclasses.fields(RenderSettings)]


def parse(*args: str) -> argparse.Namespace:
    return build_parser().parse_args(["render", *args])


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def test_every_field_has_a_spec_and_every_spec_a_field():
    assert list(SETTINGS) == FIELDS  # a field added without a spec (or a stale spec) fails here


@pytest.mark.parametrize("name", FIELDS)
def test_spec_matches_the_field_type(name):
    spec, (kind, optional) = SETTINGS[name], setting_type(name)
    assert optional == (spec.auto is not None)  # None means auto, and only where it is described
    assert (spec.fixed_default is not None) == (getattr(RenderSettings(), name) is None)
    if spec.choices:
        assert kind is str and getattr(RenderSettings(), name) in spec.values
    elif kind in (int, float):
        assert spec.minimum is not None and spec.maximum is not None and spec.minimum < spec.maximum
    else:
        assert kind is bool and spec.minimum is None and spec.maximum is None


@pytest.mark.parametrize("name", FIELDS)
def test_cli_option_per_field_with_the_cores_default_and_choices(name, capsys):
    spec, (kind, _) = SETTINGS[name], setting_type(name)
    assert getattr(parse(), name) == getattr(RenderSettings(), name)
    if kind is bool:
        assert getattr(parse(flag(name)), name) is True
        assert getattr(parse("--no-" + flag(name)[2:]), name) is False
    elif spec.choices:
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
    spec, (kind, _) = SETTINGS[name], setting_type(name)
    for value in (spec.minimum, spec.maximum):
        assert getattr(RenderSettings(**{name: getattr(parse(flag(name), str(value)), name)}), name) == value
    below = spec.minimum / 2 if spec.minimum > 0 else spec.minimum - 1  # a float limit of 0 has no half
    outside = (spec.minimum - 1, spec.maximum + 1) if kind is int else (below, spec.maximum * 2)
    for value in outside:
        with pytest.raises(SettingsError, match=name):
            RenderSettings(**{name: getattr(parse(flag(name), str(value)), name)})


def test_cli_builds_the_settings_by_field_name():
    from core.cli import settings_from_arguments

    args = parse("--classification", "post", "--rays", "2", "--samples", "auto", "--no-jitter",
                 "--table-size", "512", "--termination", "1e-1")
    assert settings_from_arguments(args) == RenderSettings(classification="post", rays=2, samples=None,
                                                           jitter=False, table_size=512, termination=0.1)
    assert settings_from_arguments(parse()) == RenderSettings()


def test_the_shading_and_filter_choices_are_the_cores():
    from core.lighting import MODELS
    from core.tricubic import FILTERS

    assert SETTINGS["shading"].values == MODELS and SETTINGS["filter"].values == FILTERS
    assert RenderSettings().shading == "phong"  # issue 10: lit by a headlight unless told otherwise
