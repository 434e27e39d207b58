"""The scene's lights as the core's (core.lighting.Light), in each volume's box space.

Sun lights are directional (they shine down their local -Z); point and spot lights are point
lights at their location (the core has no cone and no distance falloff); area lights are left
out. Colour is the light's colour; strength is a sun's strength as it is, and a point or spot
light's power over REFERENCE_WATTS (Blender's default 1000 W lights as strength 1). At most
core.lighting.MAX_LIGHTS lights: the strongest. No light in the scene: the core's headlight.
"""

from __future__ import annotations

from collections.abc import Iterable

import bpy
import numpy as np
from mathutils import Matrix

from ..core import SettingsError
from ..core.lighting import MAX_LIGHTS, Light
from ..core.scene import lights_in

REFERENCE_WATTS = 1000.0  # a point or spot light of this power lights as strength 1
POINT_TYPES = ("POINT", "SPOT")


# A light in world space (``vector``: a sun's direction of travel or a light's position).
SceneLight = Light


def scene_light(light: bpy.types.Light, matrix_world: Matrix) -> SceneLight | None:
    """The world-space light of a Blender light placed at ``matrix_world``; None for kinds the
    core does not model (area lights)."""
    world = np.array(matrix_world, dtype=np.float64)
    color = tuple(float(c) for c in light.color)
    if light.type == "SUN":
        direction = world[:3, :3] @ np.array([0.0, 0.0, -1.0])
        return SceneLight("directional", tuple(direction / np.linalg.norm(direction)), color, float(light.energy))
    if light.type in POINT_TYPES:
        return SceneLight("point", tuple(world[:3, 3]), color, float(light.energy) / REFERENCE_WATTS)
    return None


def collect(pairs: Iterable[tuple[bpy.types.Object, Matrix]]) -> tuple[SceneLight, ...]:
    """The world-space lights of the (object, world matrix) pairs that are lights: the
    MAX_LIGHTS strongest, in a fixed order."""
    found = [scene_light(obj.data, matrix_world) for obj, matrix_world in pairs if obj.type == "LIGHT"]
    lights = sorted((light for light in found if light is not None and light.strength > 0),
                    key=lambda light: (-light.strength, light.kind, light.vector))
    return tuple(lights[:MAX_LIGHTS])


def depsgraph_lights(depsgraph: bpy.types.Depsgraph) -> tuple[SceneLight, ...]:
    """The lights a render of ``depsgraph`` shows, instances included, as evaluated."""
    return collect((inst.object, inst.matrix_world.copy()) for inst in depsgraph.object_instances
                   if inst.object.type == "LIGHT")


def view_lights(context: bpy.types.Context) -> tuple[SceneLight, ...]:
    """The lights visible in the context's 3D view (hidden objects, collections, local view)."""
    view_layer, space = context.view_layer, context.space_data
    return collect((obj, obj.matrix_world) for obj in view_layer.objects
                   if obj.type == "LIGHT" and obj.visible_get(view_layer=view_layer, viewport=space))


def in_box(lights: Iterable[SceneLight], box_to_world: np.ndarray) -> tuple[Light, ...]:
    """``lights`` in the box space of a volume placed by ``box_to_world`` (box -> world)."""
    try:
        world_to_box = np.linalg.inv(np.asarray(box_to_world, dtype=np.float64))
    except np.linalg.LinAlgError:
        raise SettingsError("a volume scaled to nothing (a zero scale) cannot be lit") from None
    return lights_in(tuple(lights), world_to_box)
