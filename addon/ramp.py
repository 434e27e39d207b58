"""Color Ramp <-> core TransferFunction: positions are s, colours the emission, alpha the
opacity per unit, so a linear RGB ramp is exactly the core's piecewise-linear function."""

from __future__ import annotations

import bpy

from ..core import ControlPoint, SettingsError, TransferFunction

# Ramps that do not interpolate linearly in RGB are sampled this densely.
SAMPLED_POINTS = 256
MAX_ELEMENTS = 32  # Blender's limit on Color Ramp stops


def to_transfer_function(ramp: bpy.types.ColorRamp, unit: float | None = None,
                         name: str = "color ramp") -> TransferFunction:
    if ramp.interpolation == "LINEAR" and ramp.color_mode == "RGB":
        stops = [(e.position, e.color) for e in ramp.elements]
    else:
        # ease, constant, splines and HSV/HSL blends: take Blender's own evaluation
        positions = [i / (SAMPLED_POINTS - 1) for i in range(SAMPLED_POINTS)]
        stops = [(s, ramp.evaluate(s)) for s in positions]
    # HDR colours are fine (emission), negative ones and alpha outside [0, 1] are not
    points = [ControlPoint(float(s), tuple(max(float(c), 0.0) for c in rgba[:3]),
                           min(max(float(rgba[3]), 0.0), 1.0)) for s, rgba in stops]
    return TransferFunction(points, unit=unit, name=name)


def set_from_transfer_function(ramp: bpy.types.ColorRamp, tf: TransferFunction) -> None:
    if len(tf.points) > MAX_ELEMENTS:
        raise SettingsError(f"{tf.name}: {len(tf.points)} points; a Color Ramp holds at most {MAX_ELEMENTS}")
    ramp.interpolation = "LINEAR"
    ramp.color_mode = "RGB"
    elements = ramp.elements
    while len(elements) > 1:  # a ramp keeps at least one element
        elements.remove(elements[-1])
    first, *rest = tf.points
    elements[0].position = first.s
    elements[0].color = (*first.color, first.alpha)
    for p in rest:
        # new() sorts by position; equal positions keep the TF's order
        elements.new(p.s).color = (*p.color, p.alpha)
