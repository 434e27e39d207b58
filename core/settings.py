"""Render settings, validated once so that no absurd value reaches the GPU.

:data:`SETTINGS` is the one table of what each :class:`RenderSettings` field means: its help,
label, choices and limits. The CLI's flags (core/cli.py), the add-on's properties
(addon/properties.py) and RenderSettings' own validation are all made from it, so the three
cannot disagree.

Every limit is a fixed range of its own field, so that no value a UI can hold is rejected
because of another field. In particular ``samples`` (per pixel, shared by the rays) lies in
1..MAX_SAMPLES whatever ``rays`` is; the step of one ray follows from both and is at most the
box diagonal (:meth:`RenderSettings.step`), so every ray takes at least one sample per diagonal.
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import asdict, dataclass, fields, replace
from functools import cache
from typing import TYPE_CHECKING, Any, get_args, get_type_hints

from .errors import SettingsError, VolRayWarning
from .transfer import DEFAULT_TABLE_SIZE, MAX_TABLE_SIZE, MIN_TABLE_SIZE

if TYPE_CHECKING:
    from .transfer import TransferFunction

MAX_RAYS = 16
# Samples per pixel (all rays together): more would only hang the GPU (and trip the driver's
# watchdog).
MAX_SAMPLES = 16384
# the panel's slider stops here; typing a number reaches MAX_SAMPLES
SOFT_MAX_SAMPLES = 4096
# early termination below this opacity would stop at the first faint sample
MIN_TERMINATION = 1e-3
MAX_PREINT_TABLE = 1024
# the iso value is a windowed s strictly inside (0, 1): the window's ends are no surface
ISO_MARGIN = 1e-3
# the value a user gives (CLI: --samples auto; add-on: the field's Auto toggle) for a field
# whose None means "choose for the scene"
AUTO = "auto"


@dataclass(frozen=True)
class Choice:
    value: str
    label: str
    description: str


@dataclass(frozen=True)
class SettingSpec:
    """What one RenderSettings field means, for every front end.

    help: one phrase, lower case (the CLI's help; the add-on's description capitalises it).
    minimum, maximum: inclusive limits of a number. soft_maximum: where a UI slider stops.
    auto: for fields that take None, what None means (the CLI's ``auto``, the add-on's
    ``<field>_auto`` toggle). fixed_default: the number a UI offers when auto is off, for a
    field whose default is None. metavar: the CLI's name for the value.
    """

    label: str
    help: str
    choices: tuple[Choice, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    soft_maximum: float | None = None
    auto: str | None = None
    fixed_default: int | None = None
    metavar: str | None = None

    @property
    def values(self) -> tuple[str, ...]:
        return tuple(c.value for c in self.choices)


SETTINGS: dict[str, SettingSpec] = {
    "classification": SettingSpec(
        "Classification", "how samples become colour and opacity", choices=(
            Choice("post", "Post", "Post-classification: look up the transfer function at each sample"),
            Choice("preint", "Pre-Integrated",
                   "Pre-integrated classification from a 2D table (PAPER.md section 4)"),
            Choice("preint-approx", "Pre-Integrated (Approx.)",
                   "Approximate pre-integration from two 1D integral functions (PAPER.md section 5)"))),
    "compositing": SettingSpec(
        "Compositing", "the order samples are composited in", choices=(
            Choice("ftb", "Front to Back", "Front-to-back compositing with early ray termination"),
            Choice("btf", "Back to Front", "Back-to-front compositing"),
            Choice("mip", "Maximum Intensity", "Maximum intensity projection (unlit)"),
            Choice("iso", "Iso-Surface", "The lit surface where the windowed value crosses the iso value, "
                                         "in the transfer function's colour there"))),
    "rays": SettingSpec("Rays", "rays per pixel", minimum=1, maximum=MAX_RAYS, metavar="R"),
    "samples": SettingSpec(
        "Samples", "samples per pixel along the box diagonal, shared by the rays",
        minimum=1, maximum=MAX_SAMPLES, soft_maximum=SOFT_MAX_SAMPLES, metavar="S",
        auto="no more samples than the scene needs: the core's estimate for an image error of 1e-2 "
             "RMSE from the transfer function's sharpness and the data (core.sampling.estimate_samples)"),
    "jitter": SettingSpec("Jitter", "shift the rays inside the pixel (anti-aliasing) and dither their starts"),
    "coherence": SettingSpec("Coherence", "start rays 2..R where ray 1 met the first non-empty sample"),
    "opacity": SettingSpec(
        "Opacity", "1 - exp(-tau d) or its Taylor form tau d", choices=(
            Choice("exp", "Exponential", "Opacity 1 - exp(-tau d)"),
            Choice("taylor", "Taylor", "Opacity tau d, its first-order Taylor form"))),
    "termination": SettingSpec("Termination", "early ray termination opacity (1 disables)",
                               minimum=MIN_TERMINATION, maximum=1.0, metavar="A"),
    "table_size": SettingSpec(
        "Table Size", "transfer function table entries", minimum=MIN_TABLE_SIZE, maximum=MAX_TABLE_SIZE,
        fixed_default=DEFAULT_TABLE_SIZE, metavar="N",
        auto=f"{DEFAULT_TABLE_SIZE}, or as many as the transfer function's narrowest feature needs "
             f"(up to {MAX_TABLE_SIZE})"),
    "empty_skipping": SettingSpec("Empty Skipping",
                                  "jump over bricks the transfer function makes invisible (exact)"),
    "adaptive_steps": SettingSpec("Adaptive Steps",
                                  "longer pre-integrated steps in bricks on a flat part of the transfer function "
                                  "(with empty skipping)"),
    "iso": SettingSpec("Iso Value", "the windowed value s of the iso-surface (compositing iso)",
                       minimum=ISO_MARGIN, maximum=1.0 - ISO_MARGIN, metavar="S"),
    "shading": SettingSpec(
        "Shading", "how the gradient lights the emission (mip stays unlit)", choices=(
            Choice("none", "None", "Unlit emission and absorption"),
            Choice("phong", "Phong", "Blinn-Phong lighting by the lights (the headlight where there are none)"),
            Choice("gooch", "Gooch", "Gooch cool-to-warm tone shading by the lights"))),
    "filter": SettingSpec(
        "Filter", "how the volume is reconstructed between voxels", choices=(
            Choice("linear", "Linear", "Trilinear interpolation"),
            Choice("cubic", "Cubic", "Tricubic B-spline (smoother, several times the cost: docs/BENCHMARKS.md measures it)"))),
    "gradient_opacity": SettingSpec(
        "Gradient Opacity", "how much low gradients lower the opacity (0 off): hides homogeneous regions",
        minimum=0.0, maximum=1.0, metavar="K"),
}

# the values of the choice fields, for code that lists them (made from SETTINGS, not repeated)
CLASSIFICATIONS = SETTINGS["classification"].values
COMPOSITINGS = SETTINGS["compositing"].values
OPACITIES = SETTINGS["opacity"].values


@dataclass(frozen=True)
class RenderSettings:
    """How to ray-cast; the names and meanings are the CLI's (see :data:`SETTINGS`).

    samples: samples per pixel along the box diagonal, shared by the ``rays`` rays of a pixel,
    so one ray steps d = rays * diagonal / samples. termination: front-to-back stops once the
    accumulated opacity reaches it (1 disables early termination). table_size: entries of the
    1D transfer-function table; the 2D pre-integration table uses min(table_size, 1024)^2.
    empty_skipping: rays jump over bricks of voxels the transfer function makes invisible
    (exact: those segments contribute nothing). adaptive_steps: with empty_skipping and preint,
    bricks whose values meet only a flat part of the TF are marched in multiples of the step
    (core.occupancy.step_multipliers; within its FLAT_TOLERANCE of the base steps); off by
    default: docs/BENCHMARKS.md section 11 measures it faster only where such bricks dominate. None for samples or table_size: chosen for the
    scene by :meth:`resolved`, which the ray caster calls. iso: the windowed value of the surface
    ``compositing="iso"`` shows. shading, gradient_opacity: the ray caster's core.lighting.Shading
    when it is given none (core.lighting.shading_of; the lights are scene data, not settings);
    mip stays unlit. filter: trilinear or tricubic reconstruction.
    """

    classification: str = "preint"
    compositing: str = "ftb"
    rays: int = 4
    samples: int | None = 512
    jitter: bool = True
    coherence: bool = True
    opacity: str = "exp"
    termination: float = 0.99
    table_size: int | None = None
    empty_skipping: bool = True
    adaptive_steps: bool = False
    iso: float = 0.5
    shading: str = "phong"
    filter: str = "linear"
    gradient_opacity: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            check_setting(f.name, getattr(self, f.name))

    @property
    def preint_table_size(self) -> int:
        return min(self._resolved_table_size(), MAX_PREINT_TABLE)

    def step(self, diagonal: float) -> float:
        """The step d of one ray, in box units: rays * diagonal / samples, at most the diagonal."""
        if self.samples is None:
            raise SettingsError("samples is auto: call core.sampling.resolve(settings, volume, tf) first")
        return diagonal * min(self.rays / self.samples, 1.0)

    def replace(self, **changes: Any) -> RenderSettings:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    def _resolved_table_size(self) -> int:
        if self.table_size is None:
            raise SettingsError("table_size is auto: call core.sampling.resolve(settings, volume, tf) first")
        return self.table_size


def table_size_for(tf: TransferFunction) -> int:
    """The table size ``tf`` needs (TransferFunction.needed_table_size), at most MAX_TABLE_SIZE;
    beyond it a VolRayWarning names the feature the table cannot resolve."""
    needed = tf.needed_table_size()
    if needed > MAX_TABLE_SIZE:
        width, s = tf.narrowest_feature()
        warnings.warn(f"{tf.name}: the feature at s = {s:.6g} ({width:.3g} wide) needs a table of "
                      f"{needed} entries, more than {MAX_TABLE_SIZE}: it is rendered smoothed",
                      VolRayWarning, stacklevel=3)
    return min(needed, MAX_TABLE_SIZE)


@cache
def setting_type(name: str) -> tuple[type, bool]:
    """(bool, int, float or str; whether None is allowed) of a RenderSettings field."""
    hint = get_type_hints(RenderSettings)[name]
    kinds = [k for k in get_args(hint) if k is not type(None)] or [hint]
    return kinds[0], len(kinds) < len(get_args(hint))


def check_setting(name: str, value: object) -> None:
    """Raises SettingsError naming ``name`` unless ``value`` is one SETTINGS allows for it."""
    spec = SETTINGS.get(name)
    if spec is None:
        raise SettingsError(f"unknown render setting {name!r}")
    kind, optional = setting_type(name)
    if value is None and optional:
        return
    if spec.choices:
        if value not in spec.values:
            raise SettingsError(f"{name} must be one of {', '.join(spec.values)}; got {value!r}")
    elif kind is bool:
        if not isinstance(value, bool):
            raise SettingsError(f"{name} must be true or false, got {value!r}")
    elif kind is int:
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) \
                or not spec.minimum <= value <= spec.maximum:
            raise SettingsError(f"{name} must be an integer in {spec.minimum}..{spec.maximum}"
                                f"{' or auto' if optional else ''}, got {value!r}")
    elif not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(value) \
            or not spec.minimum <= value <= spec.maximum:
        raise SettingsError(f"{name} must be a number in [{spec.minimum:g}, {spec.maximum:g}], got {value!r}")
