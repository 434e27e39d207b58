"""One frame's render request: everything a ray-cast image depends on, as one immutable value.

:func:`make_request` builds and validates it once per frame: the value window in force (the
volume's own unless the frame gives another, for objects that share one volume's texture),
the settings with every auto field chosen for that window (core.sampling.resolve) and the
shading derived from them (core.lighting.shading_of). Everything downstream (the ray caster,
the add-on's worker, the CLI's report) reads the request and decides nothing again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from .camera import Camera
from .cuts import Cuts
from .errors import SettingsError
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
    volume the frame keeps (core.cuts.Cuts; Cuts() keeps it whole).
    """

    volume: Volume
    window: tuple[float, float]
    tf: TransferFunction | None
    camera: Camera
    settings: RenderSettings
    shading: Shading | None = None
    cuts: Cuts = Cuts()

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
                 filter: str | None = None, cuts: Cuts | None = None) -> RenderRequest:
    """The validated request of one frame: ``settings`` (default RenderSettings()) resolved for
    the window in force (``window``, else the volume's own) and ``tf``, with ``filter`` (None:
    the settings') in them.

    The frame's shading: ``shading`` where given (SettingsError if it lights a compositing
    that stays unlit, such as mip), else the settings' shading by ``lights`` (none: the
    headlight; core.lighting.shading_of). ``cuts``: what of the volume the frame keeps (None:
    all of it). Raises SettingsError for an impossible window or setting, or cuts that are no
    core.cuts.Cuts."""
    settings = settings or RenderSettings()
    if filter is not None:
        settings = settings.replace(filter=filter)
    window = check_window(volume.window if window is None else window)
    if tf is not None:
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
    return RenderRequest(volume, window, tf, camera, settings, shading, cuts)
