"""Volumes kept alive between frames, and what went wrong when one could not be read.

A file is opened once per (resolved path, hints) and kept while its modification stamp holds,
so the ray caster (which keys its GPU texture on the Volume object) uploads it once. Failures
are remembered the same way: a missing file is retried only once it appears or changes.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterable
from dataclasses import dataclass

import bpy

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

    def kwargs(self) -> dict:
        return {k: v for k, v in vars(self).items() if v is not None and v is not False}


Key = tuple[str, Hints]
_entries: dict[Key, tuple[object, Volume | VolRayError]] = {}
_lock = threading.Lock()  # the render engine may run on another thread than the viewport


def resolve(source: str, library: bpy.types.Library | None = None) -> str:
    """An absolute, normalised path for a stored source ('//' is relative to the .blend)."""
    if source.startswith(BUILTIN_PREFIX):
        return source
    return os.path.normpath(bpy.path.abspath(source, library=library))


def _stamp(path: str) -> object:
    if path.startswith(BUILTIN_PREFIX):
        return BUILTIN_PREFIX
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


def load(path: str, hints: Hints) -> Volume:
    """The volume at the resolved ``path``; raises VolRayError naming the file and the problem."""
    key, stamp = (path, hints), _stamp(path)
    with _lock:
        entry = _entries.get(key)
        if entry is None or entry[0] != stamp:
            try:
                result: Volume | VolRayError = open_volume(path, **hints.kwargs())
            except VolRayError as e:
                result = e
            except Exception as e:  # a corrupt file must become a report, not a traceback
                result = VolumeFormatError(path, f"cannot read ({type(e).__name__}: {e})")
            _entries[key] = (stamp, result)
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
