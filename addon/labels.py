"""A label map on a volume object: a file of integer labels on the volume's grid, its table (value,
colour, opacity, visibility, name) in a panel list, and how it shows (core/labels.py's modes:
the labels over the volume, the labels only, the volume masked by them or tinted by them). An
empty list renders the file's own table (core.labels.table_of)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, FloatVectorProperty, IntProperty

from ..core import SettingsError, VolumeFormatError
from ..core.labels import DEFAULT_OPACITY, Label, LabelTable, table_of
from ..core.volume import Volume
from . import cache
from .panel_base import VolumeSubpanel

# the object's label_mode -> (core.labels mode, whether the object's volume is the intensity)
MODE_ITEMS = [("labels", "Labels over Volume", "Each label's colour over the volume's own transfer function"),
              ("alone", "Labels Only", "The label map alone, each label in its colour"),
              ("mask", "Mask", "The volume only inside the visible labels"),
              ("tint", "Tint", "The volume's transfer function tinted by each label's colour")]
CORE_MODES = {"labels": ("labels", True), "alone": ("labels", False), "mask": ("mask", True), "tint": ("tint", True)}


class VolRayLabel(bpy.types.PropertyGroup):
    """One label of a label map (``name``: the label's)."""

    value: IntProperty(name="Value", min=1, default=1, description="The label's value in the label map")
    color: FloatVectorProperty(name="Color", subtype="COLOR", size=3, min=0.0, max=1.0, default=(1.0, 0.5, 0.2))
    opacity: FloatProperty(name="Opacity", min=0.0, max=1.0, default=DEFAULT_OPACITY,
                           description="The label's alpha inside it, per opacity unit")
    visible: BoolProperty(name="Visible", default=True, description="Render this label")


def label_volume(obj: bpy.types.Object) -> Volume | None:
    """The label map of ``obj`` (None: it has none); VolRayError naming the file."""
    source = obj.volray.label_source
    if not source:
        return None
    return cache.load(cache.resolve(source, obj.library), cache.Hints.make())


def fill_table(obj: bpy.types.Object, table: LabelTable) -> None:
    """``obj``'s label list made of ``table``."""
    items = obj.volray.labels
    items.clear()
    for label in table.labels:
        item = items.add()
        item.name, item.value, item.color = label.name, label.value, label.color
        item.opacity, item.visible = label.opacity, label.visible
    obj.volray.active_label = 0


def attach(obj: bpy.types.Object, path: str, mode: str = "labels") -> None:
    """Gives volume object ``obj`` the label map at ``path`` (on its volume's grid), its list the
    file's table, shown in ``mode`` (MODE_ITEMS); VolRayError naming the file, and ``obj``
    untouched, where it is no label map of that grid."""
    if mode not in CORE_MODES:
        raise SettingsError(f"{obj.name}: label mode must be one of {', '.join(CORE_MODES)}, got {mode!r}")
    labels = cache.load(cache.resolve(path, obj.library), cache.Hints.make())
    table = table_of(labels)
    volume = cache.load(*cache.key_of(obj))
    if volume.dims != labels.dims:
        raise VolumeFormatError(path, f"holds {'x'.join(map(str, labels.dims))} voxels, the volume of {obj.name} "
                                f"{'x'.join(map(str, volume.dims))}: a label map shares its volume's grid")
    obj.volray.label_source = path
    obj.volray.label_mode = mode
    fill_table(obj, table)


def table(obj: bpy.types.Object, labels: Volume) -> LabelTable:
    """The core's table of ``obj``'s list (the file's own where the list is empty)."""
    items = obj.volray.labels
    if not len(items):
        return table_of(labels)
    return LabelTable(tuple(Label(item.value, tuple(item.color), item.opacity, item.visible, item.name)
                            for item in items)).checked(obj.name)


class LabelList(bpy.types.UIList):
    bl_idname = "VOLRAY_UL_labels"

    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_property, _index=0, _flt=0):
        row = layout.row(align=True)
        row.prop(item, "visible", text="", icon="HIDE_OFF" if item.visible else "HIDE_ON", emboss=False)
        row.prop(item, "color", text="")
        row.prop(item, "name", text="", emboss=False)
        row.prop(item, "opacity", text="")


class LabelsPanel(VolumeSubpanel, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_labels"
    bl_label = "Label Map"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        settings = context.object.volray
        layout = self.layout
        col = layout.column()
        col.use_property_split, col.use_property_decorate = True, False
        col.prop(settings, "label_source")
        if not settings.label_source:
            return
        col.prop(settings, "label_mode")
        layout.template_list(LabelList.bl_idname, "", settings, "labels", settings, "active_label", rows=3)
        if 0 <= settings.active_label < len(settings.labels):
            item = settings.labels[settings.active_label]
            col = layout.column()
            col.use_property_split, col.use_property_decorate = True, False
            col.prop(item, "value")


CLASSES = (LabelList, LabelsPanel)
