"""Final frames: the VOLRAY render engine draws the scene's opaque meshes and ray-casts every
volume from the scene camera, with one depth buffer, in bands (progress, cancel).

It runs wherever Blender renders (F12, ``bpy.ops.render.render``, ``blender -b file.blend -a``):
the GL work happens on the add-on's own context (worker.py), never Blender's. Everything comes
from the depsgraph being rendered, so every frame shows its own camera, objects and ramps.
It also renders the hidden volume layer scene that composites volumes into other engines'
frames (composite.py): volumes only, over transparency, cut by the meshes' depth.
The scene's lights light the volumes (lights.py; none: the headlight); the warnings of a
frame's casts (a reduced level of detail, a bricked volume's pool too small for the detail its
view asks for) are reported once each with the render's reports. A bricked volume's frame
waits for every brick of its plan (worker.BrickOptions), exact at the levels chosen.
Volumes whose boxes overlap render in one integral (frame.groups), as in the viewport.
"""

import os
import sys
import time

import bpy
import numpy as np

from ..core import SettingsError, VolRayError
from ..core.output import over
from . import frame, lights, meshes, worker

BAND_SECONDS = 0.25        # aim of one band's time: progress and cancel come this often
FIRST_BAND_PIXELS = 16384  # the first band, before any timing is known
DISPLAY_SECONDS = 1.0      # how often the partial frame is shown

# Blender's generic panels (output, camera, object, world, colour management) that VolRay
# uses as they are; their COMPAT_ENGINES get VOLRAY while the add-on is registered.
_SHARED_CONTEXTS = {"output", "data", "object", "world"}
_added_to: list[type] = []
# a Blender 4 world may hold a node tree it does not use (World.use_nodes off); Blender 5
# deprecates use_nodes (always on there): the one fact _background_node branches on
_USE_NODES = bpy.types.World.bl_rna.properties.get("use_nodes")
WORLD_MAY_IGNORE_NODES = _USE_NODES is not None and not getattr(_USE_NODES, "is_deprecated", False)


class VolRayRenderEngine(bpy.types.RenderEngine):
    bl_idname = "VOLRAY"
    bl_label = "VolRay"
    bl_use_preview = False
    bl_use_shading_nodes_custom = False
    bl_use_gpu_context = True  # the meshes are drawn with the gpu module
    # the 3D view keeps showing meshes with EEVEE in material preview; volumes come from the overlay
    bl_use_eevee_viewport = True

    def render(self, depsgraph: bpy.types.Depsgraph) -> None:
        try:
            render_frame(self, depsgraph)
        except VolRayError as e:  # the render fails (bpy.ops.render.render raises), naming the culprit
            self.report({"ERROR"}, f"VolRay: {e}")
            scene = depsgraph.scene_eval
            if scene.volray.layer_of is not None:
                fail_composited_frame(scene, e)
            elif command_line_render():
                _end_failed_frame(f"VolRay: frame {scene.frame_current} of scene {scene.name!r} failed: {e}")


# Blender's options that render frames from its command line (-f/--render-frame, -a/--render-anim)
_RENDER_OPTIONS = {"-f", "--render-frame", "-a", "--render-anim"}


def command_line_render() -> bool:
    """Whether this Blender renders frames for its command line (``blender -b file.blend -f 3``,
    a farm worker's task): there Blender prints a failed frame's error and goes on to exit 0,
    so the frame would count as done."""
    own = sys.argv[:sys.argv.index("--")] if "--" in sys.argv else sys.argv
    return bpy.app.background and not _RENDER_OPTIONS.isdisjoint(own)


def fail_composited_frame(layer: bpy.types.Scene, error: VolRayError) -> None:
    """A volume layer failed: its reports never reach the render it is part of, which would
    write the frame without volumes and succeed. So the error goes to stderr naming the frame,
    and in background (``blender -b file.blend -a`` on a farm, a bpy script) the process ends
    with exit status 1 before the frame is written, as a failed frame must. (The scene's Skip
    Invalid Volumes renders the frame without the failing volume instead.)"""
    message = f"VolRay: frame {layer.frame_current} of scene {layer.volray.layer_of.name!r} failed: {error}"
    if bpy.app.background:
        _end_failed_frame(message)
    print(message, file=sys.stderr, flush=True)


def _end_failed_frame(message: str) -> None:
    """Ends the process with exit status 1 before the failed frame is written (Blender offers
    no way to fail a frame from a render engine), the message on stderr."""
    print(message, file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(1)


def render_frame(engine: bpy.types.RenderEngine, depsgraph: bpy.types.Depsgraph) -> bool:
    """Renders one frame into the engine's result; False if it was cancelled."""
    scene = depsgraph.scene_eval
    layer_of = scene.volray.layer_of
    size = (engine.resolution_x, engine.resolution_y)  # the full frame, percentage applied
    camera = frame.frame_camera(depsgraph, size, engine.camera_override)
    skip_invalid = (layer_of or scene).volray.skip_invalid
    items, problems = frame.build(frame.depsgraph_volumes(depsgraph), skip=skip_invalid,
                                  scene_lights=lights.depsgraph_lights(depsgraph), frame=scene.frame_current_final)
    for problem in problems:
        engine.report({"WARNING"}, f"VolRay: left out: {problem}")
    groups, fallbacks = frame.groups(items, camera.view, camera.projection)
    for warning in fallbacks:
        engine.report({"WARNING"}, f"VolRay: {warning}")
        if layer_of is not None:  # a volume layer's reports never reach the render it is part of
            print(f"VolRay: {warning}", flush=True)
    groups = frame.far_to_near(groups, camera.view)
    transparent = layer_of is not None or scene.render.film_transparent
    world = world_color(scene.world)  # lights the meshes even where the film is transparent
    background = np.zeros(4, np.float32) if transparent else world
    drawn = meshes.draw(depsgraph, camera.view, camera.projection, size, world, shade=layer_of is None)
    width, height = size
    base = np.broadcast_to(background, (height, width, 4))
    depth = None if drawn is None else drawn.depth
    if drawn is not None and layer_of is None:  # a layer holds the volumes alone
        base = over(drawn.color, base)
    x, y, w, h = frame.region(scene.render, size)
    result = engine.begin_result(0, 0, width, height, layer=depsgraph.view_layer.name)
    if (result.resolution_x, result.resolution_y) != (w, h):
        engine.end_result(result, cancel=True)
        raise SettingsError(f"VolRay: the render region is {result.resolution_x} x {result.resolution_y} "
                            f"pixels, VolRay computed {w} x {h}")
    # row 0 at the top, as the core's images
    image = np.ascontiguousarray(base[height - (y + h):height - y, x:x + w], np.float32)
    try:
        done = _cast_bands(engine, groups, camera, depth, (x, y, w, h), image, result)
    except BaseException:
        engine.end_result(result, cancel=True)  # no half frame goes out as if it were one
        raise
    for message in dict.fromkeys(" ".join(m.split()) for item in items for m in worker.volume_warnings(item.volume)):
        engine.report({"WARNING"}, f"VolRay: {message}")  # once each, not per band
        if layer_of is not None:  # a volume layer's reports never reach the render it is part of
            print(f"VolRay: {message}", flush=True)
    if not done:
        engine.end_result(result, cancel=True)
        return False
    _show(result, image)
    engine.end_result(result)
    return True


def _cast_bands(engine: bpy.types.RenderEngine, groups: list[frame.VolumeGroup], camera: frame.FrameCamera,
                depth: np.ndarray | None, region: tuple[int, int, int, int], image: np.ndarray,
                result: bpy.types.RenderResult) -> bool:
    """Casts the groups of volumes (far to near) into ``image`` (the region, row 0 at the top)
    band by band from the top, each band's size aimed at BAND_SECONDS; False once the user cancels."""
    x, y, w, h = region
    # once a frame, not per band; a bricked volume's bands wait for every brick of its plan
    requests = [(group.request(camera.view, camera.projection), group.brick_options()) for group in groups]
    rows, top, shown = max(1, FIRST_BAND_PIXELS // w), 0, time.monotonic()
    while top < h and requests:
        if engine.test_break():
            return False
        rows = min(rows, h - top)
        band = (x, y + h - top - rows, w, rows)  # from the bottom left, as GL counts
        engine.update_stats("", f"VolRay: rows {top + 1}..{top + rows} of {h}")
        start = time.monotonic()
        for request, bricks in requests:
            layer = worker.render(request, camera.size, depth, band, bricks)
            image[top:top + rows] = over(layer, image[top:top + rows])
            if engine.test_break():
                return False
        seconds = max(time.monotonic() - start, 1e-4)
        top += rows
        engine.update_progress(top / h)
        rows = max(1, int(rows * BAND_SECONDS / seconds))
        if time.monotonic() - shown > DISPLAY_SECONDS:
            _show(result, image)
            engine.update_result(result)
            shown = time.monotonic()
    return True


def _show(result: bpy.types.RenderResult, image: np.ndarray) -> None:
    # Blender's pixels start at the bottom row, the core's at the top; foreach_set takes the
    # buffer whole (assigning to rect goes pixel by pixel: 4 s for a 1080p frame)
    result.layers[0].passes["Combined"].rect.foreach_set(np.ascontiguousarray(image[::-1]).ravel())


def world_color(world: bpy.types.World | None) -> np.ndarray:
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
    if world.node_tree is None or (WORLD_MAY_IGNORE_NODES and not world.use_nodes):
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
