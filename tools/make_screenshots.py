"""Renders docs/images/viewport.png headless: the viewport overlay's own draw code
(addon.overlay.draw_volumes) over a floor grid and an opaque cube that hides part of the
volume, into a GPUOffScreen with a 3D view's matrices. Run: ``python tools/make_screenshots.py``.

No window exists here, so the scene a 3D view would draw first (grid, cube, bounds) is drawn
with Blender's built-in shaders; the volume goes through exactly what the draw handler calls.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import blender_session  # noqa: E402

OUT = blender_session.ROOT / "docs" / "images" / "viewport.png"
SIZE = (560, 360)
BACKGROUND = (0.235, 0.235, 0.235, 1.0)  # Blender's default viewport grey


def _lines(shader_name: str, coords: list, color: tuple) -> None:
    import gpu
    from gpu_extras.batch import batch_for_shader

    shader = gpu.shader.from_builtin(shader_name)
    batch = batch_for_shader(shader, "LINES", {"pos": coords})
    shader.uniform_float("color", color)
    if shader_name.startswith("POLYLINE"):
        shader.uniform_float("viewportSize", SIZE)
        shader.uniform_float("lineWidth", 1.5)
    batch.draw(shader)


def _scene_geometry(view, projection, cube_centre, cube_half, box_corners) -> None:
    """Grid and axes, a shaded opaque cube (with depth), the volume's bounds: a 3D view's look."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
        gpu.matrix.load_matrix(view)
        gpu.matrix.load_projection_matrix(projection)
        gpu.state.depth_test_set("LESS_EQUAL")
        grid = [p for i in np.arange(-4, 4.01, 0.5) for p in (((i, -4, 0), (i, 4, 0)), ((-4, i, 0), (4, i, 0)))]
        _lines("POLYLINE_UNIFORM_COLOR", [c for pair in grid for c in pair], (0.33, 0.33, 0.33, 1.0))
        _lines("POLYLINE_UNIFORM_COLOR", [(-4, 0, 0.001), (4, 0, 0.001)], (0.6, 0.2, 0.22, 1.0))
        _lines("POLYLINE_UNIFORM_COLOR", [(0, -4, 0.001), (0, 4, 0.001)], (0.4, 0.55, 0.15, 1.0))
        # the cube: flat faces lit from one side, written to depth like any mesh
        shader = gpu.shader.from_builtin("SMOOTH_COLOR")
        light = np.array([0.4, -0.7, 0.6]) / np.linalg.norm([0.4, -0.7, 0.6])
        coords, colors = [], []
        for axis in range(3):
            for sign in (-1, 1):
                normal = np.zeros(3)
                normal[axis] = sign
                u, v = np.roll(np.eye(3), 1, axis=1)[axis] * cube_half, np.roll(np.eye(3), 2, axis=1)[axis] * cube_half
                c = np.array(cube_centre) + normal * cube_half
                quad = [c - u - v, c + u - v, c + u + v, c - u + v]
                shade = 0.25 + 0.55 * max(float(normal @ light), 0.0)
                coords += [tuple(quad[i]) for i in (0, 1, 2, 0, 2, 3)]
                colors += [(shade, shade, shade * 1.03, 1.0)] * 6
        gpu.state.depth_mask_set(True)
        batch_for_shader(shader, "TRIS", {"pos": coords, "color": colors}).draw(shader)
        gpu.state.depth_mask_set(False)
        edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
        _lines("POLYLINE_UNIFORM_COLOR", [box_corners[i] for e in edges for i in e], (0.05, 0.05, 0.05, 1.0))
        gpu.state.depth_test_set("NONE")


def main() -> int:
    user = blender_session.start()
    import bpy
    import gpu
    from mathutils import Matrix

    volray = blender_session.install(user=user)
    bpy.ops.wm.read_homefile(app_template="")
    api = volray.addon.api
    obj = api.add_builtin("tori")
    obj.location, obj.scale = (0.0, 0.0, 0.75), (1.5, 1.5, 1.5)
    obj.volray.samples = 1024
    bpy.context.view_layer.update()
    core_camera = volray.core.camera
    view = Matrix(core_camera.look_at((2.9, -3.3, 2.3), (0.15, 0.0, 0.55), (0, 0, 1)).tolist())
    projection = Matrix(core_camera.perspective(34.0, SIZE[0] / SIZE[1], 0.05, 100.0).tolist())
    box = [tuple(obj.matrix_world @ v.co) for v in obj.data.vertices]  # corners: bits of the index = sides

    offscreen = gpu.types.GPUOffScreen(*SIZE, format="RGBA16F")
    with offscreen.bind():
        fb = gpu.state.active_framebuffer_get()
        fb.clear(color=BACKGROUND, depth=1.0)
        _scene_geometry(view, projection, (0.45, -1.0, 0.42), 0.42, box)
        depth = np.array(fb.read_depth(0, 0, *SIZE))[::-1].copy()
        problems = volray.addon.overlay.draw_volumes([(obj, obj.matrix_world)], view, projection, SIZE, depth)
        pixels = np.array(fb.read_color(0, 0, *SIZE, 4, 0, "FLOAT")).reshape(SIZE[1], SIZE[0], 4)
    offscreen.free()
    if problems:
        raise SystemExit(f"the volume was not drawn: {problems}")

    # the overlay draws in display space: store the values as they are (8 bits, no transform)
    image = bpy.data.images.new("viewport", *SIZE, alpha=False)
    image.colorspace_settings.name = "Non-Color"
    pixels[..., 3] = 1.0
    image.pixels.foreach_set(np.clip(pixels, 0, 1).ravel())
    OUT.parent.mkdir(parents=True, exist_ok=True)
    image.filepath_raw, image.file_format = str(OUT), "PNG"
    image.save()
    print(f"wrote {OUT} ({OUT.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
