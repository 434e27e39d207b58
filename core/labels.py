"""Label maps: an integer volume of labels, each with a colour, an opacity and a visibility.

A label map renders through the channels of core/channels.py, by one exact model that the ray
caster and the float64 reference (core/reference.py) share because both receive the same
derived volume and channel styles (:func:`label_scene`):

- ``labels`` (alone, or over an intensity volume on the same grid): each visible label l is a
  channel holding its indicator chi_l (255 where the voxel's label is l, else 0), sampled
  trilinearly, so its boundary is smooth and never voxel blocks. Its transfer function has the
  label's colour everywhere and an alpha rising linearly from 0 at chi_l = 0 to the label's
  opacity at chi_l = 1. The channels mix as media: extinctions add and the colour at a sample is
  the extinction-weighted mean of the labels' colours, so no sample has a colour outside the
  convex mixtures of the table's colours (labels are never interpolated as numbers). With an
  intensity volume, the intensity is channel 0 with its own transfer function.
- ``mask``: the intensity with every voxel outside the visible labels set to its window's low
  end (s = 0), then rendered as any one-channel volume (trilinear, lit where asked).
- ``tint``: one channel per visible label holding the intensity inside that label (the window's
  low end outside), classified by the intensity's transfer function with its colours multiplied
  by the label's colour and its extinction by the label's opacity (the channel's weight); one
  more channel holds the intensity of the voxels of no label in the table, untinted.

Hidden labels get no channel: their bricks hold nothing visible and empty-space skipping jumps
them. A frame shows at most MAX_CHANNELS channels, so at most that many visible labels (one less
with an intensity volume).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, replace

import numpy as np

from .channels import CHANNEL_COLOURS, ChannelStyle
from .errors import SettingsError, VolumeFormatError
from .jsonfile import load_json
from .transfer import ControlPoint, TransferFunction
from .volume import MAX_CHANNELS, Channel, Volume

MODES = ("labels", "mask", "tint")
INDICATOR = 255  # a label's indicator voxel inside it (uint8)
DEFAULT_OPACITY = 1.0
_SEGMENT_FIELD = re.compile(r"^Segment(\d+)_(Name|Color|LabelValue)$")


@dataclass(frozen=True)
class Label:
    """One entry of a label table: its ``value`` in the label volume, ``color`` (r, g, b in
    [0, 1]), ``opacity`` (its transfer function's alpha inside it, in [0, 1]), ``visible`` and
    ``name``."""

    value: int
    color: tuple[float, float, float]
    opacity: float = DEFAULT_OPACITY
    visible: bool = True
    name: str = ""

    def checked(self, where: str) -> Label:
        """This label validated (SettingsError naming ``where``), its fields plain values."""
        try:
            value = int(self.value)
            color = tuple(float(c) for c in self.color)
            opacity = float(self.opacity)
        except (TypeError, ValueError):
            raise SettingsError(f"{where}: a label needs an integer value, a colour [r, g, b] and an opacity; "
                                f"got {self!r}") from None
        if isinstance(self.value, float) and not self.value.is_integer():
            raise SettingsError(f"{where}: label value {self.value!r} is not an integer")
        if value <= 0:
            raise SettingsError(f"{where}: label {value}: values are positive (0 is the background)")
        if len(color) != 3 or not all(0.0 <= c <= 1.0 for c in color):
            raise SettingsError(f"{where}: label {value}: colour must be three numbers in [0, 1], got {self.color!r}")
        if not 0.0 <= opacity <= 1.0:
            raise SettingsError(f"{where}: label {value}: opacity must be in [0, 1], got {self.opacity!r}")
        return Label(value, color, opacity, bool(self.visible), str(self.name or f"label {value}"))


@dataclass(frozen=True)
class LabelTable:
    """The labels of a label map, each value once."""

    labels: tuple[Label, ...]

    def checked(self, where: str = "label table") -> LabelTable:
        labels = tuple(label.checked(where) for label in self.labels)
        values = [label.value for label in labels]
        if len(set(values)) != len(values):
            raise SettingsError(f"{where}: label {next(v for v in values if values.count(v) > 1)} is listed twice")
        return LabelTable(labels)

    @property
    def shown(self) -> tuple[Label, ...]:
        """The labels that add to a frame: visible, of opacity above 0."""
        return tuple(label for label in self.labels if label.visible and label.opacity > 0.0)

    def replace_label(self, value: int, **changes) -> LabelTable:
        """A copy with label ``value``'s fields changed."""
        return LabelTable(tuple(replace(label, **changes) if label.value == value else label
                                for label in self.labels))


def load_label_colors(path: str | os.PathLike) -> LabelTable:
    """A label table from a JSON file ``{"1": [r, g, b, a], ...}`` (a: the opacity);
    SettingsError naming the file where it is not one."""
    content = load_json(path, "label colours")
    if not isinstance(content, dict) or not content:
        raise SettingsError(f"{path}: expected {{\"1\": [r, g, b, a], ...}}, one entry per label")
    labels = []
    for key, entry in content.items():
        try:
            value = int(key)
        except ValueError:
            raise SettingsError(f"{path}: {key!r} is not a label value (an integer)") from None
        if not isinstance(entry, list) or len(entry) != 4 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in entry):
            raise SettingsError(f"{path}: label {key}: expected [r, g, b, a], got {entry!r}")
        labels.append(Label(value, tuple(entry[:3]), entry[3]))
    return LabelTable(tuple(labels)).checked(str(path))


def label_values(volume: Volume) -> np.ndarray:
    """The label of every voxel (nz, ny, nx) as int64; VolumeFormatError unless ``volume`` is
    one channel of whole numbers."""
    if volume.channel_count != 1:
        raise VolumeFormatError(volume.name, f"a label map holds one channel, this holds {volume.channel_count}")
    data = volume.data
    if data.dtype.kind == "f":
        if not np.all(np.isfinite(data)) or not np.array_equal(data, np.round(data)):
            raise VolumeFormatError(volume.name, "not a label map: it holds values that are not whole numbers")
    values = data.astype(np.int64) - int(round(volume.value_offset))
    return values


def table_of(volume: Volume) -> LabelTable:
    """The label table a label volume brings: the names, colours and values of a Slicer
    segmentation's Segment<N>_* fields where its metadata holds them, else one label per
    value present (0 excluded) in colours cycled from core.channels.CHANNEL_COLOURS."""
    segments = _segments(volume.metadata.get("key_values", {}))
    if segments:
        return LabelTable(tuple(segments)).checked(volume.name)
    present = np.unique(label_values(volume))
    return LabelTable(tuple(Label(int(v), CHANNEL_COLOURS[i % len(CHANNEL_COLOURS)])
                            for i, v in enumerate(v for v in present if v > 0))).checked(volume.name)


def _segments(fields: dict) -> list[Label]:
    """The labels of Slicer's Segment<N>_Name / _Color ("r g b") / _LabelValue fields."""
    found: dict[int, dict[str, str]] = {}
    for key, text in fields.items():
        match = _SEGMENT_FIELD.match(str(key))
        if match:
            found.setdefault(int(match.group(1)), {})[match.group(2)] = str(text)
    labels = []
    for index in sorted(found):
        entry = found[index]
        try:
            value = int(entry.get("LabelValue", index + 1))
            color = tuple(float(c) for c in entry.get("Color", "").split()) or CHANNEL_COLOURS[index % 8]
        except ValueError:
            raise SettingsError(f"Segment{index}: unreadable LabelValue or Color {entry}") from None
        labels.append(Label(value, color, name=entry.get("Name", f"label {value}")))
    return labels


def label_tf(label: Label) -> TransferFunction:
    """Label ``label``'s transfer function over its indicator (the module's model)."""
    return TransferFunction([ControlPoint(0.0, label.color, 0.0), ControlPoint(1.0, label.color, label.opacity)],
                            name=f"label {label.name}")


def tinted(tf: TransferFunction, label: Label) -> TransferFunction:
    """``tf`` with its colours multiplied by ``label``'s (tint mode)."""
    return tf.replace(points=[ControlPoint(p.s, tuple(c * t for c, t in zip(p.color, label.color, strict=True)),
                                           p.alpha) for p in tf.points], name=f"{tf.name} tinted by {label.name}")


def _outside_value(volume: Volume, window: tuple[float, float]) -> float:
    """The stored value a voxel outside the shown labels takes: s = 0 of ``window`` (the type's
    floor where the window starts below it)."""
    low = volume.to_stored(window)[0]
    if volume.data.dtype.kind == "f":
        return low
    info = np.iinfo(volume.data.dtype)
    return float(np.clip(np.floor(low), info.min, info.max))


def _masked(intensity: Volume, inside: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    return np.where(inside, intensity.data, np.asarray(_outside_value(intensity, window), intensity.data.dtype))


def label_scene(labels: Volume, table: LabelTable, mode: str = "labels", intensity: Volume | None = None,
                tf: TransferFunction | None = None,
                window: tuple[float, float] | None = None) -> tuple[Volume, TransferFunction, tuple[ChannelStyle, ...]]:
    """(volume, transfer function, channel styles) that render ``labels`` styled by ``table``
    in ``mode`` (the module's model).
    ``intensity``: the volume on the same grid (needed by mask and tint), rendered with ``tf``
    in ``window`` (None: its own); a one-channel result (mask, or one label alone) has no
    styles and renders as a plain volume. SettingsError / VolumeFormatError for a bad table, mode or
    grid, naming the volume."""
    if mode not in MODES:
        raise SettingsError(f"label mode must be one of {', '.join(MODES)}, got {mode!r}")
    table = table.checked(labels.name)
    if intensity is not None:
        if intensity.dims != labels.dims:
            raise VolumeFormatError(labels.name, f"holds {'x'.join(map(str, labels.dims))} voxels, the intensity "
                                    f"{intensity.name} {'x'.join(map(str, intensity.dims))}: a label map and its "
                                    "intensity share one grid")
        if intensity.channel_count != 1:
            raise VolumeFormatError(intensity.name, "a label map pairs with an intensity of one channel")
        if tf is None:
            raise SettingsError(f"{intensity.name}: the intensity needs a transfer function")
        window = intensity.window if window is None else window
    elif mode != "labels":
        raise SettingsError(f"label mode {mode} needs an intensity volume on the label map's grid")
    shown = table.shown
    # the intensity (labels mode) or the voxels of no label (tint) take one channel
    room = MAX_CHANNELS - (0 if intensity is None else 1)
    if len(shown) > room:
        raise SettingsError(f"{labels.name}: {len(shown)} labels are visible; a frame shows at most {room} "
                            f"(hide some)")
    if not shown and (mode != "labels" or intensity is None):
        raise SettingsError(f"{labels.name}: no label is visible")
    key = (id(labels), labels.version, id(intensity), None if intensity is None else intensity.version, mode,
           tuple(label.value for label in shown), tuple(label.value for label in table.labels), window)
    volume = _derived.get(key, (None, None))[1]
    if volume is None:
        volume = _derived_volume(labels, table, shown, mode, intensity, window)
        if len(_derived) >= _DERIVED_KEPT:
            del _derived[next(iter(_derived))]
        _derived[key] = ((labels, intensity), volume)  # the sources held: their ids stay theirs
    if mode == "mask":
        return volume, tf, ()
    styles = []
    if mode == "labels":
        if intensity is not None:
            styles.append(ChannelStyle(tf, window))
        styles += [ChannelStyle(label_tf(label), (0.0, float(INDICATOR))) for label in shown]
    else:  # tint: the labels', then the voxels of no label
        styles += [ChannelStyle(tinted(tf, label), window, weight=label.opacity) for label in shown]
        styles.append(ChannelStyle(tf, window))
    # one channel of weight 1 as media is that channel alone: a plain one-channel volume
    return volume, styles[0].tf, tuple(styles) if len(styles) > 1 else ()


# label_scene's derived volumes by what their voxels depend on (not the colours or opacities,
# so editing those re-uploads nothing), the few last ones
_derived: dict = {}
_DERIVED_KEPT = 4


def _derived_volume(labels: Volume, table: LabelTable, shown: tuple[Label, ...], mode: str,
                    intensity: Volume | None, window: tuple[float, float] | None) -> Volume:
    """The voxels label_scene renders (the module's model), as a Volume."""
    values = label_values(labels)
    if mode == "mask":
        inside = np.isin(values, [label.value for label in shown])
        return Volume(_masked(intensity, inside, window), intensity.spacing, window, intensity.name,
                      dict(intensity.metadata), intensity.value_offset)
    fields, channels = [], []
    if mode == "labels":
        if intensity is not None:
            fields.append(intensity.data.astype(np.float32) - np.float32(intensity.value_offset))
            channels.append(Channel(intensity.name, window))
        for label in shown:
            fields.append((values == label.value).astype(np.uint8) * np.uint8(INDICATOR))
            channels.append(Channel(label.name, (0.0, float(INDICATOR)), label.color))
    else:  # tint
        listed = np.isin(values, [label.value for label in table.labels])
        for inside, label in [(values == label.value, label) for label in shown] + [(~listed, None)]:
            fields.append(_masked(intensity, inside, window).astype(np.float32) - np.float32(intensity.value_offset))
            channels.append(Channel(label.name if label else f"{intensity.name} (no label)", window,
                                    label.color if label else None))
    same = len({field.dtype for field in fields}) == 1
    data = np.stack(fields if same else [f.astype(np.float32) for f in fields], axis=-1)
    source = intensity or labels
    return Volume(data, source.spacing, None, f"{labels.name} ({mode})", dict(source.metadata), 0.0, tuple(channels))
