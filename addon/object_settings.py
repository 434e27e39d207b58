"""An object's ``obj.volray`` as the core's RenderSettings and value window, setting by setting
from the core's schema (core.settings.SETTINGS), so the add-on holds no second list; and the
other way, core values written into the object's properties (api.configure)."""

from __future__ import annotations

import bpy
import numpy as np

from ..core import RenderSettings, SettingsError, VolRayError, Volume
from ..core.sampling import resolve
from ..core.settings import AUTO, SETTINGS, check_setting, normalised
from ..core.volume import check_window
from . import cache, objects


def settings_of(obj: bpy.types.Object) -> RenderSettings:
    """The object's settings as the core's, as set: a setting whose Auto toggle is on is None
    (raises SettingsError for an impossible value)."""
    s = obj.volray
    return RenderSettings(**{name: None if spec.optional and getattr(s, name + "_auto") else _value(s, name)
                             for name, spec in SETTINGS.items()})


def render_settings(obj: bpy.types.Object) -> RenderSettings:
    """The object's settings with every Auto setting chosen for its volume, ramp and value
    window as the core would (samples by its estimate, the table size from the ramp)."""
    return resolve(settings_of(obj), _volume(obj), objects.transfer_function(obj), window(obj))


def configure(obj: bpy.types.Object, **values: object) -> None:
    """Sets the object's render settings by the core's names and values (``auto`` or None
    turns a setting's Auto toggle on); every value is checked before any is set, so a
    SettingsError leaves the object as it was."""
    checked = {}
    for name, value in values.items():
        value = None if value == AUTO else normalised(name, value)
        check_setting(name, value)
        checked[name] = value
    s = obj.volray
    for name, value in checked.items():
        spec = SETTINGS[name]
        if value is None and spec.optional:
            setattr(s, name + "_auto", True)
        elif spec.kind == "object":
            setattr(s, name, None if value is None else _id_collection(spec.id_type)[value])
        elif spec.kind == "list":
            items = getattr(s, name)
            items.clear()
            for item in value:
                items.add().value = item
        else:
            setattr(s, name, value)  # a number turns the Auto toggle off (properties.py)


def _value(s: bpy.types.PropertyGroup, name: str) -> object:
    """The core value of property ``name``: a float as the decimal it shows, a vector or list
    as a tuple, an object reference as the name of what it points to (None for nothing)."""
    kind, value = SETTINGS[name].kind, getattr(s, name)
    if kind == "object":
        return None if value is None else value.name
    if kind == "vector":
        return tuple(_typed(c) for c in value)
    if kind == "list":
        return tuple(tuple(_typed(c) for c in item.value) if SETTINGS[name].size > 1 else _typed(item.value)
                     for item in value)
    return _typed(value)


def _typed(value: object) -> object:
    """A float property as the decimal it shows (Blender keeps float32: 0.99 is 0.99000001)."""
    if isinstance(value, float):
        return float(np.format_float_positional(np.float32(value), unique=True))
    return value


def _id_collection(id_type: str | None):
    """bpy.data's collection of an ID type ("Object": bpy.data.objects)."""
    name = (id_type or "Object").lower() + "s"
    collection = getattr(bpy.data, name, None)
    if collection is None:
        raise SettingsError(f"unknown data-block type {id_type!r}")
    return collection


def window(obj: bpy.types.Object) -> tuple[float, float]:
    """The object's value window, checked as the core checks every window (core.volume.check_window)."""
    try:
        return check_window(tuple(obj.volray.window))
    except SettingsError as e:
        raise SettingsError(f"{obj.name}: {e}") from None


def _volume(obj: bpy.types.Object) -> Volume:
    volume, error = cache.lookup(obj)
    if volume is None:
        raise VolRayError(error)
    return volume
