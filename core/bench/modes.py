"""Names of the render modes the report compares, and the settings each one stands for."""

from __future__ import annotations

from ..settings import RenderSettings
from .config import render_settings

# What the float64 reference models: one ray through the pixel centre, no dithering, no early
# termination (termination at 0.99 alone may cost up to 0.01 per pixel).
EXACT = {"rays": 1, "jitter": False, "coherence": False, "termination": 1.0}
EXACT_TEXT = "rays=1, jitter off, coherence off, no early termination"  # EXACT, for the report


def label(classification: str, opacity: str = "exp") -> str:
    return classification + ("+taylor" if opacity == "taylor" else "")


def exact_settings(classification: str, opacity: str, samples: int, **extra) -> RenderSettings:
    return render_settings(classification=classification, opacity=opacity, samples=samples, **{**EXACT, **extra})
