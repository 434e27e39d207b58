"""A Python environment like Blender's, to try the extension as a user's Blender would run it.

    python tools/blender_env.py SCRIPT [ARGS...]     # runs SCRIPT in it (prints where it is)

The environment holds only ``bpy`` (the version requirements-dev.txt pins) and what ``pip
install bpy`` brings beside it: bpy's requirements (cattrs, Cython, numpy, requests, zstandard)
are the modules Blender ships in its own Python (bpy's own scripts import cattrs), and
OpenImageIO and openvdb live inside the bpy package, as in Blender's folder. Nothing of the
development environment is there: no moderngl, pydicom, tifffile or nibabel, which the
extension must bring as wheels. It is made once per bpy version under ~/.cache/volray
(VOLRAY_BPY_ENV overrides the folder) and reused; make it anew by deleting that folder.

SCRIPT runs with tools/ on sys.path (``import blender_session`` installs the zip into a
Blender whose user folders are temporary).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ROOT / "tools"
# modules that must not be importable before the extension is installed
NOT_IN_BLENDER = ("moderngl", "glcontext", "pydicom", "tifffile", "nibabel", "nrrd", "packaging")


def bpy_version() -> str:
    """The bpy version requirements-dev.txt pins (``bpy==X``)."""
    found = re.search(r"^bpy==([\w.]+)", (ROOT / "requirements-dev.txt").read_text(), re.MULTILINE)
    if found is None:
        raise SystemExit("requirements-dev.txt pins no bpy==VERSION")
    return found.group(1)


def env_dir(version: str) -> Path:
    override = os.environ.get("VOLRAY_BPY_ENV")
    python = f"py{sys.version_info[0]}.{sys.version_info[1]}"  # a venv is tied to its interpreter
    return Path(override) if override else Path.home() / ".cache" / "volray" / f"bpy-env-{version}-{python}"


def env_python(folder: Path) -> Path:
    return folder / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def clean_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default os.environ) without what would let the development environment's
    packages in (PYTHONPATH, a virtual environment, the user's site-packages)."""
    environment = {k: v for k, v in (env or os.environ).items()
                   if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    environment["PYTHONNOUSERSITE"] = "1"
    return environment


def ensure_env() -> Path:
    """The environment's Python, made first when this bpy version has none (or a broken one)."""
    version = bpy_version()
    folder = env_dir(version)
    python = env_python(folder)
    done = folder / "volray-env-complete"
    if done.is_file() and python.is_file():
        return python
    print(f"making a bpy {version} environment in {folder} (once per bpy version)", flush=True)
    base = getattr(sys, "_base_executable", sys.executable)  # the interpreter, not the dev venv
    subprocess.run([base, "-m", "venv", "--clear", str(folder)], check=True, env=clean_environment())
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", f"bpy=={version}"], check=True,
                   env=clean_environment())
    installed = subprocess.run([str(python), "-m", "pip", "freeze"], check=True, capture_output=True,
                               text=True, env=clean_environment()).stdout
    done.write_text(installed)
    return python


def run(script: Path, *args: str, env: dict[str, str] | None = None, timeout: float = 900) -> subprocess.CompletedProcess:
    """Runs ``script`` in the environment (tools/ on its path, nothing else), output captured."""
    python = ensure_env()
    environment = clean_environment(env)
    environment["PYTHONPATH"] = str(TOOLS)
    return subprocess.run([str(python), str(script), *args], env=environment, capture_output=True, text=True,
                          timeout=timeout)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__)
        return 2
    result = run(Path(argv[0]), *argv[1:])
    sys.stdout.write(result.stdout)
    sys.stderr.write(result.stderr)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
