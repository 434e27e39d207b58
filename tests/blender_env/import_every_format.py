"""Runs inside the bpy-only environment (tools/blender_env.py), not under pytest:

    import_every_format.py EXTENSION_ZIP CASES_JSON OUT_JSON

Installs the extension zip into a Blender whose user folders are temporary, imports every case
(tests/blender_env/make_files.py) through ``bpy.ops.volray.import_volume`` as the file browser
hands it over (a file, or a folder with nothing selected in it), renders each and writes what
it saw as JSON for tests/test_blender_env.py to judge."""

import importlib.util
import json
import os
import shutil
import sys
from pathlib import Path

import blender_env
import blender_session

zip_path, cases_path, out_path = (Path(a) for a in sys.argv[1:4])
report = {"before": {m: importlib.util.find_spec(m) is not None for m in blender_env.NOT_IN_BLENDER},
          "cases": {}}
user = blender_session.start()

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from mathutils import Matrix  # noqa: E402

# Blender's own modules (OpenImageIO, openvdb) are on a real Blender's path; the bpy wheel keeps
# them inside its package
site = Path(bpy.utils.resource_path("LOCAL")) / "python" / "lib" / \
    f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"
report["blender_site"] = str(site)
report["blender_site_on_path"] = str(site) in sys.path
if site.is_dir() and str(site) not in sys.path:
    sys.path.append(str(site))
# the readers' modules Blender ships, where this bpy build has them (bpy 4.2's wheel has neither)
report["blender_has"] = {"OpenImageIO": importlib.util.find_spec("OpenImageIO") is not None,
                         "openvdb": any(importlib.util.find_spec(n) is not None for n in ("openvdb", "pyopenvdb"))}

volray = blender_session.install(zip_path, user=user)
api, core = volray.addon.api, volray.core
view = core.camera.look_at((1.6, -2.4, 1.2), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
projection = core.camera.perspective(35.0, 1.0, 0.01, 100.0)

for case in json.loads(cases_path.read_text()):
    bpy.ops.wm.read_homefile(app_template="")
    path = Path(case["path"])
    options = dict(case["options"])
    browser = case["browser"]
    if path.is_dir():  # the browser in a folder: directory set; nothing selected unless told
        selected = browser.get("select", [])
        options.update(directory=str(path) + os.sep, files=[{"name": n} for n in selected] or [{"name": ""}],
                       filepath=str(path / selected[0]) if selected else str(path) + os.sep,
                       whole_folder=browser.get("whole_folder", False))
    else:
        options.update(filepath=str(path))
    seen: dict = {}
    try:
        seen["result"] = sorted(bpy.ops.volray.import_volume(**options))
        seen["volumes"] = sum(1 for o in bpy.context.scene.objects if o.volray.is_volume)
        obj = bpy.context.object
        volume = api.volume_of(obj)
        seen.update(object=obj.name, dims=list(volume.dims), dtype=str(volume.data.dtype),
                    spacing=list(volume.spacing), format=volume.metadata.get("format"),
                    total=float(np.asarray(volume.data, np.float64).sum()), value_offset=volume.value_offset)
        image = api.render(obj, Matrix(view.tolist()), Matrix(projection.tolist()), (32, 32))
        seen.update(finite=bool(np.isfinite(image).all()), alpha_max=float(image[..., 3].max()),
                    lit_pixels=int((image[..., 3] > 0.01).sum()))
    except Exception as exc:  # recorded for the test to show, not hidden
        seen["error"] = f"{type(exc).__name__}: {exc}"
    report["cases"][case["name"]] = seen

extension_site = blender_session.extension_site(user)
report["extension_site"] = str(extension_site)
report["modules"] = {}
for name in ("moderngl", "glcontext", "pydicom", "tifffile", "nibabel"):
    module = sys.modules.get(name)
    report["modules"][name] = getattr(module, "__file__", None) if module else None
out_path.write_text(json.dumps(report, indent=1))
shutil.rmtree(user, ignore_errors=True)
blender_session.end()  # this bpy's own crash at exit (bpy 4.2) must not replace the script's status
