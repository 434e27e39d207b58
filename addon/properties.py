"""``obj.volray``: where a volume's voxels come from and how to ray-cast them.

The render settings are made from the core's schema of them (core.settings.SETTINGS) when the
add-on registers: the CLI's names, meanings, limits and defaults, not repeated here; a vector
is a vector property, an object reference a pointer, a list a collection of one-value items.
A setting the core can choose for the scene (None: samples, table size) has an
``<name>_auto`` toggle; setting the number turns it off. The voxels themselves are never
stored: only the path and the read hints.
"""

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)

from ..core.io.raw import DTYPES
from ..core.settings import SETTINGS, SettingSpec
from ..core.transfer import MAX_UNIT, MAX_WINDOW, MIN_UNIT
from . import packing
from .cache import MODE_ITEMS, RAW_DEFAULTS
from .channels import VolRayChannel, VolRayChannelFile
from .cutters import Cutter
from .labels import MODE_ITEMS as LABEL_MODE_ITEMS
from .labels import VolRayLabel

DTYPE_ITEMS = [(name, name, f"{name} voxels") for name in DTYPES]
BYTE_ORDER_ITEMS = [("little", "Little Endian", ""), ("big", "Big Endian", "")]


# The raw-file hints are object settings and import options alike: one definition for both.
def dims_property(**options):
    return IntVectorProperty(name="Dimensions", size=3, min=0, default=(0, 0, 0), **options,
                             description="W H D of a raw file; 0 0 0 for formats with a header")


def dtype_property(**options):
    return EnumProperty(name="Data Type", items=DTYPE_ITEMS, default=RAW_DEFAULTS["dtype"], **options,
                        description="Voxel type of a raw file")


def byte_order_property(**options):
    return EnumProperty(name="Byte Order", items=BYTE_ORDER_ITEMS, default=RAW_DEFAULTS["byte_order"],
                        **options, description="Byte order of a raw file")


def header_bytes_property(**options):
    return IntProperty(name="Header Bytes", min=0, default=0, **options,
                       description="Bytes before the voxels of a raw file (a fixed-size header the file starts with)")


def spacing_property(**options):
    return FloatVectorProperty(name="Spacing", size=3, min=0.0, default=(0.0, 0.0, 0.0), **options,
                               description="Voxel spacing; 0 0 0 keeps what the file states (1 1 1 for raw)")


# Blender 4.5+ warns about '//' paths unless the property says it takes them
_PATH_OPTIONS = ({"PATH_SUPPORTS_BLEND_RELATIVE"}
                 if "is_path_supports_blend_relative" in bpy.types.Property.bl_rna.properties else set())


def _refresh(self: "VolRaySettings", _context: bpy.types.Context) -> None:
    # a new source or new hints may change the box's proportions
    from . import objects

    objects.refresh(self.id_data)


def _series_changed(self: "VolRaySettings", context: bpy.types.Context) -> None:
    # a series reads its numbered file's siblings too: their images are made or dropped
    packing.set_source(self, self.source)
    _refresh(self, context)


class VolRaySettings(bpy.types.PropertyGroup):
    is_volume: BoolProperty(name="VolRay Volume", default=False, options={"HIDDEN"})
    # the paths live in Image data-blocks, where packers and Blender's path tools see them (packing.py)
    source: StringProperty(
        name="Source", subtype="FILE_PATH", options=_PATH_OPTIONS, update=_refresh,
        get=lambda self: packing.source_of(self), set=lambda self, value: packing.set_source(self, value),
        description="Volume file (relative to the .blend where possible) or builtin:NAME; "
                    "the voxels are read from it, never stored in the .blend")
    source_files: CollectionProperty(type=packing.VolRayFile, options={"HIDDEN"})
    source_form: StringProperty(options={"HIDDEN"})
    dims: dims_property(update=_refresh)
    dtype: dtype_property(update=_refresh)
    byte_order: byte_order_property(update=_refresh)
    header_bytes: header_bytes_property(update=_refresh)
    spacing: spacing_property(update=_refresh)
    box_size: FloatProperty(
        name="Box Size", min=1e-6, default=1.0, subtype="DISTANCE", update=_refresh,
        description="Length of the box's longest side in object space")
    is_series: BoolProperty(
        name="Time Series", default=False, update=_series_changed,
        description="Read the source as a time series: a 4D file's time points, or a numbered file "
                    "(frame_0001.raw) with its siblings, or a folder or pattern of volume files")
    series_start: IntProperty(name="Start Frame", default=1, description="Scene frame that shows the first step")
    series_offset: IntProperty(name="Offset", default=0, description="Steps skipped: the start frame shows this step")
    series_frames_per_step: FloatProperty(
        name="Frames per Step", default=1.0, min=0.01, soft_max=100.0,
        description="Scene frames each step lasts (with Blend, the frames between two steps mix them)")
    series_mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="hold",
                              description="What the frames before the first and after the last step show")
    series_blend: BoolProperty(
        name="Blend Steps", default=False,
        description="Mix the two steps a frame lies between linearly (frames per step above 1)")
    transfer_material: PointerProperty(
        name="Transfer Function", type=bpy.types.Material,
        description="Material whose Color Ramp node is this volume's transfer function")

    window: FloatVectorProperty(
        name="Value Window", size=2, default=(0.0, 1.0), min=-MAX_WINDOW, max=MAX_WINDOW, precision=4,
        description="Data values mapped to the ends of the ramp (s = 0 and s = 1)")
    # a multi-channel volume's channels (addon/channels.py); empty for one channel
    channels: CollectionProperty(type=VolRayChannel, name="Channels")
    # the files whose channels follow the source's (api.add_channel), on its grid
    added_channels: CollectionProperty(type=VolRayChannelFile, name="Added Channels", options={"HIDDEN"})
    active_channel: IntProperty(name="Active Channel", default=0, min=0)
    # a label map on the volume's grid and its table (addon/labels.py); empty: none
    label_source: StringProperty(name="Label Map", subtype="FILE_PATH",
                                 description="A file of integer labels on this volume's grid (a segmentation)")
    label_mode: EnumProperty(name="Show", items=LABEL_MODE_ITEMS, default="labels")
    labels: CollectionProperty(type=VolRayLabel, name="Labels")
    active_label: IntProperty(name="Active Label", default=0, min=0)
    opacity_unit: FloatProperty(
        name="Opacity Unit", min=0.0, max=MAX_UNIT, default=0.0, precision=5, step=0.1,
        description="Length over which a ramp alpha is the opacity, in box units (the longest side is 1); "
                    f"0 means one voxel of the longest axis, and it is at least {MIN_UNIT:g}")
    cutters: CollectionProperty(
        name="Cutters", type=Cutter,
        description="Empties and meshes that cut this volume: boxes crop or cut away, planes clip")
    active_cutter: IntProperty(name="Active Cutter", default=0, min=0, options={"HIDDEN"})
    bricked: BoolProperty(
        name="Bricked", default=False,
        description="Render through a brick pool at the detail the view needs even where the volume fits "
                    "the GPU budget as one texture (beyond the budget it always does)")
    full_resolution: BoolProperty(
        name="Full Resolution", default=False,
        description="Bricked frames load level 0 wherever the view sees the volume (the CLI's "
                    "--full-resolution); the viewport refines to it over its next draws")

    @property
    def transfer_ramp(self) -> bpy.types.ColorRamp | None:
        """The transfer function: positions are s in the value window, colours the emission,
        alpha the opacity per unit."""
        from . import objects

        node = objects.ramp_node(self.id_data)
        return node.color_ramp if node is not None else None


def _description(text: str) -> str:
    return text[:1].upper() + text[1:]


def _turn_auto_off(name: str):
    def update(self: "VolRaySettings", _context: bpy.types.Context) -> None:
        if getattr(self, name + "_auto"):
            setattr(self, name + "_auto", False)

    return update


def setting_properties(item_types: dict[str, type] | None = None) -> dict:
    """The bpy properties of every render setting, by its name (plus ``<name>_auto`` for
    settings that take None), with the core's labels, choices, limits and defaults.
    item_types: the PropertyGroup of each list setting's items (:func:`list_item_types`)."""
    properties = {}
    for name, spec in SETTINGS.items():
        default = spec.default
        options = {"name": spec.label, "description": _description(spec.help)}
        if spec.auto:
            properties[name + "_auto"] = BoolProperty(name="Auto", default=default is None,
                                                      description=_description(spec.auto))
            options["update"] = _turn_auto_off(name)
            default = spec.fixed_default if default is None else default
        if spec.kind == "list":
            properties[name] = CollectionProperty(type=(item_types or {})[name], **options)
        elif spec.kind == "object":
            properties[name] = PointerProperty(type=getattr(bpy.types, spec.id_type or "Object"), **options)
        else:
            properties[name] = _value_property(spec, default, options)
    return properties


def _value_property(spec: SettingSpec, default, options: dict):
    """The property of one value of ``spec``: a switch, a choice, a number or a vector."""
    if spec.kind == "bool":
        return BoolProperty(default=default, **options)
    if spec.kind == "enum":
        return EnumProperty(items=[(c.value, c.label, c.description) for c in spec.choices],
                            default=default, **options)
    limits = {key: value for key, value in (("min", spec.minimum), ("max", spec.maximum),
                                            ("soft_max", spec.soft_maximum)) if value is not None}
    if spec.kind == "vector" or spec.size > 1:
        make = IntVectorProperty if spec.number_type is int else FloatVectorProperty
        vector_default = default if spec.kind == "vector" else (0,) * spec.size
        return make(size=spec.size, default=vector_default, **limits, **options)
    make = IntProperty if spec.number_type is int else FloatProperty
    return make(**({} if default is None or spec.kind == "list" else {"default": default}), **limits, **options)


def list_item_types() -> dict[str, type]:
    """A PropertyGroup per list setting, its items' one ``value`` property."""
    types = {}
    for name, spec in SETTINGS.items():
        if spec.kind == "list":
            item = type(f"VolRaySetting_{name}", (bpy.types.PropertyGroup,), {})
            item.__annotations__ = {"value": _value_property(spec, None, {"name": spec.label})}
            types[name] = item
    return types


# the properties VolRaySettings declares itself; the render settings are added at register()
_OWN_PROPERTIES = dict(VolRaySettings.__annotations__)
_registered: list[type] = []
CLASSES = ()


def register() -> None:
    """Registers VolRaySettings with the render settings the schema holds now."""
    item_types = list_item_types()
    VolRaySettings.__annotations__ = {**_OWN_PROPERTIES, **setting_properties(item_types)}
    for cls in (*item_types.values(), VolRayChannel, VolRayChannelFile, VolRayLabel, VolRaySettings):
        bpy.utils.register_class(cls)
        _registered.append(cls)
    bpy.types.Object.volray = PointerProperty(type=VolRaySettings)


def unregister() -> None:
    del bpy.types.Object.volray
    while _registered:
        bpy.utils.unregister_class(_registered.pop())
