"""Writing rendered images: PNG (8-bit straight alpha), EXR (float premultiplied), NPY."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .bundled import import_bundled
from .errors import SettingsError

FORMATS = (".png", ".exr", ".npy")


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Premultiplied 'over': front composited onto back (images or a background colour)."""
    return front + (1.0 - front[..., 3:4]) * back


def straight_alpha_8bit(premultiplied: np.ndarray) -> np.ndarray:
    """Premultiplied float RGBA to 8-bit straight alpha (what PNG stores)."""
    a = premultiplied[..., 3:4]
    rgb = np.where(a > 1e-6, premultiplied[..., :3] / np.maximum(a, 1e-6), 0.0)
    out = np.concatenate([rgb, a], axis=-1)
    return np.round(np.clip(out, 0.0, 1.0) * 255.0).astype(np.uint8)


def checked_path(path: str | os.PathLike) -> Path:
    """``path`` as a Path an image can be written to (a known format, in a folder that exists),
    else SettingsError naming it: checked before a render, so that a bad name costs none."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise SettingsError(f"{path}: output must end in {', '.join(FORMATS)}")
    if path.parent and not path.parent.exists():
        raise SettingsError(f"{path}: folder {path.parent} does not exist")
    if path.is_dir():
        raise SettingsError(f"{path}: is a folder, not an image file name")
    return path


def write_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Writes a premultiplied RGBA float image (H, W, 4), row 0 at the top."""
    path = checked_path(path)
    suffix = path.suffix.lower()
    image = np.ascontiguousarray(image, dtype=np.float32)
    if suffix == ".npy":
        try:
            np.save(path, image)
        except OSError as e:
            raise SettingsError(f"{path}: cannot write image ({e.strerror or e})") from None
        return path
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        raise SettingsError(f"{os.fsencode(path)!r}: OpenImageIO takes UTF-8 file names only; "
                            "rename it, or write .npy") from None
    oiio = import_bundled("OpenImageIO")

    height, width = image.shape[:2]
    if suffix == ".png":
        pixels, spec = straight_alpha_8bit(image), oiio.ImageSpec(width, height, 4, "uint8")
        spec.attribute("oiio:UnassociatedAlpha", 1)  # we hand over straight alpha already
    else:
        pixels, spec = image, oiio.ImageSpec(width, height, 4, "float")
        spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), spec) or not out.write_image(pixels):
        message = oiio.geterror() or (out.geterror() if out is not None else "")
        raise SettingsError(f"{path}: cannot write image ({message})")
    out.close()
    return path
