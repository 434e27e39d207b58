"""Raw voxel files: dims and type from hints, a sidecar header, or the file's name.

Where the layout of a raw file comes from, first match wins:
1. hints (``dims``, ``dtype``, ``byte_order``, ``spacing``, ``header_bytes``), each overriding;
2. a sidecar beside it: ``NAME.nhdr``, ``NAME.mhd`` or a ``NAME.dat`` text file
   (Inviwo/Voreen: ``ObjectFileName: x.raw``, ``Resolution: W H D``, ``SliceThickness``,
   ``Format: UCHAR``), or any such header in the folder that names the file;
3. the Open SciVis file name convention ``NAME_WxHxD_type.raw`` (bonsai_256x256x256_uint8.raw);
4. the binary ``.dat`` of the classic TU Wien data sets: three little-endian uint16 dims,
   then 16-bit voxels, recognised only when the file size matches exactly.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume
from ._common import DTYPE_NAMES, check_spacing, read_text_header, view_hints, voxel_dtype
from .header import VolumeHeader, volume_from_header
from .metaimage import read_metaimage_header
from .nrrd import read_nrrd_header
from .raw import DEFAULT_BYTE_ORDER, DEFAULT_DTYPE, read_raw_header
from .voxels import check_offset, data_file

_SCIVIS = re.compile(r"(\d+)x(\d+)x(\d+)_([a-z]+\d*)$", re.IGNORECASE)
_DAT_KEYS = ("objectfilename", "rawfile", "resolution", "format")
_DAT_TYPES = {"ushort_12": "uint16", "uint12": "uint16"}
_SCAN_LIMIT = 64  # sidecars read when looking for one that names a raw file
_LAYOUT_HINTS = ("dims", "dtype", "byte_order", "header_bytes", "spacing", "channels")


def parse_dat(path: Path, text: str | None = None) -> dict[str, str] | None:
    """The ``Key: value`` fields (keys lower-cased) of an Inviwo/Voreen .dat text header, or
    None when the file is not one (binary data, or text without the keys)."""
    if text is None:
        text = read_text_header(path, 1 << 14)
    if "\0" in text or not text.strip():
        return None
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip():
            fields[key.strip().lower()] = value.strip()
    if not any(k in fields for k in ("objectfilename", "rawfile")):
        return None
    return fields


def read_dat_header(path: str | os.PathLike, fields: dict[str, str] | None = None,
                    **hints: Any) -> VolumeHeader:
    """The header of the raw file that an Inviwo/Voreen .dat header describes."""
    path = Path(path)
    fields = fields or parse_dat(path)
    if fields is None:
        raise VolumeFormatError(path, "not a .dat volume header (no ObjectFileName or RawFile)")
    for key in ("resolution", "format"):
        if key not in fields and not (key == "resolution" and "dimensions" in fields):
            raise VolumeFormatError(path, f".dat header lacks '{key.capitalize()}'")
    dims = _numbers(path, fields.get("resolution") or fields["dimensions"], int, "Resolution")
    spacing = [1.0, 1.0, 1.0]
    for key in ("slicethickness", "spacing"):
        if key in fields:
            spacing = _numbers(path, fields[key], float, key.capitalize())
            break
    if hints.get("spacing") is None:
        check_spacing(path, spacing)  # the header's fault, not its data file's
    model = fields.get("objectmodel", "I").upper()
    if model not in ("I", ""):
        raise VolumeFormatError(path, f"ObjectModel {model} is not a scalar volume")
    fmt = fields["format"].lower()
    order = fields.get("byteorder", "littleendian").lower().replace(" ", "")
    if order not in ("littleendian", "bigendian", "little", "big"):
        raise VolumeFormatError(path, f"bad ByteOrder {fields['byteorder']!r}")
    dtype = voxel_dtype(path, _DAT_TYPES.get(fmt, fmt), big_endian=order.startswith("big"))
    try:
        offset = check_offset(path, int(fields.get("byteoffset", "0")), "ByteOffset")
    except ValueError:
        raise VolumeFormatError(path, "bad ByteOffset") from None
    source = data_file(path, fields.get("objectfilename") or fields["rawfile"],
                       bool(hints.get("allow_external_data")))
    return raw_header(source, hints, dims=dims, dtype=dtype, spacing=spacing, offset=offset,
                      fmt="dat", header=path)


# the headers that may describe a raw file beside them, by suffix: their header reader, and
# whether it takes the raw layout hints (a .dat's voxels are raw; the others state their own)
SIDECARS: dict[str, tuple[Callable[..., VolumeHeader], bool]] = {
    ".nhdr": (read_nrrd_header, False), ".mhd": (read_metaimage_header, False), ".dat": (read_dat_header, True),
}


def _numbers(path: Path, text: str, kind: type, what: str) -> list:
    try:
        values = [kind(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise VolumeFormatError(path, f"bad {what}: {text[:40]!r}") from None
    if len(values) != 3:
        raise VolumeFormatError(path, f"{what} needs three values, got {text[:40]!r}")
    return values


def raw_header(path: Path, hints: dict[str, Any], **layout: Any) -> VolumeHeader:
    """The raw header for ``layout`` (read_raw_header's arguments), with the raw hints
    (dims, dtype, byte order, offset, spacing) overriding it."""
    given = {k: v for k, v in hints.items() if v is not None and k in _LAYOUT_HINTS}
    if "dtype" in given or "byte_order" in given:  # a named type replaces the file's
        base = layout.get("dtype")
        base_order = "big" if isinstance(base, np.dtype) and base.byteorder == ">" else None
        layout["dtype"] = str(given.pop("dtype", None) or (
            base.name if isinstance(base, np.dtype) else base or DEFAULT_DTYPE))
        layout["byte_order"] = given.pop("byte_order", None) or base_order or DEFAULT_BYTE_ORDER
    if "header_bytes" in given:  # the bytes before the voxels
        layout["offset"] = given.pop("header_bytes")
    return read_raw_header(path, **{**layout, **given})


_DATA_FILE = re.compile(r"\s*(data ?file|elementdatafile|objectfilename|rawfile)\s*[:=]\s*(.*)$",
                        re.IGNORECASE)


def _names_file(header: Path, target: Path) -> bool:
    """Whether a sidecar header (NRRD, MetaImage or .dat) names ``target`` as its data."""
    try:
        text = read_text_header(header, 1 << 14)
    except VolumeFormatError:
        return False
    for line in text.splitlines():
        m = _DATA_FILE.match(line)
        if m and m[2].strip():
            try:
                return (header.parent / m[2].strip()).resolve() == target.resolve()
            except (OSError, ValueError, RuntimeError):
                return False
    return False


def find_sidecar(path: Path) -> Path | None:
    """A header file beside ``path`` that describes it, or None."""
    for suffix in SIDECARS:
        for cand in (path.with_suffix(suffix), path.with_name(path.name + suffix)):
            if cand != path and cand.is_file() and _names_file(cand, path):
                return cand
    try:
        siblings = sorted(p for p in path.parent.iterdir()
                          if p.suffix.lower() in SIDECARS and p != path)
    except OSError:
        return None
    for cand in siblings[:_SCAN_LIMIT]:
        if cand.is_file() and cand.stat().st_size < (1 << 16) and _names_file(cand, path):
            return cand
    return None


def guess_from_name(path: Path) -> tuple[tuple[int, int, int], str] | None:
    """(dims, dtype) from an Open SciVis style name such as bonsai_256x256x256_uint8.raw."""
    m = _SCIVIS.search(path.stem)
    if not m:
        return None
    return (int(m[1]), int(m[2]), int(m[3])), m[4].lower()


def _tuwien_dat(path: Path, hints: dict[str, Any]) -> VolumeHeader | None:
    """The binary .dat of the TU Wien data sets, when its size proves it is one."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(6)
        size = path.stat().st_size
    except OSError:
        return None
    if len(head) < 6:
        return None
    dims = np.frombuffer(head, dtype="<u2").astype(np.int64)
    if dims.min() < 1 or 6 + 2 * int(np.prod(dims)) != size:
        return None
    return raw_header(path, hints, dims=tuple(int(v) for v in dims), dtype="uint16", offset=6,
                      fmt="dat-binary")


def read_raw_auto_header(path: str | os.PathLike, **hints: Any) -> VolumeHeader:
    """The header of a raw (.raw, .dat, ...) file, found as the module docstring says."""
    path = Path(path)
    given = {k: v for k, v in hints.items() if v is not None}
    if path.suffix.lower() == ".dat":
        fields = parse_dat(path)
        if fields is not None:
            return read_dat_header(path, fields, **given)
    if "dims" in given:
        return raw_header(path, given)
    sidecar = find_sidecar(path)
    if sidecar is not None:
        return _sidecar_header(sidecar, given)
    guess = guess_from_name(path)
    if guess is not None:
        dims, dtype = guess
        if dtype not in DTYPE_NAMES:
            raise VolumeFormatError(path, f"unknown dtype {dtype!r} in the file name")
        return raw_header(path, given, dims=dims, dtype=dtype, guessed_from="file name")
    if path.suffix.lower() == ".dat":
        found = _tuwien_dat(path, given)
        if found is not None:
            return found
    raise VolumeFormatError(path, "raw voxels without a header: give dims and dtype "
                            "(--dims W H D --dtype uint8), a sidecar (.nhdr, .mhd, .dat), "
                            "or name it NAME_WxHxD_type.raw" + _size_hint(path))


def _sidecar_header(sidecar: Path, hints: dict[str, Any]) -> VolumeHeader:
    """The header a sidecar states, read by its SIDECARS reader with the hints it takes."""
    read, raw_hints = SIDECARS[sidecar.suffix.lower()]
    return read(sidecar, **(hints if raw_hints else view_hints(hints)))


def read_raw_auto(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a raw (.raw, .dat, ...) file, finding its layout as the module docstring says."""
    return volume_from_header(read_raw_auto_header(path, **hints), hints)


def _size_hint(path: Path) -> str:
    """Suggest cube dims that fit the file size, as a hint in the error message."""
    try:
        size = path.stat().st_size
    except OSError:
        return ""
    fits = []
    for name, item in (("uint8", 1), ("uint16", 2), ("float32", 4)):
        if size % item == 0:
            side = round((size // item) ** (1 / 3))
            for s in (side - 1, side, side + 1):
                if s > 1 and s ** 3 * item == size:
                    fits.append(f"{s}^3 {name}")
    return f" (its {size} bytes would fit {' or '.join(fits)})" if fits else ""
