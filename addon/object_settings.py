"""An object's ``obj.volray`` as the core's RenderSettings and value window, field by field
from the core's settings table (core.settings.SETTINGS), so the add-on holds no second list."""

from __future__ import annotations

import math

import bpy
import numpy as np

from ..core import RenderSettings, SettingsError, VolRayError, Volume
from ..core.sampling import resolve
from ..core.settings import SETTINGS
from . import cache, objects


def render_settings(obj: bpy.types.Object) -> RenderSettings:
    """The object's settings as the core's, field by field (raises SettingsError for an
    impossible value). A field whose Auto toggle is on is chosen for this volume and ramp as
    the core would: samples by its estimate, the table size from the ramp."""
    s = obj.volray
    values = {name: None if spec.auto and getattr(s, name + "_auto") else _typed(getattr(s, name))
              for name, spec in SETTINGS.items()}
    settings = RenderSettings(**values)
    if settings.samples is None:
        settings = resolve(settings, _volume(obj), objects.transfer_function(obj))
    return settings


def _typed(value: object) -> object:
    """A float property as the decimal it shows (Blender keeps float32: 0.99 is 0.99000001)."""
    if isinstance(value, float):
        return float(np.format_float_positional(np.float32(value), unique=True))
    return value


def window(obj: bpy.types.Object) -> tuple[float, float]:
    """The object's value window, as the core checks a volume's (finite, low < high)."""
    lo, hi = (float(v) for v in obj.volray.window)
    if not (math.isfinite(hi - lo) and lo < hi):
        raise SettingsError(f"{obj.name}: the value window must have low < high, a finite width apart; "
                            f"got {lo:g} .. {hi:g}")
    return lo, hi


def _volume(obj: bpy.types.Object) -> Volume:
    volume, error = cache.lookup(obj)
    if volume is None:
        raise VolRayError(error)
    return volume
