"""Final frames through the VOLRAY render engine, compared with the core's own render."""

import math
import time
import warnings

import bpy
import numpy as np
import pytest
from bpy_harness import core_camera, read_image
from mathutils import Euler, Matrix, Vector

FOV_Y = 32.0


def _scene(volray, raw_volume, tmp_path, transparent=True):
    path, _ = raw_volume
    scene = bpy.context.scene
    bpy.data.objects.remove(bpy.data.objects["Cube"])  # the start-up file's: volumes alone here
    # and no light: the volume is lit by the headlight, as the core's render it is compared with
    # (case_lights.py lights it with the scene's lights)
    bpy.data.objects.remove(bpy.data.objects["Light"])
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
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24)))
    # moved, turned and scaled: the rendered volume must follow
    obj.matrix_world = Matrix.LocRotScale(Vector((0.2, 0.1, -0.1)), Euler((0.3, -0.2, 0.5)), Vector((1.2, 0.9, 1.4)))
    return scene, obj, look


def _expected(volray, core_render, obj, view, projection):
    camera = core_camera(volray, obj, view, projection)
    api = volray.addon.api
    return core_render(api.volume_of(obj), api.transfer_function(obj), camera, (64, 48), api.render_settings(obj),
                       window=api.window(obj))  # a file's window is its first look's, not the volume's own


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



def test_a_world_that_does_not_use_its_nodes_is_its_colour(volray, core_render, raw_volume, tmp_path):
    """Blender 4 renders a world with use_nodes off in its colour, whatever its node tree says;
    Blender 5 deprecates use_nodes and always uses the nodes (the property reads True there)."""
    scene, obj, look = _scene(volray, raw_volume, tmp_path, transparent=False)
    world = scene.world
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.2, 0.3, 0.4, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.5
    world.color = (0.6, 0.1, 0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Blender 5: use_nodes is deprecated
        world.use_nodes = False
        uses_nodes = world.use_nodes  # what Blender itself makes of it
    scene.render.filepath = str(tmp_path / "world.exr")
    bpy.ops.render.render(write_still=True)
    image = read_image(tmp_path / "world.exr")
    volume = _expected(volray, core_render, obj, *_blender_camera(scene))
    background = np.array([0.1, 0.15, 0.2, 1.0] if uses_nodes else [0.6, 0.1, 0.05, 1.0], np.float32)
    np.testing.assert_allclose(image, volume + (1 - volume[..., 3:4]) * background, atol=1e-5)

def _rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _render(tmp_path, name, **options):
    bpy.context.scene.render.filepath = str(tmp_path / name)
    assert bpy.ops.render.render(write_still=True, **options) == {"FINISHED"}
    return read_image(tmp_path / name)


def _orbit(scene, frames=(1, 2, 3)):
    """Keys the camera on a circle round the volume, lens and shift changing too."""
    camera = scene.camera
    for i, f in enumerate(frames):
        angle = 0.5 * i
        eye = (2.8 * math.cos(angle - 1.0), 2.8 * math.sin(angle - 1.0), 1.2 + 0.2 * i)
        look = np.array(volray_core_look_at(eye, (0.1, 0.0, 0.0)))
        camera.matrix_world = Matrix(np.linalg.inv(look).tolist())
        camera.keyframe_insert("location", frame=f)
        camera.keyframe_insert("rotation_euler", frame=f)
        camera.data.lens, camera.data.ortho_scale = 35 + 10 * i, 2.5 - 0.4 * i
        camera.data.shift_x, camera.data.clip_start = 0.05 * i, 0.01 + 0.8 * i  # the near plane cuts in
        for name in ("lens", "ortho_scale", "shift_x", "clip_start"):
            camera.data.keyframe_insert(name, frame=f)
    scene.frame_start, scene.frame_end = frames[0], frames[-1]


def volray_core_look_at(eye, target):
    from bl_ext.user_default.volray.core.camera import look_at

    return look_at(eye, target, (0.0, 0.0, 1.0))


@pytest.mark.parametrize("kind", ["PERSP", "ORTHO"])
def test_every_animation_frame_is_its_own_still(volray, raw_volume, tmp_path, kind):
    # what `blender -b file.blend -a` runs: the camera (pose, lens or scale, shift, clipping) is animated
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    scene.camera.data.sensor_fit, scene.camera.data.type = "AUTO", kind
    _orbit(scene)
    obj.volray.samples = 256
    scene.frame_set(1)  # the pose the render starts from
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    frames = [read_image(tmp_path / f"frame_{n:04d}.exr") for n in (1, 2, 3)]
    for n, animated in zip((1, 2, 3), frames, strict=True):
        scene.frame_set(n)
        still = _render(tmp_path, f"still_{n}.exr")
        assert still[..., 3].max() > 0.3
        assert _rmse(animated, still) < 1e-3, n
    assert min(_rmse(frames[0], frames[1]), _rmse(frames[1], frames[2])) > 0.02  # the camera moved
    # a frame step: frames 1 and 3 only, each still its own
    scene.frame_step, scene.render.filepath = 2, str(tmp_path / "step_")
    scene.frame_set(1)
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    assert not (tmp_path / "step_0002.exr").exists()
    assert _rmse(read_image(tmp_path / "step_0003.exr"), frames[2]) < 1e-3


def test_an_animated_object_moves(volray, raw_volume, tmp_path):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    scene.frame_start, scene.frame_end = 1, 2
    obj.keyframe_insert("location", frame=1)
    obj.location.x += 0.3
    obj.keyframe_insert("location", frame=2)
    scene.frame_set(1)
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    first, second = (read_image(tmp_path / f"frame_{n:04d}.exr") for n in (1, 2))
    assert np.abs(first - second).max() > 0.1


@pytest.mark.parametrize("crop", [False, True])
def test_a_render_region_is_that_region_of_the_full_frame(volray, raw_volume, tmp_path, crop):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    full = _render(tmp_path, "full.exr")
    r = scene.render
    r.use_border, r.use_crop_to_border = True, crop
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.13, 0.71, 0.22, 0.87
    part = _render(tmp_path, "part.exr")
    # Blender truncates the region's edges to whole pixels of the 64 x 48 frame
    x0, x1, y0, y1 = int(0.13 * 64), int(0.71 * 64), int(0.22 * 48), int(0.87 * 48)
    rows, cols = slice(48 - y1, 48 - y0), slice(x0, x1)
    assert full[rows, cols, 3].max() > 0.3  # the region shows volume
    if crop:
        assert part.shape == (y1 - y0, x1 - x0, 4)
        np.testing.assert_array_equal(part, full[rows, cols])
    else:
        assert part.shape == full.shape
        np.testing.assert_array_equal(part[rows, cols], full[rows, cols])
        outside = np.ones(full.shape[:2], bool)
        outside[rows, cols] = False
        assert not part[outside].any()


def test_bands_make_the_same_frame_as_one_cast(volray, core_render, raw_volume, tmp_path, monkeypatch):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    monkeypatch.setattr(volray.addon.engine, "FIRST_BAND_PIXELS", 64 * 5)  # 5 rows, then timed bands
    frames = volray.addon.worker.stats().get("frames", 0)
    banded = _render(tmp_path, "banded.exr")
    assert volray.addon.worker.stats()["frames"] - frames >= 2  # more than one band was cast
    expected = _expected(volray, core_render, obj, *_blender_camera(scene))
    np.testing.assert_allclose(banded, expected, atol=1e-5)


def test_instances_render_too(volray, raw_volume, tmp_path):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    alone = _render(tmp_path, "alone.exr")
    group = bpy.data.collections.new("volumes")
    group.objects.link(obj)
    instance = bpy.data.objects.new("instance", None)
    instance.instance_type, instance.instance_collection = "COLLECTION", group
    instance.location = (-0.6, 0.4, 0.0)
    scene.collection.objects.link(instance)
    both = _render(tmp_path, "both.exr")
    assert both[..., 3].sum() > alone[..., 3].sum() * 1.3  # the object and its instance


def test_a_missing_file_or_bad_settings_fail_the_render(volray, raw_volume, tmp_path):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    obj.volray.source = str(tmp_path / "gone.raw")
    with pytest.raises(RuntimeError, match=r"gone\.raw.*blob|blob.*gone\.raw"):
        bpy.ops.render.render(write_still=True)
    assert not (tmp_path / "frame_.exr").exists()
    scene.frame_start = scene.frame_end = 1
    with pytest.raises(RuntimeError, match="gone.raw"):
        bpy.ops.render.render(animation=True)
    assert not (tmp_path / "frame_0001.exr").exists()
    scene.volray.skip_invalid = True  # a farm that would rather have frames without it
    assert bpy.ops.render.render(write_still=False) == {"FINISHED"}
    scene.volray.skip_invalid = False
    obj.volray.source = str(raw_volume[0])
    obj.volray.window = (0.8, 0.2)
    with pytest.raises(RuntimeError, match="blob.*window"):
        bpy.ops.render.render(write_still=False)


def test_stereo_is_refused(volray, raw_volume, tmp_path):
    scene, _, _ = _scene(volray, raw_volume, tmp_path)
    scene.render.use_multiview = True
    with pytest.raises(RuntimeError, match="multi-view"):
        bpy.ops.render.render(write_still=False)


class _Cancelling:
    """The engine as render_frame sees it, with a user who cancels after ``bands`` bands."""

    def __init__(self, engine, bands):
        self.engine, self.bands, self.progress = engine, bands, []

    def __getattr__(self, name):
        return getattr(self.engine, name)

    def update_progress(self, value):
        self.progress.append((time.monotonic(), value))
        self.engine.update_progress(value)

    def test_break(self):
        return len(self.progress) >= self.bands


def test_progress_and_cancel_within_a_1080p_frame(volray, raw_volume, tmp_path, monkeypatch):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 1920, 1080, 100
    obj.scale = (4, 4, 4)  # the volume fills the frame
    engine, seen = volray.addon.engine, []

    def render(self, depsgraph):
        seen.append(_Cancelling(self, bands=6))
        seen.append(engine.render_frame(seen[0], depsgraph))

    monkeypatch.setattr(engine.VolRayRenderEngine, "render", render)
    frames = volray.addon.worker.stats().get("frames", 0)
    bpy.ops.render.render(write_still=False)
    stopped = time.monotonic()
    user, finished = seen
    times, done = zip(*user.progress, strict=True)
    bands = np.diff(times)  # the first band's time includes the upload and the shader's compile
    print(f"1080p: {np.round(np.diff((0, *done)) * 1080).astype(int)} rows in the bands, "
          f"{np.round(bands, 2)} s each after the first, stopped {stopped - times[-1]:.2f} s after the last")
    assert finished is False and len(done) == 6 and done[-1] < 0.9  # it stopped early, after six bands
    assert stopped - times[-1] < 1.0  # and at once
    assert bands.max() < 1.5  # bands take about BAND_SECONDS (0.25 s; more on a busy machine), not a frame
    assert volray.addon.worker.stats()["frames"] - frames == 6


def test_meshes_are_drawn_shaded_and_hide_the_volume(volray, raw_volume, tmp_path):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 3.0  # shining straight down: the top face only (and it lights the volume too)
    scene.collection.objects.link(sun)
    free = _render(tmp_path, "volume.exr")
    bpy.ops.mesh.primitive_cube_add(size=0.45, location=(0.8, -1.0, 0.55))  # between camera and volume
    cube = bpy.context.object
    material = bpy.data.materials.new("paint")
    if material.node_tree is None:  # Blender 4.x: a new material has no nodes until asked
        material.use_nodes = True
    material.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.2, 0.5, 0.8, 1.0)
    cube.data.materials.append(material)
    both = _render(tmp_path, "both.exr")
    obj.hide_render = True
    cube_only = _render(tmp_path, "cube.exr")
    covered = cube_only[..., 3] == 1.0
    assert covered.sum() > 50 and (free[covered, 3] > 0.05).sum() > 20  # the cube is in front of volume
    np.testing.assert_array_equal(both[covered], cube_only[covered])  # which it hides
    albedo, world = np.array([0.2, 0.5, 0.8]), volray.addon.engine.world_color(scene.world)[:3]  # uniform ambient
    top = albedo * 3.0 / math.pi + albedo * world  # albedo / pi x irradiance, plus albedo x world
    colors = cube_only[covered, :3]
    lit = np.abs(colors - top).max(axis=1) < 1e-4
    dark = np.abs(colors - albedo * world).max(axis=1) < 1e-5  # the sides the sun does not reach
    assert lit.sum() > 10 and dark.sum() > 10 and (lit | dark).all()
    elsewhere = ~covered
    np.testing.assert_allclose(both[elsewhere], free[elsewhere], atol=1e-6)


def test_a_hung_driver_is_an_error_not_a_frozen_blender(volray):
    worker = volray.addon.worker
    worker.call(lambda w: w.raycaster())  # started
    start = time.monotonic()
    with pytest.raises(volray.core.errors.GpuError, match="not answered"):
        worker.call(lambda w: time.sleep(5.0), timeout=0.5)  # a draw that never comes back, as far as we wait
    assert time.monotonic() - start < 1.5
    # the next call does not queue behind the hung one: a fresh thread and context answer it
    assert worker.call(lambda w: w.raycaster().renderer_name)
    assert time.monotonic() - start < 3.5


def test_animated_settings_and_ramps_follow_each_frame(volray, raw_volume, tmp_path):
    scene, obj, _ = _scene(volray, raw_volume, tmp_path)
    scene.frame_start, scene.frame_end = 1, 2
    obj.volray.window = (0.0, 255.0)
    obj.keyframe_insert('volray.window', frame=1)
    obj.volray.window = (60.0, 200.0)
    obj.keyframe_insert('volray.window', frame=2)
    ramp = obj.volray.transfer_ramp
    element = ramp.elements[len(ramp.elements) - 1]
    element.color = (1.0, 0.2, 0.1, 0.9)
    element.keyframe_insert("color", frame=1)
    element.color = (0.1, 0.3, 1.0, 0.9)
    element.keyframe_insert("color", frame=2)
    scene.frame_set(1)
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    frames = [read_image(tmp_path / f"frame_{n:04d}.exr") for n in (1, 2)]
    for n, animated in zip((1, 2), frames, strict=True):
        scene.frame_set(n)
        assert _rmse(animated, _render(tmp_path, f"still_{n}.exr")) < 1e-3, n
    assert _rmse(frames[0], frames[1]) > 0.01
