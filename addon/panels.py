"""Object properties > VolRay: the source, the transfer function ramp and the ray casting.
Each group of settings is drawn by one function, also used by the sidebar tab (sidebar.py) and
the render panel (scene_settings.py). The render settings are drawn from the core's schema
(core.settings.SETTINGS): each in its UI group, greyed out where the chosen modes make it not
apply (its ``applies`` capabilities), so a new setting shows without an edit here."""

import bpy

from ..core import SettingsError
from ..core.settings import GROUPS, SETTINGS
from . import api, cache, cutters, histogram, object_settings, objects, worker
from .panel_base import VOLUME_PANEL, VolumePanelBase
from .presets import PresetsMenu


def draw_source(layout: bpy.types.UILayout, obj: bpy.types.Object) -> None:
    layout.prop(obj.volray, "source")
    problem = api.problem(obj)
    if problem is not None:
        col = layout.column(align=True)
        col.alert = True
        col.label(text=problem, icon="ERROR")


def draw_ramp(layout: bpy.types.UILayout, obj: bpy.types.Object) -> None:
    node = objects.ramp_node(obj)
    if node is None:
        layout.label(text="The Color Ramp node is gone: pick a preset to make one", icon="ERROR")
    else:
        # the ramp template lays itself out: no property split
        layout.template_color_ramp(node, "color_ramp", expand=True)
        draw_histogram(layout, obj)


def draw_histogram(layout: bpy.types.UILayout, obj: bpy.types.Object) -> None:
    """The data's histogram over the value window, under the ramp (nothing while the file or
    the window is unusable: draw_source and the window field say why)."""
    volume = cache.lookup(obj)[0]
    if volume is None:
        return
    try:
        window = object_settings.window(obj)
    except SettingsError:
        return
    col = layout.column(align=True)
    col.label(text=histogram.line(volume, window))
    col.label(text="Histogram over the value window (log scale)")


def draw_window(layout: bpy.types.UILayout, obj: bpy.types.Object) -> None:
    row = layout.row(align=True)
    row.prop(obj.volray, "window")
    row.operator("volray.default_window", text="", icon="FILE_REFRESH")
    layout.prop(obj.volray, "opacity_unit")


def draw_settings(layout: bpy.types.UILayout, s: bpy.types.PropertyGroup, group: str) -> None:
    """The render settings of UI group ``group`` (core.settings.GROUPS) in the schema's order,
    under the group's heading; the settings of one block share an aligned column."""
    heading = GROUPS[group].heading
    target = layout.column(heading=heading) if heading else layout
    blocks: dict[str, bpy.types.UILayout] = {}
    for name, spec in SETTINGS.items():
        if spec.group == group:
            if spec.block is not None and spec.block not in blocks:
                blocks[spec.block] = target.column(align=True)
            draw_setting(blocks[spec.block] if spec.block is not None else target, s, name)


def draw_setting(layout: bpy.types.UILayout, s: bpy.types.PropertyGroup, name: str) -> None:
    """One render setting: greyed out where it does not apply; a setting the core can choose
    (samples, table size) beside its Auto toggle; a list as its items."""
    spec = SETTINGS[name]
    row = layout.row(align=True)
    row.active = spec.is_active(lambda setting: getattr(s, setting))
    if spec.kind == "list":
        col = row.column(align=True)
        col.label(text=spec.label)
        for item in getattr(s, name):
            col.prop(item, "value", text="")
    elif spec.auto:
        value = row.row(align=True)
        value.active = not getattr(s, name + "_auto")  # the core's choice replaces it
        value.prop(s, name)
        row.prop(s, name + "_auto", toggle=True)
    else:
        row.prop(s, name)


def draw_panel_settings(layout: bpy.types.UILayout, s: bpy.types.PropertyGroup, panel: str) -> None:
    """The render settings of every group shown in the panel labelled ``panel``."""
    for group, spec in GROUPS.items():
        if spec.panel == panel:
            draw_settings(layout, s, group)


def draw_main_settings(layout: bpy.types.UILayout, s: bpy.types.PropertyGroup) -> None:
    """The settings at hand in the sidebar too (the groups GROUPS marks ``sidebar``)."""
    for group, spec in GROUPS.items():
        if spec.sidebar:
            draw_settings(layout, s, group)


def draw_scene_settings(layout: bpy.types.UILayout, scene: bpy.types.Scene) -> None:
    layout.prop(scene.volray, "composite")
    layout.prop(scene.volray, "skip_invalid")


class VolumePanel(VolumePanelBase, bpy.types.Panel):
    bl_idname = VOLUME_PANEL
    bl_label = "VolRay Volume"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.split_layout()
        obj = context.object
        draw_source(layout, obj)
        volume = cache.lookup(obj)[0]
        if volume is not None:
            w, h, d = volume.dims
            col = layout.column(align=True)
            col.label(text=f"{w} x {h} x {d} {volume.data.dtype.newbyteorder('=').name}", icon="INFO")
            col.label(text="Spacing " + " ".join(f"{v:g}" for v in volume.spacing))
        draw_bricks(layout, obj, volume)
        layout.operator("volray.reload", icon="FILE_REFRESH")


def draw_bricks(layout: bpy.types.UILayout, obj: bpy.types.Object, volume) -> None:
    """The Bricked and Full Resolution options, and what the volume's latest bricked frame drew."""
    col = layout.column(heading="Bricks", align=True)
    col.prop(obj.volray, "bricked")
    col.prop(obj.volray, "full_resolution")
    bricks = None if volume is None else worker.brick_frame(volume)
    if bricks is not None:
        levels = ", ".join(f"{count} at level {level}" for level, count in sorted(bricks.plan.levels().items()))
        col.label(text=f"Last frame: {levels}" + (f", {bricks.pending} loading" if bricks.pending else ""),
                  icon="ERROR" if bricks.plan.coarsened else "INFO")


class TransferPanel(VolumePanelBase, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_transfer"
    bl_label = "Transfer Function"
    bl_parent_id = VolumePanel.bl_idname

    def draw_header_preset(self, _context: bpy.types.Context) -> None:
        self.layout.menu(PresetsMenu.bl_idname, text="", icon="PRESET")

    def draw(self, context: bpy.types.Context) -> None:
        draw_ramp(self.layout, context.object)
        draw_window(self.split_layout(), context.object)


class RayCastingPanel(VolumePanelBase, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_raycasting"
    bl_label = "Ray Casting"
    bl_parent_id = VolumePanel.bl_idname

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.split_layout()
        draw_panel_settings(layout, context.object.volray, RayCastingPanel.bl_label)


class AdvancedPanel(VolumePanelBase, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_advanced"
    bl_label = "Advanced"
    bl_parent_id = RayCastingPanel.bl_idname
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        draw_panel_settings(self.split_layout(), context.object.volray, AdvancedPanel.bl_label)


class CuttersPanel(VolumePanelBase, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_cutters"
    bl_label = "Cutters"
    bl_parent_id = VolumePanel.bl_idname

    def draw(self, context: bpy.types.Context) -> None:
        cutters.draw(self.split_layout(), context.object)


class ReadingPanel(VolumePanelBase, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_file"
    bl_label = "Reading"
    bl_parent_id = VolumePanel.bl_idname
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.split_layout()
        s = context.object.volray
        col = layout.column(heading="Raw File")
        col.prop(s, "dims")
        sub = col.column()
        sub.active = any(s.dims)
        sub.prop(s, "dtype")
        sub.prop(s, "byte_order")
        sub.prop(s, "header_bytes")
        layout.prop(s, "spacing")
        layout.prop(s, "box_size")


CLASSES = (VolumePanel, TransferPanel, RayCastingPanel, AdvancedPanel, CuttersPanel, ReadingPanel)
