"""Where the ray caster's time goes, per sample: the FTB loop timed whole and with one part at a
time replaced by a trivial stand-in (the ABLATE_* builds of addon/shaders/raycast.glsl), next to
the fetch-only ceiling program, interleaved round-robin. Every variant runs without early
termination, coherence or empty skipping, so all march the same segments; a part's cost is the
full frame's time less the time without it (parts overlap: the rest is in ``interaction_ms``)."""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field

from ..settings import RenderSettings
from .ceiling import CEILING_PROGRAM
from .context import BenchContext

DATASETS = ("bucky", "daisy")  # dense (and small) and mostly empty (and larger)
CLASSIFICATIONS = ("post", "preint")
SAMPLES = 600  # one ray, the 600 samples along the diagonal
# part -> the #defines that take it out; "fixed" is the frame without any march at all
ABLATIONS: dict[str, tuple[str, ...]] = {
    "fetch": ("ABLATE_FETCH",),
    "classification": ("ABLATE_CLASSIFICATION",),
    "compositing": ("ABLATE_COMPOSITING",),
    "loop": ("ABLATE_FETCH", "ABLATE_CLASSIFICATION", "ABLATE_COMPOSITING"),
    "fixed": ("ABLATE_MARCH",),
}


def breakdown_settings(classification: str, empty_skipping: bool = False) -> RenderSettings:
    return RenderSettings(classification=classification, compositing="ftb", rays=1, samples=SAMPLES, jitter=False,
                          coherence=False, termination=1.0, empty_skipping=empty_skipping)


@dataclass(frozen=True)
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

    def percent(self, ms: float) -> float:
        return 100.0 * ms / self.frame_ms


@dataclass(frozen=True)
class BreakdownResult:
    status: str  # "ok", or why the section did not run
    size: tuple[int, int] = (0, 0)
    repeats: int = 0
    rows: list[PartRow] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)  # dataset -> why


def _median_times(rc, fbo, dataset, jobs: dict, repeats: int, warmup: int) -> dict[str, float]:
    """Median ms of each job, round-robin; a job is (settings, variant) or the ceiling."""
    times: dict[str, list[float]] = {key: [] for key in jobs}
    for round_ in range(warmup + repeats):
        for key, (settings, variant) in jobs.items():
            if variant is None:
                ms = rc.draw_program(fbo, CEILING_PROGRAM, dataset.volume, dataset.camera, settings)
            else:
                ms = rc.render_to(fbo, dataset.volume, dataset.tf_solid, dataset.camera, settings, variant=variant)
            if round_ >= warmup:
                times[key].append(ms)
    return {key: statistics.median(t) for key, t in times.items()}


def run(ctx: BenchContext) -> BreakdownResult:
    cfg, rc = ctx.config, ctx.raycaster
    size = cfg.timing_size
    fbo = rc.target(size)
    rows, skipped = [], {}
    for key in DATASETS:
        dataset = ctx.dataset(key)
        if dataset is None:
            skipped[key] = ctx.skip_reason(key) or "not available"
            continue
        for classification in CLASSIFICATIONS:
            settings = breakdown_settings(classification)
            jobs = {"full": (settings, ()), "ceiling": (settings, None),
                    "skip": (breakdown_settings(classification, empty_skipping=True), ()),
                    **{part: (settings, defines) for part, defines in ABLATIONS.items()}}
            ms = _median_times(rc, fbo, dataset, jobs, cfg.timing_repeats, cfg.warmup)
            full = ms["full"]
            parts = {part: full - ms[part] for part in ("fetch", "classification", "compositing")}
            loop = ms["loop"] - ms["fixed"]
            rows.append(PartRow(key, classification, full, ms["ceiling"], ms["skip"] - full, parts, loop,
                                ms["fixed"], full - sum(parts.values()) - loop - ms["fixed"]))
    return BreakdownResult("ok" if rows else "no dataset", size, cfg.timing_repeats, rows, skipped)


def format_rows(result: BreakdownResult) -> str:
    """A plain-text table: ms and % of the full frame per part."""
    lines = [f"{result.size[0]}x{result.size[1]}, 1 ray x {SAMPLES} samples, FTB, no termination / coherence / "
             f"skipping; median of {result.repeats}"]
    for row in result.rows:
        cells = [f"{name} {ms:6.1f} ms {row.percent(ms):4.0f}%" for name, ms in
                 (*row.part_ms.items(), ("loop", row.loop_ms), ("fixed", row.fixed_ms),
                  ("rest", row.interaction_ms), ("skipping on", row.skipping_ms))]
        lines.append(f"{row.dataset:6s} {row.classification:7s} full {row.frame_ms:6.1f} ms, ceiling "
                     f"{row.ceiling_ms:6.1f} ms ({100 * row.ceiling_ms / row.frame_ms:3.0f}%) | " + " | ".join(cells))
    return "\n".join(lines)
