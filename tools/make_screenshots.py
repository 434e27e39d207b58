"""Renders the add-on's pictures headless. Run: ``python tools/make_screenshots.py [viewport|cycles]``
(both by default).

docs/images/viewport.png: the viewport overlay's own draw code (addon.overlay.draw_volumes)
over a floor grid and an opaque cube that hides part of the volume, into a GPUOffScreen with a
3D view's matrices. No window exists here, so the scene a 3D view would draw first (grid, cube,
bounds) is drawn with Blender's built-in shaders; the volume goes through exactly what the draw
handler calls.

docs/images/cycles.png: a Cycles frame, as ``bpy.ops.render.render`` writes it, of meshes and a
VolRay volume composited in (a cube in front of it, a sphere inside it, a floor behind).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import blender_session  # noqa: E402

IMAGES = blender_session.ROOT / "docs" / "images"
OUT = IMAGES / "viewport.png"
CYCLES_OUT = IMAGES / "cycles.png"
CYCLES_SIZE = (480, 300)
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


def cycles_frame(volray) -> None:
    """A Cycles frame with the volume composited in, written by Blender itself."""
    import bpy
    from mathutils import Vector

    bpy.ops.wm.read_homefile(app_template="")
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples, scene.cycles.use_denoising = 32, False
    scene.render.resolution_x, scene.render.resolution_y = CYCLES_SIZE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format, scene.render.image_settings.color_mode = "PNG", "RGB"
    camera = scene.camera
    camera.location, camera.data.lens = (3.4, -3.9, 2.5), 45
    camera.rotation_euler = (Vector((0.0, 0.0, 0.6)) - camera.location).to_track_quat("-Z", "Y").to_euler()
    cube = bpy.data.objects["Cube"]
    cube.location, cube.scale = (0.8, -0.9, 0.5), (0.28, 0.28, 0.5)  # on the floor, hiding a part
    _paint(bpy, cube, (0.8, 0.25, 0.1))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.28, location=(-0.1, 0.1, 0.7), segments=48, ring_count=24)
    bpy.ops.object.shade_smooth()
    _paint(bpy, bpy.context.object, (0.9, 0.9, 0.85))
    bpy.ops.mesh.primitive_plane_add(size=12, location=(0, 0, 0))
    _paint(bpy, bpy.context.object, (0.35, 0.37, 0.4))
    obj = volray.addon.api.add_builtin("tori")
    obj.location, obj.scale = (0.0, 0.0, 0.75), (1.5, 1.5, 1.5)
    obj.volray.samples = 1024
    scene.render.filepath = str(CYCLES_OUT)
    CYCLES_OUT.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.render.render(write_still=True)
    print(f"wrote {CYCLES_OUT} ({CYCLES_OUT.stat().st_size // 1024} KB)")


def _paint(bpy, obj, color) -> None:
    material = bpy.data.materials.new(obj.name)
    material.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (*color, 1.0)
    if obj.data.materials:
        obj.data.materials[0] = material
    else:
        obj.data.materials.append(material)


def main() -> int:
    wanted = set(sys.argv[1:]) or {"viewport", "cycles"}
    user = blender_session.start()
    volray = blender_session.install(user=user)
    if "cycles" in wanted:
        cycles_frame(volray)
    if "viewport" in wanted:
        viewport(volray)
    return 0


def viewport(volray) -> None:
    import bpy
    import gpu
    from mathutils import Matrix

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

    transform = volray.addon.display.view_transform(bpy.context.scene)
    offscreen = gpu.types.GPUOffScreen(*SIZE, format="RGBA16F")
    with offscreen.bind():
        fb = gpu.state.active_framebuffer_get()
        fb.clear(color=BACKGROUND, depth=1.0)
        _scene_geometry(view, projection, (0.45, -1.0, 0.42), 0.42, box)
        depth = volray.addon.meshes.buffer_array(fb.read_depth(0, 0, *SIZE), SIZE[::-1])[::-1].copy()
        # through the scene's view transform, as the draw handler shows it
        problems = volray.addon.overlay.draw_volumes([(obj, obj.matrix_world)], view, projection, SIZE, depth,
                                                     transform=transform)
        pixels = volray.addon.meshes.buffer_array(fb.read_color(0, 0, *SIZE, 4, 0, "FLOAT"), (SIZE[1], SIZE[0], 4)).copy()
    offscreen.free()
    if problems:
        raise SystemExit(f"the volume was not drawn: {problems}")

    # the overlay draws in display space: store the values as they are (8 bits, no transform; the
    # grid and cube colours are display values too)
    image = bpy.data.images.new("viewport", *SIZE, alpha=False)
    image.colorspace_settings.name = "Non-Color"
    pixels[..., 3] = 1.0
    image.pixels.foreach_set(np.clip(pixels, 0, 1).ravel())
    OUT.parent.mkdir(parents=True, exist_ok=True)
    image.filepath_raw, image.file_format = str(OUT), "PNG"
    image.save()
    print(f"wrote {OUT} ({OUT.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    sys.exit(main())
