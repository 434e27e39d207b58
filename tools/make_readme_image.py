"""Renders the README's picture: the default volume, transfer function and camera of
`python -m core render`, lit by the headlight (Blinn-Phong, core.lighting's defaults),
composited over a dark background. Run: .venv/bin/python tools/make_readme_image.py"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import RenderSettings, default_camera, default_transfer_function  # noqa: E402
from core.builtin import builtin_volume  # noqa: E402
from core.gpu import Raycaster  # noqa: E402
from core.lighting import Shading  # noqa: E402
from core.output import over, write_image  # noqa: E402


def main() -> None:
    volume = builtin_volume("marschner-lobb")
    with Raycaster() as raycaster:
        image = raycaster.render(volume, default_transfer_function(), default_camera(volume.extent),
                                 (640, 480), RenderSettings(rays=4, samples=1024),
                                 shading=Shading(model="phong"))
    background = np.array([0.06, 0.065, 0.08, 1.0])
    print(write_image(ROOT / "docs" / "images" / "default.png", over(image, background)))


if __name__ == "__main__":
    main()
