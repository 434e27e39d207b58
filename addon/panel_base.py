"""What every panel of a VolRay volume's object properties shares: where it is drawn, that it
shows for volume objects only, and its parent (the VolRay Volume panel) for the sub-panels."""

from __future__ import annotations

import bpy

from . import objects

VOLUME_PANEL = "VOLRAY_PT_volume"  # the bl_idname of the VolRay Volume panel (addon/panels.py)


class VolumePanelBase:
    """Mixin of the panels of a volume object's properties."""

    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return objects.is_volume(context.object)

    def split_layout(self) -> bpy.types.UILayout:
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False
        return layout


class VolumeSubpanel(VolumePanelBase):
    """Mixin of a sub-panel of the VolRay Volume panel."""

    bl_parent_id = VOLUME_PANEL
