"""The optional Python modules the readers import on use, with an error that says how to get one."""

from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import VolumeFormatError

# module name -> the package that brings it (pip install NAME); the Blender extension bundles
# each as a wheel (tools/build_extension.py)
PACKAGES = {"nibabel": "nibabel", "pydicom": "pydicom", "tifffile": "tifffile"}


def require(module: str, path: object, what: str) -> ModuleType:
    """``module`` imported, or a VolumeFormatError naming ``path``, the module and its package."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        package = PACKAGES.get(module, module)
        raise VolumeFormatError(
            path, f"reading {what} needs the Python module {module!r}, which is missing "
            f"({exc}): pip install {package} (the VolRay extension for Blender bundles it)") from None
