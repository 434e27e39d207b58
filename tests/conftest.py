"""Shared fixtures. One function creates every GL context (core.gpu.create_context); each GL
test is checked for a clean ctx.error before and after it. Where no GL context can be made
(no driver, no display, no EGL), GL tests skip with the reason instead of erroring: whether a
context can be made is probed once, in a subprocess, since a failing driver may crash the
process that asks (as pygfx's test suite does)."""

from __future__ import annotations

import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_VOLUMES = ROOT.parent / "shared" / "volumes"
PROBE = "from core.gpu import create_context; create_context().release()"
PROBE_TIMEOUT_S = 120


@cache
def gl_unavailable() -> str | None:
    """None where a GL context can be made here, else why not (one line)."""
    try:
        probe = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True,
                               timeout=PROBE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return f"creating an OpenGL context took over {PROBE_TIMEOUT_S} s"
    if probe.returncode == 0:
        return None
    lines = (probe.stderr or probe.stdout).strip().splitlines()
    return "no OpenGL context: " + (lines[-1] if lines else f"the probe exited with {probe.returncode}")


def require_gl() -> None:
    """Skips the calling test where no GL context can be made."""
    reason = gl_unavailable()
    if reason:
        pytest.skip(reason)


@pytest.fixture(scope="session")
def gl_context():
    require_gl()
    from core.gpu import create_context

    ctx = create_context()
    yield ctx
    ctx.release()


@pytest.fixture(scope="session")
def raycaster(gl_context):
    from core.gpu import Raycaster

    rc = Raycaster(gl_context)
    yield rc
    rc.release()


@pytest.fixture
def gl(raycaster):
    """The session ray caster, its context current for the test (a test may have made and
    dropped contexts of its own), with GL errors checked around the test."""
    raycaster.make_current()
    assert raycaster.ctx.error == "GL_NO_ERROR"
    yield raycaster
    assert raycaster.ctx.error == "GL_NO_ERROR"


@pytest.fixture
def shared_volumes() -> Path:
    if not SHARED_VOLUMES.is_dir():
        pytest.skip(f"real data folder {SHARED_VOLUMES} is absent")
    return SHARED_VOLUMES
