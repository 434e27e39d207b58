"""Small test scenes shared by the GL tests, with their float64 references cached per run. The
bench's synthetic scenes (the stability field and the sweeps' TFs) are core/bench/scenes.py;
what the reference models (EXACT) and the image error (rmse) are the bench's, not copies."""

from __future__ import annotations

from functools import cache

import numpy as np

from core import Camera, ControlPoint, RenderSettings, TransferFunction, Volume
from core.bench.metrics import rmse
from core.bench.modes import EXACT
from core.builtin import builtin_volume
from core.reference import render_reference
from core.transfer import peak

__all__ = ["EXACT", "SIZE", "reference", "rmse", "scene", "settings", "sharp_tf", "smooth_tf"]
SIZE = (40, 40)


def settings(**kw) -> RenderSettings:
    """EXACT settings, unlit unless ``kw`` says otherwise: the references these scenes are
    compared with are unshaded emission-absorption."""
    return RenderSettings(**{"shading": "none", **EXACT, **kw})


def sharp_tf() -> TransferFunction:
    """A thin, nearly opaque shell: the case that shows slab artefacts in post-classification."""
    return TransferFunction([ControlPoint(0.0, (0, 0, 0), 0.0), *peak(0.5, 0.02, (1.0, 0.6, 0.2), 0.8),
                             ControlPoint(1.0, (0, 0, 0), 0.0)], name="sharp")


def smooth_tf() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (0.1, 0.2, 0.9), 0.0), ControlPoint(0.5, (0.3, 0.8, 0.4), 0.05),
                             ControlPoint(1.0, (1.0, 0.5, 0.1), 0.3)], name="smooth")


@cache
def sphere() -> Volume:
    return builtin_volume("sphere", dims=(32, 32, 32))


@cache
def marschner_lobb() -> Volume:
    return builtin_volume("marschner-lobb")


def ortho_top() -> Camera:
    """Looks down -z with +y up: +x is to the right of the image, +y at its top."""
    return Camera.orthographic((0.5, 0.5, 3.0), (0.5, 0.5, 0.5), (0.0, 1.0, 0.0), 1.2)


def perspective_oblique() -> Camera:
    return Camera.perspective((1.9, -1.2, 1.5), (0.5, 0.5, 0.5), (0.0, 0.0, 1.0), 35.0)


SCENES = {
    "sphere-sharp-ortho": (sphere, sharp_tf, ortho_top),
    "ml-smooth-perspective": (marschner_lobb, smooth_tf, perspective_oblique),
}


def scene(name: str):
    volume, tf, camera = SCENES[name]
    return volume(), tf(), camera()


@cache
def reference(name: str, compositing: str = "ftb") -> np.ndarray:
    volume, tf, camera = scene(name)
    return render_reference(volume, tf, camera, SIZE, compositing=compositing)
