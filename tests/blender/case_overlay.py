"""The viewport overlay's draw code, drawing into a GPUOffScreen with a viewport's matrices."""

import time
from types import SimpleNamespace

import bpy
import gpu
import numpy as np
import pytest
from bpy_harness import core_camera, read_color, read_depth, view_matrices
from gpu_extras.batch import batch_for_shader

SIZE = (64, 56)
CUBE = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
CUBE_TRIS = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),
             (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]


def _draw_cube(view, projection, centre, half):
    """An opaque grey cube, drawn like Blender draws a mesh: colour and depth."""
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    coords = [tuple(c + half * v for c, v in zip(centre, corner, strict=True)) for corner in CUBE]
    batch = batch_for_shader(shader, "TRIS", {"pos": coords}, indices=CUBE_TRIS)
    gpu.state.depth_test_set("LESS_EQUAL")
    gpu.state.depth_mask_set(True)
    with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
        gpu.matrix.load_matrix(view)
        gpu.matrix.load_projection_matrix(projection)
        shader.uniform_float("color", (0.5, 0.5, 0.55, 1.0))
        batch.draw(shader)
    gpu.state.depth_test_set("NONE")


def _offscreen(volray, items, view, projection, size=SIZE, cube=None, **options):
    """(final image, image before the volumes, depth, problems), rows from the top."""
    w, h = size
    offscreen = gpu.types.GPUOffScreen(w, h, format="RGBA32F")
    try:
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            if cube is not None:
                _draw_cube(view, projection, *cube)
            before = read_color(volray, fb, size)
            depth = read_depth(volray, fb, size)
            problems = volray.addon.overlay.draw_volumes(items, view, projection, size, depth, **options)
            return read_color(volray, fb, size), before, depth, problems
    finally:
        offscreen.free()


def _core(volray, core_render, obj, view, projection, size=SIZE, depth=None):
    api = volray.addon.api
    return core_render(api.volume_of(obj), api.transfer_function(obj), core_camera(volray, obj, view, projection),
                       size, api.render_settings(obj), depth)


def _over(front, back):
    return front + (1 - front[..., 3:4]) * back


@pytest.fixture
def tori(volray):
    return volray.addon.api.add_builtin("tori")


def test_the_overlay_draws_the_core_image(volray, core_render, tori):
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    image, before, _, problems = _offscreen(volray, [(tori, tori.matrix_world)], view, projection)
    assert problems == [] and not before.any()
    expected = _core(volray, core_render, tori, view, projection)
    assert expected[..., 3].max() > 0.5
    np.testing.assert_allclose(image, expected, atol=1e-5)


def test_opaque_geometry_occludes(volray, core_render, tori):
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    tori.location = (0.1, 0.0, 0.0)
    bpy.context.view_layer.update()  # matrix_world follows location on evaluation
    image, before, depth, _ = _offscreen(volray, [(tori, tori.matrix_world)], view, projection,
                                         cube=((0.35, -0.55, 0.2), 0.22))
    assert (depth < 1).mean() > 0.05  # the cube is there
    occluded = _core(volray, core_render, tori, view, projection, depth=depth)
    np.testing.assert_allclose(image, _over(occluded, before), atol=1e-5)
    free = _core(volray, core_render, tori, view, projection)
    assert np.abs(occluded - free).max() > 0.2  # rays stopped at the cube


def test_several_volumes_far_ones_first(volray, core_render, tori):
    sphere = volray.addon.api.add_builtin("sphere")
    # apart along the view (their boxes do not overlap: overlapping ones are one integral,
    # case_overlap), one over the other on screen
    tori.location, sphere.location = (-0.35, 0.6, 0.0), (0.3, -0.6, 0.1)
    bpy.context.view_layer.update()
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    image, _, _, _ = _offscreen(volray, [(sphere, sphere.matrix_world), (tori, tori.matrix_world)], view, projection)
    near, far = (_core(volray, core_render, o, view, projection) for o in (sphere, tori))
    both = (near[..., 3] > 0.05) & (far[..., 3] > 0.05)
    assert both.any()  # the near one covers part of the far one
    # the other order is far off where both show; a ray grazing a box edge may differ by 1e-3
    assert np.abs(_over(far, near) - _over(near, far))[both].max() > 0.05
    np.testing.assert_allclose(image, _over(near, far), atol=1e-3)


def test_coarse_frames_and_reuse(volray, tori):
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    items, textures = [(tori, tori.matrix_world)], {}
    full, _, _, _ = _offscreen(volray, items, view, projection, textures=textures)
    frames = volray.addon.worker.stats()["frames"]
    again, _, _, _ = _offscreen(volray, items, view, projection, textures=textures)
    assert volray.addon.worker.stats()["frames"] == frames  # nothing changed: the last image is drawn
    np.testing.assert_array_equal(again, full)
    coarse, _, _, _ = _offscreen(volray, items, view, projection, textures=textures, coarse=True)
    assert volray.addon.worker.stats()["frames"] == frames + 1
    assert 0 < np.abs(coarse - full).mean() < 0.05  # cheaper, and still the same picture
    settings = volray.addon.overlay.interactive(volray.addon.api.render_settings(tori))
    assert (settings.rays, settings.samples) == (2, 128)
    small, _, _, _ = _offscreen(volray, items, view, projection, size=(40, 30), textures=textures)  # a resize
    assert small.shape == (30, 40, 4) and small[..., 3].max() > 0.5


def test_hidden_objects_are_not_drawn(volray, tori):
    sphere = volray.addon.api.add_builtin("sphere")
    context = SimpleNamespace(view_layer=bpy.context.view_layer, space_data=None)
    visible = volray.addon.overlay._visible_volumes
    assert {o.name for o, _ in visible(context)} == {"tori", "sphere"}
    sphere.hide_set(True)
    assert {o.name for o, _ in visible(context)} == {"tori"}
    tori.hide_viewport = True
    assert visible(context) == []


def test_a_missing_file_is_a_problem_not_a_crash(volray, tori, tmp_path):
    tori.volray.source = str(tmp_path / "lost.raw")
    view, projection = view_matrices(volray)
    image, _, _, problems = _offscreen(volray, [(tori, tori.matrix_world)], view, projection)
    assert not image.any() and len(problems) == 1 and "lost.raw" in problems[0]


def test_the_draw_callback_refines_once_the_view_rests(volray, tori, monkeypatch):
    overlay = volray.addon.overlay
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    region = SimpleNamespace(width=SIZE[0], height=SIZE[1], as_pointer=lambda: 12345)
    context = SimpleNamespace(region=region, region_data=SimpleNamespace(view_matrix=view, window_matrix=projection),
                              view_layer=bpy.context.view_layer, space_data=None, window_manager=None,
                              scene=bpy.context.scene)
    volray.addon.display.view_transform(bpy.context.scene)  # made outside drawing, as its timer does
    # bpy.context cannot be replaced; the module's view of bpy can
    monkeypatch.setattr(overlay, "bpy", SimpleNamespace(context=context, app=bpy.app, types=bpy.types))
    offscreen = gpu.types.GPUOffScreen(*SIZE, format="RGBA32F")
    try:
        with offscreen.bind():
            overlay._draw()
            state = overlay._regions[12345]
            assert state.coarse and bpy.app.timers.is_registered(overlay._refine)
            time.sleep(overlay.REST_SECONDS + 0.05)
            assert overlay._refine() is None  # at rest: redraws (no windows here) and stops
            overlay._draw()
            assert not state.coarse
    finally:
        offscreen.free()
        if bpy.app.timers.is_registered(overlay._refine):
            bpy.app.timers.unregister(overlay._refine)
        overlay._regions.clear()


def _read_display(path):
    """A PNG's stored values (display space), straight alpha, row 0 at the top."""
    image = bpy.data.images.load(str(path))
    image.colorspace_settings.is_data = True
    pixels = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(pixels)
    out = pixels.reshape(image.size[1], image.size[0], 4)[::-1].copy()
    bpy.data.images.remove(image)
    return out


@pytest.mark.parametrize("view_transform", ["Standard", "AgX"])
def test_the_overlay_looks_like_the_final_frame(volray, tori, tmp_path, view_transform):
    from mathutils import Matrix

    scene = bpy.context.scene
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    bpy.data.objects.remove(bpy.data.objects["Light"])  # both lit by the headlight (case_lights: lights)
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.render.film_transparent = True
    scene.render.image_settings.file_format, scene.render.image_settings.color_mode = "PNG", "RGBA"
    scene.view_settings.view_transform = view_transform
    look = volray.core.camera.look_at((1.6, -2.4, 1.2), (0.0, 0.0, 0.0), (0, 0, 1))
    scene.camera.matrix_world = Matrix(np.linalg.inv(look).tolist())
    scene.render.filepath = str(tmp_path / "f12.png")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    f12 = _read_display(tmp_path / "f12.png")
    f12 = np.concatenate([f12[..., :3] * f12[..., 3:4], f12[..., 3:4]], axis=-1)  # premultiplied, as drawn
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view = Matrix(np.linalg.inv(np.array(scene.camera.matrix_world)).tolist())
    projection = scene.camera.calc_matrix_camera(depsgraph, x=SIZE[0], y=SIZE[1])
    transform = volray.addon.display.view_transform(scene)
    items = [(tori, tori.matrix_world)]
    drawn, _, _, problems = _offscreen(volray, items, view, projection, transform=transform)
    raw, _, _, _ = _offscreen(volray, items, view, projection)
    assert problems == [] and f12[..., 3].max() > 0.5

    def rmse(a, b):
        return float(np.sqrt(np.mean((a - b) ** 2)))

    print(f"{view_transform}: overlay vs F12 RMSE {rmse(drawn, f12):.4f}, untransformed {rmse(raw, f12):.4f}")
    assert rmse(drawn, f12) < 0.02
    assert rmse(raw, f12) > 0.02  # what the overlay drew before: display values as they came


def test_each_volume_is_built_once_per_draw_and_per_frame(volray, tori, monkeypatch, tmp_path):
    """Issue 8: the ramp became a transfer function (and the settings were read) two or three
    times per object per draw; now once, handed down."""
    volray.addon.api.add_builtin("sphere")
    ramp, calls = volray.addon.ramp, []
    original = ramp.to_transfer_function

    def counting(*args, **options):
        calls.append(options.get("name"))
        return original(*args, **options)

    monkeypatch.setattr(ramp, "to_transfer_function", counting)
    overlay = volray.addon.overlay
    view, projection = view_matrices(volray, aspect=SIZE[0] / SIZE[1])
    region = SimpleNamespace(width=SIZE[0], height=SIZE[1], as_pointer=lambda: 4242)
    context = SimpleNamespace(region=region, region_data=SimpleNamespace(view_matrix=view, window_matrix=projection),
                              view_layer=bpy.context.view_layer, space_data=None, window_manager=None,
                              scene=bpy.context.scene)
    volray.addon.display.view_transform(bpy.context.scene)
    monkeypatch.setattr(overlay, "bpy", SimpleNamespace(context=context, app=bpy.app, types=bpy.types))
    offscreen = gpu.types.GPUOffScreen(*SIZE, format="RGBA32F")
    try:
        with offscreen.bind():
            overlay._draw()
            assert sorted(calls) == ["sphere transfer function", "tori transfer function"]
            calls.clear()
            overlay._draw()  # nothing changed: the key is built, nothing cast
            assert len(calls) == 2
    finally:
        offscreen.free()
        for timer in (overlay._refine,):
            if bpy.app.timers.is_registered(timer):
                bpy.app.timers.unregister(timer)
        overlay._regions.clear()
    calls.clear()
    scene = bpy.context.scene
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    scene.render.engine, scene.render.resolution_percentage = "VOLRAY", 10
    assert bpy.ops.render.render() == {"FINISHED"}
    assert len(calls) == 2  # a final frame too: once per volume
