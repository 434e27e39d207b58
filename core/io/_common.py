"""What the format readers share: dims checks, dtype names, memory maps, the Volume they build."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..volume import Volume

MAX_AXIS = 1 << 16  # larger axes are "absurd": almost surely a corrupt or misread header

# Spellings of voxel types across raw file names, NRRD, MetaImage and .dat headers.
DTYPE_NAMES: dict[str, str] = {
    "uint8": "u1", "uchar": "u1", "unsigned char": "u1", "uint8_t": "u1", "met_uchar": "u1",
    "int8": "i1", "char": "i1", "signed char": "i1", "int8_t": "i1", "met_char": "i1",
    "uint16": "u2", "ushort": "u2", "unsigned short": "u2", "unsigned short int": "u2",
    "uint16_t": "u2", "met_ushort": "u2",
    "int16": "i2", "short": "i2", "short int": "i2", "signed short": "i2",
    "signed short int": "i2", "int16_t": "i2", "met_short": "i2",
    "uint32": "u4", "uint": "u4", "unsigned int": "u4", "uint32_t": "u4", "met_uint": "u4",
    "met_ulong": "u4",
    "int32": "i4", "int": "i4", "signed int": "i4", "int32_t": "i4", "met_int": "i4",
    "met_long": "i4",
    "uint64": "u8", "ulonglong": "u8", "unsigned long long": "u8",
    "unsigned long long int": "u8", "uint64_t": "u8", "met_ulong_long": "u8",
    "int64": "i8", "longlong": "i8", "long long": "i8", "long long int": "i8",
    "signed long long": "i8", "signed long long int": "i8", "int64_t": "i8",
    "met_long_long": "i8",
    "float32": "f4", "float": "f4", "met_float": "f4",
    "float64": "f8", "double": "f8", "met_double": "f8",
}


def voxel_dtype(path: object, name: str, big_endian: bool = False) -> np.dtype:
    """The NumPy dtype for a type name as the formats spell it (case and spaces ignored)."""
    key = " ".join(str(name).strip().lower().split())
    if key not in DTYPE_NAMES:
        raise VolumeFormatError(path, f"unknown voxel type {name!r}")
    return np.dtype(("<", ">")[big_endian] + DTYPE_NAMES[key])


def check_dims(path: object, dims: Any) -> tuple[int, int, int]:
    """(W, H, D) as positive ints of sane size, or a VolumeFormatError."""
    try:
        w, h, d = (int(v) for v in dims)
    except (TypeError, ValueError):
        raise VolumeFormatError(path, f"dims must be three integers W H D, got {dims!r}") from None
    if min(w, h, d) < 1 or max(w, h, d) > MAX_AXIS:
        raise VolumeFormatError(path, f"absurd dims {w} x {h} x {d}")
    return w, h, d


def check_spacing(path: object, spacing: Any) -> tuple[float, float, float]:
    try:
        sx, sy, sz = (float(v) for v in spacing)
    except (TypeError, ValueError):
        raise VolumeFormatError(path, f"spacing must be three numbers, got {spacing!r}") from None
    if not all(np.isfinite((sx, sy, sz))) or min(sx, sy, sz) <= 0:
        raise VolumeFormatError(path, f"spacing must be three positive numbers, got {spacing!r}")
    return sx, sy, sz


def supported_dtype(path: object, dtype: np.dtype) -> np.dtype:
    """The native uint8/uint16/float32 type voxels of ``dtype`` are held as: signed 8/16-bit
    shifted into the unsigned range, wider integers and float64 as float32."""
    kind, size = dtype.kind, dtype.itemsize
    if (kind, size) in (("u", 1), ("u", 2), ("f", 4)):
        return dtype.newbyteorder("=")
    if kind == "i" and size in (1, 2):
        return np.dtype(f"u{size}")
    if kind in "iuf" and size <= 8:
        return np.dtype(np.float32)
    raise VolumeFormatError(path, f"unsupported voxel type {dtype}")


def signed_shift(dtype: np.dtype) -> int:
    """What is added to signed 8/16-bit values to hold them unsigned (0 for other types)."""
    return 1 << (8 * dtype.itemsize - 1) if dtype.kind == "i" and dtype.itemsize <= 2 else 0


def to_supported(path: object, data: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """Native-endian uint8/uint16/float32 (:func:`supported_dtype`) with at most one copy
    (none when already so); the metadata says by how much signed data was shifted."""
    dt = data.dtype
    target = supported_dtype(path, dt)
    if dt.kind == target.kind and dt.itemsize == target.itemsize:
        return (data if dt.isnative else data.astype(target)), {}
    if dt.kind == "i" and target.kind == "u":
        # x + 2^(bits-1) in two's complement is x with its top bit flipped: one pass, and
        # NumPy byte-swaps on the way when the input is not native.
        unsigned = data.view(np.dtype(f"{dt.byteorder}u{dt.itemsize}"))
        out = np.empty(data.shape, dtype=target)
        np.bitwise_xor(unsigned, signed_shift(dt), out=out)
        return out, {"value_offset": signed_shift(dt)}
    return data.astype(target), {}


def describe(shape: tuple[int, ...], dtype: np.dtype) -> str:
    dims = "x".join(str(v) for v in reversed(shape[:3]))
    return f"{dims} {dtype.name}" + (" big-endian" if dtype.byteorder == ">" else "")


def make_volume(path: Path, data: np.ndarray, spacing: Any, fmt: str,
                hints: dict[str, Any] | None = None, channels: Any = None, **metadata: Any) -> Volume:
    """The Volume for ``data`` (nz, ny, nx), or (nz, ny, nx, C) with ``channels`` (core.volume.Channel
    each, or None: numbered); hints ``spacing``/``window`` override the file's."""
    hints = hints or {}
    data, extra = to_supported(path, data)
    if hints.get("spacing") is not None:
        spacing = hints["spacing"]
    spacing = check_spacing(path, spacing)
    meta = {"path": str(path), "format": fmt, **extra, **metadata}
    return Volume(data, spacing=spacing, window=hints.get("window"), name=path.name,
                  metadata=meta, value_offset=float(extra.get("value_offset", 0)), channels=channels)


def time_point(path: object, time_index: Any, points: int) -> int:
    """``time_index`` as the index of one of a file's ``points`` time points, or a
    VolumeFormatError naming the file and the count."""
    try:
        t = int(time_index)
    except (TypeError, ValueError):
        raise VolumeFormatError(path, f"time_index must be an integer, got {time_index!r}") from None
    if not 0 <= t < points:
        raise VolumeFormatError(path, f"time_index {t} is out of range: the file holds {points} "
                                f"time point{'s' if points > 1 else ''} (0 to {points - 1})")
    return t


def natural_key(text: str) -> tuple:
    """Sort key that orders 'slice2' before 'slice10'."""
    return tuple(int(part) if part.isdigit() else part.lower()
                 for part in re.split(r"(\d+)", text))


def read_text_header(path: Path, limit: int = 1 << 16) -> str:
    """The first ``limit`` bytes of a text header file, or a VolumeFormatError."""
    regular_file(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(limit)
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    return raw.decode("latin-1")


def one_line(error: object, limit: int = 300) -> str:
    """An error message as one line (libraries' messages run over several), control
    characters shown escaped, at most ``limit`` characters."""
    text = " ".join(str(error).split())
    return printable(text if len(text) <= limit else text[:limit - 3] + "...")


def printable(text: str) -> str:
    """``text`` with control characters escaped, safe to print to a terminal (a header's
    strings could otherwise change a window title or clear the screen)."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in str(text))


def regular_file(path: Path) -> os.stat_result:
    """The stat of ``path``, which must be a regular file (a FIFO or a device would block or
    never end), or a VolumeFormatError."""
    try:
        info = path.stat()
    except FileNotFoundError:
        raise VolumeFormatError(path, "no such file") from None
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        kind = ("a folder" if stat.S_ISDIR(info.st_mode) else
                "a FIFO" if stat.S_ISFIFO(info.st_mode) else "a device or socket")
        raise VolumeFormatError(path, f"not a regular file ({kind})")
    return info


# hints that describe raw voxels only; a file with its own header takes the others (spacing,
# window) as overrides, and its dims are checked against a ``dims`` hint
RAW_HINTS = ("dims", "dtype", "byte_order", "header_bytes", "channels")


def view_hints(hints: dict[str, Any]) -> dict[str, Any]:
    """The hints a file with its own header takes: all but RAW_HINTS."""
    return {k: v for k, v in hints.items() if k not in RAW_HINTS}
