"""The VOLRAY frame and the Cycles composite against the core's own render, with a cube in
front of, inside and behind the volume, in whichever Blender line runs this: the depth cut,
the transparent background (exactly 0 where nothing is) and the world background."""

import bpy
import numpy as np
import pytest
from case_composite import CUBES, TOLERANCE, _over, _render, _scene
from case_render import _blender_camera, _expected


def _grown(mask):
    """``mask`` and every pixel next to it (Cycles anti-aliases edges, VolRay's raster does not)."""
    out = mask.copy()
    for axis in (0, 1):
        for shift in (-1, 1):
            out |= np.roll(mask, shift, axis=axis)
    return out


@pytest.mark.parametrize("cube", list(CUBES))
def test_the_volray_frame_and_the_composite_agree_with_the_core(volray, core_render, tmp_path, cube):
    scene, mesh, volume = _scene(volray, tmp_path, cube)
    bpy.data.objects.remove(bpy.data.objects["Light"])  # the core's render is lit by its headlight
    composited = _render(tmp_path, "composited.exr")
    volume.hide_render = True
    engine_only = _render(tmp_path, "engine_only.exr")
    scene.render.engine, scene.render.film_transparent = "VOLRAY", True
    cube_only = _render(tmp_path, "cube_only.exr")
    volume.hide_render = False
    volray_frame = _render(tmp_path, "volray.exr")
    mesh.hide_render = True
    free = _render(tmp_path, "free.exr")
    mesh.hide_render = False
    core = _expected(volray, core_render, volume, *_blender_camera(scene))
    assert core[..., 3].max() > 0.5 and (core[..., 3] == 0).sum() > 100

    # the VOLRAY frame is the core's render; nothing at all where neither volume nor cube is
    np.testing.assert_allclose(free, core, atol=1e-5)
    cube_mask = cube_only[..., 3] == 1.0
    assert cube_mask.sum() > 20 and set(np.unique(cube_only[..., 3])) <= {0.0, 1.0}
    empty = (core[..., 3] == 0) & ~cube_mask
    assert not volray_frame[empty].any() and not cube_only[~cube_mask].any()
    seen = cube_mask & (core[..., 3] > 0.05)  # the cube's pixels where the volume would show
    assert seen.sum() > 5
    np.testing.assert_allclose(volray_frame[~cube_mask], core[~cube_mask], atol=1e-5)

    # the composite: the core's volume over the engine's frame, cut where the cube is in front
    away = ~_grown(cube_mask)
    np.testing.assert_allclose(composited[away], _over(core, engine_only)[away], atol=TOLERANCE)
    inner = cube_mask & ~_grown(~cube_mask) & (core[..., 3] > 0.05)
    assert inner.sum() > 3
    uncut = _over(core, engine_only)[inner]
    if cube == "front":  # hidden, in both engines' frames
        np.testing.assert_array_equal(volray_frame[seen], cube_only[seen])
        np.testing.assert_allclose(composited[inner], engine_only[inner], atol=TOLERANCE)
    elif cube == "behind":  # the volume over the cube
        np.testing.assert_allclose(volray_frame[seen], _over(core, cube_only)[seen], atol=1e-5)
        np.testing.assert_allclose(composited[inner], uncut, atol=TOLERANCE)
    else:  # inside: the part in front of the cube shows, the part behind it does not
        assert np.abs(composited[inner] - engine_only[inner]).max() > 0.02
        assert (np.abs(composited[inner] - uncut).max(axis=-1) > 0.01).mean() > 0.5


def test_without_transparent_film_the_background_is_the_world_exactly(volray, core_render, tmp_path):
    scene, mesh, volume = _scene(volray, tmp_path, "front", engine="VOLRAY")
    bpy.data.objects.remove(bpy.data.objects["Light"])
    background = scene.world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (0.2, 0.3, 0.4, 1.0)
    background.inputs["Strength"].default_value = 0.5
    scene.render.film_transparent = False
    image = _render(tmp_path, "world.exr")
    scene.render.film_transparent = True
    volume.hide_render = True
    cube_only = _render(tmp_path, "cube.exr")
    core = _expected(volray, core_render, volume, *_blender_camera(scene))
    world = np.array([0.1, 0.15, 0.2, 1.0], np.float32)
    free = (core[..., 3] == 0) & (cube_only[..., 3] == 0)
    assert free.sum() > 100
    np.testing.assert_array_equal(image[free], np.broadcast_to(world, image[free].shape))
    volume_only = (cube_only[..., 3] == 0) & (core[..., 3] > 0)
    np.testing.assert_allclose(image[volume_only], _over(core, world)[volume_only], atol=1e-5)
