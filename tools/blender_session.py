"""A headless Blender (the bpy module) with its user folders in a temporary directory and the
VolRay extension installed from its zip, as a user would: for the tests and tools/ scripts.

    from blender_session import start, install, end
    start()                  # before anything imports bpy
    volray = install(zip)    # the enabled bl_ext.user_default.volray package
    end()                    # a script's last line: its own status in every line
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import blender_lines

ROOT = Path(__file__).resolve().parents[1]
MODULE = "bl_ext.user_default.volray"
_USER_FOLDERS = (("BLENDER_USER_RESOURCES", ""), ("BLENDER_USER_CONFIG", "config"),
                 ("BLENDER_USER_SCRIPTS", "scripts"), ("BLENDER_USER_DATAFILES", "datafiles"),
                 ("BLENDER_USER_EXTENSIONS", "extensions"))


def start(user: Path | None = None) -> Path:
    """Points Blender's user folders at ``user`` (a new temporary directory by default), then
    imports bpy and initialises its GPU module (GPUOffScreen, textures, shaders headless)."""
    if "bpy" in sys.modules:
        raise RuntimeError("bpy was imported before blender_session.start(): its user folders are set")
    user = Path(user or tempfile.mkdtemp(prefix="volray-blender-user-"))
    for var, sub in _USER_FOLDERS:
        os.environ[var] = str(user / sub)
    import bpy  # (Blender reads the folders above as it starts)
    import gpu

    if hasattr(gpu, "init"):  # Blender 5.2+
        gpu.init()
    else:  # earlier lines start the GPU module with the first GPU render: one 4 x 4 Workbench frame
        scene = bpy.context.scene
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = scene.render.resolution_y = 4
        bpy.ops.render.render()
        bpy.ops.wm.read_homefile(app_template="")
    return user


def end(status: int = 0) -> None:
    """Where this bpy module would crash at interpreter exit (blender_lines.Line
    module_crashes_at_exit), ends the process now with ``status`` (os._exit after flushing), so
    its parent sees the script's or pytest's own status; elsewhere returns, and the process
    ends normally."""
    import bpy

    known = blender_lines.of_version(bpy.app.version)
    if known is not None and known.module_crashes_at_exit:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


def extension_site(user: Path) -> Path:
    """Where Blender installs the wheels of extensions."""
    version = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    return user / "extensions" / ".local" / "lib" / version / "site-packages"


def build() -> Path:
    """Builds (or refreshes) the zips with tools/build_extension.py: the one for this Python
    (its last line)."""
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py")], check=True,
                         capture_output=True, text=True).stdout
    return Path(out.strip().splitlines()[-1])


def install(zip_path: Path | None = None, user: Path | None = None) -> ModuleType:
    """Installs and enables the extension; with ``user`` (start()'s folder) its wheels go first
    on sys.path, as in a Blender that has no moderngl of its own."""
    import bpy

    result = bpy.ops.extensions.package_install_files(filepath=str(zip_path or build()), repo="user_default",
                                                      enable_on_install=True)
    if result != {"FINISHED"}:
        raise RuntimeError(f"installing the extension failed: {result}")
    if user is not None:
        sys.path.insert(0, str(extension_site(user)))
    return importlib.import_module(MODULE)
