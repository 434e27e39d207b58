"""Python environments like Blender's, one per Blender line, to try the extension as a user's
Blender would run it.

    python tools/blender_env.py --line 4.2 SCRIPT [ARGS...]   # runs SCRIPT in that line's environment
    python tools/blender_env.py --line 4.2 --line 5.3         # makes (or finds) them, prints their Pythons
    python tools/blender_env.py --all                         # every line's
    python tools/blender_env.py                               # the lines the tests run (VOLRAY_BLENDER_LINES)

An environment holds only ``bpy`` at the line's release (tools/blender_lines.py) and what ``pip
install bpy`` brings beside it, with numpy at the version that line's Blender bundles: bpy's
requirements (cattrs, Cython, numpy, requests, zstandard) are the modules Blender ships in its
own Python, and OpenImageIO and openvdb live inside the bpy package, as in Blender's folder.
Nothing of the development environment is there: no moderngl, pydicom, tifffile or nibabel,
which the extension must bring as wheels. Each is made once, from the line's CPython (see
``interpreter``), as ~/.cache/volray/bpy-env-<bpy>-py<X.Y> (VOLRAY_ENV_ROOT overrides
~/.cache/volray), and reused; make one anew by deleting its folder.

pytest, to run the Blender case files there, is not installed into an environment: it lives in
~/.cache/volray/testtools-py<X.Y> (``pip install --target``), put on PYTHONPATH, so the
environment stays what Blender ships and the extension's wheels go first on sys.path.

SCRIPT runs with tools/ on sys.path (``import blender_session`` installs the zip into a
Blender whose user folders are temporary).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from blender_lines import Line, line, selected

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ROOT / "tools"
CASES = ROOT / "tests" / "blender"
# modules that must not be importable before the extension is installed
NOT_IN_BLENDER = ("moderngl", "glcontext", "pydicom", "tifffile", "nibabel", "nrrd", "packaging")
DONE = "volray-env-complete"  # written last, with pip freeze: the environment is whole


def cache_root() -> Path:
    override = os.environ.get("VOLRAY_ENV_ROOT")
    return Path(override) if override else Path.home() / ".cache" / "volray"


def env_dir(known: Line) -> Path:
    return cache_root() / f"bpy-env-{known.bpy}-py{known.python}"  # a venv is tied to its interpreter


def env_python(folder: Path) -> Path:
    return folder / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def clean_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default os.environ) without what would let the development environment's
    packages in (PYTHONPATH, a virtual environment, the user's site-packages)."""
    environment = {k: v for k, v in (env or os.environ).items()
                   if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    environment["PYTHONNOUSERSITE"] = "1"
    return environment


def _real_interpreter(candidate: str, python: str) -> Path | None:
    """The interpreter binary behind ``candidate`` (a pyenv shim, a venv's python) if it runs
    CPython ``python``, else None."""
    probe = "import sys; print('%d.%d' % sys.version_info[:2]); print(getattr(sys, '_base_executable', sys.executable))"
    try:
        found = subprocess.run([candidate, "-c", probe], capture_output=True, text=True, timeout=60,
                               env=clean_environment())
    except (OSError, subprocess.TimeoutExpired):
        return None
    lines = found.stdout.split()
    return Path(lines[1]) if found.returncode == 0 and len(lines) == 2 and lines[0] == python else None


def _pyenv_root() -> Path:
    if os.environ.get("PYENV_ROOT"):
        return Path(os.environ["PYENV_ROOT"])
    if shutil.which("pyenv"):
        found = subprocess.run(["pyenv", "root"], capture_output=True, text=True)
        if found.returncode == 0 and found.stdout.strip():
            return Path(found.stdout.strip())
    return Path.home() / ".pyenv"


def interpreter(python: str) -> Path:
    """A CPython ``python`` ("3.11") to make environments from: VOLRAY_PYTHON_3_11 (the variable
    for that version), else this interpreter if it is that version, else pyenv's newest of
    that version, else ``python3.11`` on PATH."""
    variable = "VOLRAY_PYTHON_" + python.replace(".", "_")
    candidates = [os.environ.get(variable, "")]
    if f"{sys.version_info[0]}.{sys.version_info[1]}" == python:
        candidates.append(getattr(sys, "_base_executable", sys.executable))
    versions = sorted(_pyenv_root().glob(f"versions/{python}.*/bin/python{python}"),
                      key=lambda p: [int(n) for n in re.findall(r"\d+", p.parents[1].name)], reverse=True)
    candidates += [str(p) for p in versions] + [shutil.which(f"python{python}") or ""]
    for candidate in filter(None, candidates):
        if (found := _real_interpreter(candidate, python)) is not None:
            return found
    raise SystemExit(f"no CPython {python} found: install it (e.g. pyenv install {python}) or set {variable}")


def _pip(python: Path, *args: str) -> None:
    subprocess.run([str(python), "-m", "pip", "--disable-pip-version-check", "install", "--quiet", *args],
                   check=True, env=clean_environment())


def ensure_env(known: Line) -> Path:
    """The Python of ``known``'s environment, made first when it has none (or a broken one)."""
    folder = env_dir(known)
    python = env_python(folder)
    done = folder / DONE
    if done.is_file() and python.is_file():
        return python
    print(f"making a bpy {known.bpy} environment in {folder} (once per line)", flush=True)
    subprocess.run([str(interpreter(known.python)), "-m", "venv", "--clear", str(folder)], check=True,
                   env=clean_environment())
    _pip(python, f"bpy=={known.bpy}", *([f"numpy=={known.numpy}"] if known.numpy else []))
    installed = subprocess.run([str(python), "-m", "pip", "freeze"], check=True, capture_output=True,
                               text=True, env=clean_environment()).stdout
    done.write_text(installed)
    return python


def _pytest_requirement() -> str:
    found = re.search(r"^pytest\b.*$", (ROOT / "requirements-dev.txt").read_text(), re.MULTILINE)
    return found.group(0).strip() if found else "pytest"


def ensure_testtools(known: Line) -> Path:
    """~/.cache/volray/testtools-py<X.Y>: pytest for ``known``'s Python, outside its environment."""
    folder = cache_root() / f"testtools-py{known.python}"
    if (folder / "pytest").is_dir():
        return folder
    print(f"installing pytest for Python {known.python} into {folder}", flush=True)
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=folder.name + "-", dir=folder.parent))
    _pip(ensure_env(known), "--target", str(staging), _pytest_requirement())
    staging.rename(folder)  # whole or not at all
    return folder


def run(known: Line, script: Path, *args: str, env: dict[str, str] | None = None,
        timeout: float = 900) -> subprocess.CompletedProcess:
    """Runs ``script`` in ``known``'s environment (tools/ on its path, nothing else), output captured."""
    python = ensure_env(known)
    environment = clean_environment(env)
    environment["PYTHONPATH"] = str(TOOLS)
    return subprocess.run([str(python), str(script), *args], env=environment, capture_output=True, text=True,
                          timeout=timeout)


def run_case(known: Line, case: Path, zip_path: Path, basetemp: Path, *pytest_args: str,
             timeout: float = 1800) -> subprocess.CompletedProcess:
    """One Blender case file (tests/blender/case_*.py) under pytest in ``known``'s environment,
    in a process of its own, against the extension zip ``zip_path``; output captured."""
    python = ensure_env(known)
    basetemp.parent.mkdir(parents=True, exist_ok=True)  # pytest makes basetemp, not its parents
    environment = clean_environment()
    environment["VOLRAY_TEST_ZIP"] = str(zip_path)
    environment["PYTHONPATH"] = os.pathsep.join([str(CASES), str(ensure_testtools(known))])
    cmd = [str(python), "-m", "pytest", str(case), "-q", "-p", "bpy_harness", "-p", "no:cacheprovider",
           "-o", "python_files=case_*.py", f"--basetemp={basetemp}", *pytest_args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=environment, timeout=timeout)


def without_noise(output: str) -> str:
    """Blender's harmless EGL_BAD_MATCH lines (one on every start) left out."""
    return "\n".join(text for text in output.splitlines() if "EGL_BAD_MATCH" not in text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Make Blender lines' bpy-only environments, or run a script in one.")
    parser.add_argument("--line", action="append", default=[], help="a Blender line, e.g. 4.2 (repeatable)")
    parser.add_argument("--all", action="store_true", help="every line of tools/blender_lines.py")
    parser.add_argument("script", type=Path, nargs="?", help="run this in the (one) line's environment")
    parser.add_argument("args", nargs=argparse.REMAINDER)
    args = parser.parse_args(argv)
    lines = selected("all") if args.all else tuple(line(name) for name in args.line) or selected()
    if args.script is None:
        for known in lines:
            print(f"{known.name} {ensure_env(known)} (pytest: {ensure_testtools(known)})")
        return 0
    if len(lines) != 1:
        parser.error("a script runs in one line's environment")
    result = run(lines[0], args.script, *args.args)
    sys.stdout.write(result.stdout)
    sys.stderr.write(result.stderr)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
