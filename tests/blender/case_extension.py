"""The installed extension: enabled with its wheels, and unregistering leaves nothing behind."""

import importlib
import importlib.machinery
import os
import sys
import sysconfig
import threading
import tomllib
import zipfile
from pathlib import Path

import bpy
import pytest
from bpy_harness import EXTENSION_SITE, MODULE
from mathutils import Matrix


def _leftovers() -> list[str]:
    """Everything VolRay could leave in Blender once it is unregistered."""
    found = [f"bpy.types.{n}" for n in dir(bpy.types) if n.upper().startswith("VOLRAY")]
    if hasattr(bpy.types.Object, "volray"):
        found.append("Object.volray")
    found += [f"engine {e.bl_idname}" for e in bpy.types.RenderEngine.__subclasses__()
              if getattr(e, "bl_idname", None) == "VOLRAY" and e.is_registered]
    for name in dir(bpy.app.handlers):
        handlers = getattr(bpy.app.handlers, name)
        if isinstance(handlers, list):
            found += [f"handler {name}: {f.__module__}" for f in handlers if "volray" in f.__module__]
    for menu in (bpy.types.TOPBAR_MT_file_import, bpy.types.VIEW3D_MT_add):
        funcs = getattr(menu.draw, "_draw_funcs", [])
        found += [f"menu {menu.__name__}: {f.__module__}" for f in funcs if "volray" in f.__module__]
    found += [f"COMPAT_ENGINES of {p.__name__}" for p in bpy.types.Panel.__subclasses__()
              if "VOLRAY" in getattr(p, "COMPAT_ENGINES", ()) and p.is_registered]
    found += [f"thread {t.name}" for t in threading.enumerate() if t.name.startswith("VolRay")]
    return found


def _render_once(volray) -> None:
    api = volray.addon.api
    obj = api.add_builtin("sphere")
    camera = volray.core.default_camera(api.volume_of(obj).extent)
    api.render(obj, Matrix(camera.view.tolist()), Matrix(camera.projection(1.0).tolist()), (16, 16))


def test_enabled_with_its_wheels(volray):
    assert MODULE in bpy.context.preferences.addons
    assert volray.__name__ == MODULE
    assert volray.addon.api.__name__ == MODULE + ".addon.api"
    assert volray.core.__name__ == MODULE + ".core"  # the add-on imports core relatively
    _render_once(volray)
    import moderngl

    # the manifest's wheel, installed by Blender into the extensions' own site-packages
    assert moderngl.__file__.startswith(str(EXTENSION_SITE)), moderngl.__file__
    assert moderngl.__version__ == "5.12.0"


def _for_this_blender(wheel: str) -> bool:
    """Whether Blender installs ``wheel`` here: pure, or built for this Python and platform."""
    python_tag, _, platform_tag = Path(wheel).stem.split("-")[-3:]
    if platform_tag == "any":
        return True
    system, _, machine = sysconfig.get_platform().replace("-", "_").replace(".", "_").partition("_")
    return (python_tag == f"cp{sys.version_info[0]}{sys.version_info[1]}"
            and platform_tag.startswith({"linux": "manylinux", "win": "win", "macosx": "macosx"}[system])
            and platform_tag.endswith(machine.rpartition("_")[2] if system == "macosx" else machine))


def _modules(wheel: Path) -> set[str]:
    """The top-level modules a wheel holds (a .py file, or a folder with __init__.py)."""
    names = zipfile.ZipFile(wheel).namelist()
    return {n.split("/")[0].removesuffix(".py") for n in names
            if n.count("/") == 0 and n.endswith(".py") or n.count("/") == 1 and n.endswith("/__init__.py")}


def test_every_bundled_module_comes_from_the_extensions_wheels(volray):
    """Each module of the wheels the zip holds for this Blender is in the extensions' site and is
    imported from there, or from Blender's own Python where Blender had loaded it before (bpy
    5.2 loads typing_extensions for cattrs): nothing else on this process's path (pytest's own
    ``packaging`` among it) stands in for a wheel the zip lacks."""
    package = Path(volray.__file__).parent
    manifest = tomllib.loads((package / "blender_manifest.toml").read_text())
    wheels = [package / w for w in manifest["wheels"] if _for_this_blender(w)]
    assert {w.name.split("-")[0].lower() for w in wheels} >= {"moderngl", "glcontext", "pydicom", "tifffile",
                                                             "nibabel", "pynrrd", "packaging"}
    for wheel in wheels:
        for name in _modules(wheel):
            assert importlib.machinery.PathFinder.find_spec(name, [str(EXTENSION_SITE)]) is not None, (wheel, name)
            module = importlib.import_module(name)
            assert module.__file__.startswith((str(EXTENSION_SITE), os.path.join(sys.prefix, ""))), (name, module.__file__)


def test_registered_parts(volray):
    assert bpy.ops.volray.import_volume.idname() == "VOLRAY_OT_import_volume"
    assert bpy.ops.volray.add_builtin.idname() == "VOLRAY_OT_add_builtin"
    bpy.context.scene.render.engine = "VOLRAY"  # raises if no such engine is registered
    assert "VOLRAY" in bpy.types.RENDER_PT_format.COMPAT_ENGINES  # Output > Format shows for VolRay
    handler = bpy.types.VOLRAY_FH_volume
    assert handler.bl_import_operator == "volray.import_volume"
    assert ".raw" in handler.bl_file_extensions.split(";")
    assert volray.addon.overlay._handle is not None


def test_unregister_is_clean_and_register_again_works(volray):
    _render_once(volray)  # starts the GL thread, fills the caches
    bpy.ops.preferences.addon_disable(module=MODULE)
    try:
        assert _leftovers() == []
        assert volray.addon.overlay._handle is None
        assert not bpy.app.timers.is_registered(volray.addon.overlay._refine)
        assert volray.addon.cache._entries == {}
    finally:
        bpy.ops.preferences.addon_enable(module=MODULE)
    assert hasattr(bpy.types.Object, "volray")
    _render_once(volray)


def test_a_failing_register_raises_and_rolls_back(volray, monkeypatch):
    bpy.ops.preferences.addon_disable(module=MODULE)
    try:
        def broken() -> None:
            raise RuntimeError("handlers broke")

        monkeypatch.setattr(volray.addon.handlers, "register", broken)
        with pytest.raises(RuntimeError, match="handlers broke"):
            volray.addon.register()
        assert _leftovers() == []
    finally:
        monkeypatch.undo()
        bpy.ops.preferences.addon_enable(module=MODULE)
    assert _leftovers() != []
