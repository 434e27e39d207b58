"""The Blender add-on. The extension zip is built and validated here; the cases that need
Blender (tests/blender/case_*.py) run in one bpy process per file, because bpy may be imported
once per process and Blender's GL context must not meet this process's ``gl_context``.
"""

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLENDER_CASES = sorted((ROOT / "tests" / "blender").glob("case_*.py"))
PLATFORMS = {"linux-x64": "linux", "windows-x64": "win_amd64", "macos-arm64": "arm64", "macos-x64": "macosx_10"}


@pytest.fixture(scope="session")
def extension_zip() -> Path:
    """tools/build_extension.py --check: the zip, built and validated by blender_ext.py."""
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--check"],
                            capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Success parsing TOML" in result.stdout  # blender_ext.py validate
    path = Path(result.stdout.strip().splitlines()[-1])
    assert path.is_file()
    return path


def test_manifest_names_wheels_for_every_platform_and_python():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert (manifest["schema_version"], manifest["id"], manifest["type"]) == ("1.0.0", "volray", "add-on")
    assert manifest["blender_version_min"] == "4.2.0"
    assert set(manifest["platforms"]) == set(PLATFORMS)
    wheels = [Path(w).name for w in manifest["wheels"]]
    for package in ("moderngl", "glcontext"):
        assert len({w.split("-")[1] for w in wheels if w.startswith(package + "-")}) == 1  # one pinned version
        for python in ("cp311", "cp313"):
            for platform, tag in PLATFORMS.items():
                assert any(w.startswith(package + "-") and f"-{python}-" in w and tag in w for w in wheels), \
                    (package, python, platform)
    assert not any(w.startswith("numpy") for w in wheels)  # Blender's own


def test_zip_holds_the_extension_and_nothing_else(extension_zip):
    names = zipfile.ZipFile(extension_zip).namelist()
    for needed in ("blender_manifest.toml", "__init__.py", "addon/__init__.py", "addon/shaders/raycast.glsl",
                   "core/__init__.py", "core/gpu/raycaster.py"):
        assert needed in names
    assert sum(n.startswith("wheels/") for n in names) == 16
    for excluded in (".venv/", "tests/", "docs/", "tools/", ".git/", "pyproject.toml", "__pycache__/"):
        assert not any(n.startswith(excluded) or f"/{excluded}" in n for n in names), excluded


@pytest.mark.parametrize("case", BLENDER_CASES, ids=[c.stem for c in BLENDER_CASES])
def test_in_blender(case, extension_zip, tmp_path):
    env = dict(os.environ, VOLRAY_TEST_ZIP=str(extension_zip),
               PYTHONPATH=os.pathsep.join(filter(None, [str(case.parent), os.environ.get("PYTHONPATH")])))
    cmd = [sys.executable, "-m", "pytest", str(case), "-q", "-p", "bpy_harness", "-p", "no:cacheprovider",
           "-o", "python_files=case_*.py", f"--basetemp={tmp_path / 'bpy'}"]
    result = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    # Blender's harmless EGL_BAD_MATCH lines on every start are noise here
    output = "\n".join(line for line in (result.stdout + result.stderr).splitlines() if "EGL_BAD_MATCH" not in line)
    assert result.returncode == 0, output
    print(output.strip().splitlines()[-1])
