"""Shared fixtures. One function creates every GL context (core.gpu.create_context); each GL
test is checked for a clean ctx.error before and after it."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_VOLUMES = ROOT.parent / "shared" / "volumes"


@pytest.fixture(scope="session")
def gl_context():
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
    """The session ray caster, with GL errors checked around the test."""
    assert raycaster.ctx.error == "GL_NO_ERROR"
    yield raycaster
    assert raycaster.ctx.error == "GL_NO_ERROR"


@pytest.fixture
def shared_volumes() -> Path:
    if not SHARED_VOLUMES.is_dir():
        pytest.skip(f"real data folder {SHARED_VOLUMES} is absent")
    return SHARED_VOLUMES
