"""Volumes kept alive between frames, and what went wrong when one could not be read.

A file is opened once per (resolved path, hints) and kept while the files its bytes came from
are unchanged: the header, the data file it names and the file its voxels are memory-mapped
from, each identified by one stat (inode, size, modification time), checked on every lookup. So
the ray caster (which keys its GPU texture on the Volume object) uploads it once, and a data
file rewritten or truncated after loading is read again (or reported) before anything reads its
old map, which past a truncated file's end would be a SIGBUS. Failures are remembered the same
way: a missing or truncated file is retried only once it, or the file its error names, changes.

A time series (``obj.volray.is_series``) is one entry too: its steps (core.series.open_series,
listed again once the folder or 4D file changes) and a StepCache of decoded steps within the
preferences' budget, whose thread reads the next steps ahead of playback. :func:`series_volume`
gives the volume of a frame: final frames wait for exactly their step; the viewport never
waits, keeping the step it showed last while the one it wants is read (:func:`series_notes`
says so).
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
from ..core.io.zarr_store import is_url
from ..core.series import MODES, Playback, StepCache, StepTime, VolumeSeries, open_series, step_at, volume_at
from ..core.volume import stack_channels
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
    """An absolute, normalised path for a stored source ('//' is relative to the .blend); a
    built-in's name and a URL as they are."""
    if source.startswith(BUILTIN_PREFIX) or is_url(source):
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


def keys_of(obj: bpy.types.Object) -> list[Key]:
    """The keys of every file ``obj`` reads: its own, then those of the files added to it as
    channels (read with its hints, as the CLI reads --add-channel's)."""
    key = key_of(obj)
    return [key, *((resolve(item.source, obj.library), key[1]) for item in obj.volray.added_channels)]


# (the keys of an object's files) -> (the versions of their volumes, the volume they stack to)
_stacks: dict[tuple[Key, ...], tuple[tuple[int, ...], Volume]] = {}


def object_volume(obj: bpy.types.Object) -> Volume:
    """The volume of ``obj`` (not a series): its file's, followed by the channels of the files
    added to it (core.volume.stack_channels); the same Volume while none of them changes, so
    its GPU texture is uploaded once. Raises VolRayError naming the file at fault."""
    keys = tuple(keys_of(obj))
    parts = [load(*key) for key in keys]
    if len(parts) == 1:
        return parts[0]
    versions = tuple(part.version for part in parts)
    with _lock:
        held = _stacks.get(keys)
    if held is not None and held[0] == versions:
        return held[1]
    stacked = stack_channels(parts)
    with _lock:
        _stacks[keys] = (versions, stacked)
    return stacked


def lookup(obj: bpy.types.Object) -> tuple[Volume | None, str | None]:
    """(volume, None) or (None, what is wrong): never raises, for drawing and rendering. A
    series gives the step of the scene's frame, as the viewport shows it."""
    if not obj.volray.source:
        return None, f"{obj.name}: no volume file set"
    try:
        if obj.volray.is_series:
            return series_volume(obj, wait=False), None
        return object_volume(obj), None
    except VolRayError as e:
        return None, str(e)


def forget(keys: Iterable[Key] | None = None) -> None:
    """Drops the entries of ``keys`` (all by default): their next lookup reads the file again."""
    keys = None if keys is None else list(keys)
    with _lock:
        for stack in [k for k in _stacks if keys is None or set(k) & set(keys)]:
            del _stacks[stack]
        for key in set(_entries) | set(_series) if keys is None else keys:
            _entries.pop(key, None)
            entry = _series.pop(key, None)
            if entry is not None and isinstance(entry[1], SeriesEntry):
                entry[1].steps.close()
        for name in [n for n, shown in _shown.items() if keys is None or shown.key in keys]:
            del _shown[name]


def prune(keep: Iterable[Key]) -> None:
    """Drops the entries no object uses any more (their Volume, and so their GPU texture)."""
    keep = set(keep)
    forget([k for k in list(_entries) + list(_series) if k not in keep])


# -- time series -----------------------------------------------------------------------------
PREFETCH_STEPS = 8  # steps read ahead of the viewport's frame, in playback direction (budget allowing)
MODE_ITEMS = [(mode, {"pingpong": "Ping-Pong"}.get(mode, mode.title()), text[:1].upper() + text[1:])
              for mode, text in MODES.items()]


@dataclass
class SeriesEntry:
    """A series' steps and the cache of its decoded steps."""

    series: VolumeSeries
    steps: StepCache


@dataclass
class _Shown:
    """What the viewport last showed of one object: its entry's key, the frame, the steps and
    the volume (a blend made once), and the steps it waits for (none: it shows its frame)."""

    key: Key
    frame: float
    time: StepTime
    volume: Volume
    waiting: StepTime | None = None


_series: dict[Key, tuple[Stamp, SeriesEntry | VolRayError]] = {}
_shown: dict[str, _Shown] = {}  # object name -> what the viewport shows of its series


def _series_stamp(path: str) -> Stamp:
    """The files whose change lists a series' steps again: the source (a 4D file, a folder) or,
    for a numbered file or a pattern, its folder (files added or removed)."""
    folder = path if os.path.isdir(path) else os.path.dirname(path)
    files = dict.fromkeys(p for p in (path, folder) if os.path.exists(p))
    return tuple((p, _identity(p)) for p in files)


def load_series(path: str, hints: Hints) -> SeriesEntry:
    """The series at the resolved ``path`` (its steps listed, none read); raises VolRayError
    naming the path."""
    key = (path, hints)
    with _lock:
        entry = _series.get(key)
        if entry is None or not _current(entry[0]):
            if entry is not None and isinstance(entry[1], SeriesEntry):
                entry[1].steps.close()
            stamp = _series_stamp(path)
            try:
                series = open_series(path, **hints.kwargs())
                result: SeriesEntry | VolRayError = SeriesEntry(series, StepCache(series, preferences.series_cache_bytes()))
            except VolRayError as e:
                result = e
            except Exception as e:  # a listing's surprise must become a report, not a traceback
                result = VolumeFormatError(path, f"cannot list the series ({type(e).__name__}: {e})")
            _series[key] = (stamp, result)
        result = _series[key][1]
    if isinstance(result, VolRayError):
        raise result.with_traceback(None)
    result.steps.budget = preferences.series_cache_bytes()  # the preference may have changed
    return result


def playback_of(obj: bpy.types.Object) -> Playback:
    """The object's frame -> step settings (core.series.Playback)."""
    s = obj.volray
    return Playback(start=s.series_start, offset=s.series_offset, frames_per_step=s.series_frames_per_step,
                    mode=s.series_mode, blend=s.series_blend)


def scene_frame() -> float:
    """The frame the current scene shows (subframe included)."""
    return float(bpy.context.scene.frame_current_final)


def series_volume(obj: bpy.types.Object, frame: float | None = None, wait: bool = True) -> Volume:
    """The volume ``obj``'s series shows at scene ``frame`` (None: the scene's). ``wait``: the
    exact step(s), read now where not held (final frames: no state of the viewport enters).
    Otherwise the viewport's: the step(s) if held, else the volume it showed last (read now
    only when it has shown none), with the wanted ones read in the background. Either way the
    next steps in playback direction are prefetched. Raises VolRayError naming the step's
    file where a step it needs cannot be read."""
    key = key_of(obj)
    entry = load_series(*key)
    playback = playback_of(obj)
    frame = scene_frame() if frame is None else float(frame)
    time = step_at(frame, len(entry.series), playback)
    shown = _shown.get(obj.name)
    mine = shown if shown is not None and shown.key == key else None
    before = mine.frame if mine is not None else frame - 1  # where playback comes from
    if wait:
        volume = volume_at(time, entry.steps.get)
        _prefetch(entry, playback, frame, before, time)
        return volume
    held = [entry.steps.ready(i) for i in time.steps]  # a step whose file changed is not held
    have = all(volume is not None for volume in held)
    if mine is not None and mine.time == time and have:
        mine.frame, mine.waiting = frame, None
        return mine.volume  # a blend is made once
    failed = next((e for e in map(entry.steps.error, time.steps) if e is not None), None)
    if failed is not None and not have:
        raise failed.with_traceback(None)
    if have or mine is None:  # nothing shown yet: the first draw reads its step
        volume = volume_at(time, lambda i: held[time.steps.index(i)] or entry.steps.get(i))
        _shown[obj.name] = _Shown(key, frame, time, volume)
        _prefetch(entry, playback, frame, before, time)
        return volume
    _prefetch(entry, playback, frame, before, time, wanted=time)
    mine.waiting = time
    return mine.volume


def _prefetch(entry: SeriesEntry, playback: Playback, frame: float, before: float, time: StepTime,
              wanted: StepTime | None = None) -> None:
    """Has ``entry``'s thread read ``wanted``'s steps, then those of the next frames in the
    direction playback moves (from frame ``before`` to ``frame``), PREFETCH_STEPS at most."""
    direction = -1.0 if frame < before else 1.0
    ahead = list(wanted.steps) if wanted is not None else []
    count = len(entry.series)
    reach = int(PREFETCH_STEPS * max(playback.frames_per_step, 1.0)) + 2
    for k in range(1, reach):
        ahead += [i for i in step_at(frame + direction * k, count, playback).steps if i not in time.steps]
        if len(dict.fromkeys(ahead)) >= PREFETCH_STEPS:
            break
    entry.steps.prefetch(list(dict.fromkeys(ahead))[:PREFETCH_STEPS])


def series_notes(objs: Iterable[bpy.types.Object]) -> list[str]:
    """For the viewport: the objects that show an older step while the one of their frame is
    read, as ``warning: <object>: ...`` lines."""
    notes = []
    for obj in objs:
        shown = _shown.get(obj.name)
        if shown is None or shown.waiting is None:
            continue
        entry = _series.get(shown.key)
        series = entry[1].series if entry is not None and isinstance(entry[1], SeriesEntry) else None
        label = f" ({series.steps[shown.waiting.first].label})" if series is not None else ""
        notes.append(f"warning: {obj.name}: step {shown.waiting.first}{label} is being read; "
                     f"showing step {shown.time.first}")
    return notes


def waiting_ready() -> bool:
    """Whether a step some viewport waits for has been read (or has failed) since: it should
    draw again."""
    for shown in _shown.values():
        entry = _series.get(shown.key)
        if shown.waiting is None or entry is None or not isinstance(entry[1], SeriesEntry):
            continue
        steps = entry[1].steps
        if all(steps.ready(i) is not None or steps.error(i) is not None for i in shown.waiting.steps):
            return True
    return False


def any_waiting() -> bool:
    return any(shown.waiting is not None for shown in _shown.values())
