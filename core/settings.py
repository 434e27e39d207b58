"""Render settings, validated once so that no absurd value reaches the GPU.

:data:`SETTINGS` is the one schema of the render settings: for each, its kind (a switch, an
integer, a number, a choice, a vector, an object reference or a list), its limits, default,
help, label, UI group and when it applies (a capability of the chosen modes, :class:`When`).
:class:`RenderSettings` holds exactly the settings :data:`SETTINGS` names and validates them
against it; the CLI's options (core/cli.py), the add-on's properties, its api keywords and its
panels (addon/properties.py, api.py, panels.py) are all made from it. Adding a setting is one
entry here, plus its use in the core.

The choices of the mode settings (classification, compositing, opacity) carry their
capability records (:class:`CompositingMode` ...): code asks ``settings.compositing_mode.lit``,
never compares the value's string. The strings stay the user-facing values.

Every limit is a fixed range of its own setting, so that no value a UI can hold is rejected
because of another setting. In particular ``samples`` (per pixel, shared by the rays) lies in
1..MAX_SAMPLES whatever ``rays`` is; the step of one ray follows from both and is at most the
box diagonal (:meth:`RenderSettings.step`), so every ray takes at least one sample per diagonal.
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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
# the kinds of setting the schema holds
KINDS = ("bool", "int", "float", "enum", "vector", "object", "list")


@dataclass(frozen=True)
class CompositingMode:
    """What a compositing order can do; the ray caster, the lighting and the panels read these.

    lit: the gradient may light it (a maximum intensity projection shows the maximum only).
    skips_empty: empty-space skipping applies (the maximum of a skipped brick would be lost).
    coherent: rays 2..R may start where ray 1 met the first non-empty sample.
    terminates: early ray termination applies (front to back only).
    surface: it shows the iso-surface of the ``iso`` setting, not the classified integral.
    classified: it reads the transfer function's tables (the iso-surface reads one colour).
    integrates: it composites the classified segments between samples along the ray (the
    maximum and the surface take no segments), so a segment may be split in two.
    """

    lit: bool
    skips_empty: bool
    coherent: bool
    terminates: bool
    surface: bool
    classified: bool
    integrates: bool


@dataclass(frozen=True)
class ClassificationMode:
    """What a classification needs and allows.

    segments: it integrates the TF over each segment between two samples (pre-integration),
    so its error is that of a linear segment (core.sampling). preint_table: it reads the 2D
    pre-integration table; integral_functions: the two 1D integral functions. adaptive: longer
    steps in flat bricks keep it exact (the full table integrates any segment length).
    """

    segments: bool
    preint_table: bool
    integral_functions: bool
    adaptive: bool


@dataclass(frozen=True)
class OpacityMode:
    """first_order: opacity tau d (the Taylor form) rather than 1 - exp(-tau d)."""

    first_order: bool


@dataclass(frozen=True)
class Choice:
    """One value of a choice setting; ``mode``: its capability record, for mode settings."""

    value: str
    label: str
    description: str
    mode: Any = None


@dataclass(frozen=True)
class When:
    """A setting applies when the mode record of setting ``setting`` has ``capability`` true
    (``When("compositing", "surface")``: the iso value, only for the iso-surface)."""

    setting: str
    capability: str


@dataclass(frozen=True)
class Group:
    """A UI group of settings: the label of the panel that shows them (``sidebar``: also the
    3D view's sidebar tab) and the column heading they are drawn under."""

    panel: str
    heading: str | None = None
    sidebar: bool = False


GROUPS: dict[str, Group] = {
    "main": Group("Ray Casting", sidebar=True),
    "rays": Group("Ray Casting", heading="Rays"),
    "advanced": Group("Advanced"),
}


@dataclass(frozen=True)
class SettingSpec:
    """What one render setting is, for every front end.

    kind: one of KINDS. default: the value RenderSettings() holds (None: auto). help: one
    phrase, lower case (the CLI's help; the add-on's description capitalises it).
    minimum, maximum: inclusive limits of a number (of each component of a vector, of each
    item of a list). soft_maximum: where a UI slider stops. size: components of a vector (and
    of a list's items; 1: plain numbers). id_type: what an object reference names (a Blender ID
    type such as "Object"; the core holds its name, or None). auto: for settings that take None,
    what None means (the CLI's ``auto``, the add-on's ``<name>_auto`` toggle). fixed_default:
    the number a UI offers when auto is off. metavar: the CLI's name for the value (for a
    vector, one per component). group: its UI group (GROUPS). block: settings of one block are
    drawn as one aligned column. applies: the capabilities that must all hold for the setting
    to change the image (the panels grey it out otherwise).
    """

    kind: str
    default: Any
    label: str
    help: str
    choices: tuple[Choice, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    soft_maximum: float | None = None
    size: int = 1
    id_type: str | None = None
    auto: str | None = None
    fixed_default: int | None = None
    metavar: str | tuple[str, ...] | None = None
    group: str = "advanced"
    block: str | None = None
    applies: tuple[When, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise SettingsError(f"unknown setting kind {self.kind!r}; one of {', '.join(KINDS)}")
        if self.group not in GROUPS:
            raise SettingsError(f"unknown settings group {self.group!r}; one of {', '.join(GROUPS)}")

    @property
    def values(self) -> tuple[str, ...]:
        return tuple(c.value for c in self.choices)

    @property
    def optional(self) -> bool:
        """Whether None (auto) is a value."""
        return self.auto is not None

    @property
    def number_type(self) -> type:
        """int or float: the type of a number, a vector's components or a list's items."""
        return int if self.kind == "int" else float

    def choice(self, value: str) -> Choice:
        for c in self.choices:
            if c.value == value:
                return c
        raise SettingsError(f"unknown value {value!r}; one of {', '.join(self.values)}")

    def is_active(self, value_of: Callable[[str], object]) -> bool:
        """Whether the setting applies where ``value_of(name)`` gives each setting's value."""
        return all(getattr(mode_of(w.setting, value_of(w.setting)), w.capability) for w in self.applies)


LIT, SURFACE = When("compositing", "lit"), When("compositing", "surface")

SETTINGS: dict[str, SettingSpec] = {
    "classification": SettingSpec(
        "enum", "preint", "Classification", "how samples become colour and opacity", group="main", choices=(
            Choice("post", "Post", "Post-classification: look up the transfer function at each sample",
                   ClassificationMode(segments=False, preint_table=False, integral_functions=False,
                                      adaptive=False)),
            Choice("preint", "Pre-Integrated",
                   "Pre-integrated classification from a 2D table (PAPER.md section 4)",
                   ClassificationMode(segments=True, preint_table=True, integral_functions=False,
                                      adaptive=True)),
            Choice("preint-approx", "Pre-Integrated (Approx.)",
                   "Approximate pre-integration from two 1D integral functions (PAPER.md section 5)",
                   ClassificationMode(segments=True, preint_table=False, integral_functions=True,
                                      adaptive=False)))),
    "compositing": SettingSpec(
        "enum", "ftb", "Compositing", "the order samples are composited in", group="main", choices=(
            Choice("ftb", "Front to Back", "Front-to-back compositing with early ray termination",
                   CompositingMode(lit=True, skips_empty=True, coherent=True, terminates=True,
                                   surface=False, classified=True, integrates=True)),
            Choice("btf", "Back to Front", "Back-to-front compositing",
                   CompositingMode(lit=True, skips_empty=True, coherent=True, terminates=False,
                                   surface=False, classified=True, integrates=True)),
            Choice("mip", "Maximum Intensity", "Maximum intensity projection (unlit)",
                   CompositingMode(lit=False, skips_empty=False, coherent=False, terminates=False,
                                   surface=False, classified=True, integrates=False)),
            Choice("iso", "Iso-Surface", "The lit surface where the windowed value crosses the iso value, "
                                         "in the transfer function's colour there",
                   CompositingMode(lit=True, skips_empty=False, coherent=False, terminates=False,
                                   surface=True, classified=False, integrates=False)))),
    "iso": SettingSpec("float", 0.5, "Iso Value", "the windowed value s of the iso-surface (compositing iso)",
                       minimum=ISO_MARGIN, maximum=1.0 - ISO_MARGIN, metavar="S", group="main", applies=(SURFACE,)),
    "shading": SettingSpec(
        "enum", "phong", "Shading", "how the gradient lights the emission (mip stays unlit)", group="main",
        block="shading", applies=(LIT,), choices=(
            Choice("none", "None", "Unlit emission and absorption"),
            Choice("phong", "Phong", "Blinn-Phong lighting by the lights (the headlight where there are none)"),
            Choice("gooch", "Gooch", "Gooch cool-to-warm tone shading by the lights"))),
    "gradient_opacity": SettingSpec(
        "float", 0.0, "Gradient Opacity", "how much low gradients lower the opacity (0 off): hides homogeneous regions",
        minimum=0.0, maximum=1.0, metavar="K", group="main", block="shading", applies=(LIT,)),
    "cut_shading": SettingSpec(
        "bool", True, "Cut Shading", "light the material behind a cut face by the face's normal, not the data's "
        "gradient, so the cut reads as a solid face", group="main", block="shading", applies=(LIT,)),
    "filter": SettingSpec(
        "enum", "linear", "Filter", "how the volume is reconstructed between voxels", group="main", choices=(
            Choice("linear", "Linear", "Trilinear interpolation"),
            Choice("cubic", "Cubic", "Tricubic B-spline (smoother, several times the cost: docs/BENCHMARKS.md measures it)"))),
    "rays": SettingSpec("int", 4, "Rays", "rays per pixel", minimum=1, maximum=MAX_RAYS, metavar="R",
                        group="main", block="samples"),
    "samples": SettingSpec(
        "int", 512, "Samples", "samples per pixel along the box diagonal, shared by the rays",
        minimum=1, maximum=MAX_SAMPLES, soft_maximum=SOFT_MAX_SAMPLES, metavar="S", group="main", block="samples",
        auto="no more samples than the scene needs: the core's estimate for an image error of 1e-2 "
             "RMSE from the transfer function's sharpness and the data (core.sampling.estimate_samples)"),
    "jitter": SettingSpec("bool", True, "Jitter",
                          "shift the rays inside the pixel (anti-aliasing) and dither their starts", group="rays"),
    "coherence": SettingSpec("bool", True, "Coherence", "start rays 2..R where ray 1 met the first non-empty sample",
                             group="rays", applies=(When("compositing", "coherent"),)),
    "empty_skipping": SettingSpec("bool", True, "Empty Skipping",
                                  "jump over bricks the transfer function makes invisible (exact)", group="rays",
                                  applies=(When("compositing", "skips_empty"),)),
    "adaptive_steps": SettingSpec("bool", False, "Adaptive Steps",
                                  "longer pre-integrated steps in bricks on a flat part of the transfer function "
                                  "(with empty skipping)", group="rays",
                                  applies=(When("compositing", "skips_empty"), When("classification", "adaptive"))),
    "adaptive_preint": SettingSpec(
        "bool", False, "Adaptive Pre-Integration",
        "split a pre-integrated segment at its midpoint into two half steps where its values meet a sharp "
        "part of the transfer function (one channel: each channel would need its own split and tables)",
        group="rays", applies=(When("compositing", "integrates"), When("classification", "preint_table"))),
    "opacity": SettingSpec(
        "enum", "exp", "Opacity", "1 - exp(-tau d) or its Taylor form tau d", choices=(
            Choice("exp", "Exponential", "Opacity 1 - exp(-tau d)", OpacityMode(first_order=False)),
            Choice("taylor", "Taylor", "Opacity tau d, its first-order Taylor form", OpacityMode(first_order=True)))),
    "termination": SettingSpec("float", 0.99, "Termination", "early ray termination opacity (1 disables)",
                               minimum=MIN_TERMINATION, maximum=1.0, metavar="A",
                               applies=(When("compositing", "terminates"),)),
    "table_size": SettingSpec(
        "int", None, "Table Size", "transfer function table entries", minimum=MIN_TABLE_SIZE, maximum=MAX_TABLE_SIZE,
        fixed_default=DEFAULT_TABLE_SIZE, metavar="N",
        auto=f"{DEFAULT_TABLE_SIZE}, or as many as the transfer function's narrowest feature needs "
             f"(up to {MAX_TABLE_SIZE})"),
}

# the values of the choice settings, for code that lists them (made from SETTINGS, not repeated)
CLASSIFICATIONS = SETTINGS["classification"].values
COMPOSITINGS = SETTINGS["compositing"].values
OPACITIES = SETTINGS["opacity"].values


class RenderSettings:
    """How to ray-cast: one immutable value per setting of :data:`SETTINGS` (the CLI's names
    and meanings), each validated against its spec; unnamed settings take their defaults.

    samples: samples per pixel along the box diagonal, shared by the ``rays`` rays of a pixel,
    so one ray steps d = rays * diagonal / samples. termination: front-to-back stops once the
    accumulated opacity reaches it (1 disables early termination). table_size: entries of the
    1D transfer-function table; the 2D pre-integration table uses min(table_size, 1024)^2.
    empty_skipping: rays jump over bricks of voxels the transfer function makes invisible
    (exact: those segments contribute nothing). adaptive_steps: with empty_skipping and preint,
    bricks whose values meet only a flat part of the TF are marched in multiples of the step
    (core.occupancy.step_multipliers; within its FLAT_TOLERANCE of the base steps); off by
    default: docs/BENCHMARKS.md section 11 measures it faster only where such bricks dominate.
    adaptive_preint: preint, front to back or back to front, one channel: a segment whose
    values meet a sharp cell of the TF (core.preintegration.sharp_cells) is two half steps
    through its midpoint's value (raycast.glsl's adaptive.glsl). Off by default:
    docs/BENCHMARKS.md section 13 measures it 1.3 to 3.3 times as accurate at equal samples but
    slower than linear preint at equal frame time on llvmpipe, which runs a branch's body for
    every lane whether or not one takes it.
    None for samples or table_size: chosen for the scene by core.sampling.resolve, which
    core.request.make_request calls. iso: the windowed value of the surface
    ``compositing="iso"`` shows. shading, gradient_opacity: the request's core.lighting.Shading
    (core.lighting.shading_of; the lights are scene data, not settings); mip stays unlit.
    filter: trilinear or tricubic reconstruction. Vectors and lists are tuples.
    """

    __slots__ = ("_values",)

    def __init__(self, **values: Any) -> None:
        unknown = [name for name in values if name not in SETTINGS]
        if unknown:
            raise SettingsError(f"unknown render setting {unknown[0]!r}")
        checked = {}
        for name, spec in SETTINGS.items():
            value = normalised(name, values[name]) if name in values else spec.default
            check_setting(name, value)
            checked[name] = value
        object.__setattr__(self, "_values", checked)

    def __getattr__(self, name: str) -> Any:
        try:
            return object.__getattribute__(self, "_values")[name]
        except KeyError:
            raise AttributeError(f"RenderSettings has no setting {name!r}") from None

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("RenderSettings is immutable: use replace()")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RenderSettings) and self._values == other._values

    def __hash__(self) -> int:
        return hash(tuple(self._values.items()))

    def __repr__(self) -> str:
        return f"RenderSettings({', '.join(f'{k}={v!r}' for k, v in self._values.items())})"

    def __reduce__(self) -> tuple:
        return _settings_from_dict, (dict(self._values),)

    @property
    def compositing_mode(self) -> CompositingMode:
        return mode_of("compositing", self.compositing)

    @property
    def classification_mode(self) -> ClassificationMode:
        return mode_of("classification", self.classification)

    @property
    def opacity_mode(self) -> OpacityMode:
        return mode_of("opacity", self.opacity)

    @property
    def preint_table_size(self) -> int:
        return min(self._resolved_table_size(), MAX_PREINT_TABLE)

    def step(self, diagonal: float) -> float:
        """The step d of one ray, in box units: rays * diagonal / samples, at most the diagonal."""
        if self.samples is None:
            raise SettingsError("samples is auto: call core.sampling.resolve(settings, volume, tf) first")
        return diagonal * min(self.rays / self.samples, 1.0)

    def replace(self, **changes: Any) -> RenderSettings:
        return RenderSettings(**{**self._values, **changes})

    def to_dict(self) -> dict:
        return dict(self._values)

    def _resolved_table_size(self) -> int:
        if self.table_size is None:
            raise SettingsError("table_size is auto: call core.sampling.resolve(settings, volume, tf) first")
        return self.table_size


def mode_of(setting: str, value: str) -> Any:
    """The capability record of ``value`` of the mode setting ``setting`` (the one place a
    mode's string is looked up): ``mode_of("compositing", "mip").lit`` is False."""
    return SETTINGS[setting].choice(value).mode


def _settings_from_dict(values: dict) -> RenderSettings:
    return RenderSettings(**values)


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


def normalised(name: str, value: object) -> object:
    """``value`` of setting ``name`` in the form RenderSettings holds: vectors and lists as
    tuples (a front end may hand over lists or its own arrays); anything else as given."""
    kind = SETTINGS[name].kind if name in SETTINGS else None
    if kind == "vector" and _is_sequence(value):
        return tuple(value)  # type: ignore[arg-type]
    if kind == "list" and _is_sequence(value):
        return tuple(tuple(item) if _is_sequence(item) else item for item in value)  # type: ignore[union-attr]
    return value


def _is_sequence(value: object) -> bool:
    return not isinstance(value, (str, bytes)) and hasattr(value, "__iter__") and hasattr(value, "__len__")


def check_setting(name: str, value: object) -> None:
    """Raises SettingsError naming ``name`` unless ``value`` is one SETTINGS allows for it."""
    spec = SETTINGS.get(name)
    if spec is None:
        raise SettingsError(f"unknown render setting {name!r}")
    if value is None and spec.optional:
        return
    if spec.kind == "enum":
        if value not in spec.values:
            raise SettingsError(f"{name} must be one of {', '.join(spec.values)}; got {value!r}")
    elif spec.kind == "bool":
        if not isinstance(value, bool):
            raise SettingsError(f"{name} must be true or false, got {value!r}")
    elif spec.kind == "object":
        if value is not None and not (isinstance(value, str) and value):
            raise SettingsError(f"{name} must name a {spec.id_type or 'data-block'} (or be none), got {value!r}")
    elif spec.kind == "vector":
        if not (isinstance(value, tuple) and len(value) == spec.size) \
                or not all(_in_limits(spec, c) for c in value):
            raise SettingsError(f"{name} must be {spec.size} {_numbers(spec)}, got {value!r}")
    elif spec.kind == "list":
        if not isinstance(value, tuple) or not all(_item_ok(spec, item) for item in value):
            raise SettingsError(f"{name} must be a list of {_item_text(spec)}, got {value!r}")
    elif not _in_limits(spec, value):
        if spec.kind == "int":
            raise SettingsError(f"{name} must be an integer in {spec.minimum}..{spec.maximum}"
                                f"{' or auto' if spec.optional else ''}, got {value!r}")
        raise SettingsError(f"{name} must be a number in [{spec.minimum:g}, {spec.maximum:g}], got {value!r}")


def _in_limits(spec: SettingSpec, value: object) -> bool:
    """A number of the spec's type within its limits (no bool, no NaN or infinity)."""
    if isinstance(value, bool):
        return False
    if spec.number_type is int:
        if not isinstance(value, numbers.Integral):
            return False
    elif not (isinstance(value, numbers.Real) and math.isfinite(value)):
        return False
    return (spec.minimum is None or value >= spec.minimum) and (spec.maximum is None or value <= spec.maximum)


def _item_ok(spec: SettingSpec, item: object) -> bool:
    if spec.size == 1:
        return _in_limits(spec, item)
    return isinstance(item, tuple) and len(item) == spec.size and all(_in_limits(spec, c) for c in item)


def _numbers(spec: SettingSpec) -> str:
    kind = "integers" if spec.number_type is int else "numbers"
    if spec.minimum is None and spec.maximum is None:
        return kind
    return f"{kind} in [{'-inf' if spec.minimum is None else f'{spec.minimum:g}'}, " \
           f"{'inf' if spec.maximum is None else f'{spec.maximum:g}'}]"


def _item_text(spec: SettingSpec) -> str:
    return _numbers(spec) if spec.size == 1 else f"groups of {spec.size} {_numbers(spec)}"
