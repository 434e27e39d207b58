"""Time series in Blender: one object plays its steps with the timeline; each final frame is
exactly its step, the viewport never waits for a read, a missing step fails its frame."""

import math
import threading
import time

import bpy
import numpy as np
import pytest
from bpy_harness import core_camera, read_image
from mathutils import Matrix

DIMS = (24, 20, 16)  # W H D
SIZE = (48, 40)


def _blob(t: int) -> np.ndarray:
    """(D, H, W) uint8: a blob that moves along x with t."""
    w, h, d = DIMS
    z, y, x = np.mgrid[0:d, 0:h, 0:w]
    return (255 * np.exp(-((x - 5 - 3 * t) ** 2 + (y - 10) ** 2 + (z - 8) ** 2) / 20.0)).astype(np.uint8)


def _raw_series(folder, count):
    folder.mkdir(exist_ok=True)
    paths = [folder / f"frame_{t + 1:04d}.raw" for t in range(count)]
    for t, path in enumerate(paths):
        _blob(t % 6).tofile(path)
    return paths


def _scene(tmp_path):
    scene = bpy.context.scene
    for name in ("Cube", "Light"):
        bpy.data.objects.remove(bpy.data.objects[name])
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.render.film_transparent = True
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    scene.render.filepath = str(tmp_path / "out_")
    camera = scene.camera
    camera.data.sensor_fit, camera.data.angle_y = "VERTICAL", math.radians(35.0)
    camera.data.clip_start, camera.data.clip_end = 0.01, 100.0
    from bl_ext.user_default.volray.core.camera import look_at

    camera.matrix_world = Matrix(np.linalg.inv(look_at((1.4, -1.9, 1.1), (0.0, 0.0, 0.0), (0, 0, 1))).tolist())
    scene.frame_start, scene.frame_end, scene.frame_current = 1, 3, 1
    return scene


def _import(volray, source, **hints):
    api = volray.addon.api
    obj = api.import_volume(source, api.Hints(**hints), series=True)
    obj.volray.samples, obj.volray.rays = 96, 1
    return obj


def _step_alone(volray, core_render, obj, volume):
    """The core's render of ``volume`` (a step opened by itself) with the object's ramp,
    window and settings, seen by the scene camera."""
    api = volray.addon.api
    camera = bpy.context.scene.camera
    projection = camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=SIZE[0], y=SIZE[1])
    view = np.linalg.inv(np.array(camera.matrix_world, dtype=np.float64))
    return core_render(volume, api.transfer_function(obj), core_camera(volray, obj, view, projection), SIZE,
                       api.render_settings(obj), window=api.window(obj))


def _rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _sources(volray, tmp_path):
    """(source, hints, step k opened alone) of a file series, a 4D NIfTI and an OME-TIFF with T
    (written by the extension's nibabel and tifffile)."""
    core = volray.core
    paths = _raw_series(tmp_path / "files", 3)
    made = {"files": (paths[0], {"dims": DIMS}, lambda k: core.open_volume(paths[k], dims=DIMS))}
    four = np.stack([_blob(t) for t in range(3)])
    import nibabel  # the extension's own wheels
    import tifffile

    nifti = tmp_path / "four.nii.gz"
    nibabel.save(nibabel.Nifti1Image(four.transpose(3, 2, 1, 0).copy(), np.eye(4)), nifti)
    made["nifti"] = (nifti, {}, lambda k: core.open_volume(nifti, time_index=k))

    tiff = tmp_path / "four.ome.tif"
    tifffile.imwrite(tiff, four, metadata={"axes": "TZYX"})
    made["tiff"] = (tiff, {}, lambda k: core.open_volume(tiff, time_index=k))
    return made


def test_each_frame_of_an_animation_is_its_step_alone(volray, core_render, tmp_path):
    scene = _scene(tmp_path)
    sources = _sources(volray, tmp_path)
    for name, (source, hints, alone) in sources.items():
        obj = _import(volray, source, **hints)
        assert obj.volray.is_series and obj.volray.series_start == 1
        scene.render.filepath = str(tmp_path / f"{name}_")
        scene.frame_set(1)
        assert bpy.ops.render.render(animation=True) == {"FINISHED"}
        frames = [read_image(tmp_path / f"{name}_{n:04d}.exr") for n in (1, 2, 3)]
        for k, image in enumerate(frames):
            expected = _step_alone(volray, core_render, obj, alone(k))
            assert expected[..., 3].max() > 0.1, name
            assert _rmse(image, expected) < 1e-6, (name, k)
        assert _rmse(frames[0], frames[2]) > 1e-3  # the steps differ
        # out of order, each frame still shows exactly its own step
        for n in (3, 1, 2):
            scene.frame_set(n)
            scene.render.filepath = str(tmp_path / f"{name}_still_{n}.exr")
            assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
            assert _rmse(read_image(tmp_path / f"{name}_still_{n}.exr"), frames[n - 1]) < 1e-6
        volray.addon.objects.remove(obj)


def test_playback_settings_choose_the_step(volray, tmp_path):
    paths = _raw_series(tmp_path / "files", 4)
    obj = _import(volray, paths[0], dims=DIMS)
    cache = volray.addon.cache

    def shown(frame):
        data = cache.series_volume(obj, frame).data
        return next(k for k in range(4) if np.array_equal(data, _blob(k)))

    assert [shown(f) for f in range(1, 8)] == [0, 1, 2, 3, 3, 3, 3]  # hold
    obj.volray.series_mode = "loop"
    assert [shown(f) for f in range(1, 8)] == [0, 1, 2, 3, 0, 1, 2]
    obj.volray.series_mode = "pingpong"
    assert [shown(f) for f in range(1, 10)] == [0, 1, 2, 3, 2, 1, 0, 1, 2]
    obj.volray.series_mode, obj.volray.series_start, obj.volray.series_offset = "hold", 10, 1
    obj.volray.series_frames_per_step = 2
    assert [shown(f) for f in range(10, 16)] == [1, 1, 2, 2, 3, 3]
    obj.volray.series_blend = True
    mixed = cache.series_volume(obj, 11).data  # half way from step 1 to step 2
    np.testing.assert_allclose(mixed, 0.5 * _blob(1) + 0.5 * _blob(2), atol=1e-3)


def test_importing_a_100_step_series_reads_one_step(volray, tmp_path, monkeypatch):
    _raw_series(tmp_path / "files", 100)
    io = volray.core.io
    reads = []
    real = io.open_volume

    def counting(path, **hints):
        reads.append((path.name, threading.current_thread() is threading.main_thread()))
        return real(path, **hints)

    monkeypatch.setattr(io, "open_volume", counting)
    obj = _import(volray, tmp_path / "files", dims=DIMS)
    volray.addon.api.problem(obj)  # what the panel asks when it draws
    assert volray.addon.api.volume_of(obj).dims == DIMS
    assert [name for name, here in reads if here] == ["frame_0001.raw"]  # the import read one step
    cache = volray.addon.cache
    cache.load_series(*cache.key_of(obj)).steps.wait_idle(10.0)
    # and the background read ahead a few steps for playback, not the hundred
    ahead = [name for name, here in reads if not here]
    assert ahead == [f"frame_{n:04d}.raw" for n in range(2, 2 + cache.PREFETCH_STEPS)]


def test_a_missing_step_fails_its_frame_naming_the_file(volray, tmp_path):
    scene = _scene(tmp_path)
    paths = _raw_series(tmp_path / "files", 3)
    _import(volray, paths[0], dims=DIMS)
    paths[1].unlink()
    scene.frame_set(2)
    with pytest.raises(RuntimeError, match=r"frame_0002\.raw"):
        bpy.ops.render.render(write_still=True)
    for n in (1, 3):  # the other frames render
        scene.frame_set(n)
        scene.render.filepath = str(tmp_path / f"ok_{n}.exr")
        assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
        assert read_image(tmp_path / f"ok_{n}.exr")[..., 3].max() > 0.1
    scene.frame_set(2)
    scene.volray.skip_invalid = True  # a farm that would rather have the frame without it
    scene.render.filepath = str(tmp_path / "skipped.exr")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    assert read_image(tmp_path / "skipped.exr")[..., 3].max() == 0.0


def test_the_viewport_keeps_the_last_step_while_the_next_is_read(volray, tmp_path, monkeypatch):
    paths = _raw_series(tmp_path / "files", 4)
    cache, frame = volray.addon.cache, volray.addon.frame
    io = volray.core.io
    real = io.open_volume

    def slow(path, **hints):
        time.sleep(1.0)
        return real(path, **hints)

    monkeypatch.setattr(io, "open_volume", slow)  # from the import on: its read-ahead is slow too
    obj = _import(volray, paths[0], dims=DIMS)
    first = cache.series_volume(obj, 1, wait=False)
    started = time.monotonic()
    items, problems = frame.build([(obj, obj.matrix_world)], frame=2, wait=False)
    assert time.monotonic() - started < 0.2  # it did not wait for the read
    assert problems == [] and items[0].volume is first  # step 0 still shows
    notes = volray.addon.series.viewport_status([obj])
    assert notes and "step 1 (frame_0002.raw) is being read; showing step 0" in notes[0]
    deadline = time.monotonic() + 10
    while not cache.waiting_ready() and time.monotonic() < deadline:
        time.sleep(0.05)
    items, _ = frame.build([(obj, obj.matrix_world)], frame=2, wait=False)
    np.testing.assert_array_equal(items[0].volume.data, _blob(1))
    assert volray.addon.series.viewport_status([obj]) == []
    # the steps after it were read ahead: frame 3 shows its step at once
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and len(cache.load_series(*cache.key_of(obj)).steps.held()) < 4:
        time.sleep(0.05)
    started = time.monotonic()
    items, _ = frame.build([(obj, obj.matrix_world)], frame=3, wait=False)
    assert time.monotonic() - started < 0.2
    np.testing.assert_array_equal(items[0].volume.data, _blob(2))


def test_the_cache_budget_is_a_preference(volray, tmp_path):
    paths = _raw_series(tmp_path / "files", 2)
    obj = _import(volray, paths[0], dims=DIMS)
    preferences = bpy.context.preferences.addons[volray.addon.preferences.ADDON_PACKAGE].preferences
    preferences.series_cache = 64
    cache = volray.addon.cache
    assert cache.load_series(*cache.key_of(obj)).steps.budget == 64 << 20


def test_a_missing_series_is_reported_and_leaves_the_scene(volray, tmp_path):
    before = sorted(bpy.data.objects.keys())
    with pytest.raises(volray.core.VolRayError, match="gone"):
        volray.addon.api.import_volume(tmp_path / "gone", series=True)
    assert sorted(bpy.data.objects.keys()) == before
    (tmp_path / "files").mkdir()
    with pytest.raises(RuntimeError, match=r"x_0001\.nrrd: no such file"):  # the operator's error report
        bpy.ops.volray.import_volume(filepath=str(tmp_path / "files" / "x_0001.nrrd"), time_series=True)
    assert sorted(bpy.data.objects.keys()) == before


def test_frames_of_another_engine_composite_their_step(volray, tmp_path):
    """A Workbench animation with the volume composited in: each frame holds VolRay's frame of
    its own step over the engine's."""
    scene = _scene(tmp_path)
    paths = _raw_series(tmp_path / "files", 3)
    obj = _import(volray, paths[0], dims=DIMS)
    scene.view_settings.view_transform = "Standard"

    def render(name, engine):
        scene.render.engine = engine
        scene.render.filepath = str(tmp_path / name)
        assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
        return read_image(tmp_path / name)

    obj.hide_render = True
    engine_only = render("engine_only.exr", "BLENDER_WORKBENCH")
    obj.hide_render = False
    layers = []
    for n in (3, 1):
        scene.frame_set(n)
        layers.append(render(f"volray_{n}.exr", "VOLRAY"))
        composited = render(f"workbench_{n}.exr", "BLENDER_WORKBENCH")
        over = layers[-1] + (1 - layers[-1][..., 3:4]) * engine_only
        assert _rmse(composited[..., :3], over[..., :3]) < 2e-4, n
    assert _rmse(layers[0], layers[1]) > 1e-3  # frames 3 and 1 show different steps


def test_every_step_of_a_numbered_series_is_a_path_packers_see(volray, tmp_path):
    """A numbered file stands for its siblings: each step's file is an Image data-block's path
    (what BAT and Blender's path tools walk and rewrite), not the first file's alone."""
    paths = _raw_series(tmp_path / "files", 4)
    obj = _import(volray, paths[0], dims=DIMS)
    seen = sorted(bpy.path.abspath(item.image.filepath_raw) for item in obj.volray.source_files)
    assert seen == sorted(str(p) for p in paths)
    assert obj.volray.source == str(paths[0])  # the first file still names the series
    obj.volray.is_series = False  # one file again: its siblings' images go
    assert [bpy.path.abspath(item.image.filepath_raw) for item in obj.volray.source_files] == [str(paths[0])]
    volray.addon.objects.remove(obj)
