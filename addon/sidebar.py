"""The 3D view's sidebar tab "VolRay": the selected volume's ramp, presets, window and main
settings at hand, and the scene's final-frame settings."""

import bpy

from . import objects
from .panels import draw_main_settings, draw_ramp, draw_scene_settings, draw_source, draw_window
from .presets import PresetsMenu


class _SidebarPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "VolRay"

    def split_layout(self) -> bpy.types.UILayout:
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False
        return layout


class SidebarPanel(_SidebarPanel, bpy.types.Panel):
    """The selected volume at hand in the 3D view"""

    bl_idname = "VOLRAY_PT_sidebar"
    bl_label = "Volume"

    def draw(self, context: bpy.types.Context) -> None:
        obj = context.active_object
        if not objects.is_volume(obj):
            self.layout.label(text="Select a VolRay volume", icon="INFO")
            self.layout.operator_menu_enum("volray.add_builtin", "name", text="Add a Test Volume", icon="ADD")
            return
        self.layout.label(text=obj.name, icon="OUTLINER_OB_VOLUME")
        draw_source(self.split_layout(), obj)


class _SelectedVolumePanel(_SidebarPanel):
    """A sub-panel shown while the active object is a volume."""

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return objects.is_volume(context.active_object)


class SidebarTransferPanel(_SelectedVolumePanel, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_sidebar_transfer"
    bl_label = "Transfer Function"
    bl_parent_id = SidebarPanel.bl_idname

    def draw_header_preset(self, _context: bpy.types.Context) -> None:
        self.layout.menu(PresetsMenu.bl_idname, text="", icon="PRESET")

    def draw(self, context: bpy.types.Context) -> None:
        self.layout.menu(PresetsMenu.bl_idname, icon="PRESET")
        draw_ramp(self.layout, context.active_object)
        draw_window(self.split_layout(), context.active_object)


class SidebarSettingsPanel(_SelectedVolumePanel, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_sidebar_settings"
    bl_label = "Ray Casting"
    bl_parent_id = SidebarPanel.bl_idname

    def draw(self, context: bpy.types.Context) -> None:
        draw_main_settings(self.split_layout(), context.active_object.volray)


class SidebarScenePanel(_SidebarPanel, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_sidebar_scene"
    bl_label = "Final Frames"
    bl_parent_id = SidebarPanel.bl_idname
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        draw_scene_settings(self.split_layout(), context.scene)


CLASSES = (SidebarPanel, SidebarTransferPanel, SidebarSettingsPanel, SidebarScenePanel)
