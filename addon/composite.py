"""VolRay volumes in the frames of other engines (Cycles, EEVEE, Workbench).

Blender's compositor renders every scene a Render Layers node names, each with that scene's own
engine, at the main render's frame, size and region, and composites before the file is
written. So a hidden *volume layer* scene shares the main scene's collections and camera and
renders with VOLRAY: its volumes alone, premultiplied over transparency, their rays cut by the
depth of the same (evaluated) meshes drawn by VolRay. An Alpha Over node puts that layer over
the engine's image, in scene-linear light; the view transform and the file output follow as
for any frame. Each render start (render_init) makes the layer scene or brings it up to date
and wires the compositor; the toggle ``scene.volray.composite`` unwires it at once.

Failures: the layer's reports do not reach the main render, so a volume that cannot render is
found at render_init; unless ``skip_invalid``, that render runs with VOLRAY, which fails with
the error naming the object and file (bpy.ops.render.render raises), and the scene's engine
is restored when the render ends.
"""

from __future__ import annotations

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
_swapped: dict[str, str] = {}  # scene name -> its engine, while a failing render runs with VOLRAY


def is_layer(scene: bpy.types.Scene) -> bool:
    return scene.volray.layer_of is not None


def _render_volumes(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    return [obj for obj in scene.objects if objects.is_volume(obj) and not obj.hide_render]


def wanted(scene: bpy.types.Scene) -> bool:
    """Whether ``scene``'s frames get their volumes composited in."""
    return (scene.render.engine != ENGINE and scene.volray.composite and not is_layer(scene)
            and bool(_render_volumes(scene)))


def _layer_of(scene: bpy.types.Scene) -> bpy.types.Scene | None:
    layer = bpy.data.scenes.get(LAYER_PREFIX + scene.name)
    return layer if layer is not None and layer.volray.layer_of == scene else None


def layer_scene(scene: bpy.types.Scene) -> bpy.types.Scene:
    """The volume layer of ``scene``, made or brought up to date."""
    layer = _layer_of(scene)
    if layer is None:
        layer = bpy.data.scenes.new(LAYER_PREFIX + scene.name)
    _set(layer.volray, "layer_of", scene)
    _set(layer.volray, "skip_invalid", scene.volray.skip_invalid)
    _set(layer.render, "engine", ENGINE)
    _set(layer.render, "film_transparent", True)
    for setting in _SHARED_RENDER:
        _set(layer.render, setting, getattr(scene.render, setting))
    _set(layer, "camera", scene.camera)
    _share_camera_markers(scene, layer)
    if _share(scene.collection, layer.collection):
        # the layer's view layer syncs its collections lazily; a render of it before that crashes
        layer.view_layers[0].update()
    _mirror_exclusion(scene.view_layers[0].layer_collection, layer.view_layers[0].layer_collection)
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


def _share(source: bpy.types.Collection, target: bpy.types.Collection) -> bool:
    """Links what ``source`` holds into ``target`` and nothing else; True if anything changed."""
    changed = False
    for members, wanted in ((target.children, source.children), (target.objects, source.objects)):
        for member in [m for m in members if m.name not in wanted]:
            members.unlink(member)
            changed = True
        for member in [m for m in wanted if m.name not in members]:
            members.link(member)
            changed = True
    return changed


def _mirror_exclusion(source: bpy.types.LayerCollection, target: bpy.types.LayerCollection) -> None:
    """Collections excluded from the main view layer are excluded from the layer's."""
    for child in source.children:
        other = target.children.get(child.name)
        if other is not None:
            if other.exclude != child.exclude:
                other.exclude = child.exclude
            _mirror_exclusion(child, other)


def _tree(scene: bpy.types.Scene) -> bpy.types.NodeTree:
    tree = scene.compositing_node_group
    if tree is None:
        tree = bpy.data.node_groups.new(TREE_NAME, "CompositorNodeTree")
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        source = tree.nodes.new("CompositorNodeRLayers")
        source.scene, source.location = scene, (-300, 0)
        output = tree.nodes.new("NodeGroupOutput")
        output.location = (300, 0)
        tree.links.new(source.outputs["Image"], output.inputs[0])
        scene.compositing_node_group = tree
    return tree


def _main_image_links(tree: bpy.types.NodeTree, scene: bpy.types.Scene) -> list[bpy.types.NodeLink]:
    return [link for link in tree.links if link.from_node.bl_idname == "CompositorNodeRLayers"
            and link.from_node.name != LAYER_NODE and link.from_node.scene in (None, scene)
            and link.from_socket.name == "Image"]


def attach(scene: bpy.types.Scene) -> bpy.types.Scene:
    """Sets up the volume layer and puts it over the Image of the scene's Render Layers in its
    compositor (making a compositor if it has none). Returns the layer scene."""
    layer = layer_scene(scene)
    tree = _tree(scene)
    over = tree.nodes.get(OVER_NODE)
    if over is None:
        links = _main_image_links(tree, scene)
        if not links:
            raise SettingsError(f"VolRay: the compositor of {scene.name!r} shows no Render Layers image "
                                "to put the volumes over")
        source = links[0].from_socket
        over = tree.nodes.new("CompositorNodeAlphaOver")
        over.name = over.label = OVER_NODE
        over.location = links[0].from_node.location.x + 250, links[0].from_node.location.y + 150
        for link in links:  # everything that took the engine's image takes it with the volumes
            target = link.to_socket
            tree.links.remove(link)
            tree.links.new(over.outputs[0], target)
        tree.links.new(source, over.inputs["Background"])
    node = tree.nodes.get(LAYER_NODE)
    if node is None:
        node = tree.nodes.new("CompositorNodeRLayers")
        node.name = node.label = LAYER_NODE
        node.location = over.location.x - 250, over.location.y + 250
        tree.links.new(node.outputs["Image"], over.inputs["Foreground"])
    _set(node, "scene", layer)
    return layer


def detach(scene: bpy.types.Scene, *, rendering: bool = False) -> None:
    """Undoes attach: the compositor as it was (a tree VolRay made is removed, unless
    ``rendering``: removing data blocks as a render starts crashes Blender). The layer scene
    stays, unused: Blender keeps a render of every scene it rendered, and removing the scene
    under it crashes when the file is closed."""
    tree = scene.compositing_node_group
    if tree is not None:
        over = tree.nodes.get(OVER_NODE)
        if over is not None:
            background = [link.from_socket for link in over.inputs["Background"].links]
            targets = [link.to_socket for link in over.outputs[0].links]
            tree.nodes.remove(over)
            for socket in background:
                for target in targets:
                    tree.links.new(socket, target)
        node = tree.nodes.get(LAYER_NODE)
        if node is not None:
            tree.nodes.remove(node)
        if not rendering and tree.name.startswith(TREE_NAME) and len(tree.nodes) == 2:
            scene.compositing_node_group = None
            if tree.users == 0:
                bpy.data.node_groups.remove(tree)


def sync(scene: bpy.types.Scene, *, rendering: bool = False) -> None:
    """attach or detach, as the scene's engine, toggle and volumes ask; ``rendering``: at a
    render's start, where no data block may be removed."""
    if is_layer(scene):
        return
    if wanted(scene):
        attach(scene)
    else:
        detach(scene, rendering=rendering)


@persistent
def _render_init(scene: bpy.types.Scene, *_args) -> None:
    if is_layer(scene):
        return
    try:
        sync(scene, rendering=True)
    except SettingsError as e:  # the user's compositor: say so in one line, render on
        print(e)
    if wanted(scene) and not scene.render.use_compositing:
        print(f"VolRay: {scene.name!r} has Output > Post Processing > Compositing off: its frames have no volumes")
    if wanted(scene) and not scene.volray.skip_invalid:
        _, problems = frame.build([(obj, obj.matrix_world) for obj in _render_volumes(scene)])
        if problems:  # the VOLRAY engine fails this render with the error (see the module's text)
            _swapped[scene.name] = scene.render.engine
            scene.render.engine = ENGINE


@persistent
def _render_end(scene: bpy.types.Scene, *_args) -> None:
    engine = _swapped.pop(scene.name, None)
    if engine is not None:
        scene.render.engine = engine


_HANDLERS = ((bpy.app.handlers.render_init, _render_init), (bpy.app.handlers.render_complete, _render_end),
             (bpy.app.handlers.render_cancel, _render_end))
CLASSES = ()


def register() -> None:
    handlers.add_handlers(_HANDLERS)


def unregister() -> None:
    handlers.remove_handlers(_HANDLERS)
