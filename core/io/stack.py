"""Image stacks: a multi-page TIFF, or numbered 2D slices (TIFF, PNG) in a folder or a glob.

Slices are sorted naturally by the numbers in their names (slice2 before slice10) and read
one at a time into the final array, so a stack costs one array plus one slice.
"""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import check_dims, make_volume, natural_key

SLICE_SUFFIXES = (".tif", ".tiff", ".png")
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def _scalar(path: Path, img: np.ndarray) -> np.ndarray:
    """A 2D slice from (h, w) or (h, w, channels): colour becomes luminance, alpha is dropped."""
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] in (1, 2):
        return img[..., 0]
    if img.ndim == 3 and img.shape[2] in (3, 4):
        luma = img[..., :3] @ _LUMA
        if img.dtype.kind in "ui":
            luma = luma.round()
        return luma.astype(img.dtype)
    raise VolumeFormatError(path, f"an image of shape {img.shape} is not a 2D slice")


def _read_slice(path: Path) -> np.ndarray:
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            img = tifffile.imread(path)
        except Exception as exc:  # tifffile raises many types for a damaged file
            raise VolumeFormatError(path, f"cannot read the TIFF slice: {exc}") from None
        if img.ndim == 3 and img.shape[-1] not in (1, 2, 3, 4):
            raise VolumeFormatError(path, f"a slice file holds {img.shape[0]} pages")
        return _scalar(path, img)
    import OpenImageIO as oiio  # noqa: N813 (its documented name)

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise VolumeFormatError(path, f"cannot read the image: {oiio.geterror() or 'unknown'}")
    try:
        img = inp.read_image(format=oiio.UNKNOWN)  # the file's own type, not float
        error = inp.geterror() if img is None else ""
    finally:
        inp.close()
    if img is None:
        raise VolumeFormatError(path, f"cannot read the image: {error or 'damaged file'}")
    return _scalar(path, np.asarray(img))


def list_slices(path: Path) -> list[Path]:
    """The slice files of a folder or glob pattern, in natural order (no check of content)."""
    if path.is_dir():
        files = [p for p in path.iterdir() if p.is_file() and not p.name.startswith(".")]
    elif path.is_file():  # one image: a volume one slice deep
        files = [path]
    else:
        files = [Path(p) for p in glob.glob(str(path)) if Path(p).is_file()]
    files = [p for p in files if p.suffix.lower() in SLICE_SUFFIXES]
    return sorted(files, key=lambda p: natural_key(str(p)))


def read_stack(path: str | os.PathLike, files: list[Path] | None = None,
               **hints: Any) -> Volume:
    """Open numbered slices (a folder or a glob pattern) as one volume."""
    path = Path(path)
    files = list_slices(path) if files is None else files
    if not files:
        where = "folder" if path.is_dir() else "pattern"
        raise VolumeFormatError(path, f"no TIFF or PNG slices match this {where}"
                                if where == "pattern" else "empty folder: no TIFF, PNG or "
                                "DICOM slices in it")
    if len(files) == 1 and files[0].suffix.lower() in (".tif", ".tiff"):
        return read_tiff(files[0], **hints)
    first = _read_slice(files[0])
    check_dims(files[0], (first.shape[1], first.shape[0], len(files)))
    data = np.empty((len(files), *first.shape), dtype=first.dtype)
    data[0] = first
    for k, f in enumerate(files[1:], 1):
        img = _read_slice(f)
        if img.shape != first.shape or img.dtype != first.dtype:
            raise VolumeFormatError(
                f, f"mixed slices: this one is {img.shape[1]}x{img.shape[0]} {img.dtype}, "
                f"{files[0].name} is {first.shape[1]}x{first.shape[0]} {first.dtype}")
        data[k] = img
    return make_volume(path, data, (1.0, 1.0, 1.0), "stack", hints, slices=len(files),
                       first_slice=files[0].name, last_slice=files[-1].name)


def read_tiff(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a (multi-page) TIFF; contiguous uncompressed pages are memory-mapped."""
    import tifffile

    path = Path(path)
    try:
        with tifffile.TiffFile(path) as tif:
            if not tif.series:
                raise VolumeFormatError(path, "the TIFF holds no image")
            if len(tif.series) > 1:
                shapes = ", ".join("x".join(map(str, s.shape[::-1])) for s in tif.series[:4])
                raise VolumeFormatError(path, f"mixed page sizes or types ({shapes}): "
                                        "not one volume")
            series = tif.series[0]
            shape, axes = series.shape, series.axes
            offset = series.dataoffset
            dtype = series.dtype.newbyteorder(tif.byteorder)
            spacing = _tiff_spacing(tif)
            data = None if offset is not None else series.asarray()
    except VolumeFormatError:
        raise
    except Exception as exc:  # tifffile raises many types (TiffFileError, ValueError, ...)
        raise VolumeFormatError(path, f"cannot read the TIFF: {exc}") from None
    if data is None:  # uncompressed and contiguous: map it
        data = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape)
    if "S" in axes and data.shape[axes.index("S")] > 1:  # colour samples: luminance
        data = np.moveaxis(data, axes.index("S"), -1)
        axes = axes.replace("S", "")
        flat = data.reshape(-1, *data.shape[-3:])
        data = np.stack([_scalar(path, s) for s in flat]).reshape(data.shape[:-1])
    keep = [i for i, a in enumerate(axes) if a in "YX" or data.shape[i] > 1]
    data = data.reshape([data.shape[i] for i in keep]) if len(keep) != data.ndim else data
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3:
        raise VolumeFormatError(path, f"the TIFF is {data.ndim}D (axes {axes}), "
                                "not one 3D volume")
    check_dims(path, data.shape[::-1])
    return make_volume(path, data, spacing, "tiff", hints, pages=int(data.shape[0]))


def _tiff_spacing(tif: Any) -> tuple[float, float, float]:
    """ImageJ's spacing (x, y from the resolution tags, z from 'spacing'), else 1 1 1.

    Plain resolution tags are ignored: 72 dpi is a common default that says nothing about
    voxels, and without a z spacing in the same unit the aspect ratio would be wrong.
    """
    meta = tif.imagej_metadata or {}
    if "spacing" not in meta:
        return (1.0, 1.0, 1.0)
    page = tif.pages[0]
    out = []
    for tag in ("XResolution", "YResolution"):
        value = page.tags.get(tag)
        num, den = value.value if value is not None else (1, 1)
        out.append(den / num if num else 1.0)
    return (out[0], out[1], float(meta["spacing"]))
