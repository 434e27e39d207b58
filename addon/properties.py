"""``obj.volray``: where a volume's voxels come from and how to ray-cast them.

The render settings are made from the core's table of them (core.settings.SETTINGS): the
CLI's names, meanings, limits and defaults, not repeated here. A field the core can choose for
the scene (None: samples, table size) has an ``<name>_auto`` toggle; setting the number turns
it off. The voxels themselves are never stored: only the path and the read hints.
"""

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)

from ..core.io.raw import DTYPES
from ..core.settings import SETTINGS, RenderSettings, setting_type
from ..core.transfer import MAX_UNIT, MAX_WINDOW, MIN_UNIT
from .cache import RAW_DEFAULTS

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


class VolRaySettings(bpy.types.PropertyGroup):
    is_volume: BoolProperty(name="VolRay Volume", default=False, options={"HIDDEN"})
    source: StringProperty(
        name="Source", subtype="FILE_PATH", options=_PATH_OPTIONS, update=_refresh,
        description="Volume file (relative to the .blend where possible) or builtin:NAME; "
                    "the voxels are read from it, never stored in the .blend")
    dims: dims_property(update=_refresh)
    dtype: dtype_property(update=_refresh)
    byte_order: byte_order_property(update=_refresh)
    header_bytes: header_bytes_property(update=_refresh)
    spacing: spacing_property(update=_refresh)
    box_size: FloatProperty(
        name="Box Size", min=1e-6, default=1.0, subtype="DISTANCE", update=_refresh,
        description="Length of the box's longest side in object space")
    transfer_material: PointerProperty(
        name="Transfer Function", type=bpy.types.Material,
        description="Material whose Color Ramp node is this volume's transfer function")

    window: FloatVectorProperty(
        name="Value Window", size=2, default=(0.0, 1.0), min=-MAX_WINDOW, max=MAX_WINDOW, precision=4,
        description="Data values mapped to the ends of the ramp (s = 0 and s = 1)")
    opacity_unit: FloatProperty(
        name="Opacity Unit", min=0.0, max=MAX_UNIT, default=0.0, precision=5, step=0.1,
        description="Length over which a ramp alpha is the opacity, in box units (the longest side is 1); "
                    f"0 means one voxel of the longest axis, and it is at least {MIN_UNIT:g}")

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


def setting_properties() -> dict:
    """The bpy properties of every RenderSettings field, by field name (plus ``<name>_auto``
    for fields that take None), with the core's labels, choices, limits and defaults."""
    defaults = RenderSettings()
    properties = {}
    for name, spec in SETTINGS.items():
        kind, _ = setting_type(name)
        default = getattr(defaults, name)
        options = {"name": spec.label, "description": _description(spec.help)}
        if spec.auto:
            properties[name + "_auto"] = BoolProperty(name="Auto", default=default is None,
                                                      description=_description(spec.auto))
            options["update"] = _turn_auto_off(name)
            default = spec.fixed_default if default is None else default
        if kind is bool:
            properties[name] = BoolProperty(default=default, **options)
        elif spec.choices:
            properties[name] = EnumProperty(items=[(c.value, c.label, c.description) for c in spec.choices],
                                            default=default, **options)
        else:
            make = IntProperty if kind is int else FloatProperty
            limits = {"min": spec.minimum, "max": spec.maximum}
            if spec.soft_maximum is not None:
                limits["soft_max"] = spec.soft_maximum
            properties[name] = make(default=default, **limits, **options)
    return properties


VolRaySettings.__annotations__.update(setting_properties())
CLASSES = (VolRaySettings,)


def register() -> None:
    bpy.types.Object.volray = PointerProperty(type=VolRaySettings)


def unregister() -> None:
    del bpy.types.Object.volray
