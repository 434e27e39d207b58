"""Final frames through the VOLRAY render engine, compared with the core's own render."""

import math
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from bpy_harness import core_camera, read_image
from mathutils import Euler, Matrix, Vector

FOV_Y = 32.0


def _scene(volray, raw_volume, tmp_path, transparent=True):
    path, _ = raw_volume
    scene = bpy.context.scene
    scene.render.engine = "VOLRAY"
    # 128 x 96 at 50 %: the engine must render 64 x 48
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 128, 96, 50
    scene.render.film_transparent = transparent
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    scene.render.filepath = str(tmp_path / "frame_")
    camera = scene.camera
    camera.data.sensor_fit, camera.data.angle_y = "VERTICAL", math.radians(FOV_Y)
    camera.data.clip_start, camera.data.clip_end = 0.01, 100.0
    look = volray.core.camera.look_at((1.7, -2.2, 1.3), (0.1, 0.0, 0.0), (0, 0, 1))
    camera.matrix_world = Matrix(np.linalg.inv(look).tolist())
    obj = volray.addon.api.import_volume(path, dims=(48, 32, 24))
    # moved, turned and scaled: the rendered volume must follow
    obj.matrix_world = Matrix.LocRotScale(Vector((0.2, 0.1, -0.1)), Euler((0.3, -0.2, 0.5)), Vector((1.2, 0.9, 1.4)))
    return scene, obj, look


def _expected(volray, core_render, obj, view, projection):
    camera = core_camera(volray, obj, view, projection)
    return core_render(volray.addon.api.volume_of(obj), volray.addon.api.transfer_function(obj), camera, (64, 48),
                       volray.addon.api.render_settings(obj))


def _blender_camera(scene):
    """The scene camera's view and projection as Blender states them (single precision)."""
    camera = scene.camera
    projection = camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=64, y=48)
    return np.linalg.inv(np.array(camera.matrix_world, dtype=np.float64)), projection


def test_a_still_equals_the_core_render(volray, core_render, raw_volume, tmp_path):
    scene, obj, look = _scene(volray, raw_volume, tmp_path)
    scene.render.filepath = str(tmp_path / "still.exr")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    image = read_image(tmp_path / "still.exr")
    assert image.shape == (48, 64, 4)
    expected = _expected(volray, core_render, obj, *_blender_camera(scene))
    assert expected[..., 3].max() > 0.3 and expected[..., 3].min() == 0.0  # a volume, inside the frame
    np.testing.assert_allclose(image, expected, atol=1e-5)
    # and that camera is the one we meant: the core's own look-at and perspective, in double
    # precision, differ only where a ray grazes an edge
    ideal = _expected(volray, core_render, obj, look, volray.core.camera.perspective(FOV_Y, 64 / 48, 0.01, 100.0))
    assert np.abs(image - ideal).mean() < 1e-4 and np.abs(image - ideal).max() < 0.05


def test_without_transparent_film_the_world_is_the_background(volray, core_render, raw_volume, tmp_path):
    scene, obj, look = _scene(volray, raw_volume, tmp_path, transparent=False)
    background = scene.world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (0.2, 0.3, 0.4, 1.0)
    background.inputs["Strength"].default_value = 0.5
    scene.render.filepath = str(tmp_path / "world.exr")
    bpy.ops.render.render(write_still=True)
    image = read_image(tmp_path / "world.exr")
    volume = _expected(volray, core_render, obj, *_blender_camera(scene))
    world = np.array([0.1, 0.15, 0.2, 1.0], np.float32)
    np.testing.assert_allclose(image, volume + (1 - volume[..., 3:4]) * world, atol=1e-5)


def test_an_animation_renders_every_frame(volray, raw_volume, tmp_path):
    # what `blender -b file.blend -a` runs
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    scene.frame_start, scene.frame_end = 1, 2
    obj.keyframe_insert("location", frame=1)
    obj.location.x += 0.3
    obj.keyframe_insert("location", frame=2)
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    first, second = (read_image(tmp_path / f"frame_{n:04d}.exr") for n in (1, 2))
    assert np.abs(first - second).max() > 0.1


def test_instances_render_too(volray, raw_volume, tmp_path):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    group = bpy.data.collections.new("volumes")
    group.objects.link(obj)
    instance = bpy.data.objects.new("instance", None)
    instance.instance_type, instance.instance_collection = "COLLECTION", group
    instance.location = (-0.6, 0.4, 0.0)
    scene.collection.objects.link(instance)
    engine = _Engine()
    volray.addon.engine.render_scene(engine, bpy.context.evaluated_depsgraph_get(), 32, 24)
    assert len(engine.progress) == 2  # the object and its instance


class _Engine(SimpleNamespace):
    """Records what render_scene tells Blender; breaks after ``stop_after`` volumes."""

    def __init__(self, stop_after=None):
        super().__init__(progress=[], stats=[], reports=[], stop_after=stop_after)

    def test_break(self):
        return self.stop_after is not None and len(self.progress) >= self.stop_after

    def update_progress(self, value):
        self.progress.append(value)

    def update_stats(self, *text):
        self.stats.append(text)

    def report(self, kind, message):
        self.reports.append((kind, message))


def test_progress_cancel_and_missing_volumes(volray, raw_volume, tmp_path):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    for name in ("sphere", "tori"):
        volray.addon.api.add_builtin(name)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    engine = _Engine()
    volray.addon.engine.render_scene(engine, depsgraph, 32, 24)
    assert engine.progress == pytest.approx([1 / 3, 2 / 3, 1.0]) and len(engine.stats) == 3
    cancelled = _Engine(stop_after=1)
    volray.addon.engine.render_scene(cancelled, depsgraph, 32, 24)
    assert cancelled.progress == pytest.approx([1 / 3])
    obj.volray.source = str(tmp_path / "gone.raw")
    missing = _Engine()
    image = volray.addon.engine.render_scene(missing, bpy.context.evaluated_depsgraph_get(), 32, 24)
    assert image.shape == (24, 32, 4)
    assert any("gone.raw" in message for _, message in missing.reports)
    assert bpy.ops.render.render(write_still=False) == {"FINISHED"}  # and the real engine does not fail
