"""DICOM series: a folder of slices (or one multi-frame file), sorted along the slice normal.

Slices are sorted by ImagePositionPatient projected on the normal of ImageOrientationPatient
(falling back to InstanceNumber), spacing comes from PixelSpacing and the slice positions,
and Rescale Slope/Intercept are applied: the result is float32 (e.g. CT in Hounsfield units)
unless every slice has slope 1, intercept 0 and unsigned pixels, which stay uint8/uint16.
Headers are read first without pixels; pixels then go slice by slice into the final array.
A file opens the series it belongs to (its SeriesInstanceUID in its folder); a folder must
hold one series: several are named in the error, never guessed. A series whose slices name
several TemporalPositionIdentifiers (4D CT, perfusion) is read at one time point (hint
``time_index``, default 0): a time series of core.series.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import Volume
from ._common import check_dims, check_spacing, make_volume, natural_key, one_line, time_point
from .header import VolumeHeader


class _Clamped(io.BufferedReader):
    """A DICOM file whose ``read(n)`` never asks for more than the file still holds:
    pydicom reads a value's stated length at once, and Python allocates what is asked
    before reading, so a 400-byte file with a hostile length took 700 MiB."""

    def __init__(self, path: Path) -> None:
        raw = io.FileIO(path)
        super().__init__(raw)
        self._size = os.fstat(raw.fileno()).st_size

    def read(self, n: int | None = -1) -> bytes:
        if n is not None and n > 0:
            n = min(n, max(self._size - self.tell(), 0))
        return super().read(n)


def _dcmread(path: Path, **options: Any) -> Any:
    import pydicom

    with _Clamped(path) as fh:
        return pydicom.dcmread(fh, **options)


def _guard(path: Path, work: Callable[[], Any]) -> Any:
    """pydicom converts values when they are first used, and raises whatever fits then
    (NotImplementedError for an unknown VR, ValueError, ...): one message for all."""
    try:
        return work()
    except VolumeFormatError:
        raise
    except Exception as exc:
        raise VolumeFormatError(path, f"bad DICOM data: {one_line(exc)}") from None


def _floats(value: Any, n: int) -> list[float] | None:
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        return None
    return out if len(out) == n and all(np.isfinite(out)) else None


def _headers(files: list[Path]) -> list[tuple[Path, Any]]:
    out = []
    for f in files:
        try:
            ds = _dcmread(f, stop_before_pixels=True)
        except Exception:  # not DICOM (a DICOMDIR, a text file, ...): not a slice
            continue
        if "PixelData" in ds or "Rows" in ds:
            out.append((f, ds))
    return out


def _uid(ds: Any) -> str:
    return str(ds.get("SeriesInstanceUID", ""))


def series_key(path: Path) -> tuple[Path, str] | None:
    """(folder, SeriesInstanceUID) of a DICOM image file: the series opening it reads; None
    for a file that is no DICOM image."""
    found = _headers([Path(path)])
    return (Path(path).parent.resolve(), _uid(found[0][1])) if found else None


def _describe_series(uid: str, slices: list[tuple[Path, Any]]) -> str:
    description = str(slices[0][1].get("SeriesDescription", "") or "")
    label = f"{description!r} " if description else ""
    return f"{label}(UID {uid or 'none'}: {len(slices)} file(s), e.g. {slices[0][0].name})"


def _series(path: Path) -> list[tuple[Path, Any]]:
    """The slices (file, header without pixels) of the series a file belongs to, or of the one
    series in a folder; a folder of several series is refused with their names (which to
    show is the user's choice, made by opening one file of it)."""
    folder = path if path.is_dir() else path.parent
    try:
        files = sorted((p for p in folder.iterdir() if p.is_file()),
                       key=lambda p: natural_key(p.name))
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot list the folder: {exc.strerror or exc}") from None
    if not files:
        raise VolumeFormatError(path, "empty folder")
    headers = _headers(files)
    if not headers:
        raise VolumeFormatError(path, "no DICOM image slices in this folder")
    series: dict[str, list[tuple[Path, Any]]] = {}
    for f, ds in headers:
        series.setdefault(_uid(ds), []).append((f, ds))
    if path.is_file():
        uid = next((_uid(ds) for f, ds in headers if f == path), None)
        if uid is None:
            raise VolumeFormatError(path, "not a DICOM image file")
        return series[uid]
    if len(series) > 1:
        names = "; ".join(_describe_series(uid, slices) for uid, slices in series.items())
        raise VolumeFormatError(path, f"the folder holds {len(series)} DICOM series: {names}. "
                                "Open one file of the series you mean")
    return next(iter(series.values()))


def _temporal_position(ds: Any) -> int | None:
    try:
        return int(ds.get("TemporalPositionIdentifier"))
    except (TypeError, ValueError):
        return None


def _time_point(path: Path, slices: list[tuple[Path, Any]], hints: dict[str, Any]
                ) -> tuple[list[tuple[Path, Any]], dict[str, Any]]:
    """The slices of one time point (hint ``time_index``, default 0) of a series whose slices
    name several TemporalPositionIdentifiers (4D CT, perfusion), and what the metadata says of
    it; all slices where they name one or none."""
    positions = [_temporal_position(ds) for _, ds in slices]
    found = sorted(set(positions) - {None})
    if len(found) < 2 or None in positions:
        return slices, {}
    t = time_point(path, hints.get("time_index", 0), len(found))
    return ([item for item, position in zip(slices, positions, strict=True) if position == found[t]],
            {"time_index": t, "time_points": len(found)})


def _geometry(path: Path, slices: list[tuple[Path, Any]], hints: dict[str, Any]
              ) -> tuple[list[tuple[Path, Any]], VolumeHeader]:
    """The slices in order and the series' header (dims, type, spacing, claim); for one
    multi-frame file, its frames; of a 4D series, one time point's."""
    slices, time_meta = _time_point(path, slices, hints)
    first_file, first = slices[0]
    frames = int(first.get("NumberOfFrames", 1) or 1) if len(slices) == 1 else 1
    slices, along = _order(slices) if frames == 1 else (slices, None)
    first = slices[0][1]
    try:
        rows, cols = int(first.get("Rows", 0)), int(first.get("Columns", 0))
        bits = int(first.get("BitsAllocated", 16) or 16)
    except (TypeError, ValueError):
        raise VolumeFormatError(slices[0][0], "bad Rows, Columns or BitsAllocated") from None
    for f, ds in slices:
        if (int(ds.get("Rows", 0)), int(ds.get("Columns", 0))) != (rows, cols):
            raise VolumeFormatError(
                f, f"mixed slice sizes: {ds.get('Columns')}x{ds.get('Rows')}, but "
                f"{slices[0][0].name} is {cols}x{rows}")
    depth = frames if frames > 1 else len(slices)
    dims = check_dims(path, (cols, rows, depth))
    pixel = _floats(first.get("PixelSpacing"), 2) or [1.0, 1.0]
    meta: dict[str, Any] = {"slices": depth, **time_meta}
    sz = 1.0
    if along is not None and len(along) > 1:
        gaps = np.diff(along)
        if gaps.min() <= 1e-6 * max(1.0, abs(gaps).max()):
            dup = next(i for i, g in enumerate(gaps) if g <= 1e-6 * max(1.0, abs(gaps).max()))
            raise VolumeFormatError(slices[dup + 1][0], "two slices lie at the same position "
                                    f"as {slices[dup][0].name}: more than one volume here?")
        sz = float(np.median(gaps))
        if gaps.max() - gaps.min() > 0.01 * sz:
            meta["irregular_slice_spacing"] = [float(gaps.min()), float(gaps.max())]
    else:
        thick = _floats([first.get("SpacingBetweenSlices", first.get("SliceThickness"))], 1)
        sz = abs(thick[0]) if thick and thick[0] else 1.0
    rescales = [_rescale(ds) for _, ds in slices]
    unsigned = all(int(ds.get("PixelRepresentation", 0) or 0) == 0 for _, ds in slices)
    keep_raw = unsigned and all(r == (1.0, 0.0) for r in rescales) and bits in (8, 16)
    dtype = np.dtype(f"u{bits // 8}") if keep_raw else np.dtype(np.float32)
    meta.update(_describe(first, rescales))
    if meta.get("modality") == "CT" and dtype == np.float32:
        meta["units"] = "HU"
    spacing = check_spacing(path, hints["spacing"] if hints.get("spacing") is not None
                            else (pixel[1], pixel[0], sz))
    # what decoding costs: the pixels of one frame (or all frames) beside the volume
    decoded = rows * cols * max(bits // 8, 1) * frames
    header = VolumeHeader(path, "dicom", dims, dtype, spacing,
                          dims[0] * dims[1] * dims[2] * dtype.itemsize + decoded, meta)
    return slices, header


def read_dicom_header(path: str | os.PathLike, **hints: Any) -> VolumeHeader:
    """The header of the DICOM series in a folder (or that a .dcm file belongs to), from
    the slices' headers alone."""
    path = Path(path)

    def work() -> VolumeHeader:
        return _geometry(path, _series(path), hints)[1]

    return _guard(path, work)


def read_dicom(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open the DICOM series in a folder, or the series a given .dcm file belongs to."""
    path = Path(path)

    def work() -> Volume:
        slices, header = _geometry(path, _series(path), hints)
        check_claim(path, header.claimed_bytes, "the DICOM series")
        if int(header.metadata["slices"]) > 1 and len(slices) == 1:
            return _read_multiframe(slices[0][0], header, hints)
        return _read_series(path, slices, header, hints)

    return _guard(path, work)


def _order(slices: list[tuple[Path, Any]]) -> tuple[list[tuple[Path, Any]], list[float] | None]:
    """Slices sorted along the normal, with their positions on it (None when unknown)."""
    iop = _floats(slices[0][1].get("ImageOrientationPatient"), 6)
    positions = [_floats(ds.get("ImagePositionPatient"), 3) for _, ds in slices]
    if iop is not None and all(p is not None for p in positions):
        normal = np.cross(iop[:3], iop[3:])
        along = [float(np.dot(normal, p)) for p in positions]
        order = sorted(range(len(slices)), key=lambda i: along[i])
        return [slices[i] for i in order], [along[i] for i in order]

    def number(item: tuple[Path, Any]) -> tuple:
        value = item[1].get("InstanceNumber")
        try:
            return (0, int(value), natural_key(item[0].name))
        except (TypeError, ValueError):
            return (1, 0, natural_key(item[0].name))

    return sorted(slices, key=number), None


def _rescale(ds: Any) -> tuple[float, float]:
    try:
        slope = float(ds.get("RescaleSlope", 1) or 1)
        intercept = float(ds.get("RescaleIntercept", 0) or 0)
    except (TypeError, ValueError):
        return 1.0, 0.0
    return slope, intercept


def _pixels(path: Path, ds: Any) -> np.ndarray:
    try:
        return ds.pixel_array
    except Exception as exc:  # no pixel data, or a compressed syntax without a decoder
        raise VolumeFormatError(path, f"cannot decode the pixel data: {one_line(exc)}") from None


def _read_series(path: Path, slices: list[tuple[Path, Any]], header: VolumeHeader,
                 hints: dict[str, Any]) -> Volume:

    cols, rows, _ = header.dims
    rescales = [_rescale(ds) for _, ds in slices]
    data = np.empty(header.dims[::-1], dtype=header.dtype)
    for k, (f, _) in enumerate(slices):
        try:
            ds = _dcmread(f)
        except Exception as exc:
            raise VolumeFormatError(f, f"cannot read the DICOM file: {one_line(exc)}") from None
        img = _pixels(f, ds)
        if img.shape != (rows, cols):
            raise VolumeFormatError(f, f"pixel data of shape {img.shape} in a "
                                    f"{cols}x{rows} series")
        if data.dtype == np.float32:
            slope, intercept = rescales[k]
            np.multiply(img, slope, out=data[k], casting="unsafe")
            data[k] += intercept
        elif img.dtype != data.dtype:
            raise VolumeFormatError(f, f"{img.dtype} pixels in a {data.dtype} series")
        else:
            data[k] = img
    return make_volume(path, data, header.spacing, "dicom", hints, **header.metadata)


def _read_multiframe(path: Path, header: VolumeHeader, hints: dict[str, Any]) -> Volume:

    try:
        ds = _dcmread(path)
    except Exception as exc:
        raise VolumeFormatError(path, f"cannot read the DICOM file: {one_line(exc)}") from None
    img = _pixels(path, ds)
    if img.shape != header.dims[::-1]:
        raise VolumeFormatError(path, f"multi-frame pixel data of shape {img.shape} is not "
                                "the scalar volume its header describes")
    slope, intercept = _rescale(ds)
    if header.dtype == np.float32:
        img = img.astype(np.float32) * np.float32(slope) + np.float32(intercept)
    return make_volume(path, img, header.spacing, "dicom", hints, **header.metadata)


def _describe(ds: Any, rescales: list[tuple[float, float]]) -> dict[str, Any]:
    """A few descriptive strings; nothing that identifies the patient."""
    meta: dict[str, Any] = {}
    for key, name in (("Modality", "modality"), ("SeriesDescription", "series_description"),
                      ("SeriesInstanceUID", "series_uid"), ("BodyPartExamined", "body_part")):
        if ds.get(key):
            meta[name] = str(ds.get(key))
    if len(set(rescales)) == 1:
        meta["rescale_slope"], meta["rescale_intercept"] = rescales[0]
    iop = _floats(ds.get("ImageOrientationPatient"), 6)
    if iop is not None:
        meta["orientation"] = iop
    ipp = _floats(ds.get("ImagePositionPatient"), 3)
    if ipp is not None:
        meta["origin"] = ipp
    return meta
