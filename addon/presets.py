"""Transfer function presets, written into a volume's Color Ramp.

Positions are s in the value window. The CT presets are made for the full CT range in
Hounsfield units, CT_WINDOW (s = (HU + 1024) / 4095), and set that window with their ramp;
the others keep the volume's window. Alphas are opacities per one voxel.
"""

from collections.abc import Callable
from dataclasses import dataclass

import bpy

from ..core import ControlPoint, TransferFunction, VolRayError, default_transfer_function
from ..core.histogram import first_look
from . import cache, channels, objects


def _tf(name: str, points: list[tuple[float, tuple[float, float, float], float]]) -> TransferFunction:
    return TransferFunction([ControlPoint(s, c, a) for s, c, a in points], name=name)


def _ct_bone() -> TransferFunction:
    # nothing below ~ 150 HU, then bone from cancellous (~ 300 HU) to cortical (~ 1500 HU)
    return _tf("CT bone", [(0.0, (0.0, 0.0, 0.0), 0.0), (0.286, (0.55, 0.25, 0.15), 0.0),
                           (0.33, (0.90, 0.75, 0.60), 0.15), (0.45, (1.0, 0.95, 0.85), 0.6),
                           (1.0, (1.0, 1.0, 1.0), 0.9)])


def _ct_soft_tissue() -> TransferFunction:
    # air and fat transparent, soft tissue (~ 0 .. 100 HU) faint red, bone opaque white
    return _tf("CT soft tissue", [(0.0, (0.0, 0.0, 0.0), 0.0), (0.235, (0.45, 0.15, 0.10), 0.0),
                                  (0.255, (0.85, 0.40, 0.30), 0.02), (0.28, (0.95, 0.60, 0.50), 0.04),
                                  (0.31, (1.0, 0.90, 0.80), 0.3), (1.0, (1.0, 1.0, 1.0), 0.6)])


def _mri() -> TransferFunction:
    # MRI intensities have no absolute scale: a soft, monotone ramp from dark to bright
    return _tf("MRI", [(0.0, (0.0, 0.0, 0.0), 0.0), (0.12, (0.15, 0.12, 0.20), 0.0),
                       (0.35, (0.70, 0.55, 0.45), 0.03), (0.7, (1.0, 0.90, 0.80), 0.15),
                       (1.0, (1.0, 1.0, 1.0), 0.3)])


def _neutral() -> TransferFunction:
    return _tf("neutral", [(0.0, (0.0, 0.0, 0.0), 0.0), (1.0, (1.0, 1.0, 1.0), 0.1)])


CT_WINDOW = (-1024.0, 3071.0)  # Hounsfield units: air to the top of 12-bit CT
_CT_RANGE = f"{CT_WINDOW[0]:g} .. {CT_WINDOW[1]:g} HU"


@dataclass(frozen=True)
class Preset:
    """A ramp and, where the ramp is made for one, the value window it is made for (None: the
    volume keeps its window)."""

    label: str
    description: str
    make: Callable[[], TransferFunction]
    window: tuple[float, float] | None = None


PRESETS = {
    "default": Preset("Default", "The core's default: a blue haze and a sharp orange shell",
                      default_transfer_function),
    "ct_bone": Preset("CT Bone", f"Bone of a CT; sets the value window to {_CT_RANGE}", _ct_bone, CT_WINDOW),
    "ct_soft_tissue": Preset("CT Soft Tissue", f"Soft tissue and bone of a CT; sets the value window to "
                             f"{_CT_RANGE}", _ct_soft_tissue, CT_WINDOW),
    "mri": Preset("MRI", "A soft ramp from dark to bright", _mri),
    "neutral": Preset("Neutral", "Black to white, opacity rising linearly", _neutral),
}


def preset(name: str) -> TransferFunction:
    return PRESETS[name].make()


def apply_preset(obj: bpy.types.Object, name: str) -> None:
    """Writes preset ``name`` into the volume: its ramp and, where it has one, its window."""
    chosen = PRESETS[name]
    objects.set_transfer_function(obj, chosen.make())
    if chosen.window is not None:
        obj.volray.window = chosen.window


class ApplyPreset(bpy.types.Operator):
    """Replace the transfer function of the active volume with a preset"""

    bl_idname = "volray.apply_preset"
    bl_label = "Apply Transfer Function Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: bpy.props.EnumProperty(name="Preset", items=[(k, v.label, v.description) for k, v in PRESETS.items()])

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return objects.is_volume(context.object) and context.object.library is None

    def execute(self, context: bpy.types.Context) -> set[str]:
        apply_preset(context.object, self.preset)
        return {"FINISHED"}


def apply_first_look(obj: bpy.types.Object) -> None:
    """Sets the volume's value window and ramp to its data's first look
    (core.histogram.first_look: the window and a ramp from the histogram, as a file's import
    does). Raises VolRayError where the volume cannot be read."""
    volume, error = cache.lookup(obj)
    if volume is None:
        raise VolRayError(error)
    if volume.channel_count > 1:
        channels.apply_first_looks(obj, volume)
        return
    look = first_look(volume)
    objects.set_transfer_function(obj, look.transfer_function)
    obj.volray.window = look.window


class ApplyFirstLook(bpy.types.Operator):
    """Set the value window and transfer function of the active volume from its histogram"""

    bl_idname = "volray.first_look"
    bl_label = "First Look"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return objects.is_volume(context.object) and context.object.library is None

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            apply_first_look(context.object)
        except VolRayError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class PresetsMenu(bpy.types.Menu):
    bl_idname = "VOLRAY_MT_transfer_presets"
    bl_label = "Transfer Function Presets"

    def draw(self, _context: bpy.types.Context) -> None:
        self.layout.operator(ApplyFirstLook.bl_idname, text="First Look (from the histogram)")
        self.layout.separator()
        for key, chosen in PRESETS.items():
            self.layout.operator(ApplyPreset.bl_idname, text=chosen.label).preset = key


CLASSES = (ApplyPreset, ApplyFirstLook, PresetsMenu)
