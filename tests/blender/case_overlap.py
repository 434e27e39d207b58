"""Volume objects whose boxes overlap render in one integral (addon/frame.py groups): in the
VOLRAY engine, the viewport overlay and a Cycles composite; objects apart render as before; a
cluster the core cannot render as one falls back to whole objects far to near, with a warning.
Lit objects merge as unlit ones do (each volume lit by its own gradient)."""

import math
from types import SimpleNamespace

import bpy
import gpu
import numpy as np
import pytest
from bpy_harness import engine_id, read_color, read_image, view_matrices
from mathutils import Matrix

SIZE = (40, 32)
# fine enough steps: media mixed per segment (each channel's table attenuates by its own extinction
# only) differ from one medium by up to 7e-3 at 128 samples of the tori, within TOLERANCE here
SAMPLES = 512
UNIT = 0.02  # the full extinction's opacity unit (box units); float32 doubles it exactly
TOLERANCE = 1e-3  # as the core's own test of two half-extinction copies
# the core tests' exact settings (core.bench.modes.EXACT, which the extension does not ship)
EXACT = {"rays": 1, "jitter": False, "coherence": False, "termination": 1.0}


def _scene(volray, engine="VOLRAY"):
    scene = bpy.context.scene
    scene.render.engine = engine_id(engine)
    scene.cycles.samples, scene.cycles.use_denoising = 4, False
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.render.film_transparent = True
    scene.view_settings.view_transform = "Standard"
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    look = volray.core.camera.look_at((1.7, -2.2, 1.3), (0.0, 0.0, 0.0), (0, 0, 1))
    scene.camera.matrix_world = Matrix(np.linalg.inv(look).tolist())
    scene.camera.data.lens = 40
    bpy.data.objects["Cube"].hide_render = True
    return scene


def _volume(volray, name="tori", unit=UNIT, shading="none", location=(0.0, 0.0, 0.0)):
    """A built-in volume object at ``location`` with the core tests' exact settings (one ray a
    pixel, no jitter: frames that integrate alike are alike pixel for pixel)."""
    obj = volray.addon.api.add_builtin(name, location=location)
    volray.addon.api.configure(obj, shading=shading, samples=SAMPLES, table_size=256, **EXACT)
    obj.volray.opacity_unit = unit
    bpy.context.view_layer.update()
    return obj


def _render(tmp_path, name):
    bpy.context.scene.render.filepath = str(tmp_path / name)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return read_image(tmp_path / name)


def _alone(tmp_path, shown, hidden, name):
    """The frame of ``shown`` with ``hidden`` left out of the render."""
    for obj in hidden:
        obj.hide_render = True
    try:
        return _render(tmp_path, name)
    finally:
        for obj in hidden:
            obj.hide_render = False


def _over(front, back):
    return front + (1 - front[..., 3:4]) * back


def _items(volray, objects):
    items, problems = volray.addon.frame.build([(obj, obj.matrix_world) for obj in objects])
    assert problems == []
    return items


def _draw(volray, objects, view, projection):
    """The overlay's image of ``objects`` (or (object, world matrix) pairs) in a GPUOffScreen,
    and its problems."""
    pairs = [obj if isinstance(obj, tuple) else (obj, obj.matrix_world) for obj in objects]
    w, h = SIZE
    offscreen = gpu.types.GPUOffScreen(w, h, format="RGBA32F")
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            problems = volray.addon.overlay.draw_volumes(pairs, view, projection, SIZE)
            return read_color(volray, framebuffer, SIZE), problems
    finally:
        offscreen.free()


@pytest.mark.parametrize("engine", ["VOLRAY", "CYCLES"])
def test_two_copies_with_half_the_extinction_are_one_copy(volray, tmp_path, engine):
    _scene(volray, engine)
    one = _volume(volray)
    copies = [_volume(volray, unit=2 * UNIT) for _ in range(2)]
    full = _alone(tmp_path, [one], copies, "one.exr")
    both = _alone(tmp_path, copies, [one], "two.exr")
    half = _alone(tmp_path, copies[:1], [one, copies[1]], "half.exr")
    assert full[..., 3].max() > 0.5
    np.testing.assert_allclose(both, full, atol=TOLERANCE)
    # whole objects one over the other (the sort by box centre) are not the one copy
    assert np.abs(_over(half, half) - full).max() > 20 * TOLERANCE


def test_two_lit_copies_with_half_the_extinction_are_one_lit_copy(volray, tmp_path):
    scene = _scene(volray)
    assert any(obj.type == "LIGHT" for obj in scene.objects)  # the scene's light lights them all
    one = _volume(volray, shading="phong")
    copies = [_volume(volray, unit=2 * UNIT, shading="phong") for _ in range(2)]
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    groups, warnings = volray.addon.frame.groups(_items(volray, copies), view, projection)
    assert warnings == [] and [len(group.items) for group in groups] == [2]
    full = _alone(tmp_path, [one], copies, "one_lit.exr")
    both = _alone(tmp_path, copies, [one], "two_lit.exr")
    unlit = _volume(volray)
    plain = _alone(tmp_path, [unlit], [one, *copies], "one_unlit.exr")
    assert full[..., 3].max() > 0.5 and np.abs(full - plain).max() > 20 * TOLERANCE  # the lighting shows
    np.testing.assert_allclose(both, full, atol=TOLERANCE)


def _instanced(volray, scene, obj):
    """An Empty instancing a collection that holds ``obj`` (moved there), at the same place."""
    copies = bpy.data.collections.new("Copies")
    scene.collection.children.link(copies)
    for collection in list(obj.users_collection):
        collection.objects.unlink(obj)
    copies.objects.link(obj)
    instancer = bpy.data.objects.new("Instancer", None)
    instancer.instance_type, instancer.instance_collection = "COLLECTION", copies
    scene.collection.objects.link(instancer)
    bpy.context.view_layer.update()
    return instancer


def test_an_instance_over_its_object_is_one_integral_with_it(volray, tmp_path):
    scene = _scene(volray)
    one = _volume(volray)
    copy = _volume(volray, unit=2 * UNIT)
    instancer = _instanced(volray, scene, copy)
    full = _alone(tmp_path, [one], [copy, instancer], "one.exr")
    both = _alone(tmp_path, [copy, instancer], [one], "instanced.exr")
    assert full[..., 3].max() > 0.5
    np.testing.assert_allclose(both, full, atol=TOLERANCE)


def test_the_viewport_draws_an_instance_over_its_object_as_one(volray):
    overlay = volray.addon.overlay
    scene = bpy.context.scene
    one = _volume(volray)
    copy = _volume(volray, unit=2 * UNIT)
    instancer = _instanced(volray, scene, copy)  # the copy where its collection is, and its instance
    one.hide_set(True)
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    full, _ = _draw(volray, [one], view, projection)
    context = SimpleNamespace(view_layer=bpy.context.view_layer, space_data=None)
    pairs = overlay._visible_volumes(context)
    assert [obj.name for obj, _ in pairs] == [copy.name, copy.name]
    items = _items(volray, [obj for obj, _ in pairs])
    assert [len(group.items) for group in volray.addon.frame.groups(items, view, projection)[0]] == [2]
    both, problems = _draw(volray, pairs, view, projection)
    assert problems == []
    np.testing.assert_allclose(both, full, atol=TOLERANCE)
    instancer.hide_set(True)  # a hidden instancer shows no instances
    assert [obj.name for obj, _ in overlay._visible_volumes(context)] == [copy.name]


def test_the_viewport_draws_two_copies_as_one(volray):
    one = _volume(volray)
    copies = [_volume(volray, unit=2 * UNIT) for _ in range(2)]
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    full, problems = _draw(volray, [one], view, projection)
    both, both_problems = _draw(volray, copies, view, projection)
    assert problems == both_problems == []
    assert full[..., 3].max() > 0.5
    np.testing.assert_allclose(both, full, atol=TOLERANCE)


def test_a_small_rotated_volume_inside_a_big_one_is_the_cores_frame_of_the_two(volray, tmp_path):
    scene = _scene(volray)
    big = _volume(volray, "marschner-lobb", unit=0.1)
    inner = _volume(volray, "sphere")
    inner.scale = (0.45, 0.45, 0.45)
    inner.rotation_euler = (0.0, 0.0, 0.5)
    bpy.context.view_layer.update()
    image = _render(tmp_path, "inside.exr")
    big_alone = _alone(tmp_path, [big], [inner], "big.exr")
    inner_alone = _alone(tmp_path, [inner], [big], "inner.exr")
    # the same placement built here: world <- object <- box, the box centred, its longest side box_size
    core, api = volray.core, volray.addon.api
    placed = []
    for obj in (big, inner):
        volume = api.volume_of(obj)
        box_to_local = np.diag([obj.volray.box_size] * 3 + [1.0])
        box_to_local[:3, 3] = -volume.extent * obj.volray.box_size / 2
        placed.append(core.scene.PlacedVolume(volume, api.transfer_function(obj), name=obj.name,
                                              to_scene=np.array(obj.matrix_world, dtype=np.float64) @ box_to_local))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    projection = scene.camera.calc_matrix_camera(depsgraph, x=SIZE[0], y=SIZE[1])
    camera = core.Camera.from_matrices(np.linalg.inv(np.array(scene.camera.matrix_world, dtype=np.float64)),
                                       np.array(projection, dtype=np.float64))
    request = core.scene.make_scene_request(placed, camera, api.render_settings(big))
    assert isinstance(request, core.scene.SceneRequest)
    expected = volray.addon.worker.call(lambda w: w.raycaster().render_request(request, SIZE))
    assert np.abs(image - big_alone).max() > 0.05  # the small volume shows
    np.testing.assert_allclose(image, expected, atol=TOLERANCE)
    # neither whole object over the other is that frame
    for sorted_whole in (_over(inner_alone, big_alone), _over(big_alone, inner_alone)):
        assert np.abs(sorted_whole - image).max() > 20 * TOLERANCE


def test_objects_apart_render_as_before(volray, tmp_path):
    _scene(volray)
    near = _volume(volray, location=(0.2, -0.6, 0.0))
    far = _volume(volray, "sphere", location=(-0.6, 0.9, 0.0))
    items = _items(volray, [near, far])
    groups, warnings = volray.addon.frame.groups(items, np.eye(4), np.eye(4))
    assert warnings == [] and [len(group.items) for group in groups] == [1, 1]
    both = _render(tmp_path, "both.exr")
    near_alone = _alone(tmp_path, [near], [far], "near.exr")
    far_alone = _alone(tmp_path, [far], [near], "far.exr")
    assert min(near_alone[..., 3].max(), far_alone[..., 3].max()) > 0.3
    np.testing.assert_allclose(both, _over(near_alone, far_alone), atol=1e-5)


def test_overlap_is_of_the_boxes_not_their_bounds(volray):
    frame = volray.addon.frame
    a = _volume(volray, "sphere")
    touching = _volume(volray, "sphere", location=(1.0, 0.0, 0.0))  # shares a face: apart
    turned = _volume(volray, "sphere", location=(1.0, 1.0, 0.0))
    turned.rotation_euler = (0.0, 0.0, math.pi / 4)  # its bounds reach past (0.5, 0.5), the box not
    inside = _volume(volray, "sphere", location=(0.2, 0.1, 0.0))
    inside.scale = (0.2, 0.2, 0.2)
    bpy.context.view_layer.update()
    first, touching_item, turned_item, inside_item = _items(volray, [a, touching, turned, inside])
    assert not frame.overlap(first, touching_item)
    assert not frame.overlap(first, turned_item)
    assert frame.overlap(first, inside_item) and frame.overlap(inside_item, first)
    turned.location = (0.8, 0.8, 0.0)  # its edge now cuts the box's corner
    bpy.context.view_layer.update()
    assert frame.overlap(first, _items(volray, [turned])[0])
    # transitively: a chain of overlaps is one cluster
    chain = [_volume(volray, "sphere", location=(0.8 * i, 3.0, 0.0)) for i in range(3)]
    bpy.context.view_layer.update()
    assert [len(c) for c in frame.clusters(_items(volray, chain + [a]))] == [3, 1]


def test_a_cluster_the_core_cannot_render_as_one_falls_back_with_a_warning(volray, tmp_path):
    _scene(volray)
    lit = _volume(volray, shading="phong")
    unlit = _volume(volray, unit=2 * UNIT)
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    groups, warnings = volray.addon.frame.groups(_items(volray, [lit, unlit]), view, projection)
    assert [len(group.items) for group in groups] == [1, 1]
    assert len(warnings) == 1 and "'tori'" in warnings[0] and "'tori.001'" in warnings[0]
    assert "differ (shading)" in warnings[0] and "far to near" in warnings[0]
    _, problems = _draw(volray, [lit, unlit], view, projection)
    assert problems == [volray.addon.overlay.WARNING_PREFIX + warnings[0]]
    # the frame renders, whole objects far to near as before
    both = _render(tmp_path, "fallback.exr")
    lit_alone = _alone(tmp_path, [lit], [unlit], "lit.exr")
    unlit_alone = _alone(tmp_path, [unlit], [lit], "unlit.exr")
    assert both[..., 3].max() > 0.5
    candidates = [_over(lit_alone, unlit_alone), _over(unlit_alone, lit_alone)]
    assert min(np.abs(both - c).max() for c in candidates) < 1e-5
    # settings that differ beyond samples and table size: the same fallback, naming them
    volray.addon.api.configure(lit, shading="none", rays=2)
    groups, warnings = volray.addon.frame.groups(_items(volray, [lit, unlit]), view, projection)
    assert len(groups) == 2 and len(warnings) == 1 and "differ (rays)" in warnings[0]
    volray.addon.api.configure(lit, rays=1, samples=2 * SAMPLES)  # the most samples of the two
    groups, warnings = volray.addon.frame.groups(_items(volray, [lit, unlit]), view, projection)
    assert warnings == [] and [group.settings.samples for group in groups] == [2 * SAMPLES]
    # too many volumes for one frame: the same fallback, naming the reason
    limit = volray.core.scene.MAX_SCENE_VOLUMES
    many = [_volume(volray, "sphere") for _ in range(limit + 1)]
    groups, warnings = volray.addon.frame.groups(_items(volray, many), view, projection)
    assert len(groups) == len(many) and len(warnings) == 1 and f"1 to {limit} volumes" in warnings[0]


def test_a_composite_says_why_it_falls_back(volray, tmp_path, capsys):
    _scene(volray, "CYCLES")
    lit = _volume(volray, shading="phong")
    _volume(volray, unit=2 * UNIT)
    capsys.readouterr()
    image = _render(tmp_path, "composite_fallback.exr")
    out = capsys.readouterr().out
    assert image[..., 3].max() > 0.5  # the volumes are in the frame
    assert "overlap but are drawn whole" in out and f"{lit.name!r}" in out and "differ (shading)" in out
