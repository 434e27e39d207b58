"""Volumes composited into Cycles (and EEVEE) frames, depth-correct against a cube in front of, inside and
behind the volume, compared with the engine's frame without the volume and VolRay's own layer."""

import bpy
import numpy as np
import pytest
from bpy_harness import engine_id, read_image
from mathutils import Matrix

SIZE = (64, 48)
CUBES = {"front": ((0.45, -0.7, 0.15), 0.18), "inside": ((0.05, 0.0, 0.0), 0.22), "behind": ((-0.9, 1.2, -0.2), 0.45)}
# Cycles renders these frames the same way each time (fixed seed): what differs is VolRay's
TOLERANCE = 2e-4


def _scene(volray, tmp_path, cube, engine="CYCLES"):
    scene = bpy.context.scene
    scene.render.engine = engine_id(engine)
    scene.cycles.samples, scene.cycles.use_denoising = 4, False
    scene.eevee.taa_render_samples = 1  # EEVEE is slow on a software GL
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.view_settings.view_transform = "Standard"
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    look = volray.core.camera.look_at((1.7, -2.2, 1.3), (0.1, 0.0, 0.0), (0, 0, 1))
    scene.camera.matrix_world = Matrix(np.linalg.inv(look).tolist())
    scene.camera.data.lens = 40
    mesh = bpy.data.objects["Cube"]
    centre, half = CUBES[cube]
    mesh.location, mesh.scale = centre, (half, half, half)
    volume = volray.addon.api.add_builtin("tori")
    volume.volray.samples = 256
    return scene, mesh, volume


def _render(tmp_path, name, **options):
    bpy.context.scene.render.filepath = str(tmp_path / name)
    assert bpy.ops.render.render(write_still=True, **options) == {"FINISHED"}
    return read_image(tmp_path / name)


def _without_volume(scene, volume, tmp_path):
    volume.hide_render = True
    image = _render(tmp_path, "engine_only.exr")
    volume.hide_render = False
    return image


def _volray_layer(scene, mesh, tmp_path, with_mesh):
    """VolRay's own frame over transparency (the volume cut by the cube where it stands)."""
    engine, transparent = scene.render.engine, scene.render.film_transparent
    scene.render.engine, scene.render.film_transparent = "VOLRAY", True
    mesh.hide_render = not with_mesh
    image = _render(tmp_path, "volray.exr")
    scene.render.engine, scene.render.film_transparent, mesh.hide_render = engine, transparent, False
    return image


def _cube_masks(volray, scene, mesh, volume, tmp_path):
    """(pixels the cube covers fully, pixels it touches): one pixel in from its edges and one
    out, as Cycles anti-aliases edges and VolRay's raster does not."""
    volume.hide_render = True
    alpha = _volray_layer(scene, mesh, tmp_path, with_mesh=True)[..., 3] > 0.5
    volume.hide_render = False
    inner, outer = alpha.copy(), alpha.copy()
    for axis in (0, 1):
        for shift in (-1, 1):
            inner &= np.roll(alpha, shift, axis=axis)
            outer |= np.roll(alpha, shift, axis=axis)
    return inner, outer


def _over(front, back):
    return front + (1 - front[..., 3:4]) * back


@pytest.mark.parametrize(("engine", "cube"), [("CYCLES", cube) for cube in CUBES] + [("EEVEE", "inside"), ("BLENDER_WORKBENCH", "inside")])
def test_volumes_in_engine_frames(volray, tmp_path, engine, cube):
    scene, mesh, volume = _scene(volray, tmp_path, cube, engine)
    composited = _render(tmp_path, "composited.exr")
    engine_only = _without_volume(scene, volume, tmp_path)
    mask, touched = _cube_masks(volray, scene, mesh, volume, tmp_path)
    free_layer = _volray_layer(scene, mesh, tmp_path, with_mesh=False)  # the volume, nothing cutting it
    assert mask.sum() > 20 and free_layer[..., 3].max() > 0.5
    volume_pixels = (free_layer[..., 3] > 0.05) & ~touched
    # where nothing covers the volume: VolRay's layer over the engine's frame
    np.testing.assert_allclose(composited[volume_pixels], _over(free_layer, engine_only)[volume_pixels],
                               atol=TOLERANCE)
    covered = mask & (free_layer[..., 3] > 0.05)  # the cube's pixels where the volume would show
    assert covered.sum() > 5
    uncut = _over(free_layer, engine_only)[covered]
    seen = np.abs(composited[covered] - engine_only[covered]).max(axis=-1)
    if cube == "front":  # hidden: the engine's frame as it is
        np.testing.assert_allclose(composited[covered], engine_only[covered], atol=TOLERANCE)
    elif cube == "behind":  # the volume over the cube
        np.testing.assert_allclose(composited[covered], uncut, atol=TOLERANCE)
    else:  # inside: the part in front of the cube shows, the part behind it does not
        assert seen.max() > 0.02
        assert (np.abs(composited[covered] - uncut).max(axis=-1) > 0.01).mean() > 0.5


def test_an_animation_writes_the_composited_frames(volray, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    scene.frame_start, scene.frame_end = 1, 2
    volume.keyframe_insert("location", frame=1)
    volume.location.x += 0.4
    volume.keyframe_insert("location", frame=2)
    scene.render.filepath = str(tmp_path / "anim_")
    scene.frame_set(1)
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    written = [read_image(tmp_path / f"anim_{n:04d}.exr") for n in (1, 2)]
    for n, image in zip((1, 2), written, strict=True):
        scene.frame_set(n)
        still = _render(tmp_path, f"still_{n}.exr")
        np.testing.assert_allclose(image, still, atol=TOLERANCE)
    scene.frame_set(1)
    assert np.abs(written[0] - _without_volume(scene, volume, tmp_path)).max() > 0.2  # the volume is in it
    assert np.abs(written[0] - written[1]).max() > 0.1  # and it moved


def test_the_toggle_and_failures(volray, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    with_volume = _render(tmp_path, "on.exr")
    scene.volray.composite = False
    off = _render(tmp_path, "off.exr")
    assert np.abs(with_volume - off).max() > 0.2
    np.testing.assert_allclose(off, _without_volume(scene, volume, tmp_path), atol=TOLERANCE)
    assert volray.addon.composite.compositor(scene) is None  # the compositor as it was
    scene.volray.composite = True
    volume.volray.source = str(tmp_path / "gone.raw")
    with pytest.raises(RuntimeError, match=r"gone\.raw.*tori"):
        bpy.ops.render.render(write_still=True)
    assert scene.render.engine == "CYCLES"  # as it was
    scene.frame_start, scene.frame_end, scene.render.filepath = 1, 2, str(tmp_path / "failed_")
    with pytest.raises(RuntimeError, match=r"gone\.raw"):
        bpy.ops.render.render(animation=True)
    assert scene.render.engine == "CYCLES" and not list(tmp_path.glob("failed_*"))  # no frame written
    scene.volray.skip_invalid = True
    np.testing.assert_allclose(_render(tmp_path, "skipped.exr"), off, atol=TOLERANCE)


def test_a_region_of_a_composited_frame(volray, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    full = _render(tmp_path, "full.exr")
    r = scene.render
    r.use_border, r.use_crop_to_border = True, True
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.2, 0.8, 0.1, 0.7
    part = _render(tmp_path, "part.exr")
    x0, x1, y0, y1 = int(0.2 * 64), int(0.8 * 64), int(0.1 * 48), int(0.7 * 48)
    assert part.shape == (y1 - y0, x1 - x0, 4)
    np.testing.assert_allclose(part, full[48 - y1:48 - y0, x0:x1], atol=TOLERANCE)


def test_markers_that_switch_cameras_switch_the_volumes_camera(volray, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "inside")
    first = scene.camera
    second = bpy.data.objects.new("second", first.data.copy())
    scene.collection.objects.link(second)
    second.matrix_world = Matrix(np.linalg.inv(volray.core.camera.look_at((-1.9, -2.0, 1.1), (0, 0, 0), (0, 0, 1))).tolist())
    scene.timeline_markers.new("one", frame=1).camera = first
    scene.timeline_markers.new("two", frame=2).camera = second
    scene.frame_start, scene.frame_end = 1, 2
    scene.render.filepath = str(tmp_path / "cams_")
    scene.frame_set(1)
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    written = read_image(tmp_path / "cams_0002.exr")
    scene.timeline_markers.clear()
    scene.camera = second
    scene.frame_set(2)
    np.testing.assert_allclose(written, _render(tmp_path, "second.exr"), atol=TOLERANCE)

