"""The volume model: voxels, spacing, value window, and the world box they span.

A volume holds 1 to MAX_CHANNELS channels: fields on one grid (fluorescence channels, an MRI
with its tissue maps). The channel count is a property of the volume, not a mode: ``data`` is
(nz, ny, nx) for one channel and (nz, ny, nx, C) for C >= 2 (channel last, as interleaved files
and multi-component textures hold them). Each channel has its name, value window and, where
the file gives one, colour (:class:`Channel`); a one-channel volume's only channel carries the
volume's own window, so one-channel volumes are what they always were.

The value window's one home: :func:`check_window` is the one rule a window obeys, whether it is
the volume's own or the one a render request puts in force (core.request), and
:meth:`Volume.to_stored` the one conversion into what the texture holds.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import SettingsError, VolumeFormatError
from .transfer import MAX_WINDOW

SUPPORTED_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))
MAX_CHANNELS = 8
# what the readers keep of where a grid lies in space (NIfTI's affine, DICOM's orientation and
# origin, VTK's origin and direction, MetaImage's offset and matrix): two files on one grid
# agree on each that both give
PLACEMENT_KEYS = ("affine", "orientation", "origin", "direction", "offset", "transformmatrix")
# relative difference of spacing or placement below which two grids are one (float32 headers)
GRID_TOLERANCE = 1e-5
_versions = itertools.count(1)
# the box's longest side over its shortest: beyond, its thinnest side is below float32's
# resolution of the box (and dims * spacing may overflow to a NaN extent)
MAX_BOX_ASPECT = 1e6


def check_window(window: object) -> tuple[float, float]:
    """``window`` as (lo, hi) floats; SettingsError unless it is two numbers with lo < hi, a
    finite width apart, within +-MAX_WINDOW."""
    try:
        lo, hi = (float(v) for v in window)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise SettingsError(f"value window must be two numbers (lo, hi), got {window!r}") from None
    with np.errstate(over="ignore", invalid="ignore"):
        finite = np.isfinite(hi - lo)
    if not finite or hi <= lo:
        raise SettingsError(f"value window must have low < high, a finite width apart; got {lo:g} .. {hi:g}")
    with np.errstate(over="ignore"):  # compared as a float32 property holds them; beyond its range is inf
        beyond = np.float32(max(abs(lo), abs(hi))) > np.float32(MAX_WINDOW)
    if beyond:
        raise SettingsError(f"value window {lo:g} .. {hi:g} reaches beyond +-{MAX_WINDOW:g}, "
                            "the values the GPU can map to the transfer function")
    return lo, hi


def box_extent(dims: tuple[int, int, int], spacing: tuple[float, float, float]) -> np.ndarray:
    """World box size e = (nx sx, ny sy, nz sz) / max(...) of a grid: the longest side is 1."""
    size = np.array(dims, dtype=np.float64) * np.array(spacing, dtype=np.float64)
    return size / size.max()


@dataclass(frozen=True)
class Channel:
    """One channel of a volume: its name, value window (data units) and the colour the file
    gives it (None where it gives none)."""

    name: str
    window: tuple[float, float] | None = None  # None: the volume's default for the channel
    color: tuple[float, float, float] | None = None


@dataclass(eq=False)
class Volume:
    """A 3D scalar field on a regular grid.

    ``data`` has shape (nz, ny, nx), x fastest, as raw files store it, or (nz, ny, nx, C) for
    C = 2..MAX_CHANNELS channels; dtype uint8, uint16 or float32. ``channels``: one
    :class:`Channel` per channel (None: named "channel 1" .., each windowed by its own values,
    or all by ``window`` where it is given). ``window`` is the first channel's: where both are
    given it replaces that channel's (so dataclasses.replace(volume, window=...) re-windows a
    one-channel volume, as it always did). ``spacing`` is (sx, sy, sz). ``window`` (lo, hi) in data units maps to s in [0, 1].
    ``value_offset``: stored = data value + offset, for signed files kept unsigned (int16 CT
    stored as uint16 + 32768), so windows stay in the file's own units (Hounsfield).
    The GPU texture is keyed on ``version``: call :meth:`mark_changed` after editing ``data``
    in place, so the next render re-uploads it. ``texture_slot``: volumes sharing one (the steps
    of a time series) take turns in one GPU texture, rewritten in place, instead of one each.
    """

    data: np.ndarray
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    window: tuple[float, float] | None = None
    name: str = "volume"
    metadata: dict[str, Any] = field(default_factory=dict)
    value_offset: float = 0.0
    channels: tuple[Channel, ...] | None = None
    texture_slot: object = None
    version: int = field(default_factory=lambda: next(_versions), init=False)

    def __post_init__(self) -> None:
        data = self.data
        if not isinstance(data, np.ndarray):
            data = np.asarray(data)
        if data.ndim == 4 and data.shape[3] == 1:
            data = data[..., 0]
        if data.ndim not in (3, 4) or (data.ndim == 4 and data.shape[3] > MAX_CHANNELS):
            raise VolumeFormatError(self.name, "expected a 3D array (nz, ny, nx) or one of "
                                    f"1..{MAX_CHANNELS} channels (nz, ny, nx, C), got shape {data.shape}")
        if min(data.shape) < 1:
            raise VolumeFormatError(self.name, f"empty volume of shape {data.shape}")
        if data.dtype.newbyteorder("=") not in SUPPORTED_DTYPES:
            if data.dtype == np.float64:
                data = data.astype(np.float32)
            else:
                raise VolumeFormatError(
                    self.name, f"unsupported dtype {data.dtype}; use uint8, uint16 or float32"
                )
        self.data = data
        spacing = tuple(float(v) for v in self.spacing)
        if len(spacing) != 3 or not all(np.isfinite(spacing)) or min(spacing) <= 0:
            raise VolumeFormatError(self.name, f"spacing must be three positive numbers, got {self.spacing}")
        with np.errstate(over="ignore"):  # an overflow is refused just below
            size = np.array(data.shape[2::-1], dtype=np.float64) * spacing
        if not np.all(np.isfinite(size)) or size.max() > MAX_BOX_ASPECT * size.min():
            raise VolumeFormatError(self.name, f"spacing {spacing} gives a box of {size.tolist()}: its sides "
                                    f"must be finite and within a factor {MAX_BOX_ASPECT:g} of each other")
        self.spacing = spacing  # type: ignore[assignment]
        self.channels = self._checked_channels(self.channels, self.window)
        self.window = self.channels[0].window

    def _checked_channels(self, channels, window) -> tuple[Channel, ...]:
        """One checked Channel per channel of ``data``, windows defaulting as the class says."""
        count = self.channel_count
        if channels is None:
            channels = [Channel(self.name if count == 1 else f"channel {i + 1}", window) for i in range(count)]
        channels = list(channels)
        if len(channels) != count or not all(isinstance(c, Channel) for c in channels):
            raise VolumeFormatError(self.name, f"{count} channel(s) of data need as many core.volume.Channel, "
                                    f"got {len(channels)}")
        out = []
        for index, channel in enumerate(channels):
            own = window if index == 0 and window is not None else channel.window
            if own is None:
                own = self.default_window(index)
            try:
                own = check_window(own)
            except SettingsError as e:
                raise VolumeFormatError(self.name, f"{channel.name}: {e}" if count > 1 else str(e)) from None
            color = channel.color
            if color is not None:
                color = tuple(float(c) for c in color)
                if len(color) != 3 or not all(0.0 <= c <= 1.0 for c in color):
                    raise VolumeFormatError(self.name, f"{channel.name}: colour must be three numbers in [0, 1], "
                                            f"got {channel.color!r}")
            out.append(Channel(str(channel.name), own, color))
        return tuple(out)

    @property
    def channel_count(self) -> int:
        return 1 if self.data.ndim == 3 else int(self.data.shape[3])

    def channel_data(self, index: int) -> np.ndarray:
        """Channel ``index``'s voxels (nz, ny, nx), a view."""
        if not 0 <= index < self.channel_count:
            raise SettingsError(f"{self.name} has {self.channel_count} channel(s); there is no channel {index}")
        return self.data if self.data.ndim == 3 else self.data[..., index]

    def channel_volume(self, index: int) -> Volume:
        """Channel ``index`` as a one-channel Volume (its voxels a view, its window its own)."""
        channel = self.channels[index]
        return Volume(self.channel_data(index), self.spacing, channel.window,
                      channel.name if self.channel_count > 1 else self.name, dict(self.metadata), self.value_offset)

    def with_windows(self, windows) -> Volume:
        """A copy sharing the voxels with channel i windowed by ``windows[i]`` (None: kept)."""
        channels = tuple(Channel(c.name, c.window if w is None else w, c.color)
                         for c, w in zip(self.channels, windows, strict=True))
        return Volume(self.data, self.spacing, None, self.name, dict(self.metadata), self.value_offset,
                      channels=channels)

    @property
    def dims(self) -> tuple[int, int, int]:
        """(W, H, D) = (nx, ny, nz)."""
        nz, ny, nx = self.data.shape[:3]
        return nx, ny, nz

    @property
    def extent(self) -> np.ndarray:
        """World box size e = (nx sx, ny sy, nz sz) / max(...): the longest side is 1."""
        return box_extent(self.dims, self.spacing)

    @property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.extent))

    @property
    def default_unit(self) -> float:
        """One voxel of the longest axis, in box units: the TF opacity reference length."""
        size = np.array(self.dims, dtype=np.float64) * np.array(self.spacing)
        return float(1.0 / self.dims[int(np.argmax(size))])

    def default_window(self, channel: int = 0) -> tuple[float, float]:
        """Channel ``channel``'s full value range (uint8: 0..255)."""
        data = self.channel_data(channel)
        if data.dtype == np.uint8:
            return (0.0 - self.value_offset, 255.0 - self.value_offset)
        if data.dtype.kind == "f" and not np.isfinite(data).any():
            raise VolumeFormatError(self.name, "volume holds no finite value")
        lo, hi = self.value_range(channel)
        if hi <= lo:  # a constant volume: centre it in a unit window
            return (lo - 0.5, lo + 0.5)
        return (lo, hi)

    def value_range(self, channel: int | None = None) -> tuple[float, float]:
        """Smallest and largest data value (in the data's own units), of one channel or of all
        (None)."""
        data = self.data if channel is None else self.channel_data(channel)
        return (float(np.nanmin(data)) - self.value_offset,
                float(np.nanmax(data)) - self.value_offset)

    @property
    def stored_window(self) -> tuple[float, float]:
        """The volume's window in stored units: what the texture holds."""
        return self.to_stored(self.window)

    def to_stored(self, window: tuple[float, float]) -> tuple[float, float]:
        """A window (in data units) in stored units (the texture holds data value + offset)."""
        return (window[0] + self.value_offset, window[1] + self.value_offset)

    def mark_changed(self) -> None:
        self.version = next(_versions)


def grid_mismatch(first: Volume, other: Volume) -> str | None:
    """How ``other``'s grid differs from ``first``'s (voxel counts, spacing, or where both
    files place their grid in space, that placement), or None where it is the same grid."""
    if other.dims != first.dims:
        return (f"holds {'x'.join(map(str, other.dims))} voxels, {first.name} "
                f"{'x'.join(map(str, first.dims))}")
    if not np.allclose(other.spacing, first.spacing, rtol=GRID_TOLERANCE, atol=0.0):
        return f"has spacing {_numbers(other.spacing)}, {first.name} {_numbers(first.spacing)}"
    for key in PLACEMENT_KEYS:
        mine, theirs = _placement(first.metadata.get(key)), _placement(other.metadata.get(key))
        if mine is None or theirs is None:
            continue
        scale = max(float(np.abs(mine).max(initial=0.0)), 1.0)
        if mine.shape != theirs.shape or not np.allclose(mine, theirs, rtol=0.0, atol=GRID_TOLERANCE * scale):
            return f"places its grid elsewhere ({key} {_numbers(theirs)}, {first.name} {_numbers(mine)})"
    return None


def _placement(value: object) -> np.ndarray | None:
    """A placement entry (numbers, nested lists, or a header's text of numbers) as a flat
    float64 array; None where there is none or it is no list of numbers."""
    if value is None:
        return None
    try:
        return np.asarray(value.split() if isinstance(value, str) else value, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        return None


def _numbers(values) -> str:
    return " ".join(f"{float(v):g}" for v in values)


def stack_channels(volumes: list[Volume], name: str | None = None) -> Volume:
    """One volume whose channels are the channels of ``volumes`` in turn (fields on one grid:
    an MRI and its tissue maps in separate files). Each keeps its name, window and colour; the
    spacing is the first's. Voxels of different types or offsets are held as float32 data
    values. VolumeFormatError naming the file whose grid differs from the first's
    (:func:`grid_mismatch`), or where there are more than MAX_CHANNELS."""
    first = volumes[0]
    for other in volumes[1:]:
        mismatch = grid_mismatch(first, other)
        if mismatch:
            raise VolumeFormatError(other.name, f"{mismatch}: channels share one grid")
    fields = [(v.channel_data(i), v.value_offset, c) for v in volumes for i, c in enumerate(v.channels)]
    if len(fields) > MAX_CHANNELS:
        raise VolumeFormatError(first.name, f"{len(fields)} channels in all; a volume holds 1..{MAX_CHANNELS}")
    same = len({(data.dtype, offset) for data, offset, _ in fields}) == 1
    data = np.stack([data if same else data.astype(np.float32) - np.float32(offset)
                     for data, offset, _ in fields], axis=-1)
    channels = tuple(Channel(c.name if len(v.channels) > 1 else v.name, c.window, c.color)
                     for v in volumes for c in v.channels)
    return Volume(data, first.spacing, None, name or first.name, dict(first.metadata),
                  first.value_offset if same else 0.0, channels)

