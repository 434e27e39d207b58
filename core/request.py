"""One frame's render request: everything a ray-cast image depends on, as one immutable value.

:func:`make_request` builds and validates it once per frame: the value window in force (the
volume's own unless the frame gives another, for objects that share one volume's texture),
the settings with every auto field chosen for that window (core.sampling.resolve) and the
shading derived from them (core.lighting.shading_of). Everything downstream (the ray caster,
the add-on's worker, the CLI's report) reads the request and decides nothing again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from .camera import Camera
from .channels import ChannelStyle
from .cuts import Cuts
from .errors import SettingsError
from .labels import LabelTable, label_scene
from .lighting import Light, Shading, shading_of
from .sampling import resolve
from .settings import CompositingMode, RenderSettings
from .transfer import TransferFunction
from .volume import Volume, check_window


@dataclass(frozen=True, eq=False)
class RenderRequest:
    """What to ray-cast, validated (made by :func:`make_request`).

    window: the value window in force, (lo, hi) in data units. tf: the transfer function; None
    only for the bare iso-surface of Raycaster.render_isosurface, which has a colour instead.
    settings: resolved for this volume, window and tf (no auto field left where a tf is given).
    shading: the lighting of the emission, None where the frame is unlit. cuts: what of the
    volume the frame keeps (core.cuts.Cuts; Cuts() keeps it whole). labels, label_mode: the
    table and mode of the label map the volume and channels were made of (core.labels;
    :func:`make_label_request`), else None.
    """

    volume: Volume
    window: tuple[float, float]
    tf: TransferFunction | None
    camera: Camera
    settings: RenderSettings
    shading: Shading | None = None
    cuts: Cuts = Cuts()
    channels: tuple[ChannelStyle, ...] = ()
    labels: LabelTable | None = None
    label_mode: str | None = None

    @property
    def mode(self) -> CompositingMode:
        """The capabilities of the request's compositing."""
        return self.settings.compositing_mode

    @property
    def stored_window(self) -> tuple[float, float]:
        """The window in force in stored units: what the texture holds."""
        return self.volume.to_stored(self.window)

    @property
    def step(self) -> float:
        """The step of one ray in box units."""
        return self.settings.step(self.volume.diagonal)

    @property
    def unit(self) -> float:
        """The transfer function's opacity unit in box units."""
        if self.tf is None:
            raise SettingsError("this request has no transfer function")
        return self.tf.resolve_unit(self.volume.default_unit)


def make_request(volume: Volume, tf: TransferFunction | None, camera: Camera,
                 settings: RenderSettings | None = None, *, window: tuple[float, float] | None = None,
                 lights: Sequence[Light] | None = None, shading: Shading | None = None,
                 filter: str | None = None, cuts: Cuts | None = None,
                 channels: Sequence[ChannelStyle] | None = None) -> RenderRequest:
    """The validated request of one frame: ``settings`` (default RenderSettings()) resolved for
    the window in force (``window``, else the volume's own) and ``tf``, with ``filter`` (None:
    the settings') in them.

    The frame's shading: ``shading`` where given (SettingsError if it lights a compositing
    that stays unlit, such as mip), else the settings' shading by ``lights`` (none: the
    headlight; core.lighting.shading_of). ``cuts``: what of the volume the frame keeps (None:
    all of it). ``channels``: a volume of several channels styles each (core.channels; None:
    each with ``tf`` and its own window, or ``window`` where given, as media); auto settings
    are then chosen for the most demanding visible channel. Raises SettingsError for an
    impossible window or setting, cuts that are no core.cuts.Cuts, or channels that do not
    match the volume's."""
    settings = settings or RenderSettings()
    if filter is not None:
        settings = settings.replace(filter=filter)
    styles: tuple[ChannelStyle, ...] = ()
    if volume.channel_count > 1 or channels is not None:
        styles = channel_styles(volume, tf, window, channels)
        tf, window = styles[0].tf, styles[0].window
        settings = _resolve_channels(settings, volume, styles)
    window = check_window(volume.window if window is None else window)
    if tf is not None and not styles:
        settings = resolve(settings, volume, tf, window)
    if shading is None:
        shading = shading_of(settings, lights)
    elif not isinstance(shading, Shading):
        raise SettingsError(f"shading must be a core.lighting.Shading or None, got {type(shading).__name__}")
    elif not shading.active:
        shading = None
    elif not settings.compositing_mode.lit:
        raise SettingsError(f"shading does not apply to {settings.compositing} compositing "
                            "(it shows the maximum only)")
    if cuts is None:
        cuts = Cuts()
    elif not isinstance(cuts, Cuts):
        raise SettingsError(f"cuts must be a core.cuts.Cuts or None, got {type(cuts).__name__}")
    return RenderRequest(volume, window, tf, camera, settings, shading, cuts, styles)


def make_label_request(labels: Volume, table: LabelTable, camera: Camera, settings: RenderSettings | None = None,
                       *, mode: str = "labels", intensity: Volume | None = None, tf: TransferFunction | None = None,
                       window: tuple[float, float] | None = None, lights: Sequence[Light] | None = None,
                       shading: Shading | None = None) -> RenderRequest:
    """The request of a label map ``labels`` styled by ``table`` in ``mode`` (core.labels:
    its volume and channels are core.labels.label_scene's), carrying the table; ``intensity``,
    ``tf`` and ``window`` as label_scene takes them."""
    volume, tf, styles = label_scene(labels, table, mode, intensity, tf, window)
    request = make_request(volume, tf, camera, settings, lights=lights, shading=shading, channels=styles or None)
    return replace(request, labels=table.checked(labels.name), label_mode=mode)


def channel_styles(volume: Volume, tf: TransferFunction | None, window: tuple[float, float] | None,
                   channels: Sequence[ChannelStyle] | None) -> tuple[ChannelStyle, ...]:
    """One checked ChannelStyle per channel of ``volume``, windows resolved (the style's, else
    ``window``, else the channel's own)."""
    count = volume.channel_count
    if channels is None:
        if tf is None:
            raise SettingsError(f"{volume.name}: a volume of {count} channels needs a transfer function")
        channels = [ChannelStyle(tf) for _ in range(count)]
    channels = list(channels)
    if len(channels) != count:
        raise SettingsError(f"{volume.name} has {count} channel(s), got styles for {len(channels)}")
    out = []
    for style, channel in zip(channels, volume.channels, strict=True):
        if not isinstance(style, ChannelStyle):
            raise SettingsError(f"{channel.name}: a channel's style must be a core.channels.ChannelStyle, "
                                f"got {type(style).__name__}")
        style = style.checked(channel.name)
        own = style.window if style.window is not None else window if window is not None else channel.window
        try:
            own = check_window(own)
        except SettingsError as e:
            raise SettingsError(f"{channel.name}: {e}") from None
        out.append(ChannelStyle(style.tf, own, style.visible, style.weight, style.blend))
    if not any(style.shown for style in out):
        raise SettingsError(f"{volume.name}: no channel is visible (each is hidden or of weight 0)")
    return tuple(out)


def _resolve_channels(settings: RenderSettings, volume: Volume, styles: tuple[ChannelStyle, ...]) -> RenderSettings:
    """``settings`` with each auto field chosen for the visible channel that needs the most."""
    if settings.filter != "linear":
        raise SettingsError(f"{volume.name}: filter {settings.filter} does not apply to a volume of "
                            f"{len(styles)} channels (trilinear only)")
    if settings.opacity_mode.first_order:
        raise SettingsError(f"{volume.name}: opacity {settings.opacity} does not apply to a volume of "
                            f"{len(styles)} channels (their optical depths add: exp only)")
    if settings.compositing_mode.surface:
        raise SettingsError(f"{volume.name}: {settings.compositing} compositing shows one field's surface; "
                            f"a volume of {len(styles)} channels renders ftb, btf or mip")
    chosen = [resolve(settings, volume.channel_volume(i), style.tf, style.window)
              for i, style in enumerate(styles) if style.shown]
    return settings.replace(samples=max(c.samples for c in chosen), table_size=max(c.table_size for c in chosen))
