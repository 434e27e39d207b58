"""What a render farm sees: a child process that opens a saved .blend and renders its animation
(as ``blender -b file.blend -a`` does), where one of two volumes fails on frame 2 only (its
window keyed to a degenerate one). The frame fails (the process exits non-zero, frame 2 is not
written) unless the scene skips invalid volumes; then frame 2 holds the other volume."""

import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
from bpy_harness import CLEAN_EXIT_STATUS, ROOT, read_image
from case_composite import TOLERANCE, _render, _scene

CHILD = """
import os, sys
from pathlib import Path
sys.path.insert(0, {tools!r})
import blender_session
user = blender_session.start()
import bpy
zip_path = os.environ.get("VOLRAY_TEST_ZIP")
blender_session.install(Path(zip_path) if zip_path else None, user=user)
bpy.ops.wm.open_mainfile(filepath={blend!r})
bpy.ops.render.render(animation=True)
"""


def _farm_render(tmp_path, blend):
    script = CHILD.format(tools=str(ROOT / "tools"), blend=str(blend))
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONNOUSERSITE="1"))


def _two_volumes_one_failing_on_frame_two(volray, tmp_path, skip):
    scene, mesh, healthy = _scene(volray, tmp_path, "behind")
    failing = volray.addon.api.add_builtin("sphere")
    failing.name = "flawed"
    failing.location, failing.scale = (0.5, -0.6, 0.3), (0.5, 0.5, 0.5)
    low, high = failing.volray.window
    failing.keyframe_insert("volray.window", frame=1)
    failing.volray.window = (high, low)  # upside down: invalid
    failing.keyframe_insert("volray.window", frame=2)
    scene.frame_start, scene.frame_end = 1, 2
    scene.volray.skip_invalid = skip
    scene.render.filepath = str(tmp_path / "farm_")
    scene.frame_set(1)
    blend = tmp_path / f"farm_skip_{skip}.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    return scene, healthy, failing, blend


def test_a_volume_failing_on_one_frame_fails_that_frame(volray, tmp_path):
    scene, healthy, failing, blend = _two_volumes_one_failing_on_frame_two(volray, tmp_path, skip=False)
    result = _farm_render(tmp_path, blend)
    assert result.returncode == 1, result.stdout[-2000:] + result.stderr[-2000:]
    assert "flawed" in result.stderr and "frame 2" in result.stderr
    assert (tmp_path / "farm_0001.exr").exists() and not (tmp_path / "farm_0002.exr").exists()
    first = read_image(tmp_path / "farm_0001.exr")
    scene.frame_set(1)
    np.testing.assert_allclose(first, _render(tmp_path, "still_1.exr"), atol=TOLERANCE)


def test_skipping_the_failing_volume_keeps_the_others(volray, tmp_path):
    scene, healthy, failing, blend = _two_volumes_one_failing_on_frame_two(volray, tmp_path, skip=True)
    result = _farm_render(tmp_path, blend)
    assert result.returncode == CLEAN_EXIT_STATUS, result.stdout[-2000:] + result.stderr[-2000:]
    second = read_image(Path(tmp_path / "farm_0002.exr"))
    scene.frame_set(2)
    failing.hide_render = True
    np.testing.assert_allclose(second, _render(tmp_path, "healthy_only.exr"), atol=TOLERANCE)
    healthy.hide_render = True
    assert np.abs(second - _render(tmp_path, "no_volume.exr")).max() > 0.1  # the healthy volume is in it
