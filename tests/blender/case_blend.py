"""A .blend keeps the volume as a path: saved and reopened it shows again; a missing file keeps
the object and says what is missing."""

import shutil

import bpy
import numpy as np
import pytest
from bpy_harness import render_view, view_matrices


def _render(volray, obj):
    return render_view(volray, obj, (40, 40))


def _volume_scene(volray, raw_volume):
    path, _ = raw_volume
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24)))
    obj.location = (0.3, 0.0, 0.1)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.volray.apply_preset(preset="ct_bone")  # its ramp and window, then a window of the scene's own
    obj.volray.classification, obj.volray.rays, obj.volray.window = "preint-approx", 3, (10.0, 240.0)
    bpy.context.view_layer.update()
    return obj


def _reopen(path):
    bpy.ops.wm.read_homefile(app_template="")
    assert "blob" not in bpy.data.objects
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.data.objects["blob"]


def test_round_trip(volray, raw_volume, tmp_path):
    obj = _volume_scene(volray, raw_volume)
    before, tf = _render(volray, obj), volray.addon.api.transfer_function(obj)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    assert obj.volray.source == "//data/blob.raw"  # made relative on the first save
    obj = _reopen(blend)
    assert obj.volray.is_volume and obj.volray.classification == "preint-approx" and obj.volray.rays == 3
    assert tuple(obj.volray.window) == (10.0, 240.0)
    assert volray.addon.api.transfer_function(obj) == tf
    assert volray.addon.api.problem(obj) is None
    np.testing.assert_allclose(_render(volray, obj), before, atol=1e-6)


def test_saving_elsewhere_rebases_the_relative_path(volray, raw_volume, tmp_path):
    _volume_scene(volray, raw_volume)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    (tmp_path / "sub" / "deeper").mkdir(parents=True)
    moved = tmp_path / "sub" / "deeper" / "moved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(moved))
    obj = _reopen(moved)
    assert obj.volray.source == "//../../data/blob.raw"
    assert volray.addon.api.problem(obj) is None


def test_save_copy_leaves_this_session_as_it_was(volray, raw_volume, tmp_path):
    obj = _volume_scene(volray, raw_volume)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    (tmp_path / "copies").mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "copies" / "copy.blend"), copy=True)
    assert obj.volray.source == "//data/blob.raw" and volray.addon.api.problem(obj) is None
    copy = _reopen(tmp_path / "copies" / "copy.blend")
    assert copy.volray.source == "//../data/blob.raw" and volray.addon.api.problem(copy) is None


def test_a_missing_file_keeps_the_object_and_says_what_is_missing(volray, raw_volume, tmp_path, capsys):
    path, _ = raw_volume
    _volume_scene(volray, raw_volume)
    dimensions = tuple(bpy.data.objects["blob"].dimensions)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    hidden = tmp_path / "elsewhere.raw"
    shutil.move(path, hidden)
    capsys.readouterr()
    obj = _reopen(blend)
    assert "VolRay: volume object 'blob' cannot be shown" in capsys.readouterr().out
    assert tuple(obj.dimensions) == pytest.approx(dimensions)  # the box stays as it was
    problem = volray.addon.api.problem(obj)
    assert str(path) in problem and "no such file" in problem
    # the viewport does not fail over it; a final render does, naming it (issue 9)
    view, projection = view_matrices(volray)
    assert volray.addon.overlay.draw_volumes([(obj, obj.matrix_world)], view, projection, (16, 16)) == [problem]
    scene = bpy.context.scene
    scene.render.engine, scene.render.resolution_percentage = "VOLRAY", 10
    with pytest.raises(RuntimeError, match="blob"):
        bpy.ops.render.render()
    # the file comes back: Reload picks it up
    shutil.move(hidden, path)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.volray.reload() == {"FINISHED"}
    assert volray.addon.api.problem(obj) is None
