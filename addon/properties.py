"""``obj.volray``: where a volume's voxels come from and how to ray-cast them.

The render settings carry the CLI's names, meanings and defaults (read from core, not
repeated here). The voxels themselves are never stored: only the path and the read hints.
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
from ..core.settings import CLASSIFICATIONS, COMPOSITINGS, MAX_RAYS, MAX_SAMPLES, OPACITIES, RenderSettings
from ..core.transfer import MAX_TABLE_SIZE
from .cache import RAW_DEFAULTS

DEFAULTS = RenderSettings()

# labels of the values core accepts (a value core adds without a label here fails registration)
_LABELS = {
    "post": ("Post", "Post-classification: look up the transfer function at each sample"),
    "preint": ("Pre-Integrated", "Pre-integrated classification from a 2D table (PAPER.md section 4)"),
    "preint-approx": ("Pre-Integrated (Approx.)",
                      "Approximate pre-integration from two 1D integral functions (PAPER.md section 5)"),
    "ftb": ("Front to Back", "Front-to-back compositing with early ray termination"),
    "btf": ("Back to Front", "Back-to-front compositing"),
    "mip": ("Maximum Intensity", "Maximum intensity projection"),
    "exp": ("Exponential", "Opacity 1 - exp(-tau d)"),
    "taylor": ("Taylor", "Opacity tau d, its first-order Taylor form"),
}
CLASSIFICATION_ITEMS = [(k, *_LABELS[k]) for k in CLASSIFICATIONS]
COMPOSITING_ITEMS = [(k, *_LABELS[k]) for k in COMPOSITINGS]
OPACITY_ITEMS = [(k, *_LABELS[k]) for k in OPACITIES]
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
    spacing: spacing_property(update=_refresh)
    box_size: FloatProperty(
        name="Box Size", min=1e-6, default=1.0, subtype="DISTANCE", update=_refresh,
        description="Length of the box's longest side in object space")
    transfer_material: PointerProperty(
        name="Transfer Function", type=bpy.types.Material,
        description="Material whose Color Ramp node is this volume's transfer function")

    window: FloatVectorProperty(
        name="Value Window", size=2, default=(0.0, 1.0), precision=4,
        description="Data values mapped to the ends of the ramp (s = 0 and s = 1)")
    opacity_unit: FloatProperty(
        name="Opacity Unit", min=0.0, default=0.0, precision=5, step=0.1,
        description="Length over which a ramp alpha is the opacity, in box units (the longest side is 1); "
                    "0 means one voxel of the longest axis")

    classification: EnumProperty(name="Classification", items=CLASSIFICATION_ITEMS,
                                 default=DEFAULTS.classification)
    compositing: EnumProperty(name="Compositing", items=COMPOSITING_ITEMS, default=DEFAULTS.compositing)
    rays: IntProperty(name="Rays", min=1, max=MAX_RAYS, default=DEFAULTS.rays,
                      description="Rays per pixel")
    samples: IntProperty(name="Samples", min=1, max=MAX_SAMPLES * MAX_RAYS, soft_max=4096,
                         default=DEFAULTS.samples,
                         description="Samples per pixel along the box diagonal, shared by the rays")
    samples_auto: BoolProperty(name="Auto", default=False,
                               description="No more samples than the scene needs: the core's estimate "
                               "for an image error of 1e-2 RMSE from the ramp's sharpness and the data")
    jitter: BoolProperty(name="Jitter", default=DEFAULTS.jitter,
                         description="Shift the rays inside the pixel (anti-aliasing) and dither their starts")
    coherence: BoolProperty(name="Coherence", default=DEFAULTS.coherence,
                            description="Start rays 2..R where ray 1 met the first non-empty sample")
    empty_skipping: BoolProperty(name="Empty Skipping", default=DEFAULTS.empty_skipping,
                                 description="Jump over bricks the transfer function makes invisible (exact)")
    opacity: EnumProperty(name="Opacity", items=OPACITY_ITEMS, default=DEFAULTS.opacity)
    termination: FloatProperty(name="Termination", min=1e-3, max=1.0, default=DEFAULTS.termination,
                               description="Early ray termination opacity (1 disables)")
    table_size: IntProperty(name="Table Size", min=2, max=MAX_TABLE_SIZE, default=DEFAULTS.table_size,
                            description="Transfer function table entries")

    @property
    def transfer_ramp(self) -> bpy.types.ColorRamp | None:
        """The transfer function: positions are s in the value window, colours the emission,
        alpha the opacity per unit."""
        from . import objects

        node = objects.ramp_node(self.id_data)
        return node.color_ramp if node is not None else None


CLASSES = (VolRaySettings,)


def register() -> None:
    bpy.types.Object.volray = PointerProperty(type=VolRaySettings)


def unregister() -> None:
    del bpy.types.Object.volray
