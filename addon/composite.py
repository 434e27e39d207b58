"""VolRay volumes in the frames of other engines (Cycles, EEVEE, Workbench).

Blender's compositor renders every scene a Render Layers node names, each with that scene's own
engine, at the main render's frame, size and region, and composites before the file is
written. So a hidden *volume layer* scene renders with VOLRAY: its background set is the main
scene, so its depsgraph holds the main scene's objects as the main scene's render view layer
shows them (excluded collections, animated visibility, every frame's own state), and the
add-on writes nothing to the main scene's collections or view layers. The layer renders the
volumes alone, premultiplied over transparency, their rays cut by the depth of the same
(evaluated) meshes drawn by VolRay. An Alpha Over node puts that layer over the image of the
Render Layers node of the scene's render view layer, in scene-linear light; the view transform
and the file output follow as for any frame.

The compositor is wired for a render only: at render_init VolRay adds its nodes (turning the
compositor on, or giving the scene one, if it had none), and when the render ends or is
cancelled it removes them and puts back every link it replaced, so the user's tree is as it
was. Blender 4.x keeps the compositor in ``scene.node_tree`` (used when ``scene.use_nodes``),
5.x in ``scene.compositing_node_group`` (``COMPOSITOR_IS_GROUP``).

Failures: the layer's reports do not reach the main render, so what would fail the layer is
found at render_init (the volumes at the render's first frame and the camera); unless
``skip_invalid``, that render runs with VOLRAY, which fails with the error naming the object,
file or camera (bpy.ops.render.render raises), and the scene's engine is restored when the
render ends. A volume that fails only on a later frame of an animation is found by the
layer's own render, which fails that frame (engine.fail_composited_frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
from bpy.app.handlers import persistent

from ..core import SettingsError
from . import frame, handlers, objects
from .engine import VolRayRenderEngine

LAYER_PREFIX = ".VolRay volumes of "
TREE_NAME = "VolRay Compositing"
OVER_NODE = "VolRay Volumes Over"
LAYER_NODE = "VolRay Volume Layer"
ENGINE = VolRayRenderEngine.bl_idname
# the main scene's render settings the layer must share (size and region come from the main render)
_SHARED_RENDER = ("use_border", "use_crop_to_border", "border_min_x", "border_max_x", "border_min_y",
                  "border_max_y", "pixel_aspect_x", "pixel_aspect_y", "use_multiview")
_PLAIN_NODES = {"CompositorNodeRLayers", "CompositorNodeComposite", "CompositorNodeViewer", "NodeGroupOutput",
                "NodeReroute"}
# Blender 5 keeps the compositor in a node group the scene points at, Blender 4 in the scene's
# own node tree (used when scene.use_nodes): the one fact the code below branches on
COMPOSITOR_IS_GROUP = "compositing_node_group" in bpy.types.Scene.bl_rna.properties
_swapped: dict[str, str] = {}  # scene name -> its engine, while a failing render runs with VOLRAY


@dataclass
class _Wiring:
    """What attach changed in a scene's compositor, for detach to undo exactly."""

    made_tree: bool = False       # 5.x: the scene had no compositor; VolRay's is assigned
    made_effect: bool = False     # 5.3+: assigning it added a compositor effect to the scene
    turned_on: bool = False       # 4.x: scene.use_nodes was off
    nodes: list[str] = field(default_factory=list)  # the nodes VolRay added
    # the user's links VolRay replaced: (from node, output index, to node, input index)
    links: list[tuple[str, int, str, int]] = field(default_factory=list)


_wired: dict[str, _Wiring] = {}  # scene name -> its compositor's changes, while it renders


def is_layer(scene: bpy.types.Scene) -> bool:
    return scene.volray.layer_of is not None


def _may_render(obj: bpy.types.Object) -> bool:
    # a hidden volume with animation may be shown on some frame (hide_render can be keyed)
    return not obj.hide_render or obj.animation_data is not None


def _render_volumes(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    """The volumes a render of the current frame shows."""
    return [obj for obj in scene.objects if objects.is_volume(obj) and not obj.hide_render]


def wanted(scene: bpy.types.Scene) -> bool:
    """Whether ``scene``'s frames get their volumes composited in."""
    return (scene.render.engine != ENGINE and scene.volray.composite and not is_layer(scene)
            and any(objects.is_volume(obj) and _may_render(obj) for obj in scene.objects))


def _layer_of(scene: bpy.types.Scene) -> bpy.types.Scene | None:
    layer = bpy.data.scenes.get(LAYER_PREFIX + scene.name)
    return layer if layer is not None and layer.volray.layer_of == scene else None


def layer_scene(scene: bpy.types.Scene) -> bpy.types.Scene:
    """The volume layer of ``scene``, made or brought up to date (only the layer is written)."""
    layer = _layer_of(scene)
    if layer is None:
        layer = bpy.data.scenes.new(LAYER_PREFIX + scene.name)
    _set(layer.volray, "layer_of", scene)
    _set(layer.volray, "skip_invalid", scene.volray.skip_invalid)
    own = layer.collection
    if layer.background_set != scene or own.children or own.objects:
        layer.background_set = scene
        # what a layer of an earlier VolRay linked in would show twice over the set's objects
        for child in list(own.children):
            own.children.unlink(child)
        for obj in list(own.objects):
            own.objects.unlink(obj)
        # a new scene's view layer syncs lazily; a render of it before that crashes
        layer.view_layers[0].update()
    _set(layer.render, "engine", ENGINE)
    _set(layer.render, "film_transparent", True)
    for setting in _SHARED_RENDER:
        _set(layer.render, setting, getattr(scene.render, setting))
    _set(layer, "camera", scene.camera)
    _share_camera_markers(scene, layer)
    return layer


def _set(data: bpy.types.bpy_struct, name: str, value: object) -> None:
    # written only when it differs: a render start (which may be on the render thread) changes
    # nothing that is already right
    if getattr(data, name) != value:
        setattr(data, name, value)


def _share_camera_markers(scene: bpy.types.Scene, layer: bpy.types.Scene) -> None:
    """Markers that switch the camera switch the layer's too."""
    wanted = [(m.name, m.frame, m.camera) for m in scene.timeline_markers if m.camera is not None]
    if [(m.name, m.frame, m.camera) for m in layer.timeline_markers] != wanted:
        layer.timeline_markers.clear()
        for name, frame_number, camera in wanted:
            layer.timeline_markers.new(name, frame=frame_number).camera = camera


def compositor(scene: bpy.types.Scene) -> bpy.types.NodeTree | None:
    """The compositor node tree a render of ``scene`` uses; None when it uses none."""
    if COMPOSITOR_IS_GROUP:
        return scene.compositing_node_group
    return scene.node_tree if scene.use_nodes else None


def _new_compositor(scene: bpy.types.Scene, wiring: _Wiring) -> bpy.types.NodeTree:
    """Gives the scene a compositor that shows its render as it is, noting that in ``wiring``."""
    if COMPOSITOR_IS_GROUP:
        tree = bpy.data.node_groups.get(TREE_NAME)
        if tree is None or tree.users or len(tree.nodes) != 2:  # an unused one of an earlier render serves
            tree = bpy.data.node_groups.new(TREE_NAME, "CompositorNodeTree")
            tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
            source = tree.nodes.new("CompositorNodeRLayers")
            output = tree.nodes.new("NodeGroupOutput")
            source.location, output.location = (-300, 0), (300, 0)
            tree.links.new(source.outputs["Image"], output.inputs[0])
        next(node for node in tree.nodes if node.bl_idname == "CompositorNodeRLayers").scene = scene
        count = len(_effects(scene))
        scene.compositing_node_group = tree  # Blender 5.3+ makes an effect for it if there is none
        wiring.made_tree, wiring.made_effect = True, len(_effects(scene)) > count
        return tree
    if scene.node_tree is not None and not _plain(scene.node_tree):
        raise SettingsError(f"VolRay: the compositor of {scene.name!r} is off but holds nodes of its own: "
                            "turn Use Nodes on (or clear the tree) for its frames to have volumes")
    scene.use_nodes = True  # Blender makes the default tree (Render Layers -> Composite) if there is none
    wiring.turned_on = True
    return scene.node_tree


def _effects(scene: bpy.types.Scene) -> list:
    """The scene's compositor effects (Blender 5.3+; none before)."""
    return list(getattr(scene, "compositor_effects", ()))


def _plain(tree: bpy.types.NodeTree) -> bool:
    """Whether ``tree`` only passes render images to its outputs (what having no compositor does)."""
    return (all(node.bl_idname in _PLAIN_NODES for node in tree.nodes)
            and all(link.from_node.bl_idname in ("CompositorNodeRLayers", "NodeReroute") for link in tree.links))


def _over_inputs(node: bpy.types.Node) -> tuple[bpy.types.NodeSocket, bpy.types.NodeSocket]:
    """(background, foreground) of an Alpha Over node (Blender 4 names both "Image")."""
    if "Background" in node.inputs:
        return node.inputs["Background"], node.inputs["Foreground"]
    return node.inputs[1], node.inputs[2]


def _index(sockets: bpy.types.bpy_prop_collection, socket: bpy.types.NodeSocket) -> int:
    return next(i for i, candidate in enumerate(sockets) if candidate == socket)


def _render_view_layer(scene: bpy.types.Scene) -> bpy.types.ViewLayer:
    """The view layer the volume layer shows (a background set's: the first one rendered)."""
    return next((layer for layer in scene.view_layers if layer.use), scene.view_layers[0])


def attach(scene: bpy.types.Scene) -> bpy.types.Scene:
    """Sets up the volume layer and puts it over the Image of the Render Layers node of the
    scene's render view layer (giving the scene a compositor if it has none). Returns the
    layer scene. Every change is noted for detach."""
    layer = layer_scene(scene)
    wiring = _Wiring()
    tree = compositor(scene) or _new_compositor(scene, wiring)
    _wired[scene.name] = wiring  # from here on detach undoes what was done, even if this fails
    view_layer = _render_view_layer(scene).name
    sources = [node for node in tree.nodes if node.bl_idname == "CompositorNodeRLayers"
               and node.scene in (None, scene) and node.layer == view_layer and node.outputs["Image"].is_linked]
    if not sources:
        raise SettingsError(f"VolRay: the compositor of {scene.name!r} shows no Render Layers image of "
                            f"view layer {view_layer!r} to put the volumes over")
    volumes = tree.nodes.new("CompositorNodeRLayers")
    wiring.nodes.append(volumes.name)
    volumes.label, volumes.scene = LAYER_NODE, layer
    volumes.layer = layer.view_layers[0].name
    volumes.location = sources[0].location.x, sources[0].location.y + 300
    for source in sources:
        image = source.outputs["Image"]
        over = tree.nodes.new("CompositorNodeAlphaOver")
        wiring.nodes.append(over.name)
        over.label = OVER_NODE
        over.location = source.location.x + 250, source.location.y + 150
        for link in list(image.links):  # everything that took the engine's image takes it with the volumes
            target = link.to_socket
            wiring.links.append((source.name, _index(source.outputs, image), target.node.name,
                                 _index(target.node.inputs, target)))
            tree.links.remove(link)
            tree.links.new(over.outputs[0], target)
        background, foreground = _over_inputs(over)
        tree.links.new(image, background)
        tree.links.new(volumes.outputs["Image"], foreground)
    return layer


def detach(scene: bpy.types.Scene) -> None:
    """Undoes attach exactly: VolRay's nodes go, the links they took are put back, the
    compositor is as it was (off, or none). A tree VolRay made is left unused, not removed:
    removing data blocks as a render ends crashes Blender. The layer scene stays, unused:
    Blender keeps a render of every scene it rendered, and removing the scene under it crashes
    when the file is closed."""
    wiring = _wired.pop(scene.name, None)
    if wiring is None:
        return
    tree = scene.compositing_node_group if COMPOSITOR_IS_GROUP else scene.node_tree
    if tree is not None:
        for name in wiring.nodes:
            node = tree.nodes.get(name)
            if node is not None:
                tree.nodes.remove(node)
        for from_name, output, to_name, input_index in wiring.links:
            source, target = tree.nodes.get(from_name), tree.nodes.get(to_name)
            if source is not None and target is not None:
                tree.links.new(source.outputs[output], target.inputs[input_index])
    if wiring.made_tree:
        made = [effect for effect in _effects(scene) if effect.node_group == tree] if wiring.made_effect else []
        scene.compositing_node_group = None
        for effect in made:
            scene.compositor_effects.remove(effect)
    if wiring.turned_on:
        scene.use_nodes = False


def _first_problem(scene: bpy.types.Scene) -> str | None:
    """What would fail the volume layer at the render's start: the camera, or a volume."""
    problem = frame.camera_problem(scene, scene.camera)
    if problem is None:
        problems = frame.build([(obj, obj.matrix_world) for obj in _render_volumes(scene)])[1]
        problem = problems[0] if problems else None
    return problem


@persistent
def _render_init(scene: bpy.types.Scene, *_args) -> None:
    if is_layer(scene):
        return
    detach(scene)  # what a render that never ended left
    if not wanted(scene):
        return
    if not scene.render.use_compositing:
        print(f"VolRay: {scene.name!r} has Output > Post Processing > Compositing off: its frames have no volumes")
        return
    if not scene.volray.skip_invalid and _first_problem(scene) is not None:
        # the VOLRAY engine fails this render with the error (see the module's text)
        _swapped[scene.name] = scene.render.engine
        scene.render.engine = ENGINE
        return
    try:
        attach(scene)
    except SettingsError as e:  # the user's compositor: say so in one line, render on without volumes
        detach(scene)
        print(e)


@persistent
def _render_end(scene: bpy.types.Scene, *_args) -> None:
    detach(scene)
    engine = _swapped.pop(scene.name, None)
    if engine is not None:
        scene.render.engine = engine


SAVED_ENGINE = "BLENDER_WORKBENCH"  # what a volume layer renders with in a saved file
_saving: list[str] = []  # the layers whose engine a save set to SAVED_ENGINE


@persistent
def _save_pre(*_args) -> None:
    """A saved file opens cleanly without VolRay (a farm's packer opens it with
    --factory-startup): no scene in it names the VOLRAY engine, which Blender would report
    missing. The layers get VOLRAY back after the save, and every render start sets it anyway."""
    _saving.clear()
    for scene in bpy.data.scenes:
        if is_layer(scene) and scene.render.engine == ENGINE and scene.library is None:
            scene.render.engine = SAVED_ENGINE
            _saving.append(scene.name)


@persistent
def _save_post(*_args) -> None:
    for name in _saving:
        if name in bpy.data.scenes:
            bpy.data.scenes[name].render.engine = ENGINE
    _saving.clear()


_HANDLERS = ((bpy.app.handlers.render_init, _render_init), (bpy.app.handlers.render_complete, _render_end),
             (bpy.app.handlers.render_cancel, _render_end), (bpy.app.handlers.save_pre, _save_pre),
             (bpy.app.handlers.save_post, _save_post), (bpy.app.handlers.save_post_fail, _save_post))
CLASSES = ()


def register() -> None:
    handlers.add_handlers(_HANDLERS)


def unregister() -> None:
    handlers.remove_handlers(_HANDLERS)
