"""What a bench run measured, typed: one dataclass per section (and per row where rows differ),
each with a status, so that the report, the charts and the summary read fields rather than
probe dicts for "skipped" keys. results.json is these dataclasses as JSON (``to_json``);
fields marked ``IMAGE`` (renders, for the charts) stay out of it."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from enum import StrEnum

import numpy as np

IMAGE = {"json": False}  # field metadata: kept for the charts, left out of results.json


class Status(StrEnum):
    OK = "ok"
    SKIPPED = "skipped"  # could not run here (a missing dataset, VTK, --sections), with the reason
    FAILED = "failed"  # raised: the reason is the error, the traceback is in Results.errors


@dataclass(kw_only=True)
class Outcome:
    status: Status = Status.OK
    reason: str | None = None  # why it is not ok

    @property
    def ok(self) -> bool:
        return self.status is Status.OK


@dataclass(kw_only=True)
class Skipped(Outcome):
    """Something that was not measured (the failure catalogue of a smoke run, say)."""

    status: Status = Status.SKIPPED


@dataclass(kw_only=True)
class SkippedDataset(Skipped):
    """A row for a dataset that could not be had."""

    dataset: str


@dataclass(kw_only=True)
class Section(Outcome):
    wall_s: float | None = None  # how long the section took, set by the run


@dataclass(kw_only=True)
class SkippedSection(Section):
    """A section with no figures: not run, nothing to run it on, or failed."""

    status: Status = Status.SKIPPED

    @classmethod
    def failed(cls, error: BaseException) -> SkippedSection:
        return cls(status=Status.FAILED, reason=f"{type(error).__name__}: {error}")


# -- run-wide --------------------------------------------------------------------------------
@dataclass(kw_only=True)
class Machine:
    cpu: str
    cores: int
    os: str
    python: str
    gl_renderer: str
    gl_version: str
    gl_vendor: str
    software_renderer: bool
    timing_method: str
    packages: dict[str, str | None]
    load_start: float | None = None  # 1-minute load average: other work on the machine shows here
    load_end: float | None = None


@dataclass(kw_only=True)
class Meta:
    command: str
    level: str
    paper_size: bool
    date: str
    config: dict
    wall_s: float | None = None


# -- 1. Table 1 ------------------------------------------------------------------------------
@dataclass(kw_only=True)
class Table1Row(Outcome):
    dataset: str
    title: str
    dims: list[int]
    bits: int
    source: str
    tf: str
    timings: dict[str, dict]
    fps: dict[str, float]
    paper_fps: dict[str, float]
    image: np.ndarray | None = field(default=None, repr=False, metadata=IMAGE)  # the gallery's


@dataclass(kw_only=True)
class RatioOnDataset:
    ours: float
    paper: float
    ours_pairs: dict[str, float]
    paper_pairs: dict[str, float]


@dataclass(kw_only=True)
class Ratio:
    what: str
    per_dataset: dict[str, RatioOnDataset]
    ours: float
    paper: float


@dataclass(kw_only=True)
class Table1(Section):
    size: list[int]
    rays: int
    samples: int
    repeats: int
    warmup: int
    paper_size: bool
    rows: list[Table1Row | SkippedDataset]
    ratios: dict[str, Ratio]

    @property
    def measured(self) -> list[Table1Row]:
        return [r for r in self.rows if isinstance(r, Table1Row)]


# -- 2. accuracy -----------------------------------------------------------------------------
@dataclass(kw_only=True)
class AccuracyPoint:
    samples: int
    rmse: float
    psnr: float
    frame_ms: float


@dataclass(kw_only=True)
class Curve:
    label: str
    classification: str
    opacity: str
    points: list[AccuracyPoint]
    measured_min_samples: float | None
    estimated_samples: int

    def at(self, samples: int) -> AccuracyPoint | None:
        return next((p for p in self.points if p.samples == samples), None)


@dataclass(kw_only=True)
class ParetoPoint:
    label: str
    samples: int


@dataclass(kw_only=True)
class PostMatch:
    """How many samples post-classification needs to match pre-integration's error."""

    preint_samples: int
    preint_rmse: float
    post_samples: float | None
    post_max_tried: int
    factor: float | None


@dataclass(kw_only=True)
class AccuracyScene:
    dataset: str
    title: str
    tf: str
    source: str
    curves: list[Curve]
    pareto: list[ParetoPoint]
    post_to_match_preint600: PostMatch | None


@dataclass(kw_only=True)
class Accuracy(Section):
    size: list[int]
    timing_size: list[int]
    target_rmse: float
    repeats: int
    settings: str
    scenes: list[AccuracyScene]
    skipped_datasets: list[str]


# -- 3. stability ----------------------------------------------------------------------------
@dataclass(kw_only=True)
class MethodInfo:
    label: str
    note: str


@dataclass(kw_only=True)
class FailsAt:
    """Where a one-sided sweep (easy to hard) first misses the target; None: it never does."""

    fails_at: float | None


@dataclass(kw_only=True)
class HoldsRange:
    """The range of a two-sided sweep (the step sweep) that meets the target; None: nowhere."""

    holds_from: float | None
    holds_to: float | None


@dataclass(kw_only=True)
class Sweep:
    param: list[float]
    rmse: dict[str, list[float]]
    breakdown: dict[str, FailsAt | HoldsRange]


@dataclass(kw_only=True)
class FailureCase:
    key: str
    title: str
    regime: str
    test: str
    values: dict[str, float]
    bounds: list[list]
    bound: str
    holds: bool
    measured: str


@dataclass(kw_only=True)
class FailureCatalogue(Outcome):
    size: list[int]
    volume: str
    cases: list[FailureCase]


@dataclass(kw_only=True)
class Stability(Section):
    volume: str
    size: list[int]
    samples: int
    extinction_samples: int
    peak_alpha: float
    tables: dict[str, int]
    target_rmse: float
    settings: str
    methods: list[MethodInfo]
    sweeps: dict[str, Sweep]
    failures: FailureCatalogue | Skipped


# -- 4. TF editing ---------------------------------------------------------------------------
@dataclass(kw_only=True)
class EditRow:
    table_size: int
    table_ms: float
    edit_wall_ms: float
    approx_ms: float
    frame_ms: float
    table_over_frame: float
    approx_over_frame: float


@dataclass(kw_only=True)
class Editing(Section):
    dataset: str
    title: str
    size: list[int]
    frame_settings: str
    repeats: int
    rows: list[EditRow]


def editing_result(measured: Mapping) -> Editing | SkippedSection:
    """core/bench/editing.py's figures, typed."""
    if "skipped" in measured:
        return SkippedSection(reason=measured["skipped"])
    return Editing(**{**measured, "rows": [EditRow(**r) for r in measured["rows"]]})


# -- 5. the ceiling --------------------------------------------------------------------------
@dataclass(kw_only=True)
class CeilingMode:
    frame_ms: float
    samples_per_s: float
    fraction: float  # of the fetch-only ceiling's samples per second


@dataclass(kw_only=True)
class CeilingRow(Outcome):
    dataset: str
    title: str
    fetches: int
    ceiling_ms: float
    ceiling_samples_per_s: float
    modes: dict[str, CeilingMode]


@dataclass(kw_only=True)
class Ceiling(Section):
    size: list[int]
    rays: int
    samples: int
    repeats: int
    settings: str
    rows: list[CeilingRow | SkippedDataset]

    @property
    def measured(self) -> list[CeilingRow]:
        return [r for r in self.rows if isinstance(r, CeilingRow)]


def ceiling_result(measured: Mapping) -> Ceiling:
    """core/bench/ceiling.py's figures, typed."""
    rows = [SkippedDataset(dataset=r["dataset"], reason=r["skipped"]) if "skipped" in r else
            CeilingRow(**{**r, "modes": {k: CeilingMode(**m) for k, m in r["modes"].items()}})
            for r in measured["rows"]]
    return Ceiling(**{**measured, "rows": rows})


# -- 6. the VTK peer -------------------------------------------------------------------------
@dataclass(kw_only=True)
class PeerRow:
    renderer: str
    frame_ms: float
    rmse_rgb: float
    psnr_rgb: float
    rmse_rgba: float
    psnr_rgba: float


@dataclass(kw_only=True)
class Peer(Section):
    dataset: str
    title: str
    samples: int
    sample_distance: float
    error_size: list[int]
    timing_size: list[int]
    repeats: int
    rows: list[PeerRow]
    vtk_version: str | None = None
    vtk_window: str | None = None
    vtk_renderer: str | None = None
    vtk_alpha_valid: bool | None = None
    images: dict[str, np.ndarray] | None = field(default=None, repr=False, metadata=IMAGE)


@dataclass(kw_only=True)
class VersusRow(Outcome):
    """The side-by-side on one scene: frame times at its settings (VTK and ours,
    with our empty skipping as ``skipping`` says), and ours again with every sample fetched (no
    early termination, no skipping) against the fetch-only ceiling program on the same rays."""

    dataset: str
    title: str
    skipping: bool
    vtk_ms: float | None  # None: VTK could not run (``Peer.versus_vtk`` says why)
    frame_ms: dict[str, float]  # classification -> ms at the side-by-side's settings
    all_fetches_ms: dict[str, float]  # classification -> ms with every sample fetched
    ceiling_ms: float
    fetches: int  # per frame, read back from the ceiling program
    # samples counted at the side-by-side's settings over the frame: VTK's by its counting
    # shader replacement (peer_vtk.count_shader), ours by the COUNT_WORK build's fetches
    vtk_samples: int | None = None
    samples: dict[str, int] = field(default_factory=dict)  # classification -> counted samples

    def per_counted_sample_over_vtk(self, classification: str) -> float | None:
        """Our frame time per counted sample / VTK's."""
        if self.vtk_ms is None or not self.vtk_samples or not self.samples.get(classification):
            return None
        return (self.frame_ms[classification] / self.samples[classification]) / (self.vtk_ms / self.vtk_samples)

    def over_vtk(self, classification: str) -> float | None:
        return None if self.vtk_ms is None else self.frame_ms[classification] / self.vtk_ms

    def of_ceiling(self, classification: str) -> float:
        """Samples per second as a fraction of the ceiling's (same fetches)."""
        return self.ceiling_ms / self.all_fetches_ms[classification]


@dataclass(kw_only=True)
class Versus(Section):
    size: list[int]
    samples: int
    termination: float
    repeats: int
    settings: str
    vtk: str | None  # why VTK is missing from the rows, or None
    rows: list[VersusRow | SkippedDataset]

    @property
    def measured(self) -> list[VersusRow]:
        return [r for r in self.rows if isinstance(r, VersusRow)]


# -- 8. lighting and tricubic ----------------------------------------------------------------
@dataclass(kw_only=True)
class ShadingCost:
    frame_ms: float
    ratio: float  # to the unshaded trilinear frame


@dataclass(kw_only=True)
class ShadingCostRow:
    dataset: str
    title: str
    modes: dict[str, ShadingCost]  # label (core.bench.shading.COST_MODES) -> cost


@dataclass(kw_only=True)
class ShadedPoint:
    samples: int
    rmse: float
    frame_ms: float


@dataclass(kw_only=True)
class ShadingSection(Section):
    """costs: per dataset, each mode's frame time as a ratio to unshaded trilinear; accuracy:
    per classification, the shaded error against the converged shaded reference of
    ``accuracy_dataset`` over samples (``reference_converged``: whether it met the tolerance)."""

    size: list[int]
    repeats: int
    settings: str
    costs: list[ShadingCostRow]
    accuracy_model: str
    accuracy_dataset: str | None = None
    accuracy_size: list[int] = field(default_factory=list)
    timing_size: list[int] = field(default_factory=list)
    accuracy: dict[str, list[ShadedPoint]] = field(default_factory=dict)
    reference_converged: bool = True


# -- 9. where the time goes ------------------------------------------------------------------
@dataclass(kw_only=True)
class PartRow:
    dataset: str
    classification: str
    frame_ms: float  # the full loop
    ceiling_ms: float  # the fetch-only program, same rays and segments
    skipping_ms: float  # the full loop with empty skipping on, less frame_ms: on dense data what
    # the skipping tests cost, on sparse data (negative) what skipping saves
    part_ms: dict[str, float]  # fetch, classification, compositing: frame_ms less the frame without it
    loop_ms: float  # loop control alone: the loop with no fetch, classification or compositing, less fixed
    fixed_ms: float  # per frame, not per sample: ray set-up and the draw, no march
    interaction_ms: float  # frame_ms less the sum of the parts, loop and fixed
    # the frame of each other form of a sample (core.bench.breakdown.OTHER_FORMS), ms
    other_form_ms: dict[str, float] = field(default_factory=dict)

    def percent(self, ms: float) -> float:
        return 100.0 * ms / self.frame_ms


@dataclass(kw_only=True)
class Breakdown(Section):
    size: list[int]
    samples: int
    repeats: int
    settings: str
    rows: list[PartRow]
    skipped: dict[str, str] = field(default_factory=dict)  # dataset -> why
    fixed: FixedCost | None = None  # the fixed per-frame cost, ours beside the GL's and VTK's


# -- 11. adaptive steps ---------------------------------------------------------------------
@dataclass(kw_only=True)
class AdaptivePoint:
    samples: int
    adaptive: bool
    rmse: float  # against the converged float64 reference
    frame_ms: float
    segments: float  # classified over the accuracy image (the COUNT_WORK build)


@dataclass(kw_only=True)
class AdaptiveScene:
    dataset: str
    title: str
    tf: str
    points: list[AdaptivePoint]

    def curve(self, adaptive: bool) -> list[AdaptivePoint]:
        return [p for p in self.points if p.adaptive == adaptive]

    def pairs(self) -> list[tuple[AdaptivePoint, AdaptivePoint]]:
        """(off, on) at each sample count."""
        return list(zip(self.curve(False), self.curve(True), strict=True))


@dataclass(kw_only=True)
class AdaptiveSteps(Section):
    size: list[int]  # where the error and the segments are measured
    timing_size: list[int]
    repeats: int
    settings: str
    scenes: list[AdaptiveScene]
    skipped: list[str] = field(default_factory=list)  # datasets that could not be had


# -- 13. adaptive pre-integration -----------------------------------------------------------
@dataclass(kw_only=True)
class SplitPoint:
    samples: int
    adaptive: bool  # adaptive pre-integration on
    rmse: float  # against the converged float64 reference
    model_rmse: float | None  # the float64 model of the same scheme (render_segments) against it, where measured
    frame_ms: float
    split_share: float  # segments split / segments (COUNT_WORK: a split takes SPLIT_ITERATIONS fetches more)
    # adaptive only: the correlation over the pixels of its error indicator (render_split_error)
    # with the image's true error (largest channel of |image - reference|)
    indicator_correlation: float | None = None


@dataclass(kw_only=True)
class SplitScene:
    dataset: str
    title: str
    tf: str
    points: list[SplitPoint]

    def curve(self, adaptive: bool) -> list[SplitPoint]:
        return [p for p in self.points if p.adaptive == adaptive]

    def pairs(self) -> list[tuple[SplitPoint, SplitPoint]]:
        """(linear, adaptive) at each sample count."""
        return list(zip(self.curve(False), self.curve(True), strict=True))


@dataclass(kw_only=True)
class AdaptivePreint(Section):
    size: list[int]  # where the error and the splits are measured
    timing_size: list[int]
    repeats: int
    settings: str
    scenes: list[SplitScene]
    skipped: list[str] = field(default_factory=list)  # datasets that could not be had


# -- 12. cuts --------------------------------------------------------------------------------
@dataclass(kw_only=True)
class CutPoint:
    samples: int
    classification: str
    cut: bool  # the tilted clip plane in force
    rmse: float  # against the converged float64 reference with the same cut


@dataclass(kw_only=True)
class CropTiming:
    crop: str  # "none", "octant", "whole box"
    frame_ms: float
    ratio: float  # frame time / the uncropped frame's
    fetch_ratio: float  # volume fetches / the uncropped frame's (the COUNT_WORK build)
    shaded_ratio: float  # fragments shaded / the uncropped frame's (instrumentation.fragments_shaded)


@dataclass(kw_only=True)
class CutsSection(Section):
    dataset: str
    title: str
    tf: str
    plane: list[float]  # the clip plane: point (3) and normal (3), box space
    size: list[int]  # where the error and the fetches are measured
    timing_size: list[int]
    repeats: int
    settings: str  # of the accuracy frames
    timing_settings: str
    points: list[CutPoint]
    crops: list[CropTiming]
    reference_converged: bool

    def curve(self, classification: str, cut: bool) -> list[CutPoint]:
        return [p for p in self.points if p.classification == classification and p.cut == cut]


# -- 14. channels ----------------------------------------------------------------------------
@dataclass(kw_only=True)
class ChannelFrame:
    channels: int  # of the volume; 1: the plain one-channel volume, no channel styles
    hidden: int
    classification: str
    skipping: bool
    frame_ms: float
    ratio: float  # frame time / the one-channel frame's (same classification and skipping)
    fetches: float  # counted over the timed image (the COUNT_WORK builds)
    segments: float
    table_reads: float  # a channel's segment each (COUNT_TABLE_READS)
    difference: float  # largest difference of a pixel's RGBA from the one-channel frame's

    @property
    def shown(self) -> int:
        return self.channels - self.hidden


@dataclass(kw_only=True)
class ChannelCost(Section):
    volume: str
    tf: str
    size: list[int]  # where frames are timed and their work counted
    samples: int
    repeats: int
    settings: str
    frames: list[ChannelFrame]

    def frame(self, channels: int, hidden: int, classification: str, skipping: bool) -> ChannelFrame | None:
        return next((f for f in self.frames if (f.channels, f.hidden, f.classification, f.skipping)
                     == (channels, hidden, classification, skipping)), None)


# -- 16. overlapping volumes -------------------------------------------------------------------
@dataclass(kw_only=True)
class OverlapTiming:
    frame: str
    frame_ms: float


@dataclass(kw_only=True)
class OverlapSection(Section):
    big: str
    small: str
    settings: str
    frame_samples: int  # the frame's samples over its diagonal (its step: the small volume's)
    size: list[int]
    repeats: int
    timings: list[OverlapTiming]
    over_separate: float  # the frame / (big alone + small alone), each at its own samples
    over_separate_at_frame_samples: float  # the frame / (big alone at the frame's samples + small alone)

# -- 7. --samples auto -----------------------------------------------------------------------
@dataclass(kw_only=True)
class EstimatePoint:
    dataset: str
    label: str
    fitted_on: bool  # core.sampling's constants were fitted to this scene
    measured: float
    estimated: int

    @property
    def ratio(self) -> float:
        return self.estimated / self.measured


@dataclass(kw_only=True)
class Sampling(Section):
    target_rmse: float
    fitted_on: list[str]
    points: list[EstimatePoint]
    within_1_5x: int
    within_2x: int
    count: int


# -- the run ---------------------------------------------------------------------------------
SECTIONS_INLINE = {"json": "inline"}  # field metadata: a dict whose entries are top-level keys of results.json


@dataclass(kw_only=True)
class Results:
    """One run: its sections' results by name (core/bench/section.py: the registry), in the
    order they ran; results.json holds each under its name beside meta, machine and errors."""

    meta: Meta
    errors: dict[str, str]  # section -> traceback of the sections that raised
    machine: Machine
    sections: dict[str, Section] = field(metadata=SECTIONS_INLINE)
    notes: list[str]
    unconverged_references: list[str]

    def section(self, name: str) -> Section:
        """The result of section ``name``; a skipped one where this run has none by that name."""
        return self.sections.get(name) or SkippedSection(reason="not run")


def to_json(value):
    """``value`` as JSON-ready data: dataclasses as dicts of their fields (less IMAGE fields; the
    entries of an inline field, SECTIONS_INLINE, in the dataclass's own dict),
    NumPy scalars as numbers, non-finite floats as None."""
    if is_dataclass(value) and not isinstance(value, type):
        out = {}
        for f in fields(value):
            if f.metadata.get("json") == "inline":
                out.update(to_json(getattr(value, f.name)))
            elif f.metadata.get("json", True):
                out[f.name] = to_json(getattr(value, f.name))
        return out
    if isinstance(value, StrEnum):
        return value.value
    if isinstance(value, Mapping):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [to_json(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -- fixed per-frame cost (the breakdown's) ---------------------------------------------------
@dataclass(kw_only=True)
class FixedCost:
    """What a frame costs with (almost) no marching, at the breakdown's size, all timed by wall
    clock and interleaved: the GL's own empty frame, our frame of ``samples`` samples and VTK's."""

    dataset: str
    samples: int  # along the diagonal, ours and VTK's
    gl_clear_ms: float  # clear + glFinish of a float framebuffer of the size
    gl_clear_read_ms: float  # the same and its readback
    ours_draw_ms: float  # what draw_request reports: the draw call + glFinish
    ours_frame_ms: float  # wall clock around draw_request: uploads, state, draw, glFinish
    ours_frame_read_ms: float  # the same and its readback
    # our draw in each other form of a sample (core.bench.breakdown.OTHER_FORMS), ms
    ours_other_form_draw_ms: dict[str, float] = field(default_factory=dict)
    vtk_ms: float | None = None  # Render() + WaitForCompletion(); None: VTK absent (``vtk`` says why)
    vtk_read_ms: float | None = None  # the same and its RGBA float readback
    vtk: str | None = None


# -- the headline: error against frame time, VTK and ours -------------------------------------
@dataclass(kw_only=True)
class HeadlinePoint:
    renderer: str  # "VTK", "post", "preint", "adaptive preint"
    samples: int  # along the diagonal
    rmse: float  # premultiplied RGB against the converged float64 reference
    frame_ms: float


@dataclass(kw_only=True)
class HeadlineScene:
    dataset: str
    title: str
    tf: str
    points: list[HeadlinePoint]
    vtk_quality: float | None = None  # VTK's error at the headline's VTK sample count
    vtk_quality_ms: float | None = None  # VTK's frame time there
    # renderer -> frame time (ms) where its curve reaches vtk_quality (log-log interpolation);
    # None where it does not within the samples measured
    time_at_vtk_quality: dict[str, float | None] = field(default_factory=dict)
    reached_at_first: dict[str, bool] = field(default_factory=dict)  # already below at its fewest samples

    def curve(self, renderer: str) -> list[HeadlinePoint]:
        return sorted((p for p in self.points if p.renderer == renderer), key=lambda p: p.samples)


@dataclass(kw_only=True)
class Headline(Section):
    size: list[int]  # where the error is measured
    timing_size: list[int]
    repeats: int
    settings: str
    vtk_samples: int  # VTK's quality is its error at this many samples
    vtk: str | None  # why VTK is missing, or None
    scenes: list[HeadlineScene]
