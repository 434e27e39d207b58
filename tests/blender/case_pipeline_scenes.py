"""Users' scenes that broke the render pipeline, each reproduced: an excluded collection, a volume
shown by an animated hide_render, the user's own compositor with two Render Layers nodes, a
panoramic camera, a volume scaled to nothing."""

import bpy
import numpy as np
import pytest
from bpy_harness import engine_id
from case_composite import TOLERANCE, _render, _scene


def _compositor(volray, scene):
    return volray.addon.composite.compositor(scene)


def _snapshot(tree):
    """Everything of a node tree a user set: nodes (kind, name, label, place, scene, view layer,
    unlinked input values) and links."""
    nodes = {}
    for node in tree.nodes:
        values = tuple((i, tuple(s.default_value) if hasattr(s.default_value, "__len__") else s.default_value)
                       for i, s in enumerate(node.inputs) if hasattr(s, "default_value") and not s.is_linked)
        nodes[node.name] = (node.bl_idname, node.label, tuple(node.location), getattr(getattr(node, "scene", None), "name", None),
                            getattr(node, "layer", None), values)
    links = sorted((link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier)
                   for link in tree.links)
    return nodes, links


def _user_compositor(scene):
    """A compositor of the user's: the render view layer's image to the output, a second view
    layer's to a Viewer, a Blur in between."""
    scene.view_layers.new("Second")
    if hasattr(scene, "compositing_node_group"):  # Blender 5
        tree = bpy.data.node_groups.new("My Compositing", "CompositorNodeTree")
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        output = tree.nodes.new("NodeGroupOutput")
        scene.compositing_node_group = tree
    else:
        scene.use_nodes = True
        tree = scene.node_tree
        tree.nodes.clear()
        output = tree.nodes.new("CompositorNodeComposite")
    first, second = tree.nodes.new("CompositorNodeRLayers"), tree.nodes.new("CompositorNodeRLayers")
    first.layer, second.layer = "ViewLayer", "Second"
    first.location, second.location, output.location = (-400, 200), (-400, -200), (400, 0)
    blur = tree.nodes.new("CompositorNodeBlur")
    viewer = tree.nodes.new("CompositorNodeViewer")
    tree.links.new(first.outputs["Image"], blur.inputs[0])
    tree.links.new(blur.outputs[0], output.inputs[0])
    tree.links.new(second.outputs["Image"], viewer.inputs[0])
    return tree


def test_the_users_compositor_is_as_it_was_after_a_render(volray, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    tree = _user_compositor(scene)
    before = _snapshot(tree)
    frame = _render(tmp_path, "composited.exr")
    assert _compositor(volray, scene) == tree and _snapshot(tree) == before
    volume.hide_render = True
    without = _render(tmp_path, "without.exr")
    assert np.abs(frame - without).max() > 0.1  # the volumes were composited in
    scene.frame_start = scene.frame_end = 1
    scene.render.filepath = str(tmp_path / "anim_")
    volume.hide_render = False
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    assert _snapshot(tree) == before


def test_a_scene_without_compositor_has_none_after_a_render(volray, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    assert _compositor(volray, scene) is None
    effects = len(getattr(scene, "compositor_effects", ()))  # Blender 5.3+
    _render(tmp_path, "composited.exr")
    assert _compositor(volray, scene) is None
    assert len(getattr(scene, "compositor_effects", ())) == effects
    assert not any(node.name.startswith("VolRay") or node.label.startswith("VolRay")
                   for tree in bpy.data.node_groups for node in tree.nodes if tree.users)


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE", "BLENDER_WORKBENCH"])
def test_an_excluded_collection_renders(volray, tmp_path, engine):
    scene, mesh, volume = _scene(volray, tmp_path, "inside", engine)
    hidden = bpy.data.collections.new("Excluded")
    scene.collection.children.link(hidden)
    wall = bpy.data.objects.new("wall", mesh.data)  # between the camera and the volume
    wall.location, wall.scale = (0.9, -1.1, 0.65), (0.6, 0.6, 0.6)
    hidden.objects.link(wall)
    scene.view_layers[0].layer_collection.children["Excluded"].exclude = True
    with_excluded = _render(tmp_path, "excluded.exr")
    assert scene.view_layers[0].layer_collection.children["Excluded"].exclude
    scene.collection.children.unlink(hidden)
    plain = _render(tmp_path, "plain.exr")
    np.testing.assert_allclose(with_excluded, plain, atol=TOLERANCE)
    volume.hide_render = True
    assert np.abs(plain - _render(tmp_path, "no_volume.exr")).max() > 0.1


def test_a_volume_shown_on_frame_two_by_animated_hide_render(volray, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    volume.hide_render = True
    engine_only = _render(tmp_path, "engine_only.exr")
    volume.keyframe_insert("hide_render", frame=1)
    volume.hide_render = False
    volume.keyframe_insert("hide_render", frame=2)
    scene.frame_start, scene.frame_end = 1, 2
    scene.render.filepath = str(tmp_path / "anim_")
    scene.frame_set(1)
    assert volume.hide_render
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    first, second = (_read(tmp_path / f"anim_{n:04d}.exr") for n in (1, 2))
    np.testing.assert_allclose(first, engine_only, atol=TOLERANCE)
    volume.animation_data_clear()
    volume.hide_render = False
    np.testing.assert_allclose(second, _render(tmp_path, "shown.exr"), atol=TOLERANCE)
    assert np.abs(second - engine_only).max() > 0.1


def _read(path):
    from bpy_harness import read_image

    return read_image(path)


def _panoramic(camera):
    camera.type = "PANO"
    if hasattr(camera, "panorama_type"):  # Blender 5: the camera's own setting
        camera.panorama_type = "EQUIRECTANGULAR"
    else:  # Blender 4: Cycles' camera settings
        camera.cycles.panorama_type = "EQUIRECTANGULAR"


@pytest.mark.parametrize("engine", ["VOLRAY", "CYCLES"])
def test_a_panoramic_camera_is_refused_naming_it(volray, tmp_path, engine):
    scene, mesh, volume = _scene(volray, tmp_path, "inside", engine)
    _panoramic(scene.camera.data)
    scene.render.filepath = str(tmp_path / "pano.exr")
    with pytest.raises(RuntimeError, match=r"'Camera' is panoramic"):
        bpy.ops.render.render(write_still=True)
    assert not (tmp_path / "pano.exr").exists() and scene.render.engine == engine_id(engine)


@pytest.mark.parametrize("engine", ["VOLRAY", "CYCLES"])
def test_a_volume_of_zero_scale_is_left_out_and_the_others_render(volray, tmp_path, engine):
    scene, mesh, volume = _scene(volray, tmp_path, "behind", engine)
    flat = volray.addon.api.add_builtin("tori")
    flat.location, flat.scale = (0.3, -0.4, 0.2), (1.0, 0.0, 1.0)
    with_flat = _render(tmp_path, "with_flat.exr")
    flat.hide_render = True
    alone = _render(tmp_path, "alone.exr")
    np.testing.assert_allclose(with_flat, alone, atol=TOLERANCE)
    volume.hide_render = True
    assert np.abs(alone - _render(tmp_path, "none.exr")).max() > 0.1


def test_a_layer_scene_that_links_the_objects_shows_each_volume_once(volray, tmp_path):
    # as a file saved with an earlier VolRay has it: the scene's objects linked into the layer
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    fresh = _render(tmp_path, "fresh.exr")
    layer = bpy.data.scenes[volray.addon.composite.LAYER_PREFIX + scene.name]
    for obj in scene.collection.objects:
        layer.collection.objects.link(obj)
    np.testing.assert_allclose(_render(tmp_path, "again.exr"), fresh, atol=TOLERANCE)
    assert not layer.collection.objects
