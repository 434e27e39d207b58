"""A multi-channel volume as one object: each channel's Color Ramp (one ramp node per channel
in the volume's material, named by channel) and its window, visibility, weight and blend in a
panel list. The first channel's ramp and window are the object's own (the Transfer Function
panel's), so a one-channel volume is what it always was.

The channels come from the object's file and from the files added to it on the same grid
(``obj.volray.added_channels``, :class:`VolRayChannelFile`: an MRI and its tissue maps in
separate files), stacked as the CLI's ``--add-channel`` stacks them (core.volume.stack_channels,
in addon/cache.py). Each added file's path lives in Image data-blocks as the object's own does
(addon/packing.py), so packers and Blender's path tools carry it."""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    StringProperty,
)

from ..core import SettingsError
from ..core.channels import BLENDS, MAX_WEIGHT, ChannelStyle, first_look_styles
from ..core.transfer import MAX_WINDOW
from ..core.volume import Volume
from . import object_settings, objects, packing, ramp
from .panel_base import VolumeSubpanel

BLEND_ITEMS = [("media", "Media", "Extinctions add; colours mix by their extinction, sample by sample"),
               ("additive", "Additive", "Emits its colour without absorbing (fluorescence composed additively)"),
               ("mip", "Maximum", "Its own maximum intensity projection, added over the others")]
assert tuple(item[0] for item in BLEND_ITEMS) == BLENDS


class VolRayChannel(bpy.types.PropertyGroup):
    """One channel of a multi-channel volume (``name``: the channel's)."""

    visible: BoolProperty(name="Visible", default=True, description="Render this channel")
    weight: FloatProperty(name="Weight", min=0.0, max=MAX_WEIGHT, soft_max=4.0, default=1.0,
                          description="Scales the channel's extinction (media), emission (additive) or projection")
    blend: EnumProperty(name="Blend", items=BLEND_ITEMS, default="media")
    window: FloatVectorProperty(name="Value Window", size=2, default=(0.0, 1.0), min=-MAX_WINDOW, max=MAX_WINDOW,
                                precision=4, description="Data values mapped to the ends of this channel's ramp")


def _added_source(settings: bpy.types.PropertyGroup) -> str:
    return packing.source_of(settings)


class VolRayChannelFile(bpy.types.PropertyGroup):
    """A file whose channels follow those of the volume's own file (on its grid)."""

    is_series = False  # what packing.set_source asks: an added file is one volume, never a series
    source: StringProperty(name="File", subtype="FILE_PATH", get=_added_source,
                           description="The added file as its images store it (relative to the .blend where possible)")
    source_files: CollectionProperty(type=packing.VolRayFile, options={"HIDDEN"})
    source_form: StringProperty(options={"HIDDEN"})


def ramp_node_name(index: int) -> str:
    """The ramp node of channel ``index`` in the volume's material: the first is the object's own."""
    return objects.RAMP_NODE if index == 0 else f"VolRay Channel {index + 1}"


def channel_ramp(obj: bpy.types.Object, index: int) -> bpy.types.ShaderNodeValToRGB | None:
    mat = obj.volray.transfer_material
    if mat is None or mat.node_tree is None:
        return None
    node = mat.node_tree.nodes.get(ramp_node_name(index))
    return node if node is not None and node.bl_idname == "ShaderNodeValToRGB" else None


def apply_first_looks(obj: bpy.types.Object, volume: Volume) -> None:
    """One list entry and ramp per channel of ``volume``, each from the channel's first look
    (core.channels.first_look_styles)."""
    looks = first_look_styles(volume)
    items = obj.volray.channels
    items.clear()
    objects.set_transfer_function(obj, looks[0].tf)  # the first: the object's own ramp and window
    obj.volray.window = looks[0].window
    for index, look in enumerate(looks):
        _add_entry(obj, index, volume.channels[index].name, look)
    nodes = obj.volray.transfer_material.node_tree.nodes
    keep = {ramp_node_name(i) for i in range(len(items))}
    for node in [n for n in nodes if n.name.startswith("VolRay Channel ") and n.name not in keep]:
        nodes.remove(node)  # the ramps of channels the volume no longer has
    obj.volray.active_channel = 0


def add_first_looks(obj: bpy.types.Object, volume: Volume, first: int, looks: tuple[ChannelStyle, ...]) -> None:
    """List entries and ramps for channels ``first``.. of ``volume`` (those a file added), each
    from its first look in ``looks`` (core.channels.first_look_styles), the others left as they
    are. A one-channel object's list gets its own channel's entry first (its ramp and window
    stay the object's)."""
    if not len(obj.volray.channels):
        item = obj.volray.channels.add()
        item.name, item.window = volume.channels[0].name, tuple(obj.volray.window)
    for index in range(first, volume.channel_count):
        _add_entry(obj, index, volume.channels[index].name, looks[index])
    obj.volray.active_channel = first


def _add_entry(obj: bpy.types.Object, index: int, name: str, look: ChannelStyle) -> None:
    """Channel ``index``'s list entry and (past the first, whose ramp is the object's) ramp node."""
    item = obj.volray.channels.add()
    item.name, item.window = name, look.window
    if index == 0:
        return
    nodes = obj.volray.transfer_material.node_tree.nodes
    node = channel_ramp(obj, index) or nodes.new("ShaderNodeValToRGB")
    node.name, node.label = ramp_node_name(index), name
    node.location = (0.0, -260.0 * index)
    ramp.set_from_transfer_function(node.color_ramp, look.tf)


def styles(obj: bpy.types.Object, volume: Volume) -> tuple[ChannelStyle, ...]:
    """The core's style of each channel of ``obj``'s ``volume`` (SettingsError naming the object
    where its list or ramps do not match the volume)."""
    items = obj.volray.channels
    if len(items) != volume.channel_count:
        raise SettingsError(f"{obj.name}: the volume has {volume.channel_count} channels, the object's channel list "
                            f"{len(items)} (apply the first look to make them anew)")
    out = []
    for index, item in enumerate(items):
        node = channel_ramp(obj, index)
        if node is None:
            raise SettingsError(f"{obj.name}: the ramp node {ramp_node_name(index)!r} of channel {item.name!r} is "
                                "missing (apply the first look to make it anew)")
        tf = ramp.to_transfer_function(node.color_ramp, unit=objects.opacity_unit(obj), name=f"{obj.name} {item.name}")
        window = object_settings.window(obj) if index == 0 else tuple(item.window)
        out.append(ChannelStyle(tf, window, item.visible, item.weight, item.blend))
    return tuple(out)


class ChannelList(bpy.types.UIList):
    bl_idname = "VOLRAY_UL_channels"

    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_property, _index=0, _flt=0):
        row = layout.row(align=True)
        row.prop(item, "visible", text="", icon="HIDE_OFF" if item.visible else "HIDE_ON", emboss=False)
        row.label(text=item.name)
        row.prop(item, "blend", text="")


class ChannelsPanel(VolumeSubpanel, bpy.types.Panel):
    bl_idname = "VOLRAY_PT_channels"
    bl_label = "Channels"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return super().poll(context) and (len(context.object.volray.channels) > 1 or not context.object.volray.is_series)

    def draw(self, context: bpy.types.Context) -> None:
        obj = context.object
        s = obj.volray
        layout = self.layout
        if not s.is_series:
            layout.operator("volray.add_channel", icon="ADD")
        for added in s.added_channels:
            layout.label(text=added.source, icon="FILE")
        if len(s.channels) < 2:
            return
        layout.template_list(ChannelList.bl_idname, "", s, "channels", s, "active_channel", rows=3)
        if not 0 <= s.active_channel < len(s.channels):
            return
        item = s.channels[s.active_channel]
        node = channel_ramp(obj, s.active_channel)
        if node is not None:
            layout.template_color_ramp(node, "color_ramp", expand=True)
        col = layout.column()
        col.use_property_split, col.use_property_decorate = True, False
        col.prop(s if s.active_channel == 0 else item, "window")
        col.prop(item, "weight")
        col.prop(item, "blend")


CLASSES = (ChannelList, ChannelsPanel)
