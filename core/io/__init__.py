"""One entry point that opens every volume a user can bring: ``open_volume(path, **hints)``,
and one that reads only what its header says: ``read_header(path, **hints)``.

The formats are rows of the table in registry.py (one small module each): PVM (pvm, with the
DDS decoder in dds), NRRD (nrrd), MetaImage (metaimage), raw with hints, sidecars or a
telling file name (raw, sidecar), TIFF and PNG stacks (stack), DICOM series (dicom), OpenVDB
(vdb). Raw, NRRD, MetaImage and .dat voxels share one reading path (voxels). Every claim a
header makes is checked against the memory budget (core.limits) before anything is
allocated. docs/FORMATS.md lists the formats and the rules.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import natural_key, one_line, printable, regular_file, view_hints
from .header import VolumeHeader
from .raw import read_raw
from .registry import (
    BY_NAME,
    HEAD_BYTES,
    RAW,
    READERS,
    SUFFIXES,
    Reader,
    by_magic,
    by_sniffing,
    by_suffix,
)

__all__ = ["SUFFIXES", "VolumeHeader", "by_suffix", "header_of", "natural_key", "open_volume", "printable", "read_header",
           "read_raw", "sniff_format", "time_points", "volume_sources"]

def sniff_format(path: Path) -> str | None:
    """The format of a file from its first bytes, or None when they do not tell (or it is
    not a regular file: reading a FIFO would block)."""
    try:
        regular_file(Path(path))
        with open(path, "rb") as fh:
            head = fh.read(HEAD_BYTES)
    except (OSError, VolumeFormatError):
        return None
    reader = by_magic(head) or by_sniffing(Path(path), head)
    return reader.name if reader else None


SNIFFED_FILES = 64  # files without a telling suffix whose first bytes are read to find DICOM


def _folder_reader(path: Path) -> Reader:
    """The DICOM or stack reader for a folder, from what is in it. A folder that holds
    volumes of more than one kind (a DICOM series and TIFF slices, TIFF and PNG slices) is
    refused with what it holds: which one to open is the user's choice."""
    from .stack import SLICE_SUFFIXES

    try:
        files = sorted(p for p in path.iterdir() if p.is_file() and not p.name.startswith("."))
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot list the folder: {exc.strerror or exc}") from None
    if not files:
        raise VolumeFormatError(path, "empty folder: no TIFF, PNG or DICOM slices in it")
    kinds: dict[str, list[Path]] = {}
    for p in files:
        suffix = p.suffix.lower()
        if suffix in SLICE_SUFFIXES:
            kinds.setdefault("PNG" if suffix == ".png" else "TIFF", []).append(p)
        elif suffix in BY_NAME["dicom"].suffixes:
            kinds.setdefault("DICOM", []).append(p)
    if "DICOM" not in kinds:
        unnamed = [p for p in files if p.suffix.lower() not in SLICE_SUFFIXES][:SNIFFED_FILES]
        kinds["DICOM"] = [p for p in unnamed if sniff_format(p) == "dicom"]
    kinds = {kind: found for kind, found in kinds.items() if found}
    if len(kinds) > 1:
        held = ", ".join(f"{kind} ({len(found)} file(s), e.g. {found[0].name})" for kind, found in kinds.items())
        raise VolumeFormatError(path, f"the folder holds more than one kind of volume: {held}. Open one "
                                "file of the DICOM series, one TIFF file, or the slices by a pattern "
                                f"such as {os.fspath(path / '*.tif')!r}")
    if "DICOM" in kinds:
        return BY_NAME["dicom"]
    if kinds:
        return BY_NAME["stack"]
    volumes = [p for p in files if by_suffix(p) is not None]
    if volumes:  # a folder of volume files is the steps of a time series (core.series)
        raise VolumeFormatError(path, f"no TIFF, PNG or DICOM slices in this folder, but {len(volumes)} volume "
                                f"file(s) (e.g. {volumes[0].name}): open one of them, or the folder as a time "
                                "series (render --time T, info --series; Time Series in Blender's import)")
    raise VolumeFormatError(path, "no TIFF, PNG or DICOM slices in this folder")


def volume_sources(paths: list[str | os.PathLike]) -> list[str | os.PathLike]:
    """The volumes a selection of paths names, in the order chosen: files of one DICOM series
    are one volume (each opens the whole series), kept as the first of them chosen; every
    other path stays as it is. A file browser's "select all" in a series folder is one volume."""
    from .dicom import series_key

    seen: set[tuple[Path, str]] = set()
    out: list[str | os.PathLike] = []
    for given in paths:
        path = Path(os.fspath(given))
        key = None
        if path.is_file() and (path.suffix.lower() in BY_NAME["dicom"].suffixes or sniff_format(path) == "dicom"):
            key = _guarded(path, lambda p=path: series_key(p))
        if key is not None and key in seen:
            continue
        if key is not None:
            seen.add(key)
        out.append(given)
    return out


def _choose(path: Path, given: dict[str, Any]) -> tuple[Reader, dict[str, Any]]:
    """The reader for ``path`` and the keyword arguments it takes."""
    if not path.exists() and any(c in os.fspath(path) for c in "*?["):  # a glob of slices
        from .stack import list_slices

        files = list_slices(path)
        if not files:
            raise VolumeFormatError(path, "no TIFF or PNG slices match this pattern")
        return BY_NAME["stack"], {**view_hints(given), "files": files}
    if not path.exists():
        raise VolumeFormatError(path, "no such file or folder")
    if path.is_dir():
        return _folder_reader(path), view_hints(given)
    regular_file(path)  # a FIFO or a device would block the readers
    reader = by_suffix(path)
    if reader is None:
        sniffed = sniff_format(path)
        reader = BY_NAME[sniffed] if sniffed else (RAW if "dims" in given else None)
    if reader is None:
        suffix = path.suffix.lower()
        titles = ", ".join(r.title for r in READERS if r is not RAW)
        raise VolumeFormatError(
            path, f"unknown volume format{f' {suffix!r}' if suffix else ''}: expected "
            f"{titles} or raw (.raw/.dat with --dims W H D --dtype T)")
    return reader, (given if reader is RAW else view_hints(given))


def _check_hint_dims(path: Path, dims: tuple[int, int, int], hints: dict[str, Any]) -> None:
    """A file that states its dims must agree with a ``dims`` hint, if one was given."""
    given = hints.get("dims")
    if given is not None and tuple(int(v) for v in given) != tuple(dims):
        raise VolumeFormatError(path, f"the file holds {'x'.join(map(str, dims))} voxels "
                                f"but dims {'x'.join(map(str, given))} were given")


def _guarded(path: Path, work: Any) -> Any:
    """``work()``, with anything but a VolumeFormatError turned into one (chained, so a
    reader's missed case stays visible), and each message on one line."""
    try:
        return work()
    except VolumeFormatError:
        raise
    except ModuleNotFoundError as exc:  # a reader's optional module (pydicom, tifffile, ...)
        from ._modules import missing_module

        raise missing_module(path, exc.name) from exc
    except MemoryError:
        raise VolumeFormatError(path, "not enough memory to load this volume") from None
    except Exception as exc:
        # A reader should have turned this into a VolumeFormatError; keep the promise that
        # nothing else escapes, and chain the cause so the bug stays visible.
        raise VolumeFormatError(path, f"cannot read ({type(exc).__name__}: "
                                f"{one_line(exc)})") from exc


def open_volume(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open ``path`` (a file, a folder of slices, a glob pattern, or ``builtin:NAME``).

    hints: ``dims`` (W, H, D), ``dtype``, ``byte_order`` ('little'/'big'), ``header_bytes``
    (bytes before the voxels) for raw data; ``spacing`` (sx, sy, sz) and ``window`` (lo, hi) override what a file states;
    ``allow_external_data=True`` lets a header name a data file outside its own folder (or
    count an offset from the end of the file). Unset hints may be None. Anything wrong with
    the input raises one VolumeFormatError naming the file; no partial volume is returned.
    """
    text = os.fspath(path)
    if text.startswith("builtin:"):
        from ..builtin import builtin_volume

        return builtin_volume(text[len("builtin:"):], dims=hints.get("dims"))
    from .zarr_store import is_ome_zarr, read_ome_zarr

    if is_ome_zarr(text):  # a folder or URL of a multiscale image: bricked, read as frames need it
        return read_ome_zarr(text)
    path = Path(text)
    given = {k: v for k, v in hints.items() if v is not None}

    def work() -> Volume:
        reader, kwargs = _choose(path, given)
        vol = reader.function(path, reader.read)(path, **kwargs)
        if reader is not RAW:
            _check_hint_dims(path, vol.dims, given)
        return vol

    return _guarded(path, work)


def read_header(path: str | os.PathLike, **hints: Any) -> VolumeHeader:
    """What ``open_volume(path, **hints)`` would read, from the header alone: dims, the voxel
    type, spacing, format and the bytes of voxels claimed; no voxels are read (a format
    without a header reader is opened and described)."""
    from .zarr_store import is_ome_zarr

    text = os.fspath(path)
    path = Path(text)
    given = {k: v for k, v in hints.items() if v is not None}

    def work() -> VolumeHeader:
        if text.startswith("builtin:") or is_ome_zarr(text):  # a store: its overview, levels in the metadata
            return header_of(open_volume(text, **given))
        reader, kwargs = _choose(path, given)
        if reader.header is None:
            return header_of(reader.function(path, reader.read)(path, **kwargs))
        header = reader.function(path, reader.header)(path, **kwargs)
        if reader is not RAW:
            _check_hint_dims(path, header.dims, given)
        return header

    return _guarded(path, work)


def time_points(path: str | os.PathLike, **hints: Any) -> int:
    """How many time points the file at ``path`` holds along a time axis (a 4D NIfTI, a NRRD
    whose last axis is time, an ImageJ or OME-TIFF with T, a DICOM series whose slices name
    several temporal positions, an MRC stack of volumes), from its header alone; 1 for a 3D volume. Each is opened with
    the hint ``time_index``."""
    path = Path(os.fspath(path))
    given = {k: v for k, v in hints.items() if v is not None and k != "time_index"}

    def work() -> int:
        if os.fspath(path).startswith("builtin:") or not (path.is_file() or path.is_dir()):
            return 1
        reader, kwargs = _choose(path, given)
        if reader.name == "nifti":
            from .nifti import time_points as nifti_time_points

            return nifti_time_points(path)
        if reader.name == "mrc":
            from .mrc import time_points as mrc_time_points

            return mrc_time_points(path)
        if reader.name in ("nrrd", "tiff", "dicom"):
            header = reader.function(path, reader.header)(path, **kwargs)
            return int(header.metadata.get("time_points", 1))
        return 1

    return _guarded(path, work)


def header_of(volume: Volume) -> VolumeHeader:
    """The header an opened volume would have had."""
    meta = dict(volume.metadata)
    return VolumeHeader(Path(meta.pop("path", volume.name)), str(meta.pop("format", "volume")),
                        volume.dims, volume.data.dtype, volume.spacing, int(volume.data.nbytes),
                        meta, channels=volume.channels if volume.channel_count > 1 else ())
