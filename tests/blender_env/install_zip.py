"""Runs inside a line's bpy-only environment (tools/blender_env.py), not under pytest:

    install_zip.py EXTENSION_ZIP OUT_JSON

Installs the zip as a user would (enable on install) into a Blender whose user folders are
temporary and writes what came of it as JSON: whether the package is installed, enabled and
importable. Blender's messages go to stdout."""

import importlib
import json
import shutil
import sys
from pathlib import Path

import blender_session

zip_path, out_path = (Path(a) for a in sys.argv[1:3])
user = blender_session.start()

import bpy  # noqa: E402

try:
    result = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default",
                                                      enable_on_install=True)
    print("package_install_files:", sorted(result))
except RuntimeError as error:  # an operator that reports an error raises in background mode
    print("package_install_files raised:", error)
try:
    importlib.import_module(blender_session.MODULE)
    importable = True
except ImportError:
    importable = False
package = user / "extensions" / "user_default" / "volray"
out_path.write_text(json.dumps({"installed": package.exists(),
                                "enabled": blender_session.MODULE in bpy.context.preferences.addons,
                                "importable": importable}))
shutil.rmtree(user, ignore_errors=True)
blender_session.end()  # this bpy's own crash at exit (bpy 4.2) must not replace the script's status
