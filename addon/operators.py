"""Thin operators over addon.api: File > Import, Add > VolRay Volume, drag and drop, reload."""

import os

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..core import VolRayError
from ..core.builtin import BUILTINS
from ..core.io import SUFFIXES as VOLUME_SUFFIXES
from . import api, cutters, objects
from .properties import (
    byte_order_property,
    dims_property,
    dtype_property,
    header_bytes_property,
    spacing_property,
)

# What the file browser and drag and drop offer (core reads them; PNG is left to Blender's own
# image drop); a folder of slices (DICOM, TIFF, PNG) is imported by choosing the folder itself.
SUFFIXES = tuple(s for s in VOLUME_SUFFIXES if s != ".png")
BUILTIN_ITEMS = [(k, k.replace("-", " ").title(), f"The {k} test volume") for k in BUILTINS]


class ImportVolume(bpy.types.Operator, ImportHelper):
    """Import a volume file as a VolRay volume object (the voxels stay in the file)"""

    bl_idname = "volray.import_volume"
    bl_label = "Import Volume (VolRay)"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filter_glob: StringProperty(default=";".join("*" + s for s in SUFFIXES), options={"HIDDEN"})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    whole_folder: BoolProperty(
        name="Whole Folder", default=False,
        description="Import the folder the browser shows as one volume (a DICOM series or numbered "
                    "TIFF/PNG slices), whatever is selected in it; with nothing selected the folder is "
                    "imported anyway")
    time_series: BoolProperty(
        name="Time Series", default=False,
        description="Import one time series: a 4D file's time points, a numbered file (frame_0001.raw) "
                    "with its siblings, or the folder of volume files (Whole Folder)")
    dims: dims_property()
    dtype: dtype_property()
    byte_order: byte_order_property()
    header_bytes: header_bytes_property()
    spacing: spacing_property()
    real_size: BoolProperty(
        name="Real Size", default=False,
        description="Size the box from dims x spacing instead of a longest side of 1 unit")
    spacing_unit: FloatProperty(
        name="Spacing Unit", default=api.DEFAULT_SPACING_UNIT, min=1e-9, precision=4,
        description="Blender units per spacing unit (0.001: spacing in millimetres, scene in metres)")

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        # dropped files arrive with a path: ask for the options, else open the file browser
        return self.invoke_popup(context)

    def chosen_paths(self) -> list[str]:
        """The selected files, or the folder itself: with Whole Folder on, or when nothing in it
        is selected (the browser then hands over the folder as the file path)."""
        named = [os.path.join(self.directory, f.name) for f in self.files if f.name]
        if self.directory and (self.whole_folder or not (named or self.filepath)):
            return [os.path.normpath(self.directory)]
        if named:
            return named
        return [os.path.normpath(self.filepath)] if self.filepath else []

    def execute(self, context: bpy.types.Context) -> set[str]:
        paths = self.chosen_paths()
        if not paths:
            self.report({"ERROR"}, "choose a volume file, or a folder of slices")
            return {"CANCELLED"}
        try:
            hints = api.Hints(dims=tuple(self.dims), dtype=self.dtype, byte_order=self.byte_order,
                              header_bytes=self.header_bytes, spacing=tuple(self.spacing))
            made = api.import_volumes(paths, hints, real_size=self.real_size, spacing_unit=self.spacing_unit,
                                      series=self.time_series)
        except VolRayError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"imported {', '.join(o.name for o in made)}")
        return {"FINISHED"}

    def draw(self, _context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False
        layout.prop(self, "whole_folder")
        layout.prop(self, "time_series")
        header, body = layout.panel("VOLRAY_import_raw", default_closed=False)
        header.label(text="Raw Files")
        if body:
            body.prop(self, "dims")
            body.prop(self, "dtype")
            body.prop(self, "byte_order")
            body.prop(self, "header_bytes")
        header, body = layout.panel("VOLRAY_import_size", default_closed=False)
        header.label(text="Size")
        if body:
            body.prop(self, "spacing")
            body.prop(self, "real_size")
            row = body.row()
            row.active = self.real_size
            row.prop(self, "spacing_unit")


class AddBuiltin(bpy.types.Operator):
    """Add one of VolRay's built-in analytic volumes"""

    bl_idname = "volray.add_builtin"
    bl_label = "Add Built-in Volume (VolRay)"
    bl_options = {"REGISTER", "UNDO"}

    name: EnumProperty(name="Volume", items=BUILTIN_ITEMS)

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            api.add_builtin(self.name)
        except VolRayError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class _ActiveVolume:
    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return objects.is_volume(context.object)


class Reload(_ActiveVolume, bpy.types.Operator):
    """Read the volume file again (after it changed or reappeared) and refit the box"""

    bl_idname = "volray.reload"
    bl_label = "Reload Volume"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        api.reload(context.object)
        if (problem := api.problem(context.object)) is not None:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        return {"FINISHED"}


class DefaultWindow(_ActiveVolume, bpy.types.Operator):
    """Set the value window to the data's range"""

    bl_idname = "volray.default_window"
    bl_label = "Window from Data"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            api.default_window(context.object)
        except VolRayError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class AddChannel(bpy.types.Operator, ImportHelper):
    """Add the channels of a volume file on the same grid (voxel counts, spacing, placement) to the
    active volume, each with its own ramp and window"""

    bl_idname = "volray.add_channel"
    bl_label = "Add Channel from File"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=";".join("*" + s for s in SUFFIXES), options={"HIDDEN"})

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        obj = context.object
        return objects.is_volume(obj) and obj.library is None and not obj.volray.is_series

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            names = api.add_channel(context.object, self.filepath)
        except VolRayError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"added {', '.join(names)} to {context.object.name}")
        return {"FINISHED"}


class AddCutter(_ActiveVolume, bpy.types.Operator):
    """Add an Empty that cuts the active volume: a box spanning it (a crop; Invert: a cutaway) or a
    plane through its centre"""

    bl_idname = "volray.add_cutter"
    bl_label = "Add Cutter"
    bl_options = {"REGISTER", "UNDO"}

    kind: EnumProperty(name="Kind", items=[(cutters.BOX, "Box", "An Empty cube spanning the volume's box"),
                                           (cutters.PLANE, "Plane", "An Empty arrow through the volume's centre, "
                                                                    "normal along its Z")])

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            api.add_cutter(context.object, self.kind)
        except VolRayError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class RemoveCutter(bpy.types.Operator):
    """Take the active cutter off the volume's list (its object stays in the scene)"""

    bl_idname = "volray.remove_cutter"
    bl_label = "Remove Cutter"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return objects.is_volume(context.object) and len(context.object.volray.cutters) > 0

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            api.remove_cutter(context.object, context.object.volray.active_cutter)
        except VolRayError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class AddMenu(bpy.types.Menu):
    bl_idname = "VOLRAY_MT_add"
    bl_label = "VolRay Volume"

    def draw(self, _context: bpy.types.Context) -> None:
        layout = self.layout
        layout.operator_context = "INVOKE_REGION_WIN"
        layout.operator(ImportVolume.bl_idname, text="From File...", icon="FILE_VOLUME")
        layout.separator()
        for key, label, _ in BUILTIN_ITEMS:
            layout.operator(AddBuiltin.bl_idname, text=label).name = key


class VolumeFileHandler(bpy.types.FileHandler):
    bl_idname = "VOLRAY_FH_volume"
    bl_label = "VolRay volume"
    bl_import_operator = ImportVolume.bl_idname
    bl_file_extensions = ";".join(SUFFIXES)

    @classmethod
    def poll_drop(cls, context: bpy.types.Context) -> bool:
        return context.area is not None and context.area.type == "VIEW_3D"


def _menu_import(self: bpy.types.Menu, _context: bpy.types.Context) -> None:
    self.layout.operator(ImportVolume.bl_idname, text="Volume (VolRay)")


def _menu_add(self: bpy.types.Menu, _context: bpy.types.Context) -> None:
    self.layout.menu(AddMenu.bl_idname, icon="OUTLINER_OB_VOLUME")


CLASSES = (ImportVolume, AddBuiltin, Reload, DefaultWindow, AddChannel, AddCutter, RemoveCutter, AddMenu, VolumeFileHandler)
_MENUS = ((bpy.types.TOPBAR_MT_file_import, _menu_import), (bpy.types.VIEW3D_MT_add, _menu_add))


def register() -> None:
    for menu, fn in _MENUS:
        menu.append(fn)


def unregister() -> None:
    for menu, fn in _MENUS:
        menu.remove(fn)
