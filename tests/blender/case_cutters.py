"""Cutters: Empties and meshes that cut a volume, mapped into its box space as the core's cuts,
added by the operator, drawn in the panel, followed by the viewport, and rendered by VOLRAY and
in a Cycles composite as the core renders the same cuts."""

import importlib
import math
from types import SimpleNamespace

import bpy
import gpu
import numpy as np
import pytest
from bpy_harness import RecordingLayout, core_camera, read_color, read_image, view_matrices
from case_composite import SIZE, TOLERANCE, _over, _render, _scene
from case_render import _blender_camera


def _volume(volray, raw_volume):
    """The raw blob (48 x 32 x 24: extent 1, 2/3, 1/2), moved, turned and scaled, so that box
    space is neither the world nor the object's frame."""
    path, _ = raw_volume
    api = volray.addon.api
    obj = api.import_volume(path, api.Hints(dims=(48, 32, 24), dtype="uint8"))
    obj.location, obj.rotation_euler, obj.scale = (0.5, -0.25, 0.125), (0.0, 0.0, math.pi / 2), (2.0, 2.0, 2.0)
    obj.volray.box_size = 1.5
    bpy.context.view_layer.update()
    return obj


def _cuts(volray, obj):
    return volray.addon.frame.volume_item(obj).cuts


def _empty(name, display, location=(0.0, 0.0, 0.0), size=1.0):
    empty = bpy.data.objects.new(name, None)
    empty.empty_display_type, empty.empty_display_size, empty.location = display, size, location
    bpy.context.scene.collection.objects.link(empty)
    return empty


def test_the_operator_adds_a_box_spanning_the_volume(volray, raw_volume):
    obj = _volume(volray, raw_volume)
    assert bpy.context.object == obj
    assert bpy.ops.volray.add_cutter(kind="box") == {"FINISHED"}
    (item,) = obj.volray.cutters
    cutter = item.object
    assert (cutter.type, cutter.empty_display_type, cutter.parent) == ("EMPTY", "CUBE", obj)
    assert (item.kind, item.invert, item.cap, item.enabled, obj.volray.active_cutter) == ("box", False, "none", True, 0)
    assert cutter.name in bpy.context.scene.objects
    bpy.context.view_layer.update()
    # the cube is the volume's box [0, extent]: centre extent / 2, half sides extent / 2
    (box,) = _cuts(volray, obj).crops
    extent = np.array([1.0, 2 / 3, 0.5])
    np.testing.assert_allclose(box.center, extent / 2, atol=1e-6)
    np.testing.assert_allclose(np.array(box.axes).T, np.diag(extent / 2), atol=1e-6)
    # and it moves with the volume
    obj.location.x += 3.0
    bpy.context.view_layer.update()
    np.testing.assert_allclose(_cuts(volray, obj).crops[0].center, extent / 2, atol=1e-6)


def test_the_operator_adds_a_plane_through_the_centre(volray, raw_volume):
    obj = _volume(volray, raw_volume)
    assert bpy.ops.volray.add_cutter(kind="plane") == {"FINISHED"}
    cutter = obj.volray.cutters[0].object
    assert cutter.empty_display_type == "SINGLE_ARROW" and cutter.empty_display_size == pytest.approx(0.75)
    bpy.context.view_layer.update()
    cuts = _cuts(volray, obj)
    assert (len(cuts.planes), cuts.crops, cuts.cutaways) == (1, (), ())
    np.testing.assert_allclose(cuts.planes[0].point, (0.5, 1 / 3, 0.25), atol=1e-6)
    np.testing.assert_allclose(cuts.planes[0].normal, (0.0, 0.0, 1.0), atol=1e-6)
    obj.volray.cutters[0].invert = True
    np.testing.assert_allclose(_cuts(volray, obj).planes[0].normal, (0.0, 0.0, -1.0), atol=1e-6)
    assert bpy.ops.volray.remove_cutter() == {"FINISHED"}
    assert len(obj.volray.cutters) == 0 and cutter.name in bpy.data.objects  # the object stays
    assert not bpy.ops.volray.remove_cutter.poll()  # nothing left to remove


def test_the_operator_reports_a_volume_it_cannot_size(volray, raw_volume, tmp_path):
    obj = _volume(volray, raw_volume)
    obj.volray.source = str(tmp_path / "gone.raw")
    before = set(bpy.data.objects)
    with pytest.raises(RuntimeError, match="gone.raw"):
        bpy.ops.volray.add_cutter(kind="box")
    assert set(bpy.data.objects) == before and len(obj.volray.cutters) == 0


def test_objects_map_into_box_space(volray, raw_volume):
    """A free Empty cube, turned and scaled, and a turned mesh plane, against the box-space
    numbers worked out by hand: world -> object (rotation 90 degrees about Z, scale 2, at
    (0.5, -0.25, 0.125)) -> box (box size 1.5, centred): box = R^-1 (world - location) / 3 + extent / 2."""
    obj = _volume(volray, raw_volume)
    api = volray.addon.api
    box = _empty("Box", "CUBE", location=(0.5 + 0.3, -0.25 + 0.6, 0.125 - 0.15), size=0.5)
    box.rotation_euler, box.scale = (0.0, 0.0, math.pi / 2), (1.0, 2.0, 0.6)
    plane = bpy.data.objects.new("Plane", bpy.data.meshes.new("Plane"))
    bpy.context.scene.collection.objects.link(plane)
    plane.location, plane.rotation_euler = (0.5, -0.25 + 0.3, 0.125), (math.pi / 2, 0.0, 0.0)
    assert api.add_cutter(obj, obj=box, invert=True, cap="grey") == box
    assert api.add_cutter(obj, obj=plane, cap="tf") == plane
    bpy.context.view_layer.update()
    cuts = _cuts(volray, obj)
    extent = np.array([1.0, 2 / 3, 0.5])
    (cutaway,) = cuts.cutaways
    # R^-1 (0.3, 0.6, -0.15) = (0.6, -0.3, -0.15); / 3
    np.testing.assert_allclose(cutaway.center, extent / 2 + np.array([0.2, -0.1, -0.05]), atol=1e-6)
    # the Empty's axes (its rotation equals the volume's): its scale times its size, / 3
    np.testing.assert_allclose(np.array(cutaway.axes).T, np.diag([0.5, 1.0, 0.3]) / 3, atol=1e-6)
    assert (cuts.crops, cutaway.cap) == ((), "grey")
    (clip,) = cuts.planes
    np.testing.assert_allclose(clip.point, extent / 2 + np.array([0.1, 0.0, 0.0]), atol=1e-6)
    # the mesh's local Z, turned about X by 90 degrees: world (0, -1, 0); R^-1 of it (-1, 0, 0)
    np.testing.assert_allclose(clip.normal, (-1.0, 0.0, 0.0), atol=1e-6)
    assert clip.cap == "tf"


def test_each_plane_display_cuts_across_its_shape(volray, raw_volume):
    """Arrow, axes and image: the plane across local Z; a circle, drawn in its local XZ plane:
    the plane of the circle, normal local Y. In the volume's frame (turned 90 degrees about Z)
    world Z is box Z, world Y is box X."""
    obj = _volume(volray, raw_volume)
    for display in ("SINGLE_ARROW", "PLAIN_AXES", "IMAGE", "CIRCLE"):
        volray.addon.api.add_cutter(obj, obj=_empty(display, display))
    normals = [plane.normal for plane in _cuts(volray, obj).planes]
    np.testing.assert_allclose(normals, [(0, 0, 1)] * 3 + [(1, 0, 0)], atol=1e-6)


def test_skipped_cutters_cut_nothing(volray, raw_volume):
    obj = _volume(volray, raw_volume)
    api = volray.addon.api
    hidden, off = _empty("Hidden", "CUBE"), _empty("Off", "PLAIN_AXES")
    api.add_cutter(obj, obj=hidden)
    api.add_cutter(obj, obj=off)
    obj.volray.cutters.add()  # a slot with no object yet
    hidden.hide_render = True
    obj.volray.cutters[1].enabled = False
    assert not _cuts(volray, obj)
    hidden.hide_render, obj.volray.cutters[1].enabled = False, True
    cuts = _cuts(volray, obj)
    assert (len(cuts.crops), len(cuts.planes)) == (1, 1)
    bpy.data.objects.remove(hidden)  # deleted: its slot is empty
    assert len(_cuts(volray, obj).crops) == 0


def test_cutters_that_cannot_cut_are_reported_by_name(volray, raw_volume):
    obj = _volume(volray, raw_volume)
    api = volray.addon.api
    flat = _empty("Flat Cutter", "CUBE")
    api.add_cutter(obj, obj=flat)
    flat.scale = (1.0, 0.0, 1.0)
    bpy.context.view_layer.update()
    problem = api.problem(obj)
    assert problem.startswith("volume object blob: cutter 'Flat Cutter'") and "zero scale" in problem
    with pytest.raises(volray.core.SettingsError, match="Flat Cutter"):
        volray.addon.frame.build([(obj, obj.matrix_world)], skip=False)
    flat.scale = (1.0, 1.0, 1.0)
    flat.empty_display_type = "SPHERE"
    bpy.context.view_layer.update()
    assert "'Flat Cutter'" in api.problem(obj) and "Sphere" in api.problem(obj)
    flat.empty_display_type = "CUBE"
    assert api.problem(obj) is None
    # the scene is left as it was by a refused cutter
    lamp = bpy.data.objects["Light"]
    before = len(bpy.data.objects)
    for bad in (dict(obj=lamp), dict(kind="sphere"), dict(kind="box", cap="glass"), dict(obj=flat, kind="plane")):
        with pytest.raises(volray.core.SettingsError):
            api.add_cutter(obj, **bad)
    with pytest.raises(volray.core.SettingsError, match="not a VolRay volume"):
        api.add_cutter(lamp, "box")
    assert len(bpy.data.objects) == before and len(obj.volray.cutters) == 1


def test_too_many_planes_name_the_volume(volray, raw_volume):
    obj = _volume(volray, raw_volume)
    limit = volray.core.cuts.MAX_CLIP_PLANES
    for _ in range(limit):
        volray.addon.api.add_cutter(obj, "plane")
    assert api_problem(volray, obj) is None
    volray.addon.api.add_cutter(obj, "plane")
    problem = api_problem(volray, obj)
    assert problem.startswith("volume object blob:") and f"at most {limit} plane" in problem


def api_problem(volray, obj):
    bpy.context.view_layer.update()
    return volray.addon.api.problem(obj)


def test_the_panel_shows_the_list_and_the_active_cutter(volray, raw_volume):
    obj = _volume(volray, raw_volume)
    volray.addon.api.add_cutter(obj, "box")
    calls = []
    layout = RecordingLayout(calls)
    panel = volray.addon.panels.CuttersPanel
    context = SimpleNamespace(object=obj)
    assert panel.poll(context)
    panel.draw(SimpleNamespace(layout=layout, split_layout=lambda: layout), context)
    (listed,) = [args for name, args, _ in calls if name == "template_list"]
    assert listed[0] == "VOLRAY_UL_cutters" and hasattr(bpy.types, listed[0])
    assert (listed[2], listed[3], listed[5]) == (obj.volray, "cutters", "active_cutter")
    shown = {args[1] for name, args, _ in calls if name == "prop"}
    assert {"object", "invert", "cap"} <= shown
    operators = {args[0] for name, args, _ in calls if name in ("operator", "operator_menu_enum")}
    assert operators == {"volray.add_cutter", "volray.remove_cutter"}


def test_a_moved_cutter_redraws_the_views(volray, raw_volume, monkeypatch):
    obj = _volume(volray, raw_volume)
    cutter = volray.addon.api.add_cutter(obj, "plane")
    bpy.context.view_layer.update()
    redraws = []
    monkeypatch.setattr(volray.addon.handlers, "tag_view3d_redraw", lambda: redraws.append(1))
    bpy.data.objects["Cube"].location.x += 1.0
    bpy.context.view_layer.update()
    assert redraws == []  # not a cutter
    cutter.location.z += 0.1
    bpy.context.view_layer.update()
    assert redraws == [1]


def _core_cut(volray, obj, view, projection, cuts, size=SIZE):
    """The core's render of ``obj`` with ``cuts`` (box space), as the CLI's render makes it:
    make_request, then the ray caster's render_request (on the add-on's GL thread)."""
    api = volray.addon.api
    request = volray.core.request.make_request(api.volume_of(obj), api.transfer_function(obj),
                                               core_camera(volray, obj, view, projection), api.render_settings(obj),
                                               window=api.window(obj), cuts=cuts)
    return volray.addon.worker.call(lambda w: w.raycaster().render_request(request, size))


def _cli_cuts(volray, volume, *options):
    """The cuts the CLI makes of its cut options (``render --cutaway ...``) for ``volume``."""
    cli = importlib.import_module(f"{volray.__name__}.core.cli")
    args = cli.build_parser().parse_args(["render", *(str(option) for option in options)])
    return cli.cuts_from_arguments(args, volray.addon.api.volume_of(volume).extent)


def _animated_cutaway(volray, tmp_path):
    """The tori (box [0, 1]^3 centred on the origin) in the composite test scene, no cube and no
    light (the core's render is lit by its headlight), an Empty cube of size 0.25 at (x, 0.1,
    0.2) for x = -0.25, 0, 0.25 on frames 1, 2, 3 cutting its inside away; and those cuts as
    the CLI's: ``--cutaway`` from (x + 0.25, 0.35, 0.45) to (x + 0.75, 0.85, 0.95)."""
    scene, mesh, volume = _scene(volray, tmp_path, "behind")
    mesh.hide_render = True
    bpy.data.objects.remove(bpy.data.objects["Light"])
    cutter = _empty("Cutaway", "CUBE", size=0.25)
    volray.addon.api.add_cutter(volume, obj=cutter, invert=True)
    xs = (-0.25, 0.0, 0.25)
    for n, x in enumerate(xs, start=1):
        cutter.location = (x, 0.1, 0.2)
        cutter.keyframe_insert("location", frame=n)
    scene.frame_start, scene.frame_end = 1, len(xs)
    cuts = [_cli_cuts(volray, volume, "--cutaway", x + 0.25, 0.35, 0.45, x + 0.75, 0.85, 0.95) for x in xs]
    return scene, volume, cuts


def _animation(scene, tmp_path, name):
    scene.render.filepath = str(tmp_path / f"{name}_")
    scene.frame_set(scene.frame_start)
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    return [read_image(tmp_path / f"{name}_{n:04d}.exr") for n in range(scene.frame_start, scene.frame_end + 1)]


def test_an_animated_cutter_renders_as_the_core_renders_its_cuts(volray, tmp_path):
    scene, volume, cuts = _animated_cutaway(volray, tmp_path)
    view, projection = _blender_camera(scene)
    expected = [_core_cut(volray, volume, view, projection, frame_cuts) for frame_cuts in cuts]
    uncut = _core_cut(volray, volume, view, projection, volray.core.cuts.Cuts())
    for image in expected:  # each frame's cut shows, and it moves
        assert np.abs(image - uncut).max() > 0.2
    assert min(np.abs(a - b).max() for a, b in zip(expected[:-1], expected[1:], strict=True)) > 0.1

    scene.render.engine, scene.render.film_transparent = "VOLRAY", True
    for n, (frame_image, core) in enumerate(zip(_animation(scene, tmp_path, "volray"), expected, strict=True)):
        np.testing.assert_allclose(frame_image, core, atol=1e-5, err_msg=f"VOLRAY frame {n + 1}")

    scene.render.engine, scene.render.film_transparent = "CYCLES", False
    volume.hide_render = True
    scene.frame_set(1)
    engine_only = _render(tmp_path, "engine_only.exr")
    volume.hide_render = False
    for n, (frame_image, core) in enumerate(zip(_animation(scene, tmp_path, "cycles"), expected, strict=True)):
        np.testing.assert_allclose(frame_image, _over(core, engine_only), atol=TOLERANCE, err_msg=f"Cycles frame {n + 1}")


def _rotation(x, y, z):
    """Blender's XYZ Euler rotation: Rz Ry Rx."""
    cx, sx, cy, sy, cz, sz = math.cos(x), math.sin(x), math.cos(y), math.sin(y), math.cos(z), math.sin(z)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


@pytest.mark.parametrize("invert", [False, True])
def test_a_tilted_plane_renders_as_the_core_renders_it(volray, tmp_path, invert):
    scene, mesh, volume = _scene(volray, tmp_path, "behind", engine="VOLRAY")
    mesh.hide_render, scene.render.film_transparent = True, True
    bpy.data.objects.remove(bpy.data.objects["Light"])
    plane = _empty("Clip", "SINGLE_ARROW", location=(0.05, -0.1, 0.0))
    plane.rotation_euler = (0.4, -0.7, 0.2)
    volray.addon.api.add_cutter(volume, obj=plane, invert=invert)
    image = _render(tmp_path, "plane.exr")
    normal = _rotation(0.4, -0.7, 0.2) @ np.array([0.0, 0.0, 1.0]) * (-1 if invert else 1)
    cuts = _cli_cuts(volray, volume, "--clip-plane", 0.55, 0.4, 0.5, *normal)
    view, projection = _blender_camera(scene)
    core = _core_cut(volray, volume, view, projection, cuts)
    assert np.abs(core - _core_cut(volray, volume, view, projection, volray.core.cuts.Cuts())).max() > 0.2
    # Blender keeps the Empty's rotation in single precision: a ray grazing the plane may move
    difference = np.abs(image - core)
    assert difference.max() < 1e-4 and (difference > 1e-5).sum() <= 3


def test_a_degenerate_cutter_fails_the_render_by_name(volray, tmp_path):
    scene, _, volume = _scene(volray, tmp_path, "behind", engine="VOLRAY")
    cutter = volray.addon.api.add_cutter(volume, "box")
    cutter.scale = (0.5, 0.5, 0.0)
    with pytest.raises(RuntimeError, match="cutter 'tori Crop'.*zero scale"):
        _render(tmp_path, "flat.exr")
    scene.render.engine = "CYCLES"  # the composite fails the same way
    with pytest.raises(RuntimeError, match="cutter 'tori Crop'.*zero scale"):
        _render(tmp_path, "flat_cycles.exr")


def test_the_viewport_follows_the_cutter(volray):
    volume = volray.addon.api.add_builtin("tori")
    cutter = volray.addon.api.add_cutter(volume, "plane")
    cutter.location.z = -0.1
    bpy.context.view_layer.update()
    view, projection = view_matrices(volray, aspect=OVERLAY_SIZE[0] / OVERLAY_SIZE[1])
    textures = {}
    first = _overlay(volray, volume, view, projection, textures)
    plane = volray.core.cuts.ClipPlane((0.5, 0.5, 0.4), (0.0, 0.0, 1.0))
    np.testing.assert_allclose(first, _core_cut(volray, volume, view, projection,
                                                volray.core.cuts.Cuts(planes=(plane,)), OVERLAY_SIZE), atol=1e-5)
    cutter.location.z = 0.15  # dragged: the next draw casts again
    bpy.context.view_layer.update()
    moved = _overlay(volray, volume, view, projection, textures)
    plane = volray.core.cuts.ClipPlane((0.5, 0.5, 0.65), (0.0, 0.0, 1.0))
    np.testing.assert_allclose(moved, _core_cut(volray, volume, view, projection,
                                                volray.core.cuts.Cuts(planes=(plane,)), OVERLAY_SIZE), atol=1e-5)
    assert np.abs(moved - first).max() > 0.2


OVERLAY_SIZE = (64, 56)


def _overlay(volray, volume, view, projection, textures):
    """The overlay's draw of ``volume`` into an offscreen, reusing ``textures`` as a view does."""
    w, h = OVERLAY_SIZE
    offscreen = gpu.types.GPUOffScreen(w, h, format="RGBA32F")
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            problems = volray.addon.overlay.draw_volumes([(volume, volume.matrix_world)], view, projection,
                                                         OVERLAY_SIZE, textures=textures)
            assert problems == []
            return read_color(volray, framebuffer, OVERLAY_SIZE)
    finally:
        offscreen.free()


def test_cutters_are_saved_with_the_blend(volray, raw_volume, tmp_path):
    obj = _volume(volray, raw_volume)
    volray.addon.api.add_cutter(obj, "box", invert=True, cap="tf")
    volray.addon.api.add_cutter(obj, "plane")
    bpy.context.view_layer.update()
    before = _cuts(volray, obj)
    path = tmp_path / "cut.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(app_template="")
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects["blob"]
    assert [(item.object.name, item.invert, item.cap) for item in obj.volray.cutters] == [
        ("blob Crop", True, "tf"), ("blob Clip", False, "none")]
    assert _cuts(volray, obj) == before and before.cutaways and before.planes
