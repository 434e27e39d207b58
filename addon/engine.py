"""Final frames: the VOLRAY render engine ray-casts every volume from the scene camera.

It runs wherever Blender renders (F12, ``bpy.ops.render.render``, ``blender -b file.blend -a``):
the GL work happens on the add-on's own context (worker.py), never Blender's.
"""

import bpy
import numpy as np

from ..core import VolRayError
from ..core.output import over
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
    # the 3D view keeps showing meshes with EEVEE in material preview; volumes come from the overlay
    bl_use_eevee_viewport = True

    def render(self, depsgraph: bpy.types.Depsgraph) -> None:
        scene = depsgraph.scene
        r = scene.render
        width, height = (max(1, round(v * r.resolution_percentage / 100)) for v in (r.resolution_x, r.resolution_y))
        image = render_scene(self, depsgraph, width, height)
        result = self.begin_result(0, 0, width, height, layer=depsgraph.view_layer.name)
        # Blender's pixels start at the bottom row, the core's at the top; foreach_set takes the
        # buffer whole (assigning to rect goes pixel by pixel: 4 s for a 1080p frame)
        result.layers[0].passes["Combined"].rect.foreach_set(np.ascontiguousarray(image[::-1]).ravel())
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
    view = np.linalg.inv(np.array(camera.matrix_world, dtype=np.float64))  # inverted in double precision
    projection = camera.calc_matrix_camera(depsgraph, x=width, y=height, scale_x=scene.render.pixel_aspect_x,
                                           scale_y=scene.render.pixel_aspect_y)
    # instances included; far volumes first so nearer ones go over them
    items = [(inst.object, inst.matrix_world.copy()) for inst in depsgraph.object_instances
             if objects.is_volume(inst.object)]
    items.sort(key=lambda item: (view @ (*item[1].translation, 1.0))[2])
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


def _world_color(world: bpy.types.World | None) -> np.ndarray:
    """The world's background: colour times strength of the Background node its output shows,
    else (no nodes, or a texture there) the world's viewport colour."""
    if world is None:
        return np.array([0.0, 0.0, 0.0, 1.0], np.float32)
    color, strength = tuple(world.color), 1.0
    node = _background_node(world)
    if node is not None and not node.inputs["Color"].is_linked and not node.inputs["Strength"].is_linked:
        color, strength = tuple(node.inputs["Color"].default_value)[:3], node.inputs["Strength"].default_value
    return np.array([*(c * strength for c in color), 1.0], np.float32)


def _background_node(world: bpy.types.World) -> bpy.types.ShaderNode | None:
    # Blender 4.x worlds may have a node tree they do not use
    if world.node_tree is None or (bpy.app.version < (5, 0, 0) and not world.use_nodes):
        return None
    for node in world.node_tree.nodes:
        if node.bl_idname == "ShaderNodeOutputWorld" and node.is_active_output and node.inputs["Surface"].is_linked:
            source = node.inputs["Surface"].links[0].from_node
            return source if source.bl_idname == "ShaderNodeBackground" else None
    return None


class FilmPanel(bpy.types.Panel):
    bl_idname = "VOLRAY_RENDER_PT_film"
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


CLASSES = (VolRayRenderEngine, FilmPanel)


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
