"""DICOM series: a folder of slices (or one multi-frame file), sorted along the slice normal.

Slices are sorted by ImagePositionPatient projected on the normal of ImageOrientationPatient
(falling back to InstanceNumber), spacing comes from PixelSpacing and the slice positions,
and Rescale Slope/Intercept are applied: the result is float32 (e.g. CT in Hounsfield units)
unless every slice has slope 1, intercept 0 and unsigned pixels, which stay uint8/uint16.
Headers are read first without pixels; pixels then go slice by slice into the final array.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import check_dims, make_volume, natural_key


def is_dicom(path: Path) -> bool:
    """Whether a file carries the DICOM preamble ('DICM' at byte 128)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(128)
            return fh.read(4) == b"DICM"
    except OSError:
        return False


def _floats(value: Any, n: int) -> list[float] | None:
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        return None
    return out if len(out) == n and all(np.isfinite(out)) else None


def _headers(files: list[Path]) -> list[tuple[Path, Any]]:
    import pydicom

    out = []
    for f in files:
        try:
            ds = pydicom.dcmread(f, stop_before_pixels=True)
        except Exception:  # not DICOM (a DICOMDIR, a text file, ...): not a slice
            continue
        if "PixelData" in ds or "Rows" in ds:
            out.append((f, ds))
    return out


def read_dicom(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open the DICOM series in a folder, or the series a given .dcm file belongs to."""
    path = Path(path)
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
        series.setdefault(str(ds.get("SeriesInstanceUID", "")), []).append((f, ds))
    if path.is_file():
        uid = next((str(ds.get("SeriesInstanceUID", "")) for f, ds in headers if f == path),
                   None)
        if uid is None:
            raise VolumeFormatError(path, "not a DICOM image file")
    else:
        uid = max(series, key=lambda k: len(series[k]))  # the largest series in the folder
    chosen = series[uid]
    if len(chosen) == 1 and int(chosen[0][1].get("NumberOfFrames", 1) or 1) > 1:
        return _read_multiframe(chosen[0][0], chosen[0][1], hints)
    return _read_series(path, chosen, hints, skipped=len(series) - 1)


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
        raise VolumeFormatError(path, f"cannot decode the pixel data: {exc}") from None


def _read_series(path: Path, slices: list[tuple[Path, Any]], hints: dict[str, Any],
                 skipped: int) -> Volume:
    import pydicom

    slices, along = _order(slices)
    first = slices[0][1]
    rows, cols = int(first.get("Rows", 0)), int(first.get("Columns", 0))
    for f, ds in slices:
        if (int(ds.get("Rows", 0)), int(ds.get("Columns", 0))) != (rows, cols):
            raise VolumeFormatError(
                f, f"mixed slice sizes: {ds.get('Columns')}x{ds.get('Rows')}, but "
                f"{slices[0][0].name} is {cols}x{rows}")
    check_dims(path, (cols, rows, len(slices)))
    pixel = _floats(first.get("PixelSpacing"), 2) or [1.0, 1.0]
    sz = 1.0
    meta: dict[str, Any] = {"slices": len(slices)}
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
    keep_raw = unsigned and all(r == (1.0, 0.0) for r in rescales)
    data = None
    for k, (f, _) in enumerate(slices):
        try:
            ds = pydicom.dcmread(f)
        except Exception as exc:
            raise VolumeFormatError(f, f"cannot read the DICOM file: {exc}") from None
        img = _pixels(f, ds)
        if img.shape != (rows, cols):
            raise VolumeFormatError(f, f"pixel data of shape {img.shape} in a "
                                    f"{cols}x{rows} series")
        if data is None:
            kind = img.dtype if keep_raw and img.dtype in (np.uint8, np.uint16) else np.float32
            data = np.empty((len(slices), rows, cols), dtype=kind)
        if data.dtype == np.float32:
            slope, intercept = rescales[k]
            np.multiply(img, slope, out=data[k], casting="unsafe")
            data[k] += intercept
        else:
            data[k] = img
    meta.update(_describe(first, rescales))
    if meta.get("modality") == "CT" and data.dtype == np.float32:
        meta["units"] = "HU"
    if skipped:
        meta["other_series_in_folder"] = skipped
    return make_volume(path, data, (pixel[1], pixel[0], sz), "dicom", hints, **meta)


def _read_multiframe(path: Path, header: Any, hints: dict[str, Any]) -> Volume:
    import pydicom

    try:
        ds = pydicom.dcmread(path)
    except Exception as exc:
        raise VolumeFormatError(path, f"cannot read the DICOM file: {exc}") from None
    img = _pixels(path, ds)
    if img.ndim != 3:
        raise VolumeFormatError(path, f"multi-frame pixel data of shape {img.shape} is not "
                                "a scalar volume")
    check_dims(path, img.shape[::-1])
    slope, intercept = _rescale(ds)
    if (slope, intercept) != (1.0, 0.0) or img.dtype not in (np.uint8, np.uint16):
        img = img.astype(np.float32) * np.float32(slope) + np.float32(intercept)
    pixel = _floats(ds.get("PixelSpacing"), 2) or [1.0, 1.0]
    thick = _floats([ds.get("SpacingBetweenSlices", ds.get("SliceThickness"))], 1)
    sz = abs(thick[0]) if thick and thick[0] else 1.0
    meta = {"slices": int(img.shape[0]), **_describe(ds, [(slope, intercept)])}
    return make_volume(path, img, (pixel[1], pixel[0], sz), "dicom", hints, **meta)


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
