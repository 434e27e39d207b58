"""Bricked volumes in Blender: the preferences' GPU budget, host budget and pyramid cache reach
the core; a volume beyond the GPU budget (or with its Bricked option) renders through the brick
pool; final frames wait for every brick (as the single texture where the pool suffices, coarser
with a report where it does not, level 0 with Full Resolution); the viewport draws at once with
the resident bricks and refines, draw by draw, to the final frame's plan."""

import math
from types import SimpleNamespace

import bpy
import gpu
import numpy as np
import pytest
from bpy_harness import read_color, read_image, view_matrices
from mathutils import Matrix

DIMS = (96, 96, 96)  # 27 level-0 bricks of 32^3, 8 at level 1, 1 at level 2
SIZE = (64, 48)
FOV_Y = 32.0


def _field() -> np.ndarray:
    """A smooth blob with ripples (z, y, x), uint16, so a coarser level differs visibly."""
    z, y, x = (np.arange(n) / (n - 1) for n in DIMS[::-1])
    z, y, x = z[:, None, None], y[None, :, None], x[None, None, :]
    values = np.exp(-((x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.55) ** 2) / 0.08) * (1 + 0.3 * np.sin(20 * x))
    return (values / values.max() * 65535).astype(np.uint16)


def _preferences(volray):
    return bpy.context.preferences.addons[volray.addon.preferences.ADDON_PACKAGE].preferences


@pytest.fixture
def bricks(volray, tmp_path):
    """A 96^3 uint16 raw file as a volume object in a VOLRAY scene (unlit, no jitter, one ray,
    a small table), the pyramid cache in tmp_path; a fresh GL worker before and after, and the
    preferences back to their defaults."""
    volray.addon.worker.shutdown()
    preferences = _preferences(volray)
    preferences.pyramid_folder = str(tmp_path / "pyramids")
    path = tmp_path / "blob.raw"
    _field().tofile(path)
    api = volray.addon.api
    obj = api.import_volume(path, api.Hints(dims=DIMS, dtype="uint16"))
    api.configure(obj, shading="none", jitter=False, rays=1, samples=128, table_size=64)
    scene = bpy.context.scene
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    bpy.data.objects.remove(bpy.data.objects["Light"])
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.render.film_transparent = True
    scene.view_settings.view_transform = "Standard"
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    camera = scene.camera
    camera.data.sensor_fit, camera.data.angle_y = "VERTICAL", math.radians(FOV_Y)
    camera.data.clip_start, camera.data.clip_end = 0.01, 100.0
    look = volray.core.camera.look_at((1.2, -1.5, 0.9), (0.0, 0.0, 0.0), (0, 0, 1))
    camera.matrix_world = Matrix(np.linalg.inv(look).tolist())
    yield obj
    for name in ("gpu_budget", "host_budget", "pyramid_folder", "pyramid_cache"):
        preferences.property_unset(name)
    volray.addon.worker.shutdown()


def _render(volray, obj, tmp_path, name, monkeypatch=None):
    """(the F12 frame, its warnings as the render reports them, the volume's brick frame)."""
    engine = volray.addon.engine
    reports = []
    if monkeypatch is not None:
        original = engine.render_frame

        def recording(render_engine, depsgraph):
            proxy = SimpleNamespace(**{key: getattr(render_engine, key) for key in (
                "resolution_x", "resolution_y", "camera_override", "begin_result", "end_result", "update_result",
                "update_stats", "update_progress", "test_break")},
                report=lambda kinds, message: reports.append((kinds, message)) or render_engine.report(kinds, message))
            return original(proxy, depsgraph)

        monkeypatch.setattr(engine, "render_frame", recording)
    bpy.context.scene.render.filepath = str(tmp_path / f"{name}.exr")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    if monkeypatch is not None:
        monkeypatch.setattr(engine, "render_frame", original)
    volume = volray.addon.api.volume_of(obj)
    return (read_image(tmp_path / f"{name}.exr"), [m for kinds, m in reports if kinds == {"WARNING"}],
            volray.addon.worker.brick_frame(volume))


def test_a_bricked_final_frame_matches_the_single_texture(volray, bricks, tmp_path):
    single, _, none = _render(volray, bricks, tmp_path, "single")
    assert none is None and single[..., 3].max() > 0.5  # fits the default budget: one texture
    bricks.volray.samples = 256
    own_error = np.abs(single - _render(volray, bricks, tmp_path, "finer")[0]).max()
    bricks.volray.samples = 128
    bricks.volray.bricked = True
    image, _, frame = _render(volray, bricks, tmp_path, "bricked")
    assert frame is not None and frame.complete and not frame.plan.coarsened  # the pool suffices
    assert frame.plan.levels().get(1, 0) > 0  # the level the view asks for, not all of level 0
    assert np.abs(image - single).max() < 2 * own_error
    assert np.sqrt(np.mean((image - single) ** 2)) < own_error
    # the pyramid of the memory-mapped file went to the preferences' cache folder
    assert list((tmp_path / "pyramids").glob("*/level1.raw"))
    # full resolution: level 0 wherever the view sees the volume, the single texture exactly
    bricks.volray.full_resolution = True
    full, _, frame_full = _render(volray, bricks, tmp_path, "full")
    assert frame_full.plan.levels().get(0, 0) > frame.plan.levels().get(0, 0) and frame_full.complete
    level0 = {brick for level, brick in frame_full.plan.bricks if level == 0}
    assert len(level0) == frame_full.plan.levels()[0] and frame_full.plan.levels()[0] >= 8
    np.testing.assert_allclose(full, single, atol=1e-5)
    # Bricked off again: back to the one texture
    bricks.volray.bricked = bricks.volray.full_resolution = False
    again, _, none = _render(volray, bricks, tmp_path, "again")
    assert none is None
    np.testing.assert_array_equal(again, single)


def test_a_pool_too_small_renders_coarser_and_the_report_says_so(volray, bricks, tmp_path, monkeypatch):
    full, _, _ = _render(volray, bricks, tmp_path, "full")
    # 1.7 MiB of voxels do not fit as one texture; the pool holds a few bricks of 77 KiB
    _preferences(volray).gpu_budget = "600K"
    image, warnings, frame = _render(volray, bricks, tmp_path, "tight", monkeypatch)
    assert frame is not None and frame.plan.coarsened and frame.complete
    assert frame.slots < 9 and set(frame.plan.levels()) == {2}  # the coarsest brick alone
    assert len(warnings) == 1 and warnings[0].startswith("VolRay: blob.raw: the view needs at least ")
    assert "GPU brick pool holds" in warnings[0] and "rendering coarser levels" in warnings[0]
    assert "600.00 KiB" in warnings[0]  # the preference's budget
    assert image[..., 3].max() > 0.3  # never blank
    assert not np.array_equal(image, full) and np.sqrt(np.mean((image - full) ** 2)) < 0.05
    # and the viewport's corner says so too
    view, projection = view_matrices(volray, eye=(1.2, -1.5, 0.9), aspect=SIZE[0] / SIZE[1])
    offscreen = gpu.types.GPUOffScreen(*SIZE, format="RGBA32F")
    try:
        with offscreen.bind():
            gpu.state.active_framebuffer_get().clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            problems = volray.addon.overlay.draw_volumes([(bricks, bricks.matrix_world)], view, projection, SIZE)
            drawn = read_color(volray, gpu.state.active_framebuffer_get(), SIZE)
    finally:
        offscreen.free()
    assert len(problems) == 1 and problems[0].startswith("warning: blob: blob.raw: the view needs at least ")
    assert "rendering coarser levels" in problems[0] and drawn[..., 3].max() > 0.3


def test_a_budget_that_is_not_a_byte_count_fails_naming_the_preference(volray, bricks, tmp_path):
    _preferences(volray).host_budget = "plenty"
    bpy.context.scene.render.filepath = str(tmp_path / "bad.exr")
    with pytest.raises(RuntimeError, match=r"VolRay preference 'Host Brick Cache'.*'plenty'"):
        bpy.ops.render.render(write_still=True)
    assert not (tmp_path / "bad.exr").exists()


def test_the_pyramid_cache_keeps_within_its_size(volray, bricks, tmp_path):
    _preferences(volray).pyramid_cache = "1K"
    api = volray.addon.api
    other_path = tmp_path / "other.raw"
    (_field()[::2, ::2, ::2] // 2).tofile(other_path)
    other = api.import_volume(other_path, api.Hints(dims=(48, 48, 48), dtype="uint16"))
    view, projection = view_matrices(volray)
    # one bricked beyond the GPU budget, the other by its option: each build prunes the cache
    _preferences(volray).gpu_budget = "600K"
    assert api.render(bricks, view, projection, (16, 16))[..., 3].max() > 0
    assert volray.addon.worker.brick_frame(api.volume_of(bricks)) is not None
    first = list((tmp_path / "pyramids").glob("*/level1.raw"))
    _preferences(volray).property_unset("gpu_budget")
    other.volray.bricked = True
    assert api.render(other, view, projection, (16, 16))[..., 3].max() > 0
    kept = list((tmp_path / "pyramids").glob("*/level1.raw"))
    assert len(first) == 1 and len(kept) == 1 and kept != first  # the newest; the older went beyond the size


def test_the_viewport_refines_draw_by_draw_to_the_final_frames_plan(volray, bricks, monkeypatch):
    overlay, worker = volray.addon.overlay, volray.addon.worker
    monkeypatch.setattr(overlay, "PROGRESSIVE_SECONDS", 0.0)  # one brick past the coarsest level a draw
    bricks.volray.full_resolution = True  # a plan of many bricks
    view, projection = view_matrices(volray, eye=(1.2, -1.5, 0.9), aspect=SIZE[0] / SIZE[1])
    volume = volray.addon.api.volume_of(bricks)
    offscreen = gpu.types.GPUOffScreen(*SIZE, format="RGBA32F")
    textures, drawn, first = {}, [], None
    try:
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            for _ in range(80):
                fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
                problems = overlay.draw_volumes([(bricks, bricks.matrix_world)], view, projection, SIZE,
                                                textures=textures)
                assert problems == []
                image = read_color(volray, fb, SIZE)
                first = image if first is None else first
                frame = worker.brick_frame(volume)
                drawn.append(frame.exact)
                if not overlay.refining(textures):
                    break
    finally:
        offscreen.free()
    assert first[..., 3].max() > 0.3  # drawn at once, coarse
    assert frame.complete and drawn[0] < drawn[-1] and drawn == sorted(drawn)
    assert len(drawn) > 2  # draw by draw, never the whole volume in one
    last_plan = set(frame.plan.bricks)
    # the final frame's call (every brick, waited for) plans the same bricks and draws the same image
    final = volray.addon.api.render(bricks, view, projection, SIZE)
    assert set(worker.brick_frame(volume).plan.bricks) == last_plan and worker.brick_frame(volume).complete
    np.testing.assert_allclose(image, final, atol=1e-5)
    assert not np.allclose(first, final, atol=1e-3)  # the first draw was coarser


def test_a_cycles_composite_waits_for_the_bricks_and_says_when_coarser(volray, bricks, tmp_path, capfd):
    scene = bpy.context.scene
    _preferences(volray).gpu_budget = "600K"
    volray_frame, _, _ = _render(volray, bricks, tmp_path, "volray")
    scene.render.engine = "CYCLES"
    scene.cycles.samples, scene.cycles.use_denoising = 1, False
    capfd.readouterr()
    image, _, frame = _render(volray, bricks, tmp_path, "cycles")
    printed = capfd.readouterr().out
    assert frame is not None and frame.complete and frame.plan.coarsened
    assert "VolRay: blob.raw: the view needs at least " in printed and "rendering coarser levels" in printed
    assert image[..., 3].max() > 0.3  # the volume is in the frame, coarser, never blank
    np.testing.assert_allclose(image, volray_frame, atol=2e-4)  # the same bricks as VolRay's own frame
