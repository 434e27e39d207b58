"""The optional Python modules the readers import on use, with an error that says how to get one."""

from __future__ import annotations

import importlib
from types import ModuleType

from ..bundled import BUNDLED
from ..errors import VolumeFormatError

# module name -> the package that brings it (pip install NAME); the Blender extension bundles
# each as a wheel (tools/build_extension.py)
PACKAGES = {"nibabel": "nibabel", "nrrd": "pynrrd", "pydicom": "pydicom", "tifffile": "tifffile",
            "mrcfile": "mrcfile"}


def missing_module(path: object, name: str | None, what: str = "this file") -> VolumeFormatError:
    """The error for a reader whose module ``name`` cannot be imported: which one, and how to get it."""
    module = (name or "?").split(".")[0]
    package = BUNDLED.get(module) or PACKAGES.get(module, module)
    who = "Blender has it" if module in BUNDLED else "the VolRay extension for Blender bundles it"
    return VolumeFormatError(path, f"reading {what} needs the Python module {module!r}, which is missing: "
                             f"pip install {package} ({who})")


def require(module: str, path: object, what: str) -> ModuleType:
    """``module`` imported, or a VolumeFormatError naming ``path``, the module and its package."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise missing_module(path, module, what) from None
