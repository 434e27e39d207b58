"""The one place that creates an OpenGL context."""

from __future__ import annotations

import os
import sys

from ..errors import VolRayError

REQUIRED_GL = 330


def create_context(backend: str | None = None):
    """A standalone (headless) moderngl context: EGL on Linux unless VOLRAY_GL_BACKEND says
    otherwise, the platform default elsewhere."""
    import moderngl  # heavy and GL-bound: imported only when a context is wanted

    backend = backend or os.environ.get("VOLRAY_GL_BACKEND") or ("egl" if sys.platform.startswith("linux") else None)
    kwargs = {"backend": backend} if backend else {}
    try:
        ctx = moderngl.create_standalone_context(require=REQUIRED_GL, **kwargs)
    except Exception as e:  # moderngl raises bare Exceptions for missing drivers
        raise VolRayError(f"cannot create an OpenGL {REQUIRED_GL // 100}.{REQUIRED_GL % 100 // 10} "
                          f"context (backend {backend or 'default'}): {e}") from None
    return ctx
