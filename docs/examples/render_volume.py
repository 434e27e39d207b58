"""Render a volume with VolRay from a script:

    blender -b --python render_volume.py -- out.png

Needs the VolRay extension installed (in the default "user_default" repository).
"""

import sys

import bpy
from bl_ext.user_default.volray.addon import api

out = sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else "//volray.png"

bpy.ops.wm.read_homefile(use_empty=True)
scene = bpy.context.scene

# a built-in volume; a file works the same way:
#   obj = api.import_volume("/data/head.raw", api.Hints(dims=(256, 256, 113), dtype="uint16", spacing=(1, 1, 1.5)))
obj = api.add_builtin("tori")
obj.rotation_euler.z = 0.6
obj.volray.classification = "preint"
obj.volray.samples = 1024
ramp = obj.volray.transfer_ramp          # a bpy.types.ColorRamp: s, emission colour, opacity
ramp.elements[4].color = (1.0, 0.3, 0.1, 0.9)

camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
scene.collection.objects.link(camera)
camera.location = (1.8, -2.2, 1.4)
camera.rotation_euler = (obj.location - camera.location).to_track_quat("-Z", "Y").to_euler()
camera.data.lens = 60
scene.camera = camera

scene.render.engine = "VOLRAY"
scene.render.resolution_x, scene.render.resolution_y = 640, 480
scene.render.film_transparent = True
scene.view_settings.view_transform = "Standard"  # the ramp's colours as they are (Blender's default is AgX)
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
print("wrote", bpy.path.abspath(out), "with", len(api.transfer_function(obj).points), "ramp stops")
