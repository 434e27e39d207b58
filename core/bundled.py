"""The modules Blender brings with its Python (OpenImageIO, openvdb), found where they are.

Blender's own Python has them on its path. A Python that holds Blender as the ``bpy`` module
(the farm's and the tests' bpy-only Blenders) has them too, inside the bpy package
(``bpy/<version>/python/lib/python3.X/site-packages``), but not on its path; outside Blender
they are pip or conda packages. :func:`import_bundled` tries the path first, then that folder
(found on disk: bpy is not imported, so the core stays free of it).
"""

from __future__ import annotations

import glob
import importlib
import importlib.util
import os
import sys
from types import ModuleType

# module -> the pip package that brings it outside Blender
BUNDLED = {"OpenImageIO": "OpenImageIO", "openvdb": "openvdb", "pyopenvdb": "openvdb"}


def bundled_folders() -> list[str]:
    """The site-packages folders inside an installed bpy package (none where there is no bpy)."""
    try:
        spec = importlib.util.find_spec("bpy")  # locates the package; does not import it
    except (ImportError, ValueError):
        return []
    if spec is None or not spec.origin:
        return []
    root = os.path.dirname(spec.origin)
    return sorted(glob.glob(os.path.join(root, "*", "python", "lib", "python3*", "site-packages"))
                  + glob.glob(os.path.join(root, "*", "python", "lib", "site-packages")))


def import_bundled(name: str) -> ModuleType:
    """Module ``name`` (one of BUNDLED) imported from the path, else from the bpy package's own
    site-packages (appended to the path, after everything else, so that nothing there hides a
    module the path has). ModuleNotFoundError (naming the pip package) where neither has it."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name != name:
            raise
    for folder in bundled_folders():
        if os.path.isdir(os.path.join(folder, name)) or glob.glob(os.path.join(folder, name + ".*")):
            if folder not in sys.path:
                sys.path.append(folder)
            importlib.invalidate_caches()
            return importlib.import_module(name)
    raise ModuleNotFoundError(f"No module named {name!r} (pip install {BUNDLED.get(name, name)}; "
                              "Blender has it)", name=name)
