"""Makes the .blend files of the farm tests, in a Blender with VolRay enabled:

    tools/blender -b --python-exit-code 1 -P tools/farm_scene.py -- OUT.blend VOLUME [VOLUME ...]

One VolRay volume per VOLUME path (a file, a header, a folder of slices), side by side, a cube
in front of the first, a camera that moves over frames 1-6, Cycles at 64 x 48 with 4 samples
(VOLRAY_FARM_ENGINE picks another engine, VOLRAY_FARM_SAMPLES other samples) and the volumes composited in, EXR output. The
scene is rendered once before it is saved, so the file holds what a render leaves behind.
Volume paths are stored relative to OUT.blend (they are made relative as it is saved).
"""

import sys

import bpy

ENGINE_VARIABLE = "VOLRAY_FARM_ENGINE"
SAMPLES_VARIABLE = "VOLRAY_FARM_SAMPLES"
SIZE = (64, 48)
FRAMES = (1, 6)
SAMPLES = 4


def make(out: str, volumes: list[str], engine: str, samples: int) -> None:
    from bl_ext.user_default.volray.addon import api

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    for index, path in enumerate(volumes):
        obj = api.import_volume(path)
        obj.location = (1.2 * index - 0.6 * (len(volumes) - 1), 0.0, 0.0)
        obj.rotation_euler = (0.3, 0.2 * index, 0.5)
    mesh = bpy.data.meshes.new("cube")
    corners = [(x, y, z) for x in (-0.2, 0.2) for y in (-0.2, 0.2) for z in (-0.2, 0.2)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh.from_pydata(corners, [], faces)
    cube = bpy.data.objects.new("cube", mesh)
    cube.location = (-0.6 * (len(volumes) - 1) + 0.15, -0.9, -0.1)
    scene.collection.objects.link(cube)
    light = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    light.rotation_euler = (0.6, 0.2, 0.3)
    scene.collection.objects.link(light)
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    for frame, x in ((FRAMES[0], -0.6), (FRAMES[1], 0.6)):
        camera.location = (x, -4.0, 1.2)
        camera.rotation_euler = (1.3, 0.0, x * 0.1)
        camera.keyframe_insert("location", frame=frame)
        camera.keyframe_insert("rotation_euler", frame=frame)
    scene.frame_start, scene.frame_end = FRAMES
    render = scene.render
    render.engine = engine
    render.resolution_x, render.resolution_y = SIZE
    render.resolution_percentage = 100
    render.image_settings.file_format = "OPEN_EXR"
    render.image_settings.color_mode = "RGBA"
    render.image_settings.color_depth = "32"
    if engine == "CYCLES":
        scene.cycles.samples = samples
        scene.cycles.use_denoising = False
        scene.cycles.use_adaptive_sampling = False  # every pixel takes all the samples
        scene.cycles.device = "CPU"
    world = bpy.data.worlds.new("world")
    world.color = (0.05, 0.05, 0.06)
    scene.world = world
    bpy.ops.wm.save_as_mainfile(filepath=out)  # the volume paths become relative to it
    bpy.ops.render.render()  # what a render leaves in the file (the volume layer) is saved too
    bpy.ops.wm.save_mainfile()
    sources = [f"{obj.name} <- {obj.volray.source}" for obj in bpy.data.objects if obj.volray.is_volume]
    print(f"made {out}: {', '.join(sources)}", flush=True)


def main() -> None:
    import os

    args = sys.argv[sys.argv.index("--") + 1:]
    if len(args) < 2:
        raise SystemExit(__doc__)
    make(os.path.abspath(args[0]), [os.path.abspath(p) for p in args[1:]], os.environ.get(ENGINE_VARIABLE, "CYCLES"),
         int(os.environ.get(SAMPLES_VARIABLE, SAMPLES)))


main()
