"""Time series in the interface: the Time Series panel (playback settings, the step of the
current frame) and the viewport's status while a step is being read, with a timer that draws
the views again once it is there (the read happens on the step cache's thread, cache.py)."""

from __future__ import annotations

from collections.abc import Iterable

import bpy

from ..core import VolRayError
from ..core.series import step_at
from . import cache, handlers
from .panel_base import VolumeSubpanel

POLL_SECONDS = 0.05  # how often a view waiting for a step looks whether it has been read


def viewport_status(objs: Iterable[bpy.types.Object]) -> list[str]:
    """The overlay's lines for the objects that show an older step while theirs is read (as
    warnings); starts the timer that redraws once it is read."""
    notes = cache.series_notes(objs)
    if notes and not bpy.app.timers.is_registered(_redraw_when_read):
        bpy.app.timers.register(_redraw_when_read, first_interval=POLL_SECONDS)
    return notes


def _redraw_when_read() -> float | None:
    if cache.waiting_ready():
        handlers.tag_view3d_redraw()
    return POLL_SECONDS if cache.any_waiting() else None


def current_step(obj: bpy.types.Object) -> str:
    """What the panel says of the current frame: 'frame F: step k of N (file)'."""
    try:
        entry = cache.load_series(*cache.key_of(obj))
        frame = cache.scene_frame()
        time = step_at(frame, len(entry.series), cache.playback_of(obj))
    except VolRayError as e:
        return str(e)
    label = entry.series.steps[time.first].label
    mixed = f" + {time.weight:.2f} of step {time.second}" if time.weight else ""
    return f"frame {frame:g}: step {time.first}{mixed} of {len(entry.series)} ({label})"


class SeriesPanel(VolumeSubpanel, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_series"
    bl_label = "Time Series"
    bl_options = {"DEFAULT_CLOSED"}

    def draw_header(self, context: bpy.types.Context) -> None:
        self.layout.prop(context.object.volray, "is_series", text="")

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False
        s = context.object.volray
        layout.active = s.is_series
        col = layout.column(align=True)
        col.prop(s, "series_start")
        col.prop(s, "series_offset")
        col.prop(s, "series_frames_per_step")
        layout.prop(s, "series_mode")
        layout.prop(s, "series_blend")
        if s.is_series:
            layout.label(text=current_step(context.object), icon="TIME")


CLASSES = (SeriesPanel,)


def register() -> None:
    """Nothing to add: the timer starts when a view first waits for a step."""


def unregister() -> None:
    if bpy.app.timers.is_registered(_redraw_when_read):
        bpy.app.timers.unregister(_redraw_when_read)
