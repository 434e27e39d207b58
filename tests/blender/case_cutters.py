"""Cutters: Empties and meshes that cut a volume, mapped into its box space as the core's cuts,
added by the operator, drawn in the panel, followed by the viewport, and rendered by VOLRAY and
in a Cycles composite as the core renders the same cuts."""

import math
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from bpy_harness import RecordingLayout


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
