"""Final frames: the VOLRAY render engine ray-casts every volume from the scene camera.

It runs wherever Blender renders (F12, ``bpy.ops.render.render``, ``blender -b file.blend -a``):
the GL work happens on the add-on's own context (worker.py), never Blender's.
"""

import bpy
import numpy as np

from ..core import VolRayError
from . import api, objects

# Blender's generic panels (output, camera, object, world, colour management) that VolRay
# uses as they are; their COMPAT_ENGINES get VOLRAY while the add-on is registered.
_SHARED_CONTEXTS = {"output", "data", "object", "world"}
_added_to: list[type] = []


class VolRayRenderEngine(bpy.types.RenderEngine):
    bl_idname = "VOLRAY"
    bl_label = "VolRay"
    bl_use_preview = False
    bl_use_shading_nodes_custom = False

    def render(self, depsgraph: bpy.types.Depsgraph) -> None:
        scene = depsgraph.scene
        r = scene.render
        width, height = (max(1, round(v * r.resolution_percentage / 100)) for v in (r.resolution_x, r.resolution_y))
        image = render_scene(self, depsgraph, width, height)
        result = self.begin_result(0, 0, width, height)
        # Blender's pixels start at the bottom row; the core's at the top
        result.layers[0].passes["Combined"].rect = image[::-1].reshape(-1, 4)
        self.end_result(result)


def render_scene(engine: bpy.types.RenderEngine, depsgraph: bpy.types.Depsgraph, width: int,
                 height: int) -> np.ndarray:
    """Premultiplied RGBA (H, W, 4), row 0 at the top: every visible volume over the background."""
    scene = depsgraph.scene
    background = np.zeros(4, np.float32) if scene.render.film_transparent else _world_color(scene.world)
    image = np.broadcast_to(background, (height, width, 4)).copy()
    camera = scene.camera
    if camera is None:
        engine.report({"ERROR"}, "VolRay: the scene has no camera")
        return image
    view = camera.matrix_world.inverted()
    projection = camera.calc_matrix_camera(depsgraph, x=width, y=height, scale_x=scene.render.pixel_aspect_x,
                                           scale_y=scene.render.pixel_aspect_y)
    # instances included; far volumes first so nearer ones go over them
    items = [(inst.object, inst.matrix_world.copy()) for inst in depsgraph.object_instances
             if objects.is_volume(inst.object)]
    items.sort(key=lambda item: (view @ item[1].translation).z)
    for i, (obj, matrix_world) in enumerate(items):
        if engine.test_break():
            break
        engine.update_stats("", f"VolRay: volume {i + 1} of {len(items)} ({obj.name})")
        try:
            layer = api.render(obj, view, projection, (width, height), matrix_world=matrix_world)
        except VolRayError as e:
            engine.report({"WARNING"}, f"VolRay: {obj.name} is left out: {e}")
            continue
        image = over(layer, image)
        engine.update_progress((i + 1) / len(items))
    return image


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Premultiplied 'over' of two images: how separately ray-cast volumes stack up."""
    return front + (1.0 - front[..., 3:4]) * back


def _world_color(world: bpy.types.World | None) -> np.ndarray:
    """The world's background colour (its Background node's colour times strength if it has one)."""
    color, strength = (0.0, 0.0, 0.0), 1.0
    if world is not None:
        color = tuple(world.color)
        tree = world.node_tree
        node = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeBackground"), None) if tree else None
        if node is not None:
            color, strength = tuple(node.inputs["Color"].default_value)[:3], node.inputs["Strength"].default_value
    return np.array([*(c * strength for c in color), 1.0], np.float32)


class VOLRAY_RENDER_PT_film(bpy.types.Panel):
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_label = "Film"
    COMPAT_ENGINES = {VolRayRenderEngine.bl_idname}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.engine in cls.COMPAT_ENGINES

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False
        layout.prop(context.scene.render, "film_transparent", text="Transparent")
        if not context.scene.render.film_transparent:
            layout.label(text="Background: the world colour", icon="WORLD")


CLASSES = (VolRayRenderEngine, VOLRAY_RENDER_PT_film)


def _shared_panels() -> list[type]:
    return [p for p in bpy.types.Panel.__subclasses__()
            if {"BLENDER_RENDER", "BLENDER_WORKBENCH"} <= getattr(p, "COMPAT_ENGINES", set())
            and (getattr(p, "bl_context", None) in _SHARED_CONTEXTS or p.__name__.startswith("RENDER_PT_color_management"))]


def register() -> None:
    for panel in _shared_panels():
        if VolRayRenderEngine.bl_idname not in panel.COMPAT_ENGINES:
            panel.COMPAT_ENGINES.add(VolRayRenderEngine.bl_idname)
            _added_to.append(panel)


def unregister() -> None:
    while _added_to:
        _added_to.pop().COMPAT_ENGINES.discard(VolRayRenderEngine.bl_idname)
