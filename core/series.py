"""Time series: a sequence of volumes (steps) read when needed, and how the scene's frames play it.

- :func:`open_series` lists the steps of a 4D file (its time points: NIfTI, NRRD whose last
  axis is time, ImageJ / OME-TIFF with T), of numbered files (a folder of them, a glob pattern,
  or one numbered file standing for its siblings: ``frame_0001.raw``, ``scan_001.nrrd``,
  ``smoke_0001.vdb``) or of a list of files. Nothing but file names and one header is read.
- :class:`VolumeSeries` reads one step through ``core.io.open_volume`` (whose readers check each
  step's claim against the memory budget, core.limits); every step must have the shape of the
  first one read. One window and transfer function for the series come from a first look at a
  few steps (:meth:`VolumeSeries.look_volume`), per-step statistics on demand.
- :func:`step_at` is the frame -> step mapping (start frame, offset, frames per step, hold /
  loop / ping-pong, optional blending between two steps), a pure function.
- :class:`StepCache` keeps decoded steps within a byte budget and reads the next steps in a
  background thread (:meth:`StepCache.prefetch`), never blocking its caller.
"""

from __future__ import annotations

import dataclasses
import glob
import math
import os
import re
import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import io
from .errors import SettingsError, VolRayError, VolumeFormatError
from .histogram import FirstLook, first_look
from .volume import Volume

# what frames beyond a series' ends show, by mode
MODES = {"hold": "before the first step and after the last, hold it",
         "loop": "after the last step, start again at the first",
         "pingpong": "play forwards, then backwards, and so on, without repeating the ends"}
LOOK_STEPS = 3  # steps the series' first look reads: the first, the middle and the last
# formats whose files in a folder or pattern are slices of one volume, not steps
SLICE_FORMATS = ("stack", "dicom")
# header files that name a data file beside them: their data files are not steps of their own
SIDECAR_HEADERS = (".nhdr", ".mhd", ".dat")
_DIGITS = re.compile(r"(\d+)(?!.*\d)")  # the last run of digits of a name


@dataclass(frozen=True)
class Step:
    """One time step: the file it is read from and, in a 4D file, its time point."""

    path: Path
    time_index: int | None = None

    @property
    def label(self) -> str:
        return self.path.name if self.time_index is None else f"{self.path.name} [t={self.time_index}]"

    def hints(self) -> dict[str, Any]:
        return {} if self.time_index is None else {"time_index": self.time_index}


@dataclass(frozen=True)
class StepStatistics:
    """What one step holds: its file, dims (W, H, D), voxel type and value range (data units)."""

    index: int
    label: str
    dims: tuple[int, int, int]
    dtype: str
    value_range: tuple[float, float]


class VolumeSeries:
    """The steps of a time series and how to read them (``hints``: as for open_volume, given
    to every step). ``reader`` (default core.io.open_volume, looked up when a step is read)
    opens one step."""

    def __init__(self, steps: Sequence[Step], name: str, hints: dict[str, Any] | None = None,
                 reader: Callable[..., Volume] | None = None) -> None:
        if not steps:
            raise VolumeFormatError(name, "the series holds no steps")
        self.steps = tuple(steps)
        self.name = name
        self.hints = {k: v for k, v in (hints or {}).items() if v is not None}
        self.reader = reader
        self._shape: tuple[tuple[int, int, int], str, tuple[float, float, float], str] | None = None
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self.steps)

    def check_index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or not 0 <= index < len(self.steps):
            raise SettingsError(f"step {index!r} is out of range: {self.name} has {len(self.steps)} "
                                f"step{'s' if len(self.steps) > 1 else ''} (0 to {len(self.steps) - 1})")
        return int(index)

    def read(self, index: int) -> Volume:
        """Step ``index`` as a Volume, read now, in the series' texture slot; VolumeFormatError
        naming the step's file where it is missing or unreadable, or where its shape differs from
        the steps read before."""
        step = self.steps[self.check_index(index)]
        reader = self.reader or io.open_volume
        volume = reader(step.path, **{**self.hints, **step.hints()})
        if step.time_index is None and int(volume.metadata.get("time_points", 1)) > 1:
            raise VolumeFormatError(step.path, f"holds {volume.metadata['time_points']} time points: a step "
                                    "of a series of files must be one 3D volume")
        shape = (volume.dims, volume.data.dtype.newbyteorder("=").name, volume.spacing, step.label)
        with self._lock:
            if self._shape is None:
                self._shape = shape
        first = self._shape
        if shape[:3] != first[:3]:
            raise VolumeFormatError(step.path, f"step {index} is {_describe(shape)}, but {first[3]} is "
                                    f"{_describe(first)}: every step of a series must have the same shape")
        volume.texture_slot = self  # the steps take turns in one GPU texture
        return volume

    def statistics(self, index: int, volume: Volume | None = None) -> StepStatistics:
        """Step ``index``'s dims, type and value range (read now unless ``volume`` is that step)."""
        volume = self.read(index) if volume is None else volume
        return StepStatistics(index, self.steps[index].label, volume.dims,
                              volume.data.dtype.newbyteorder("=").name, volume.value_range())

    def look_indices(self, count: int = LOOK_STEPS) -> list[int]:
        """The steps a first look reads: ``count`` of them spread evenly, the first and the last
        included."""
        n, taken = len(self.steps), max(1, min(count, len(self.steps)))
        return sorted({round(k * (n - 1) / max(taken - 1, 1)) for k in range(taken)})

    def look_volume(self, count: int = LOOK_STEPS, read: Callable[[int], Volume] | None = None) -> Volume:
        """One volume of the shape of a step whose z slices come in turn from ``count`` steps
        spread over the series (slice z from the (z mod count)-th of them): its histogram pools
        their values, so the first look's window and ramp fit the series, not one step; steps
        that cannot be read are left out while one can. ``read``: how to get a step (default
        :meth:`read`; a StepCache's ``get`` reuses what it holds)."""
        read = read or self.read
        indices, volumes, failures = [], [], []
        for index in self.look_indices(count):  # a missing step leaves the look to the others
            try:
                volumes.append(read(index))
                indices.append(index)
            except VolumeFormatError as e:
                failures.append(e)
        if not volumes:
            raise failures[0]
        first = volumes[0]
        if len(volumes) == 1:
            return first
        data = np.empty(first.data.shape, first.data.dtype)
        for k, volume in enumerate(volumes):
            data[k::len(volumes)] = volume.data[k::len(volumes)]
        return Volume(data, spacing=first.spacing, name=f"{self.name} (steps {', '.join(map(str, indices))})",
                      value_offset=first.value_offset, metadata=dict(first.metadata))

    def first_look(self, count: int = LOOK_STEPS, read: Callable[[int], Volume] | None = None) -> FirstLook:
        """The window and starting transfer function of the whole series (see look_volume)."""
        return first_look(self.look_volume(count, read))


def _describe(shape: tuple) -> str:
    dims, dtype, spacing, _ = shape
    return f"{'x'.join(map(str, dims))} {dtype} spacing {' '.join(f'{v:g}' for v in spacing)}"


def _format_of(path: Path) -> str | None:
    reader = io.by_suffix(path)
    return reader.name if reader is not None else None


def _volume_files(where: object, files: list[Path], fill: bool = True) -> list[Path]:
    """The step files among ``files``: volume files of one kind in natural order (``fill``:
    gaps in their numbering filled, with_gaps), the data files of sidecar headers left out; a
    VolumeFormatError where none are, or several kinds."""
    candidates = sorted((p for p in files if p.is_file() and not p.name.startswith(".")),
                        key=lambda p: io.natural_key(p.name))
    headers = {p.with_suffix("").name for p in candidates if p.suffix.lower() in SIDECAR_HEADERS}
    # TIFFs are steps where they hold volumes (the first one tells), else slices of one volume
    tiffs = [p for p in candidates if _format_of(p) == "tiff"]
    volume_tiffs = bool(tiffs) and _is_volume_tiff(tiffs[0])
    steps = []
    for p in candidates:
        kind = _format_of(p)
        if kind is None or kind in SLICE_FORMATS or (kind == "tiff" and not volume_tiffs):
            continue
        if kind == "raw" and p.suffix.lower() not in SIDECAR_HEADERS and p.with_suffix("").name in headers:
            continue  # the data file of a header beside it
        steps.append(p)
    if not steps:
        raise VolumeFormatError(where, "no volume files for a time series (TIFF/PNG slices and DICOM files "
                                "are slices of one volume)")
    kinds: dict[str, list[Path]] = {}
    for p in steps:
        kinds.setdefault(_suffix(p), []).append(p)
    if len(kinds) > 1:
        held = ", ".join(f"{suffix} ({len(found)} file(s))" for suffix, found in kinds.items())
        raise VolumeFormatError(where, f"the time series mixes kinds of files: {held}; name one kind by a "
                                f"pattern such as {os.fspath(Path(os.fspath(where)) / ('*' + next(iter(kinds))))!r}")
    return with_gaps(steps) if fill else sorted(steps, key=lambda p: io.natural_key(p.name))


def _suffix(path: Path) -> str:
    name = path.name.lower()
    return max((s for s in io.SUFFIXES if name.endswith(s)), key=len, default=path.suffix.lower())


def _is_volume_tiff(path: Path) -> bool:
    """A TIFF that holds a 3D volume (several pages), not one slice."""
    try:
        return io.read_header(path).dims[2] > 1
    except VolRayError:
        return True  # a damaged file is a step that fails when it is read, naming itself


def _numbering(path: Path) -> tuple[str, str, str] | None:
    """(prefix, digits, rest) of a name whose stem ends in a number (``frame_0012`` ``.raw``)."""
    suffix = _suffix(path)
    stem = path.name[: len(path.name) - len(suffix)] if suffix else path.name
    match = _DIGITS.search(stem)
    if match is None:
        return None
    return stem[: match.start()], match.group(1), stem[match.end():] + path.name[len(stem):]


def numbered_siblings(path: Path) -> list[Path]:
    """``path`` and the files beside it whose names differ from it only in the number it ends
    with (before its suffix), gaps in the numbering filled (see with_gaps); [path] for a name
    without a number."""
    parts = _numbering(path)
    if parts is None:
        return [path]
    prefix, _, rest = parts
    pattern = re.compile(re.escape(prefix) + r"(\d+)" + re.escape(rest) + "$")
    found = [p for p in path.parent.iterdir() if pattern.match(p.name) and p.is_file()]
    return with_gaps(found) if found else [path]


MAX_GAP_SHARE = 0.5  # numbered files missing more of their numbers than this are not one sequence


def with_gaps(paths: list[Path]) -> list[Path]:
    """Files numbered in one sequence (one prefix and suffix, numbers one apart, or a common
    stride apart, most of them there) in numeric order, with the names of the numbers missing
    from it put in (steps whose file is
    gone: reading one fails naming it, and the later steps keep their places); other lists in
    natural order, as they are."""
    ordered = sorted(paths, key=lambda p: io.natural_key(p.name))
    parts = [_numbering(p) for p in ordered]
    if len(ordered) < 2 or None in parts or len({(a, c) for a, _, c in parts}) != 1 \
            or len({p.parent for p in ordered}) != 1:
        return ordered
    numbers = [int(b) for _, b, _ in parts]
    if len(set(numbers)) != len(numbers):
        return ordered
    order = sorted(range(len(numbers)), key=numbers.__getitem__)
    numbers, ordered = [numbers[i] for i in order], [ordered[i] for i in order]
    # numbered one by one (Blender's image sequences), else by a common stride (every 10th
    # output of a simulation)
    stride = next((k for k in (1, math.gcd(*(n - numbers[0] for n in numbers)))
                   if len(numbers) >= (1 - MAX_GAP_SHARE) * ((numbers[-1] - numbers[0]) // k + 1)), None)
    if stride is None:
        return ordered
    expected = range(numbers[0], numbers[-1] + 1, stride)
    widths = {len(b) for _, b, _ in parts}
    width = widths.pop() if len(widths) == 1 else 0
    prefix, _, rest = parts[0]
    by_number = dict(zip(numbers, ordered, strict=True))
    return [by_number.get(n, ordered[0].parent / f"{prefix}{n:0{width}d}{rest}") for n in expected]


def series_steps(source: str | os.PathLike | Sequence[str | os.PathLike], **hints: Any) -> list[Step]:
    """The steps ``source`` names: a 4D file's time points; a folder's or a glob pattern's volume
    files; a numbered file and its siblings; a list of files (in natural order). A VolumeFormatError
    names the path where there are none."""
    if not isinstance(source, (str, os.PathLike)):
        paths = [Path(os.fspath(p)) for p in source]
        if len(paths) == 1:
            return series_steps(paths[0], **hints)
        for p in paths:
            if not p.is_file():
                raise VolumeFormatError(p, "no such file")
        return [Step(p) for p in _volume_files(paths[0].parent, paths, fill=False)]
    path = Path(os.fspath(source))
    if os.fspath(path).startswith("builtin:"):
        raise VolumeFormatError(path, "a built-in volume is not a time series")
    if not path.exists() and any(c in os.fspath(path) for c in "*?["):
        matches = [Path(p) for p in glob.glob(os.fspath(path))]
        if not matches:
            raise VolumeFormatError(path, "no files match this pattern")
        return [Step(p) for p in _volume_files(path, matches)]
    if not path.exists():
        raise VolumeFormatError(path, "no such file or folder")
    if path.is_dir():
        try:
            listed = list(path.iterdir())
        except OSError as exc:
            raise VolumeFormatError(path, f"cannot list the folder: {exc.strerror or exc}") from None
        if any(_format_of(p) == "dicom" for p in listed):  # a DICOM series with temporal positions
            points = io.time_points(path, **hints)
            if points > 1:
                return [Step(path, t) for t in range(points)]
        return [Step(p) for p in _volume_files(path, listed)]
    points = io.time_points(path, **hints)
    if points > 1:
        return [Step(path, t) for t in range(points)]
    return [Step(p) for p in numbered_siblings(path)]


def open_series(source: str | os.PathLike | Sequence[str | os.PathLike], *,
                reader: Callable[..., Volume] | None = None, **hints: Any) -> VolumeSeries:
    """The time series ``source`` names (see series_steps); no step's voxels are read. hints:
    as for open_volume, given to every step."""
    hints = {k: v for k, v in hints.items() if v is not None and k != "time_index"}
    steps = series_steps(source, **hints)
    if len(steps) > 1 and _format_of(steps[0].path) == "vdb" and "index_box" not in hints:
        hints["index_box"] = vdb_box(steps, hints)
    if isinstance(source, (str, os.PathLike)):
        name = Path(os.fspath(source)).name
    else:
        name = Path(os.fspath(source[0])).name
    return VolumeSeries(steps, name, hints, reader)


def vdb_box(steps: Sequence[Step], hints: dict[str, Any]) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The index box holding every frame's active box of an OpenVDB sequence (from their
    headers: no tree is read), so that every step is densified over it: a smoke cache whose
    box grows has steps of one shape, in one place. Frames that cannot be read are left out
    (reading them fails, naming them)."""
    lows, highs = [], []
    for step in steps:
        try:
            header = io.read_header(step.path, **hints)
        except VolumeFormatError:
            continue
        low = np.array(header.metadata["index_min"])
        lows.append(low)
        highs.append(low + np.array(header.dims) - 1)
    if not lows:
        raise VolumeFormatError(steps[0].path, "no frame of the OpenVDB sequence can be read")
    return tuple(int(v) for v in np.min(lows, axis=0)), tuple(int(v) for v in np.max(highs, axis=0))


def is_series_source(source: str | os.PathLike) -> bool:
    """Whether ``source`` can only be a time series: a folder or glob pattern of volume files
    (not slices), which open_volume does not read as one volume."""
    path = Path(os.fspath(source))
    if os.fspath(path).startswith("builtin:"):
        return False
    if path.is_dir():
        files = [p for p in path.iterdir() if p.is_file() and not p.name.startswith(".")]
    elif not path.exists() and any(c in os.fspath(path) for c in "*?["):
        files = [Path(p) for p in glob.glob(os.fspath(path))]
    else:
        return False
    formats = {_format_of(p) for p in files} - {None}
    if not formats or formats & set(SLICE_FORMATS):
        return False
    if formats == {"tiff"}:  # TIFF slices of one volume, or TIFF volumes
        return _is_volume_tiff(min((p for p in files if _format_of(p) == "tiff"), key=lambda p: io.natural_key(p.name)))
    return True


# ---------------------------------------------------------------------------------------------
# frames to steps


@dataclass(frozen=True)
class Playback:
    """How scene frames map to steps: step 0 shows at frame ``start``; ``offset`` steps are
    skipped; each step lasts ``frames_per_step`` frames; past the ends ``mode`` holds the last
    step, loops, or plays back and forth (pingpong); ``blend`` mixes the two steps a frame lies
    between, linearly."""

    start: float = 1.0
    offset: float = 0.0
    frames_per_step: float = 1.0
    mode: str = "hold"
    blend: bool = False

    def __post_init__(self) -> None:
        for name in ("start", "offset", "frames_per_step"):
            if not math.isfinite(float(getattr(self, name))):
                raise SettingsError(f"series {name.replace('_', ' ')} must be a finite number, got "
                                    f"{getattr(self, name)!r}")
        if not float(self.frames_per_step) > 0:
            raise SettingsError(f"series frames per step must be positive, got {self.frames_per_step!r}")
        if self.mode not in MODES:
            raise SettingsError(f"series mode must be one of {', '.join(MODES)}, got {self.mode!r}")


@dataclass(frozen=True)
class StepTime:
    """What one frame shows: step ``first``, mixed with step ``second`` by ``weight`` (0: the
    first step alone, and then second == first)."""

    first: int
    second: int
    weight: float = 0.0

    @property
    def steps(self) -> tuple[int, ...]:
        return (self.first,) if self.weight == 0.0 else (self.first, self.second)


_EPSILON = 1e-9  # frame arithmetic in floats: 2.9999999 frames is frame 3


def _wrap(position: float, count: int, mode: str) -> float:
    """A position in steps (any real) onto [0, count - 1] (loop: [0, count)) by the mode."""
    if count == 1:
        return 0.0
    if mode == "hold":
        return min(max(position, 0.0), count - 1.0)
    if mode == "loop":
        return position % count
    period = 2.0 * (count - 1)
    wrapped = position % period
    return period - wrapped if wrapped > count - 1 else wrapped


def step_at(frame: float, count: int, playback: Playback = Playback()) -> StepTime:
    """The step(s) scene frame ``frame`` shows of a series of ``count`` steps."""
    if count < 1:
        raise SettingsError(f"a series has at least one step, got {count}")
    position = (float(frame) - playback.start) / playback.frames_per_step + playback.offset
    if not playback.blend:
        whole = math.floor(position + _EPSILON)
        index = int(round(_wrap(float(whole), count, playback.mode)))
        return StepTime(index, index)
    wrapped = _wrap(position, count, playback.mode)
    first = min(int(math.floor(wrapped + _EPSILON)), count - 1)
    weight = wrapped - first
    if weight < _EPSILON or count == 1:
        return StepTime(first, first)
    second = (first + 1) % count if playback.mode == "loop" else min(first + 1, count - 1)
    return StepTime(first, second, float(weight))


def time_of(time: float, count: int, what: str = "--time") -> StepTime:
    """A time given as a step index or a fraction between two steps (2.25: a quarter of the
    way from step 2 to step 3) as a StepTime; SettingsError naming ``what`` out of range."""
    value = float(time)
    if not math.isfinite(value) or not 0.0 <= value <= count - 1:
        raise SettingsError(f"{what} {time!r} is out of range: the series has {count} step"
                            f"{'s' if count > 1 else ''} (0 to {count - 1})")
    first = min(int(math.floor(value)), count - 1)
    weight = value - first
    return StepTime(first, first) if weight == 0.0 else StepTime(first, first + 1, weight)


def blend(first: Volume, second: Volume, weight: float) -> Volume:
    """The linear mix (1 - weight) first + weight second, in float32 stored units (the first
    step itself at weight 0, the second at 1)."""
    if weight <= 0.0:
        return first
    if weight >= 1.0:
        return second
    if first.dims != second.dims or first.value_offset != second.value_offset:
        raise VolumeFormatError(second.name, f"cannot blend {first.name} and {second.name}: their shapes "
                                "or value offsets differ")
    data = np.multiply(first.data, np.float32(1.0 - weight), dtype=np.float32)
    data += np.multiply(second.data, np.float32(weight), dtype=np.float32)
    return Volume(data, spacing=first.spacing, window=first.window,
                  name=f"{first.name} + {second.name} at {weight:g}", value_offset=first.value_offset,
                  metadata=dict(first.metadata), texture_slot=first.texture_slot)


def volume_at(time: StepTime, read: Callable[[int], Volume]) -> Volume:
    """The volume a StepTime shows, its steps got by ``read`` (a series' read, a cache's get)."""
    first = read(time.first)
    return first if time.weight == 0.0 else blend(first, read(time.second), time.weight)


# ---------------------------------------------------------------------------------------------
# the host cache of decoded steps


def in_memory(volume: Volume) -> Volume:
    """``volume`` with voxels in memory (a memory map is read now, so a later draw does not
    wait on the disk, and a file changed on disk cannot fault its map)."""
    data = volume.data
    while isinstance(data, np.ndarray) and not isinstance(data, np.memmap):
        data = data.base
    if not isinstance(data, np.memmap):
        return volume
    return dataclasses.replace(volume, data=np.array(volume.data))


def _identity(path: object) -> object:
    """What tells one version of a file from another (device, inode, size, modification
    time), or None where it cannot be stat'ed."""
    try:
        st = os.stat(os.fspath(path))
    except (OSError, TypeError, ValueError):
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _stamp(step: Step, volume: Volume | None = None) -> tuple:
    """The identities of the files a step's voxels came from: its file and the data file its
    header names."""
    files = [step.path] + ([volume.metadata["data_file"]] if volume is not None and
                           volume.metadata.get("data_file") else [])
    return tuple((os.fspath(f), _identity(f)) for f in files)


class StepCache:
    """Decoded steps of one series, at most ``budget`` bytes of them plus the step being
    asked for, least recently used first out. :meth:`get` returns a step (reading it in the
    caller's thread when it is not held); :meth:`ready` returns it only if held, never
    waiting; :meth:`prefetch` has a background thread read steps in the order given while
    they fit the budget beside the step last handed out. A held step whose file has changed
    or gone since it was read is dropped when asked for, so it is read again (or fails,
    naming the file) rather than shown as it was."""

    def __init__(self, series: VolumeSeries, budget: int) -> None:
        if not (isinstance(budget, int) and budget > 0):
            raise SettingsError(f"a step cache budget must be a positive number of bytes, got {budget!r}")
        self.series = series
        self.budget = budget
        self.reads = 0            # steps read, by get and prefetch together
        self.peak_bytes = 0       # the most the cache ever held
        self._entries: OrderedDict[int, Volume] = OrderedDict()
        self._stamps: dict[int, tuple] = {}
        self._errors: dict[int, tuple[tuple, VolRayError]] = {}  # with the stamp of the files then
        self._loading: set[int] = set()
        self._wanted: deque[int] = deque()
        self._pinned: int | None = None
        self._closed = False
        self._changed = threading.Condition()
        self._thread: threading.Thread | None = None

    @property
    def resident_bytes(self) -> int:
        with self._changed:
            return self._resident()

    def _resident(self) -> int:
        return sum(v.data.nbytes for v in self._entries.values())

    def held(self) -> list[int]:
        with self._changed:
            return list(self._entries)

    def _held(self, index: int) -> Volume | None:
        """The held step ``index`` if its files are as they were read, else None (dropped)."""
        volume = self._entries.get(index)
        if volume is not None and all(_identity(f) == identity for f, identity in self._stamps.get(index, ())):
            return volume
        self._entries.pop(index, None)
        return None

    def ready(self, index: int) -> Volume | None:
        """Step ``index`` if it is held now, else None; never reads or waits."""
        with self._changed:
            volume = self._held(index)
            if volume is not None:
                self._entries.move_to_end(index)
                self._pinned = index
            return volume

    def error(self, index: int) -> VolRayError | None:
        """Why the last read of step ``index`` failed, or None (also once its file changed since:
        it is worth reading again)."""
        with self._changed:
            return self._failed(index)

    def _failed(self, index: int) -> VolRayError | None:
        stamp, error = self._errors.get(index, ((), None))
        if error is not None and any(_identity(f) != identity for f, identity in stamp):
            del self._errors[index]
            return None
        return error

    def get(self, index: int) -> Volume:
        """Step ``index``: held, or read now (waiting for the prefetch thread where it is reading
        it). A failed read raises, naming the step's file, and is tried again on the next get."""
        index = self.series.check_index(index)
        with self._changed:
            while index in self._loading:
                self._changed.wait()
            volume = self._held(index)
            if volume is not None:
                self._entries.move_to_end(index)
                self._pinned = index
                return volume
            self._loading.add(index)
        before = _stamp(self.series.steps[index])  # a file rewritten during the read is read again
        try:
            volume = in_memory(self.series.read(index))
        except VolRayError as e:
            with self._changed:
                self._loading.discard(index)
                self._errors[index] = (before, e)
                self.reads += 1
                self._changed.notify_all()
            raise
        except BaseException:
            with self._changed:
                self._loading.discard(index)
                self._changed.notify_all()
            raise
        with self._changed:
            self._loading.discard(index)
            self.reads += 1
            self._errors.pop(index, None)
            self._make_room(volume.data.nbytes, keep=set())
            self._insert(index, volume, before)
            self._pinned = index
            self._changed.notify_all()
        return volume

    def prefetch(self, indices: Iterable[int]) -> None:
        """Reads ``indices`` (most wanted first) in the background, replacing the wishes of the
        last call; returns at once."""
        wanted = [self.series.check_index(i) for i in dict.fromkeys(indices)]
        with self._changed:
            if self._closed:
                return
            self._wanted = deque(wanted)
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name=f"VolRay prefetch {self.series.name}",
                                                daemon=True)
                self._thread.start()
            self._changed.notify_all()

    def wait_idle(self, timeout: float) -> bool:
        """Waits until the prefetch thread has nothing left to do (for tests and scripts)."""
        with self._changed:
            return self._changed.wait_for(lambda: not self._wanted and not self._loading, timeout)

    def close(self) -> None:
        """Stops the prefetch thread and lets go of every step."""
        with self._changed:
            self._closed = True
            self._wanted.clear()
            self._entries.clear()
            self._changed.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def _insert(self, index: int, volume: Volume, stamp: tuple) -> None:
        self._stamps[index] = stamp + _stamp(self.series.steps[index], volume)[1:]
        self._entries[index] = volume
        self._entries.move_to_end(index)
        self.peak_bytes = max(self.peak_bytes, self._resident())

    def _make_room(self, nbytes: int, keep: set[int]) -> bool:
        """Drops least recently used steps (not those in ``keep``) until ``nbytes`` more fit the
        budget; False where they cannot (what is left is kept)."""
        for index in list(self._entries):
            if self._resident() + nbytes <= self.budget:
                break
            if index not in keep:
                del self._entries[index]
        return self._resident() + nbytes <= self.budget

    def _work(self) -> None:
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._closed or self._wanted)
                if self._closed:
                    return
                index = self._wanted.popleft()
                if self._held(index) is not None or index in self._loading or self._failed(index) is not None:
                    self._changed.notify_all()
                    continue
                keep = {self._pinned, *self._wanted} - {None}
                sample = next(iter(self._entries.values()), None)
                if sample is not None and not self._make_room(sample.data.nbytes, keep | {index}):
                    self._wanted.clear()  # no room to read ahead beside what is shown
                    self._changed.notify_all()
                    continue
                self._loading.add(index)
            before = _stamp(self.series.steps[index])
            try:
                volume: Volume | None = in_memory(self.series.read(index))
                failure = None
            except VolRayError as e:
                volume, failure = None, e
            except Exception as e:  # a reader's bug must not end the thread silently
                volume, failure = None, VolumeFormatError(self.series.steps[index].path,
                                                          f"cannot read ({type(e).__name__}: {e})")
            with self._changed:
                self._loading.discard(index)
                self.reads += 1
                if failure is not None:
                    self._errors[index] = (before, failure)
                elif not self._closed and self._make_room(volume.data.nbytes, {self._pinned, *self._wanted} - {None}):
                    self._insert(index, volume, before)
                else:
                    self._wanted.clear()
                self._changed.notify_all()
