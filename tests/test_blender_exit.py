"""Blender quits cleanly in the Blender lines: tests/blender/case_exit.py (child Blenders that load
a saved .blend, draw the overlay into a GPUOffScreen and/or render an animation with VOLRAY or a
Cycles composite, then return) run in each selected line's bpy-only environment (the oldest and
the newest line unless VOLRAY_BLENDER_LINES says otherwise) against that Python's zip."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "tests" / "blender" / "case_exit.py"
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(CASE.parent))
import blender_lines  # noqa: E402
import build_extension  # noqa: E402
from case_exit import CONTROL  # noqa: E402

CACHE = Path.home() / ".cache" / "volray"


def selected_lines() -> tuple[blender_lines.Line, ...]:
    """VOLRAY_BLENDER_LINES ("4.2,5.0" or "all"), else the oldest and the newest line."""
    spec = os.environ.get("VOLRAY_BLENDER_LINES", "").strip()
    if spec == "all":
        return blender_lines.LINES
    return tuple(blender_lines.line(name.strip()) for name in spec.split(",") if name.strip()) or \
        (blender_lines.LINES[0], blender_lines.LINES[-1])


LINES = selected_lines()


def line_python(known: blender_lines.Line) -> Path:
    """The Python of ``known``'s bpy-only environment (the one place that says where it is)."""
    return CACHE / f"bpy-env-{known.bpy}-py{known.python}" / "bin" / "python"


def _environment(known: blender_lines.Line) -> dict[str, str]:
    """Nothing of this environment but pytest for the line's Python (tests/blender on the path)."""
    environment = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    environment["PYTHONNOUSERSITE"] = "1"
    environment["PYTHONPATH"] = os.pathsep.join([str(CASE.parent), str(CACHE / f"testtools-py{known.python}")])
    return environment


@pytest.fixture(scope="module")
def zips() -> dict[str, Path]:
    return build_extension.build()


@pytest.mark.parametrize("known", LINES, ids=[known.name for known in LINES])
def test_blender_quits_cleanly(known, zips, tmp_path):
    python = line_python(known)
    if not python.is_file():
        pytest.skip(f"no bpy {known.bpy} environment at {python.parent.parent} (tools/blender_env.py makes it)")
    environment = _environment(known)
    # the exit status of a process that registered a property callback without VolRay: 0, but
    # SIGSEGV in bpy 4.2 (see case_exit.py); the harness's own process ends the same way
    control = subprocess.run([str(python), "-c", CONTROL], env=environment, capture_output=True, timeout=600)
    report = tmp_path / "report.xml"
    result = subprocess.run([str(python), "-m", "pytest", str(CASE), "-q", "-s", "-p", "bpy_harness",
                             "-p", "no:cacheprovider", "-o", "python_files=case_*.py", f"--junitxml={report}",
                             f"--basetemp={tmp_path / 'bpy'}"], cwd=ROOT, capture_output=True, text=True,
                            env=dict(environment, VOLRAY_TEST_ZIP=str(zips[known.python])), timeout=1800)
    output = result.stdout + result.stderr
    suite = ElementTree.parse(report).getroot().find("testsuite")
    counts = {k: int(suite.get(k)) for k in ("tests", "failures", "errors", "skipped")}
    assert counts == {"tests": 5, "failures": 0, "errors": 0, "skipped": 0}, output
    assert result.returncode == control.returncode, output
    print("\n".join(line for line in result.stdout.splitlines() if "the process ended" in line))
