"""The scene's lights light the volumes (final frames and the viewport), the histogram under
the ramp, and GPU warnings that reach the UI (issue 10, issue 12)."""

import math
from types import SimpleNamespace

import bpy
import gpu
import numpy as np
import pytest
from bpy_harness import RecordingLayout, core_camera, read_color, read_image, view_matrices
from mathutils import Euler, Matrix, Vector

SIZE = (48, 40)


def _box_to_world(volray, obj):
    """world <- object <- box, built without the add-on (the box [0, e] centred on the origin,
    longest side box_size)."""
    volume = volray.addon.api.volume_of(obj)
    longest = obj.volray.box_size
    box_to_local = np.eye(4)
    box_to_local[:3, :3] *= longest
    box_to_local[:3, 3] = -volume.extent * longest / 2
    return np.array(obj.matrix_world) @ box_to_local


def _core_lit(volray, obj, view, projection, lights):
    """The core's render of ``obj`` lit (the object's settings' shading model) by ``lights``."""
    core = volray.core
    volume = volray.addon.api.volume_of(obj)
    tf, settings = volray.addon.api.transfer_function(obj), volray.addon.api.render_settings(obj)
    shading = core.lighting.Shading(model=settings.shading, lights=lights)
    camera, window = core_camera(volray, obj, view, projection), volray.addon.api.window(obj)
    return volray.addon.worker.call(lambda w: w.raycaster().render(volume, tf, camera, SIZE, settings, None, window,
                                                                   shading=shading))


def _final_scene(volray, raw_volume, tmp_path):
    path, _ = raw_volume
    scene = bpy.context.scene
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    bpy.data.objects.remove(bpy.data.objects["Light"])  # each test places its own
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.render.film_transparent = True
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    camera = scene.camera
    camera.data.sensor_fit, camera.data.angle_y = "VERTICAL", math.radians(32.0)
    camera.data.clip_start, camera.data.clip_end = 0.01, 100.0
    look = volray.core.camera.look_at((1.7, -2.2, 1.3), (0.0, 0.0, 0.0), (0, 0, 1))
    camera.matrix_world = Matrix(np.linalg.inv(look).tolist())
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24)))
    obj.matrix_world = Matrix.LocRotScale(Vector((0.1, 0.0, 0.0)), Euler((0.3, -0.2, 0.5)), Vector((1.1, 1.1, 1.1)))
    obj.volray.rays, obj.volray.samples = 1, 256
    return scene, obj


def _render(tmp_path, name):
    bpy.context.scene.render.filepath = str(tmp_path / name)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return read_image(tmp_path / name)


def _camera_matrices(scene):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    projection = scene.camera.calc_matrix_camera(depsgraph, x=SIZE[0], y=SIZE[1])
    return np.linalg.inv(np.array(scene.camera.matrix_world, dtype=np.float64)), projection


def _add_light(kind, name="Lamp", energy=None, color=(1.0, 1.0, 1.0)):
    data = bpy.data.lights.new(name, kind)
    if energy is not None:
        data.energy = energy
    data.color = color
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_a_scene_without_lights_renders_with_the_headlight(volray, raw_volume, tmp_path):
    scene, obj = _final_scene(volray, raw_volume, tmp_path)
    assert not [o for o in scene.objects if o.type == "LIGHT"]
    image = _render(tmp_path, "headlight.exr")
    headlight = _core_lit(volray, obj, *_camera_matrices(scene), (volray.core.lighting.Light(),))
    assert image[..., 3].max() > 0.3
    np.testing.assert_allclose(image, headlight, atol=1e-5)
    obj.volray.shading = "none"  # and the headlight really lit it
    unlit = _render(tmp_path, "unlit.exr")
    assert np.abs(unlit - image).max() > 0.05


def test_a_sun_lights_the_final_frame_and_turning_it_relights_it(volray, raw_volume, tmp_path):
    scene, obj = _final_scene(volray, raw_volume, tmp_path)
    sun = _add_light("SUN", energy=1.5, color=(1.0, 0.8, 0.6))
    sun.rotation_euler = (0.6, 0.2, 0.0)
    first = _render(tmp_path, "sun1.exr")
    # the sun shines down its -Z; in box space the inverse of box -> world maps the direction
    bpy.context.view_layer.update()
    world = np.array(sun.matrix_world)[:3, :3] @ np.array([0.0, 0.0, -1.0])
    direction = np.linalg.inv(_box_to_world(volray, obj))[:3, :3] @ world
    light = volray.core.lighting.Light("directional", tuple(direction), (1.0, 0.8, 0.6), 1.5)
    np.testing.assert_allclose(first, _core_lit(volray, obj, *_camera_matrices(scene), (light,)), atol=1e-5)
    sun.rotation_euler = (-1.2, 0.9, 0.0)  # turned: the volume is lit from elsewhere
    second = _render(tmp_path, "sun2.exr")
    assert np.abs(second - first).max() > 0.05
    np.testing.assert_allclose(first[..., 3], second[..., 3], atol=1e-6)  # light changes colour, not opacity


def test_moving_a_point_light_relights_the_final_frame(volray, raw_volume, tmp_path):
    scene, obj = _final_scene(volray, raw_volume, tmp_path)
    lamp = _add_light("POINT", energy=2000.0)  # twice Blender's default power: strength 2
    lamp.location = (2.0, -2.0, 1.0)
    first = _render(tmp_path, "point1.exr")
    bpy.context.view_layer.update()
    position = (np.linalg.inv(_box_to_world(volray, obj)) @ np.array([2.0, -2.0, 1.0, 1.0]))[:3]
    light = volray.core.lighting.Light("point", tuple(position), (1.0, 1.0, 1.0), 2.0)
    np.testing.assert_allclose(first, _core_lit(volray, obj, *_camera_matrices(scene), (light,)), atol=1e-5)
    lamp.location = (-2.0, 1.5, -1.0)
    second = _render(tmp_path, "point2.exr")
    assert np.abs(second - first).max() > 0.05
    lamp.hide_render = True  # a light the render does not show lights nothing: the headlight again
    hidden = _render(tmp_path, "hidden.exr")
    np.testing.assert_allclose(hidden, _core_lit(volray, obj, *_camera_matrices(scene),
                                                 (volray.core.lighting.Light(),)), atol=1e-5)


def test_the_viewport_is_lit_by_the_lights_it_is_given(volray):
    tori = volray.addon.api.add_builtin("tori")
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    lights = volray.addon.lights
    sun = _add_light("SUN", energy=2.0)
    sun.rotation_euler = (0.9, 0.0, 0.4)
    bpy.context.view_layer.update()
    scene_lights = lights.collect([(sun, sun.matrix_world), (bpy.data.objects["Light"], bpy.data.objects["Light"].matrix_world)])
    assert [light.kind for light in scene_lights] == ["directional", "point"]  # the strongest first
    offscreen = gpu.types.GPUOffScreen(*SIZE, format="RGBA32F")
    try:
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            images = []
            for given in ((), scene_lights):
                fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
                problems = volray.addon.overlay.draw_volumes([(tori, tori.matrix_world)], view, projection, SIZE,
                                                             None, scene_lights=given)
                assert problems == []
                images.append(read_color(volray, fb, SIZE))
    finally:
        offscreen.free()
    headlit, lit = images
    np.testing.assert_allclose(headlit, _core_lit(volray, tori, view, projection, (volray.core.lighting.Light(),)),
                               atol=1e-5)
    box = np.linalg.inv(_box_to_world(volray, tori))
    expected = (volray.core.lighting.Light("directional", tuple(box[:3, :3] @ scene_lights[0].vector), strength=2.0),
                volray.core.lighting.Light("point", tuple((box @ np.array([*scene_lights[1].vector, 1.0]))[:3])))
    np.testing.assert_allclose(lit, _core_lit(volray, tori, view, projection, expected), atol=1e-5)
    assert np.abs(lit - headlit).max() > 0.05


def test_the_histogram_is_drawn_under_the_ramp_and_cached(volray, raw_volume, monkeypatch):
    path, volume = raw_volume
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24)))
    calls = []
    context = SimpleNamespace(object=obj, active_object=obj)
    layout = RecordingLayout(calls)
    volray.addon.panels.TransferPanel.draw(SimpleNamespace(layout=layout, split_layout=lambda: layout), context)
    names = [name for name, _, _ in calls]
    ramp = names.index("template_color_ramp")
    labels = [options.get("text") for name, _, options in calls[ramp:] if name == "label"]
    histogram = volray.addon.histogram
    line = histogram.line(volray.addon.api.volume_of(obj), tuple(obj.volray.window))
    assert line in labels and len(line) == histogram.BARS
    # log scale over the window: the counts are the core's
    counts = volray.core.histogram.window_counts(volume, tuple(obj.volray.window), histogram.BARS)
    assert line == histogram.bars(counts.tolist()) and len(set(line)) > 3
    assert all(glyph != histogram.GLYPHS[0] for glyph, c in zip(line, counts, strict=True) if c > 0)
    # cached per volume and window: drawing again counts nothing
    counted = []
    monkeypatch.setattr(histogram, "window_counts", lambda *a: counted.append(a) or counts)
    assert histogram.line(volray.addon.api.volume_of(obj), tuple(obj.volray.window)) == line
    assert counted == []
    obj.volray.window = (0.0, 100.0)
    calls.clear()
    volray.addon.panels.TransferPanel.draw(SimpleNamespace(layout=layout, split_layout=lambda: layout), context)
    assert len(counted) == 1  # a new window, a new line
    # the sidebar's tab draws it too
    calls.clear()
    volray.addon.sidebar.SidebarTransferPanel.draw(SimpleNamespace(layout=layout, split_layout=lambda: layout),
                                                   context)
    assert any(name == "label" and options.get("text") == histogram.line(volray.addon.api.volume_of(obj),
                                                                         (0.0, 100.0)) for name, _, options in calls)


@pytest.fixture
def small_gpu(volray, monkeypatch, tmp_path):
    """A fresh GL worker with a 600 KiB GPU budget (VOLRAY_GPU_MEMORY_BUDGET) and a 64^3 volume
    whose tricubic texture (float32: 1 MiB) only fits at level of detail 1 (128 KiB, beside
    ~80 KiB of tables and target)."""
    volray.addon.worker.shutdown()  # nothing another test uploaded counts against the budget
    monkeypatch.setenv("VOLRAY_GPU_MEMORY_BUDGET", "600K")
    z, y, x = np.mgrid[0:64, 0:64, 0:64] / 63.0
    field = np.exp(-((x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.55) ** 2) / 0.08)
    path = tmp_path / "big.raw"
    (field * 255).astype(np.uint8).tofile(path)
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(64, 64, 64)))
    obj.volray.table_size_auto, obj.volray.table_size = False, 64
    obj.volray.rays, obj.volray.samples = 1, 128
    # tricubic: a frame the brick pool does not take, so the whole volume is downsampled (its
    # float32 texture of 1 MiB fits at level 1 too); trilinear frames would render bricked
    obj.volray.filter = "cubic"
    yield obj
    volray.addon.worker.shutdown()


def test_a_reduced_level_of_detail_is_shown_in_the_viewport(volray, small_gpu):
    view, projection = view_matrices(volray)
    overlay = volray.addon.overlay
    size = (32, 32)
    offscreen = gpu.types.GPUOffScreen(*size, format="RGBA32F")
    try:
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            problems = overlay.draw_volumes([(small_gpu, small_gpu.matrix_world)], view, projection, size)
            image = read_color(volray, fb, size)
            assert image[..., 3].max() > 0.1  # still drawn, coarser
            assert len(problems) == 1 and problems[0].startswith("warning: big: ") and "level of detail 1" in problems[0]
            # the texture stays uploaded at level 1: a new view still says so
            again = overlay.draw_volumes([(small_gpu, small_gpu.matrix_world)], view, projection, (30, 30))
            assert again == problems
            lines = overlay.problem_lines(problems + ["lost: no such file"])
            assert [color for _, color in lines] == [overlay.ERROR_COLOR, overlay.WARNING_COLOR]
            assert lines[1][0] == "VolRay " + problems[0]
            # and the view shows the lines (blf into the framebuffer)
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():  # pixel space, as POST_PIXEL
                gpu.matrix.load_identity()
                pixels = Matrix.Identity(4)
                pixels[0][0], pixels[1][1], pixels[0][3], pixels[1][3] = 2 / size[0], 2 / size[1], -1.0, -1.0
                gpu.matrix.load_projection_matrix(pixels)
                overlay.draw_problem_text(lines)
            text = read_color(volray, fb, size)
            assert text[..., :3].max() > 0.3
    finally:
        offscreen.free()


def test_a_reduced_level_of_detail_is_reported_by_the_final_frame(volray, small_gpu, tmp_path, monkeypatch):
    scene = bpy.context.scene
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 32, 32, 100
    engine = volray.addon.engine
    reports = []
    original = engine.render_frame

    def recording(render_engine, depsgraph):
        proxy = SimpleNamespace(**{name: getattr(render_engine, name) for name in (
            "resolution_x", "resolution_y", "camera_override", "begin_result", "end_result", "update_result",
            "update_stats", "update_progress", "test_break")},
            report=lambda kinds, message: reports.append((kinds, message)) or render_engine.report(kinds, message))
        return original(proxy, depsgraph)

    monkeypatch.setattr(engine, "render_frame", recording)
    assert bpy.ops.render.render() == {"FINISHED"}
    warnings = [message for kinds, message in reports if kinds == {"WARNING"}]
    assert len(warnings) == 1 and "level of detail 1" in warnings[0] and warnings[0].startswith("VolRay: big.raw: ")
