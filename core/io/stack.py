"""Image stacks: a multi-page TIFF, or numbered 2D slices (TIFF, PNG) in a folder or a glob.

Slices are sorted naturally by the numbers in their names (slice2 before slice10) and read
one at a time into the final array, so a stack costs one array plus one slice.
"""

from __future__ import annotations

import glob
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..bundled import import_bundled
from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import MAX_CHANNELS, Channel, Volume
from ._common import (
    check_dims,
    check_spacing,
    make_volume,
    natural_key,
    one_line,
    printable,
    regular_file,
    time_point,
)
from .header import VolumeHeader

SLICE_SUFFIXES = (".tif", ".tiff", ".png")
# OpenImageIO's type names -> NumPy's (what read_image(format=UNKNOWN) returns)
_OIIO_TYPES = {"uint8": "u1", "int8": "i1", "uint16": "u2", "int16": "i2", "uint32": "u4",
               "int32": "i4", "half": "f2", "float": "f4", "double": "f8"}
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


def _slice_spec(path: Path) -> tuple[int, int, int, np.dtype]:
    """(height, width, channels, type) of a slice image, from its header alone."""
    regular_file(path)
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            with _TiffLog() as log, tifffile.TiffFile(path) as tif:
                page = tif.pages[0]
                shape, dtype, pages = page.shape, page.dtype, len(tif.pages)
            log.check(path)
        except VolumeFormatError:
            raise
        except Exception as exc:  # tifffile raises many types for a damaged file
            raise VolumeFormatError(path, f"cannot read the TIFF slice: {one_line(exc)}") from None
        if pages > 1:
            raise VolumeFormatError(path, f"a slice file holds {pages} pages")
        channels = shape[2] if len(shape) == 3 else 1
        return int(shape[0]), int(shape[1]), int(channels), np.dtype(dtype)
    oiio = import_bundled("OpenImageIO")

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise VolumeFormatError(path, f"cannot read the image: {one_line(oiio.geterror()) or 'unknown'}")
    try:
        spec = inp.spec()
        kind = _OIIO_TYPES.get(str(spec.format))
        height, width, channels = spec.height, spec.width, spec.nchannels
    finally:
        inp.close()
    if kind is None:
        raise VolumeFormatError(path, f"unsupported pixel type {spec.format}")
    return int(height), int(width), int(channels), np.dtype(kind)


def _read_slice(path: Path) -> np.ndarray:
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            with _TiffLog() as log:
                img = tifffile.imread(path)
            log.check(path)
        except VolumeFormatError:
            raise
        except Exception as exc:  # tifffile raises many types for a damaged file
            raise VolumeFormatError(path, f"cannot read the TIFF slice: {one_line(exc)}") from None
        if img.ndim == 3 and img.shape[-1] not in (1, 2, 3, 4):
            raise VolumeFormatError(path, f"a slice file holds {img.shape[0]} pages")
        return _scalar(path, img)
    oiio = import_bundled("OpenImageIO")

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise VolumeFormatError(path, f"cannot read the image: {one_line(oiio.geterror()) or 'unknown'}")
    try:
        img = inp.read_image(format=oiio.UNKNOWN)  # the file's own type, not float
        error = inp.geterror() if img is None else ""
    finally:
        inp.close()
    if img is None:
        raise VolumeFormatError(path, f"cannot read the image: {one_line(error) or 'damaged file'}")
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


def read_stack_header(path: str | os.PathLike, files: list[Path] | None = None,
                      **hints: Any) -> VolumeHeader:
    """The header of a stack of slices, from the first slice's image header and their count;
    no pixels are read."""
    path = Path(path)
    files = list_slices(path) if files is None else files
    if not files:
        raise VolumeFormatError(path, "no TIFF or PNG slices match this pattern"
                                if not path.is_dir() else "empty folder: no TIFF, PNG or "
                                "DICOM slices in it")
    if len(files) == 1 and files[0].suffix.lower() in (".tif", ".tiff"):
        return read_tiff_header(files[0], **hints)
    height, width, channels, dtype = _slice_spec(files[0])
    dims = check_dims(files[0], (width, height, len(files)))
    check_claim(files[0], height * width * channels * dtype.itemsize, "one slice")
    spacing = check_spacing(path, hints.get("spacing") or (1.0, 1.0, 1.0))
    meta = {"slices": len(files), "first_slice": files[0].name, "last_slice": files[-1].name}
    return VolumeHeader(path, "stack", dims, dtype, spacing,
                        len(files) * height * width * dtype.itemsize, meta)


def read_stack(path: str | os.PathLike, files: list[Path] | None = None,
               **hints: Any) -> Volume:
    """Open numbered slices (a folder or a glob pattern) as one volume; the budget is
    checked for all slices (their count times the first one's size) before any is read."""
    path = Path(path)
    files = list_slices(path) if files is None else files
    if len(files) == 1 and files[0].suffix.lower() in (".tif", ".tiff"):
        return read_tiff(files[0], **hints)
    header = read_stack_header(path, files, **hints)
    check_claim(path, header.claimed_bytes, f"{len(files)} slices")
    first = _read_slice(files[0])
    if first.shape != header.dims[1::-1]:
        raise VolumeFormatError(files[0], f"the image is {first.shape[1]}x{first.shape[0]}, "
                                f"its header says {header.dims[0]}x{header.dims[1]}")
    data = np.empty((len(files), *first.shape), dtype=first.dtype)
    data[0] = first
    for k, f in enumerate(files[1:], 1):
        img = _read_slice(f)
        if img.shape != first.shape or img.dtype != first.dtype:
            raise VolumeFormatError(
                f, f"mixed slices: this one is {img.shape[1]}x{img.shape[0]} {img.dtype}, "
                f"{files[0].name} is {first.shape[1]}x{first.shape[0]} {first.dtype}")
        data[k] = img
    return make_volume(path, data, header.spacing, "stack", hints, **header.metadata)


class _TiffLog(logging.Handler):
    """Collects what tifffile logs (it logs damage as warnings and reads on): while
    installed, nothing reaches the terminal; ``check`` turns damage into one error."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())

    def __enter__(self) -> _TiffLog:
        logger = logging.getLogger("tifffile")
        self._propagate, logger.propagate = logger.propagate, False
        logger.addHandler(self)
        return self

    def __exit__(self, *exc: object) -> None:
        logger = logging.getLogger("tifffile")
        logger.removeHandler(self)
        logger.propagate = self._propagate

    def check(self, path: Path) -> None:
        damage = [m for m in self.messages if "invalid" in m or "failed" in m]
        if damage:  # e.g. pages cut off: reading on would return part of the volume
            raise VolumeFormatError(path, f"damaged TIFF: {one_line(damage[0])}")


def _tiff_series(path: Path, tif: Any) -> tuple[tuple[int, ...], str, np.dtype]:
    """(shape, axes, dtype) of the one image series of a TIFF."""
    if not tif.series:
        raise VolumeFormatError(path, "the TIFF holds no image")
    if len(tif.series) > 1:
        shapes = ", ".join("x".join(map(str, s.shape[::-1])) for s in tif.series[:4])
        raise VolumeFormatError(path, f"mixed page sizes or types ({shapes}): not one volume")
    series = tif.series[0]
    return tuple(series.shape), series.axes, series.dtype.newbyteorder(tif.byteorder)


def _check_segments(path: Path, series: Any, size: int) -> None:
    """Every strip or tile of the series' pages lies within the file: the decoder allocates
    what a byte count claims, and one damaged count can claim far more than the file holds."""
    for page in series.pages:
        if page is None:
            continue
        for start, count in zip(page.dataoffsets, page.databytecounts, strict=False):
            if start + count > size:
                raise VolumeFormatError(path, f"a page claims bytes {start}..{start + count} of a "
                                        f"{size}-byte file (damaged or truncated)")


def _channel_count(shape: tuple[int, ...], axes: str) -> int:
    """The channels of a TIFF series: its C axis (ImageJ hyperstacks, OME-TIFF) where the other
    axes make a volume (a time axis aside); a C axis beside Y and X alone is the depth (tifffile writes a z-stack
    without axes as ImageJ channels)."""
    if "C" not in axes:
        return 1
    others = [n for n, a in zip(shape, axes, strict=True) if a in "YX" or (a not in "SCT" and n > 1)]
    return shape[axes.index("C")] if len(others) == 3 else 1


def _tiff_dims(path: Path, shape: tuple[int, ...], axes: str) -> tuple[int, int, int]:
    """(W, H, D) of a TIFF series: colour samples become one value, a channel axis
    (:func:`_channel_count`) the volume's channels, size-1 axes and the time axis (one time
    point is read) go."""
    channels = "C" if _channel_count(shape, axes) > 1 else ""
    sizes = [n for n, a in zip(shape, axes, strict=True) if a in "YX" or (a not in "ST" + channels and n > 1)]
    if len(sizes) == 2:
        sizes = [1, *sizes]
    if len(sizes) != 3:
        raise VolumeFormatError(path, f"the TIFF is {len(sizes)}D (axes {axes}), "
                                "not one 3D volume")
    return check_dims(path, sizes[::-1])


def read_tiff_header(path: str | os.PathLike, **hints: Any) -> VolumeHeader:
    """The header of a (multi-page) TIFF: its page headers, no pixels."""
    import tifffile

    path = Path(path)
    regular_file(path)
    try:
        with _TiffLog() as log, tifffile.TiffFile(path) as tif:
            shape, axes, dtype = _tiff_series(path, tif)
            spacing = _tiff_spacing(tif)
            pages = len(tif.pages)
            count = _channel_count(shape, axes)
            channels = _tiff_channels(tif, count) if count > 1 else ()
        log.check(path)
    except VolumeFormatError:
        raise
    except Exception as exc:  # tifffile raises many types (TiffFileError, ValueError, ...)
        raise VolumeFormatError(path, f"cannot read the TIFF: {one_line(exc)}") from None
    dims = _tiff_dims(path, shape, axes)
    spacing = check_spacing(path, hints["spacing"] if hints.get("spacing") is not None
                            else spacing)
    if len(channels) > MAX_CHANNELS:
        raise VolumeFormatError(path, f"the TIFF has {len(channels)} channels; a volume holds 1..{MAX_CHANNELS}")
    meta: dict[str, Any] = {"pages": pages}
    points = shape[axes.index("T")] if "T" in axes else 1
    if points > 1:
        meta.update(time_index=time_point(path, hints.get("time_index", 0), points), time_points=points)
    # what tifffile decodes of one time point, samples and all
    claimed = int(np.prod(shape)) // points * dtype.itemsize
    return VolumeHeader(path, "tiff", dims, dtype, spacing, claimed, meta, channels=channels)


def _time_pages(shape: tuple[int, ...], axes: str, time_index: int) -> list[int]:
    """The page numbers of one time point of a series whose pages run over the axes before Y
    in C order (T among them)."""
    page_shape = shape[:axes.index("Y")]
    numbers = np.arange(int(np.prod(page_shape))).reshape(page_shape)
    return [int(n) for n in np.take(numbers, time_index, axis=axes.index("T")).ravel()]


def read_tiff(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a (multi-page) TIFF; contiguous uncompressed pages are memory-mapped. The claim
    (the series' shape) is checked against the budget before any page is decoded."""
    import tifffile

    path = Path(path)
    header = read_tiff_header(path, **hints)
    check_claim(path, header.claimed_bytes, "the TIFF's pages")
    time_index = header.metadata.get("time_index")
    try:
        with _TiffLog() as log, tifffile.TiffFile(path) as tif:
            shape, axes, dtype = _tiff_series(path, tif)
            offset = tif.series[0].dataoffset
            if offset is None:
                _check_segments(path, tif.series[0], regular_file(path).st_size)
                if time_index is None:
                    data = tif.series[0].asarray()
                else:  # the pages of one time point only
                    keep = tuple(n for n, a in zip(shape, axes, strict=True) if a != "T")
                    data = tif.series[0].asarray(key=_time_pages(shape, axes, time_index)).reshape(keep)
            else:
                data = None
        log.check(path)
    except VolumeFormatError:
        raise
    except Exception as exc:  # tifffile raises many types (TiffFileError, ValueError, ...)
        raise VolumeFormatError(path, f"cannot read the TIFF: {one_line(exc)}") from None
    if data is None:  # uncompressed and contiguous: map it
        need, size = int(np.prod(shape)) * dtype.itemsize, regular_file(path).st_size
        if offset + need > size:
            raise VolumeFormatError(path, f"truncated: the pages need {need} bytes from byte "
                                    f"{offset}, the file has {max(size - offset, 0)}")
        data = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape)
        if time_index is not None:  # a view of one time point
            data = data[(slice(None),) * axes.index("T") + (time_index,)]
    if time_index is not None:
        axes = axes.replace("T", "")
    if "S" in axes and data.shape[axes.index("S")] > 1:  # colour samples: luminance
        data = np.moveaxis(data, axes.index("S"), -1)
        axes = axes.replace("S", "")
        flat = data.reshape(-1, *data.shape[-3:])
        data = np.stack([_scalar(path, s) for s in flat]).reshape(data.shape[:-1])
    w, h, d = header.dims
    if header.channels:
        data = np.moveaxis(data, axes.index("C"), -1).reshape(d, h, w, len(header.channels))
    else:
        data = data.reshape(d, h, w)
    return make_volume(path, data, header.spacing, "tiff", hints, channels=header.channels or None,
                       **{**header.metadata, "pages": d})


def _tiff_channels(tif: Any, count: int) -> tuple[Channel, ...]:
    """The channels of a TIFF's channel axis, named and coloured as its OME metadata (Channel
    Name, Color) or its ImageJ metadata (the first planes' Labels, the LUTs' brightest entry)
    say, else numbered."""
    names: list[str | None] = [None] * count
    colours: list[tuple[float, float, float] | None] = [None] * count
    if tif.is_ome and tif.ome_metadata:
        for index, (name, colour) in enumerate(_ome_channels(tif.ome_metadata)[:count]):
            names[index], colours[index] = name, colour
    meta = tif.imagej_metadata or {}
    labels = meta.get("Labels")
    if isinstance(labels, (list, tuple)) and len(labels) >= count:
        names = [n or (str(labels[i]) if labels[i] else None) for i, n in enumerate(names)]
    luts = meta.get("LUTs")
    if isinstance(luts, (list, tuple)) and len(luts) == count:
        for index, lut in enumerate(luts):
            lut = np.asarray(lut, dtype=np.float64)
            if colours[index] is None and lut.ndim == 2 and lut.shape[0] == 3 and lut.max() > 0:
                colours[index] = tuple(float(v) for v in lut[:, -1] / 255.0)
    return tuple(Channel(printable(name) if name else f"channel {i + 1}", color=colour)
                 for i, (name, colour) in enumerate(zip(names, colours, strict=True)))


def _ome_channels(xml: str) -> list[tuple[str | None, tuple[float, float, float] | None]]:
    """(name, colour) of each Channel of an OME-XML document's first image (Color: a signed
    32-bit RGBA integer)."""
    import xml.etree.ElementTree as ElementTree

    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError:
        return []
    image = next((e for e in root.iter() if e.tag.endswith("}Image") or e.tag == "Image"), None)
    out = []
    for element in (image.iter() if image is not None else ()):
        if not (element.tag.endswith("}Channel") or element.tag == "Channel"):
            continue
        colour = None
        try:
            rgba = int(element.get("Color", "")) & 0xFFFFFFFF
            colour = tuple(((rgba >> shift) & 0xFF) / 255.0 for shift in (24, 16, 8))
        except ValueError:
            pass
        out.append((element.get("Name"), colour))
    return out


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
