"""pytest plugin for the Blender cases (``-p bpy_harness``), run by tests/test_addon.py in a
process of their own: bpy may be imported once per process, and Blender's GL context must
not meet the other tests' session context.

Before bpy is imported, Blender's user folders go to a temporary directory; the built
extension zip (VOLRAY_TEST_ZIP, else built now) is installed and enabled once per session;
every test starts and ends with a fresh scene.
"""

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
USER = Path(tempfile.mkdtemp(prefix="volray-blender-user-"))
for var, sub in (("BLENDER_USER_RESOURCES", ""), ("BLENDER_USER_CONFIG", "config"),
                 ("BLENDER_USER_SCRIPTS", "scripts"), ("BLENDER_USER_DATAFILES", "datafiles"),
                 ("BLENDER_USER_EXTENSIONS", "extensions")):
    os.environ[var] = str(USER / sub)

import bpy  # noqa: E402 (only now: Blender reads the folders above when it starts)
import gpu  # noqa: E402

gpu.init()  # GPUOffScreen, textures and shaders in background mode
MODULE = "bl_ext.user_default.volray"
EXTENSION_SITE = USER / "extensions" / ".local" / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"


def pytest_unconfigure(config: pytest.Config) -> None:
    shutil.rmtree(USER, ignore_errors=True)


def _zip() -> Path:
    if os.environ.get("VOLRAY_TEST_ZIP"):
        return Path(os.environ["VOLRAY_TEST_ZIP"])
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py")], check=True,
                         capture_output=True, text=True).stdout
    return Path(out.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def volray():
    """The installed, enabled extension package (bl_ext.user_default.volray)."""
    result = bpy.ops.extensions.package_install_files(filepath=str(_zip()), repo="user_default",
                                                      enable_on_install=True)
    assert result == {"FINISHED"}, result
    # this venv has its own moderngl: put the extension's wheels first, as in a real Blender
    assert "moderngl" not in sys.modules
    sys.path.insert(0, str(EXTENSION_SITE))
    import importlib

    return importlib.import_module(MODULE)


@pytest.fixture(autouse=True)
def fresh_scene(volray):
    bpy.ops.wm.read_homefile(app_template="")
    yield
    bpy.ops.wm.read_homefile(app_template="")


@pytest.fixture
def core_render(volray):
    """The core's own image: Raycaster.render on the add-on's GL thread (the only thread here
    that may own a standalone context without unbinding Blender's)."""

    def render(volume, tf, camera, size, settings=None, depth=None):
        settings = settings or volray.core.RenderSettings()
        return volray.addon.worker._get().call(
            lambda w: w.raycaster().render(volume, tf, camera, size, settings, depth))

    return render


@pytest.fixture
def raw_volume(tmp_path, volray):
    """A 48 x 32 x 24 uint8 raw file with a blob off-centre in x, y and z (so a flipped axis
    shows), and its Volume as the core reads it."""
    import numpy as np

    w, h, d = 48, 32, 24
    z, y, x = np.meshgrid(np.linspace(0, 1, d), np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    blob = np.exp(-((x - 0.7) ** 2 + (y - 0.35) ** 2 + (z - 0.6) ** 2) / 0.04)
    shell = np.exp(-((x - 0.3) ** 2 + (y - 0.6) ** 2 + (z - 0.4) ** 2) / 0.01)
    data = np.clip(255 * np.maximum(blob, 0.8 * shell), 0, 255).astype(np.uint8)
    path = tmp_path / "data" / "blob.raw"
    path.parent.mkdir()
    data.tofile(path)
    return path, volray.core.open_volume(path, dims=(w, h, d), dtype="uint8")
