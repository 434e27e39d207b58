"""NRRD volumes (.nrrd with attached data, .nhdr with a detached data file).

The header is parsed by pynrrd (``nrrd.read_header``), fed line by line from at most
_HEADER_LIMIT bytes, so the byte length of an attached header is known exactly and raw
voxels can be memory-mapped. The voxels come through the shared path (voxels.py):
raw (memory-mapped), gzip, bzip2 and ascii encodings.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..errors import VolumeFormatError
from ..volume import MAX_CHANNELS, Channel, Volume
from ._common import check_dims, check_spacing, one_line, printable, regular_file, time_point, voxel_dtype
from .header import VolumeHeader, volume_from_header
from .voxels import VoxelLayout, check_offset, data_file

_HEADER_LIMIT = 1 << 20
_ENCODINGS = {"raw": "raw", "gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2",
              "ascii": "ascii", "text": "ascii", "txt": "ascii"}
_MAGIC = re.compile(rb"NRRD000\d\r?\n")
# the fields NRRD defines (pynrrd's names); every other entry is a key/value pair
_FIELDS = {"dimension", "lineskip", "line skip", "byteskip", "byte skip", "space dimension",
           "min", "max", "oldmin", "old min", "oldmax", "old max", "endian", "encoding",
           "content", "sample units", "datafile", "data file", "space", "type", "sizes",
           "spacings", "thicknesses", "axismins", "axis mins", "axismaxs", "axis maxs", "kinds",
           "centerings", "labels", "units", "space units", "space origin",
           "measurement frame", "space directions", "number", "block size", "blocksize"}
_LIST = re.compile(rb"data ?file:\s*LIST\b", re.IGNORECASE)
_SLICE_NAME = re.compile(r"%0?\d*d")  # the one printf conversion a data file pattern may hold
_DESCRIPTIVE = ("content", "space", "space origin", "kinds", "units", "space units")
# the kinds of a 4D file's last axis that make it a time series ("???"/"none": unknown)
_TIME_KINDS = {"time", "domain", "list", "???", "none"}


def parse_header(path: Path) -> tuple[dict[str, Any], int, list[str]]:
    """pynrrd's parsed fields of a NRRD header, its byte length, and the file names listed
    after ``data file: LIST`` (which pynrrd cannot parse: they end the header)."""
    import nrrd

    regular_file(path)
    try:
        with open(path, "rb") as fh:
            if not _MAGIC.match(fh.read(10)):
                fh.seek(0)
                raise VolumeFormatError(path, f"not a NRRD file: it starts with {fh.read(8)!r}")
            fh.seek(0)
            consumed, listed = [0], []
            fields = dict(nrrd.read_header(_lines(path, fh, consumed, listed)))
    except VolumeFormatError:
        raise
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    except Exception as exc:  # pynrrd raises NRRDError, ValueError, IndexError, ...
        raise VolumeFormatError(path, f"bad NRRD header: {one_line(exc)}") from None
    return fields, consumed[0], listed


def _lines(path: Path, fh: BinaryIO, consumed: list[int], listed: list[str]) -> Iterator[bytes]:
    """The header's lines for pynrrd, counting their bytes, with field names lower-cased
    (key/value pairs, ``key:=value``, keep theirs); a header may not run past the limit.
    The lines after ``data file: LIST`` go to ``listed``."""
    while True:
        line = fh.readline(_HEADER_LIMIT - consumed[0] + 1)
        if not line:
            return
        consumed[0] += len(line)
        if consumed[0] > _HEADER_LIMIT:
            raise VolumeFormatError(path, "NRRD header too long (no blank line in "
                                    f"{_HEADER_LIMIT} bytes)")
        colon = line.find(b":")
        if colon > 0 and line[colon + 1:colon + 2] != b"=" and not line.startswith(b"#"):
            line = line[:colon].lower() + line[colon:]
        yield line
        if _LIST.match(line):
            rest = fh.read(_HEADER_LIMIT - consumed[0] + 1)
            if consumed[0] + len(rest) > _HEADER_LIMIT:
                raise VolumeFormatError(path, "NRRD file list too long")
            listed += [name for name in rest.decode("latin-1").splitlines() if name.strip()]
            return


def _field(path: Path, fields: dict[str, Any], *names: str, default: Any = None) -> Any:
    for name in names:
        if name in fields:
            return fields[name]
    if default is None:
        raise VolumeFormatError(path, f"NRRD header lacks the required field {names[0]!r}")
    return default


def _spacing(path: Path, fields: dict[str, Any], axes: list[int], ndim: int,
             meta: dict[str, Any]) -> list[float]:
    """Voxel spacing along the kept axes: from 'space directions' or 'spacings', else 1.

    A spacing of nan means "unknown" in NRRD: 1 is used and the metadata says so; zero or
    infinite spacings are refused.
    """
    if "space directions" in fields:
        vectors = np.atleast_2d(np.asarray(fields["space directions"], dtype=np.float64))
        if vectors.shape[0] != ndim:
            raise VolumeFormatError(path, "NRRD 'space directions' does not list one vector "
                                    "(or none) per axis")
        out = []
        for a in axes:
            if np.isnan(vectors[a]).all():
                raise VolumeFormatError(path, f"NRRD axis {a} is not spatial ('none')")
            out.append(float(np.linalg.norm(vectors[a])))
        return out
    if "spacings" in fields:
        values = np.atleast_1d(np.asarray(fields["spacings"], dtype=np.float64))
        if values.size != ndim:
            raise VolumeFormatError(path, "NRRD 'spacings' does not give one value per axis")
        out = []
        for a in axes:
            if np.isnan(values[a]):
                meta.setdefault("spacing_unknown", []).append(a)
                out.append(1.0)
            else:
                out.append(abs(float(values[a])))
        return out
    return [1.0, 1.0, 1.0][: len(axes)]


def read_nrrd_header(path: str | os.PathLike, allow_external_data: bool = False,
                     **hints: Any) -> VolumeHeader:
    """The header of a NRRD volume; its voxels are not read."""
    path = Path(path)
    fields, header_len, listed = parse_header(path)
    dtype = voxel_dtype(path, str(_field(path, fields, "type")))
    ndim = _field(path, fields, "dimension")
    sizes = [int(v) for v in np.atleast_1d(_field(path, fields, "sizes"))]
    if not isinstance(ndim, int) or len(sizes) != ndim or not 1 <= ndim <= 4 or min(sizes) < 1:
        raise VolumeFormatError(path, f"bad NRRD sizes {sizes[:8]} for dimension {ndim}")
    # Keep the spatial axes: a 4D file is accepted when its extra axis has size 1, is time (its
    # last axis: one time point is read, hint time_index, default 0) or a channel (vector) axis.
    axes = list(range(ndim))
    meta: dict[str, Any] = {}
    time_index = None
    channel_axis = None
    if ndim == 4:
        extra = [a for a in axes if sizes[a] == 1]
        if extra:
            axes.remove(extra[0])
        elif _last_axis_is_time(fields, sizes):
            time_index = time_point(path, hints.get("time_index", 0), sizes[3])
            meta.update(time_index=time_index, time_points=sizes[3])
            axes.remove(3)
        else:
            channel_axis = _channel_axis(path, fields, sizes)
            axes.remove(channel_axis)
    spacing = _spacing(path, fields, axes, ndim, meta)
    # a Slicer segmentation's Segment<N>_Name/_Color/_LabelValue key/value pairs (core.labels)
    segments = {k: str(v) for k, v in fields.items() if k.startswith("Segment") and "_" in k}
    if segments:
        meta["key_values"] = segments
    spacing = spacing + [1.0] * (3 - len(spacing))
    dims = check_dims(path, [sizes[a] for a in axes] + [1] * (3 - len(axes)))
    if hints.get("spacing") is not None:
        spacing = hints["spacing"]
    spacing = check_spacing(path, spacing)
    encoding = str(_field(path, fields, "encoding")).lower()
    if encoding not in _ENCODINGS:
        raise VolumeFormatError(path, f"unsupported NRRD encoding {encoding!r}")
    encoding = _ENCODINGS[encoding]
    endian = str(_field(path, fields, "endian", default="little")).lower()
    if endian not in ("little", "big"):
        raise VolumeFormatError(path, f"bad NRRD endian {endian!r}")
    dtype = dtype.newbyteorder(">" if endian == "big" else "<")
    line_skip = _field(path, fields, "line skip", "lineskip", default=0)
    byte_skip = _field(path, fields, "byte skip", "byteskip", default=0)
    if line_skip < 0:
        raise VolumeFormatError(path, f"bad NRRD 'line skip' {line_skip}")
    byte_skip = check_offset(path, byte_skip, "NRRD 'byte skip'", allow_external_data)
    if byte_skip == -1 and (encoding != "raw" or line_skip):
        raise VolumeFormatError(path, "NRRD 'byte skip: -1' needs raw encoding, no line skip")
    if byte_skip == -1 and time_index is not None:
        raise VolumeFormatError(path, "NRRD 'byte skip: -1' with a time axis is not supported")
    name = str(_field(path, fields, "data file", "datafile", default=""))
    names = _data_files(path, name, listed, ndim, dims[2])
    if names:
        sources = [data_file(path, n, allow_external_data) for n in names]
        base = 0
    elif path.suffix.lower() == ".nhdr":
        raise VolumeFormatError(path, "the .nhdr header names no 'data file'")
    else:
        sources, base = [path], header_len
    w, h, d = dims
    slab = d // len(sources)
    # a time point's voxels follow those of the time points before it
    before = 0 if time_index is None else time_index * w * h * d * dtype.itemsize
    channels: tuple[Channel, ...] = ()
    if channel_axis is not None:
        if len(sources) > 1:
            raise VolumeFormatError(path, "a NRRD of channels in several data files is not supported")
        channels = _channels(fields, channel_axis, sizes[channel_axis])
        # interleaved: each x row holds C values a voxel; else each channel's volume in turn
        w, slab = (w * len(channels), slab) if channel_axis == 0 else (w, slab * len(channels))
    layouts = tuple(VoxelLayout(source, (w, h, slab), dtype, encoding, offset=base,
                                from_end=byte_skip == -1, line_skip=line_skip,
                                byte_skip=max(byte_skip, 0) + before, exact=time_index is None)
                    for source in sources)
    source = sources[0]
    if len(sources) > 1:
        meta["data_files"] = len(sources)
    meta["encoding"] = encoding
    if source != path:
        meta["data_file"] = str(source)
    for key in _DESCRIPTIVE:
        if key in fields:
            meta[key.replace(" ", "_")] = _text(fields[key])
    pairs = {k: str(v) for k, v in fields.items() if k not in _FIELDS}
    if pairs:
        meta["key_values"] = pairs
    claimed = sum(layout.nbytes for layout in layouts)
    return VolumeHeader(path, "nrrd", dims, dtype, spacing, claimed, meta, layouts, channels, channel_axis == 0)


# NRRD axis kinds of space and time; any other kind of a 4D file's extra axis is a channel axis
_NOT_CHANNELS = {"domain", "space", "time"}
# kinds whose components are colours
_COLOUR_KINDS = {"rgb-color": "RGB", "rgba-color": "RGBA", "3-color": "RGB", "4-color": "RGBA"}
_COLOURS = {"R": (1.0, 0.0, 0.0), "G": (0.0, 1.0, 0.0), "B": (0.0, 0.0, 1.0), "A": None}


def _last_axis_is_time(fields: dict[str, Any], sizes: list[int]) -> bool:
    """Whether the extra axis of a 4D NRRD is time: its last axis, of kind time (or of a kind
    that says nothing, "list", "domain", "???", "none", while the first axis is no channel);
    without kinds, unless the first axis is short enough to be channels (2..MAX_CHANNELS)."""
    kinds = [str(k).lower() for k in fields.get("kinds", [])]
    if len(kinds) == len(sizes):
        return kinds[3] == "time" or (kinds[3] in _TIME_KINDS and kinds[0] in _NOT_CHANNELS)
    return not 2 <= sizes[0] <= MAX_CHANNELS


def _channel_axis(path: Path, fields: dict[str, Any], sizes: list[int]) -> int:
    """The channel axis of a 4D NRRD: the first or last axis, by its kind (or, without kinds,
    the first axis), of 2..MAX_CHANNELS values."""
    kinds = [str(k).lower() for k in fields.get("kinds", [])]
    if kinds and len(kinds) == len(sizes):
        candidates = [a for a in (0, 3) if kinds[a] not in _NOT_CHANNELS]
    else:
        candidates = [0]
    if not candidates or not 2 <= sizes[candidates[0]] <= MAX_CHANNELS:
        raise VolumeFormatError(path, f"a 4D NRRD (sizes {sizes}, kinds {kinds or 'none'}) is not a volume of "
                                f"1..{MAX_CHANNELS} channels on its first or last axis")
    return candidates[0]


def _channels(fields: dict[str, Any], axis: int, count: int) -> tuple[Channel, ...]:
    """The channels of a NRRD's channel axis: named (and coloured) by a colour kind, else by
    the axis label and number."""
    kinds = [str(k).lower() for k in fields.get("kinds", [])]
    colours = _COLOUR_KINDS.get(kinds[axis]) if axis < len(kinds) else None
    if colours is not None and len(colours) == count:
        return tuple(Channel(letter, color=_COLOURS[letter]) for letter in colours)
    labels = list(fields.get("labels", []))
    label = printable(str(labels[axis])).strip() if axis < len(labels) else ""
    return tuple(Channel(f"{label or 'channel'} {i + 1}") for i in range(count))


def _data_files(path: Path, name: str, listed: list[str], ndim: int, depth: int) -> list[str]:
    """The data file names a 'data file' field gives: one, a printf pattern with
    ``min max step [subdim]``, or ``LIST [subdim]`` and the lines after it. Several files
    each hold an equal slab along z (subdim = dimension - 1: one slice each)."""
    parts = name.split()
    if not parts:
        return []
    if parts[0].upper() == "LIST":
        names, extra = [n.strip() for n in listed], parts[1:]
    elif len(parts) >= 4 and "%" in parts[0]:
        pattern, extra = parts[0], parts[4:]
        if len(_SLICE_NAME.findall(pattern)) != 1 or "%" in _SLICE_NAME.sub("", pattern):
            raise VolumeFormatError(path, f"bad NRRD data file pattern {pattern!r}: one %d")
        try:
            first, last, step = (int(v) for v in parts[1:4])
        except ValueError:
            raise VolumeFormatError(path, f"bad NRRD data file range {name!r}") from None
        if step == 0 or (last - first) * step < 0 or (last - first) // step >= depth:
            raise VolumeFormatError(path, f"bad NRRD data file range {name!r} for {depth} "
                                    "slices")
        names = [pattern % i for i in range(first, last + (1 if step > 0 else -1), step)]
    else:
        return [name]
    try:
        subdim = int(extra[0]) if extra else ndim - 1
    except ValueError:
        raise VolumeFormatError(path, f"bad NRRD data file subdim {extra[0]!r}") from None
    if ndim != 3 or subdim not in (2, 3) or not names or depth % len(names) or \
            (subdim == 2 and len(names) != depth):
        raise VolumeFormatError(path, f"{len(names)} NRRD data files cannot split "
                                f"{depth} slices into equal slabs (subdim {subdim})")
    return names


def _text(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return " ".join(f"{v:g}" for v in value.ravel())
    if isinstance(value, (list, tuple)):
        return " ".join(map(str, value))
    return str(value)


def read_nrrd(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open a NRRD volume; raw-encoded voxels are memory-mapped."""
    return volume_from_header(read_nrrd_header(path, **hints), hints)
