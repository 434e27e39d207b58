"""The pictures of docs/LIGHTING.md: each shared volume (../shared/volumes) unlit and lit
(Blinn-Phong and Gooch, the headlight), and its first render with no transfer function given
(core.histogram.first_look's window and TF, core.framing.framing_camera), and the lit
iso-surface s = ISO of that window in the TF's colour there, as small PNGs in docs/images/. Run: .venv/bin/python tools/make_light_images.py [VOLUMES_FOLDER]"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import RenderSettings  # noqa: E402
from core.framing import framing_camera  # noqa: E402
from core.gpu import Raycaster  # noqa: E402
from core.histogram import first_look  # noqa: E402
from core.io import open_volume  # noqa: E402
from core.lighting import Shading  # noqa: E402
from core.output import over, write_image  # noqa: E402
from core.request import make_request  # noqa: E402

VOLUMES = {  # file name -> (image name, reader hints)
    "HeadMRVolume.mhd": ("head", {}),
    "Daisy.pvm": ("daisy", {}),
    "hydrogenatom.raw": ("hydrogen", {"dims": (128, 128, 128), "dtype": "uint8"}),
    "Bucky.pvm": ("bucky", {}),
}
SIZE = (256, 256)
SETTINGS = RenderSettings(rays=2, samples=512)
BACKGROUND = np.array([0.06, 0.065, 0.08, 1.0])
LOOKS = {"unlit": Shading(), "phong": Shading(model="phong"), "gooch": Shading(model="gooch")}  # Shading(): unlit whatever the settings say
ISO = 0.5  # windowed s: half-way up the first look's window


def main() -> None:
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT.parent / "shared" / "volumes"
    out = ROOT / "docs" / "images"
    with Raycaster() as raycaster:
        for file_name, (name, hints) in VOLUMES.items():
            path = folder / file_name
            if not path.is_file():
                print(f"{path}: absent, skipped")
                continue
            volume = open_volume(path, **hints)
            look = first_look(volume)
            tf = look.transfer_function
            camera = framing_camera(volume, tf, look.window)
            for label, shading in LOOKS.items():
                image = raycaster.render(volume, tf, camera, SIZE, SETTINGS, window=look.window, shading=shading)
                print(write_image(out / f"{name}-{label}.png", over(image, BACKGROUND)))
            colour = tuple(tf.rgba(np.array([ISO]))[0, :3])
            request = make_request(volume, None, camera, SETTINGS.replace(iso=ISO), window=look.window,
                                   shading=LOOKS["phong"])
            image, _ = raycaster.render_isosurface(request, SIZE, colour)
            print(write_image(out / f"{name}-iso.png", over(image, BACKGROUND)))


if __name__ == "__main__":
    main()
