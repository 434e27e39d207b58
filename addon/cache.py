"""Volumes kept alive between frames, and what went wrong when one could not be read.

A file is opened once per (resolved path, hints) and kept while the files its bytes came from
are unchanged: the header, the data file it names and the file its voxels are memory-mapped
from, each identified by one stat (inode, size, modification time), checked on every lookup. So
the ray caster (which keys its GPU texture on the Volume object) uploads it once, and a data
file rewritten or truncated after loading is read again (or reported) before anything reads its
old map, which past a truncated file's end would be a SIGBUS. Failures are remembered the same
way: a missing or truncated file is retried only once it, or the file its error names, changes.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterable
from dataclasses import dataclass

import bpy
import numpy as np

from ..core import VolRayError, Volume, VolumeFormatError, open_volume
from ..core.io.raw import DEFAULT_BYTE_ORDER, DEFAULT_DTYPE
from . import preferences

BUILTIN_PREFIX = "builtin:"
# what a raw file is read as when dtype or byte order are not given (the properties' defaults)
RAW_DEFAULTS = {"dtype": DEFAULT_DTYPE, "byte_order": DEFAULT_BYTE_ORDER}


@dataclass(frozen=True)
class Hints:
    """How to read a file without a header (dims, dtype, byte order) and spacing overrides."""

    dims: tuple[int, int, int] | None = None
    dtype: str | None = None
    byte_order: str | None = None
    spacing: tuple[float, float, float] | None = None
    header_bytes: int | None = None
    allow_external_data: bool = False  # the preference: a header may name files elsewhere

    @classmethod
    def make(cls, dims=None, dtype=None, byte_order=None, spacing=None, header_bytes=None,
             allow_external_data: bool | None = None) -> Hints:
        """Normalised hints, so equal reads get equal keys: zeros mean "not given", dtype and
        byte order go with dims only (with the raw reader's defaults). allow_external_data:
        None reads the add-on's preference."""
        dims = tuple(int(v) for v in dims) if dims is not None and any(dims) else None
        spacing = tuple(float(v) for v in spacing) if spacing is not None and any(spacing) else None
        header_bytes = int(header_bytes) if dims is not None and header_bytes else None
        if dims is None:
            dtype = byte_order = None
        else:
            dtype, byte_order = dtype or RAW_DEFAULTS["dtype"], byte_order or RAW_DEFAULTS["byte_order"]
        if allow_external_data is None:
            allow_external_data = preferences.allow_external_data()
        return cls(dims, dtype, byte_order, spacing, header_bytes, bool(allow_external_data))

    def normalised(self) -> Hints:
        """These read hints as :meth:`make` makes them (what the cache keys on); whether a header
        may name files elsewhere is the add-on's preference, whatever this record says."""
        return Hints.make(self.dims, self.dtype, self.byte_order, self.spacing, self.header_bytes)

    def kwargs(self) -> dict:
        return {k: v for k, v in vars(self).items() if v is not None and v is not False}


Key = tuple[str, Hints]
Stamp = tuple[tuple[str, object], ...]  # (file, its identity) for each file a result came from
_entries: dict[Key, tuple[Stamp, Volume | VolRayError]] = {}
_lock = threading.Lock()  # the render engine may run on another thread than the viewport


def resolve(source: str, library: bpy.types.Library | None = None) -> str:
    """An absolute, normalised path for a stored source ('//' is relative to the .blend)."""
    if source.startswith(BUILTIN_PREFIX):
        return source
    return os.path.normpath(bpy.path.abspath(source, library=library))


def _identity(path: str) -> object:
    """What tells one version of a file's bytes from another: inode, size and modification
    time (a rewrite in place or a new file renamed over it), or None when it cannot be stat'ed."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def mapped_file(data: np.ndarray) -> str | None:
    """The file ``data`` is memory-mapped from (through any views of a np.memmap), or None."""
    while isinstance(data, np.ndarray):
        if isinstance(data, np.memmap) and data.filename:
            return data.filename
        data = data.base
    return None


def _sources(result: Volume | VolRayError) -> list[str]:
    """The files besides the header that ``result`` depends on: the data file the header names
    and the mapped one for a volume, the file an error names."""
    if isinstance(result, Volume):
        return [result.metadata.get("data_file"), mapped_file(result.data)]
    return [result.path] if isinstance(result, VolumeFormatError) else []


def _current(stamp: Stamp) -> bool:
    return all(_identity(path) == identity for path, identity in stamp)


def load(path: str, hints: Hints) -> Volume:
    """The volume at the resolved ``path``; raises VolRayError naming the file and the problem."""
    key = (path, hints)
    with _lock:
        entry = _entries.get(key)
        if entry is None or not _current(entry[0]):
            header = () if path.startswith(BUILTIN_PREFIX) else ((path, _identity(path)),)  # before reading
            try:
                result: Volume | VolRayError = open_volume(path, **hints.kwargs())
            except VolRayError as e:
                result = e
            except Exception as e:  # a corrupt file must become a report, not a traceback
                result = VolumeFormatError(path, f"cannot read ({type(e).__name__}: {e})")
            others = dict.fromkeys(os.path.normpath(f) for f in _sources(result) if f)
            others.pop(path, None)
            _entries[key] = (header + tuple((f, _identity(f)) for f in others), result)
        result = _entries[key][1]
    if isinstance(result, VolRayError):
        raise result.with_traceback(None)
    return result


def key_of(obj: bpy.types.Object) -> Key:
    s = obj.volray
    hints = Hints.make(tuple(s.dims), s.dtype, s.byte_order, tuple(s.spacing), s.header_bytes)
    return resolve(s.source, obj.library), hints


def lookup(obj: bpy.types.Object) -> tuple[Volume | None, str | None]:
    """(volume, None) or (None, what is wrong): never raises, for drawing and rendering."""
    if not obj.volray.source:
        return None, f"{obj.name}: no volume file set"
    try:
        return load(*key_of(obj)), None
    except VolRayError as e:
        return None, str(e)


def forget(keys: Iterable[Key] | None = None) -> None:
    """Drops the entries of ``keys`` (all by default): their next lookup reads the file again."""
    with _lock:
        for key in list(_entries) if keys is None else keys:
            _entries.pop(key, None)


def prune(keep: Iterable[Key]) -> None:
    """Drops the entries no object uses any more (their Volume, and so their GPU texture)."""
    keep = set(keep)
    forget([k for k in list(_entries) if k not in keep])
