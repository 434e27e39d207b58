"""One entry point that opens every volume a user can bring: ``open_volume(path, **hints)``.

Formats (one small module each): PVM (pvm, with the DDS decoder in dds), NRRD (nrrd),
MetaImage (metaimage), raw with hints, sidecars or a telling file name (sidecar), TIFF and
PNG stacks (stack), DICOM series (dicom), OpenVDB (vdb), NIfTI (nifti) and VTK image data
(vtk: legacy .vtk and XML .vti). docs/FORMATS.md lists them.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import VolumeFormatError
from ..volume import Volume
from .raw import read_raw

__all__ = ["SUFFIXES", "open_volume", "read_raw", "sniff_format"]

_HEADERED = {
    ".pvm": "pvm", ".nrrd": "nrrd", ".nhdr": "nrrd", ".mhd": "metaimage", ".mha": "metaimage",
    ".tif": "tiff", ".tiff": "tiff", ".png": "stack", ".dcm": "dicom", ".ima": "dicom",
    ".vdb": "vdb", ".nii": "nifti", ".nii.gz": "nifti", ".vtk": "vtk", ".vti": "vti",
}
_RAW_HINTS = ("dims", "dtype", "byte_order", "offset")
RAW_SUFFIXES = (".raw", ".dat", ".bin", ".img", ".vol")
SUFFIXES = tuple(_HEADERED) + RAW_SUFFIXES  # what a file browser should offer


def _reader(fmt: str) -> Callable[..., Volume]:
    # Imported on use: each reader pulls in only the libraries its format needs.
    if fmt == "pvm":
        from .pvm import read_pvm
        return read_pvm
    if fmt == "nrrd":
        from .nrrd import read_nrrd
        return read_nrrd
    if fmt == "metaimage":
        from .metaimage import read_metaimage
        return read_metaimage
    if fmt == "tiff":
        from .stack import read_tiff
        return read_tiff
    if fmt == "stack":
        from .stack import read_stack
        return read_stack
    if fmt == "dicom":
        from .dicom import read_dicom
        return read_dicom
    if fmt == "vdb":
        from .vdb import read_vdb
        return read_vdb
    if fmt == "nifti":
        from .nifti import read_nifti
        return read_nifti
    if fmt == "vtk":
        from .vtk import read_vtk
        return read_vtk
    if fmt == "vti":
        from .vtk import read_vti
        return read_vti
    from .sidecar import read_raw_auto
    return read_raw_auto


def sniff_format(path: Path) -> str | None:
    """The format of a file from its first bytes, or None when they do not tell."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(540)
    except OSError:
        return None
    if head.startswith((b"DDS v3d\n", b"DDS v3e\n", b"PVM\n", b"PVM2\n", b"PVM3\n")):
        return "pvm"
    if head.startswith(b"NRRD000"):
        return "nrrd"
    if head[128:132] == b"DICM":
        return "dicom"
    if head.startswith((b"II*\0", b"MM\0*", b"II+\0", b"MM\0+")):
        return "tiff"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "stack"
    if head.startswith((b"ObjectType", b"NDims")):
        return "metaimage"
    if head.startswith(b" BDV\0\0\0\0"):  # OpenVDB: the int64 0x56444220, little-endian
        return "vdb"
    from . import nifti, vtk

    if nifti.is_nifti_header(head) or (head.startswith(nifti.GZIP_MAGIC) and nifti.sniff_gzip(path)):
        return "nifti"
    if head.startswith(vtk.LEGACY_MAGIC):
        return "vtk"
    if vtk.is_vti_head(head):
        return "vti"
    return None


def _folder_format(path: Path) -> str:
    """'dicom' or 'stack' for a folder, from what is in it."""
    from .stack import SLICE_SUFFIXES

    try:
        files = sorted(p for p in path.iterdir() if p.is_file() and not p.name.startswith("."))
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot list the folder: {exc.strerror or exc}") from None
    if not files:
        raise VolumeFormatError(path, "empty folder: no TIFF, PNG or DICOM slices in it")
    if any(p.suffix.lower() in SLICE_SUFFIXES for p in files):
        return "stack"
    if any(p.suffix.lower() in (".dcm", ".ima") or sniff_format(p) == "dicom"
           for p in files[:64]):
        return "dicom"
    raise VolumeFormatError(path, "no TIFF, PNG or DICOM slices in this folder")


def _dispatch(path: Path, hints: dict[str, Any]) -> Volume:
    text = os.fspath(path)
    given = {k: v for k, v in hints.items() if v is not None}
    if not path.exists() and any(c in text for c in "*?["):  # a glob pattern of slices
        from .stack import list_slices, read_stack

        files = list_slices(path)
        if not files:
            raise VolumeFormatError(path, "no TIFF or PNG slices match this pattern")
        return read_stack(path, files=files, **_view_hints(given))
    if not path.exists():
        raise VolumeFormatError(path, "no such file or folder")
    if path.is_dir():
        fmt = _folder_format(path)
    else:
        suffix = path.suffix.lower()
        fmt = _HEADERED.get(suffix) or ("raw" if suffix in RAW_SUFFIXES else None)
        if fmt is None:
            fmt = sniff_format(path) or ("raw" if "dims" in given else None)
        if fmt is None:
            raise VolumeFormatError(
                path, f"unknown volume format{f' {suffix!r}' if suffix else ''}: expected "
                "PVM, NRRD, MetaImage, TIFF, PNG, DICOM, OpenVDB, NIfTI, VTK or raw (.raw/.dat with "
                "--dims W H D --dtype T)")
    if fmt == "raw":
        return _reader("raw")(path, **given)
    vol = _reader(fmt)(path, **_view_hints(given))
    from .sidecar import check_hint_dims

    return check_hint_dims(path, vol, given)


def _view_hints(hints: dict[str, Any]) -> dict[str, Any]:
    """The hints a file with its own header takes: spacing and window override it; dims,
    dtype, byte order and offset describe raw data only (dims is checked against the file)."""
    return {k: v for k, v in hints.items() if k not in _RAW_HINTS}


def open_volume(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open ``path`` (a file, a folder of slices, a glob pattern, or ``builtin:NAME``).

    hints: ``dims`` (W, H, D), ``dtype``, ``byte_order`` ('little'/'big'), ``offset`` for raw
    data; ``spacing`` (sx, sy, sz) and ``window`` (lo, hi) override what a file states.
    Unset hints may be None. Anything wrong with the input raises one VolumeFormatError
    naming the file; no partial volume is returned.
    """
    text = os.fspath(path)
    if text.startswith("builtin:"):
        from ..builtin import builtin_volume

        return builtin_volume(text[len("builtin:"):], dims=hints.get("dims"))
    path = Path(text)
    try:
        return _dispatch(path, hints)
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
        raise VolumeFormatError(path, f"cannot read ({type(exc).__name__}: {exc})") from exc
