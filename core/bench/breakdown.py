"""Where the ray caster's time goes, per sample: the FTB loop timed whole and with one part at a
time replaced by a trivial stand-in (the ABLATE_* builds of core/bench/shaders/march_hooks.glsl), next to
the fetch-only ceiling program, interleaved round-robin. Every variant runs without early
termination, coherence or empty skipping, so all march the same segments; a part's cost is the
full frame's time less the time without it (parts overlap: the rest is in ``interaction_ms``)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from ..request import make_request
from ..settings import RenderSettings
from . import peer_vtk
from .ceiling import ceiling_frame
from .config import PAPER_SAMPLES, side_by_side_settings
from .context import BenchContext
from .instrumentation import instrumented, read_target
from .results import Breakdown, FixedCost, PartRow, SkippedSection
from .timing import time_rounds

DATASETS = ("bucky", "daisy")  # dense (and small) and mostly empty (and larger)
CLASSIFICATIONS = ("post", "preint")
SAMPLES = PAPER_SAMPLES  # one ray, the side-by-side's 600 samples along the diagonal
SETTINGS_TEXT = "1 ray, no jitter, FTB, no early termination, coherence or empty skipping"
# part -> the #defines that take it out; "fixed" is the frame without any march at all
ABLATIONS: dict[str, tuple[str, ...]] = {
    "fetch": ("ABLATE_FETCH",),
    "classification": ("ABLATE_CLASSIFICATION",),
    "compositing": ("ABLATE_COMPOSITING",),
    "loop": ("ABLATE_FETCH", "ABLATE_CLASSIFICATION", "ABLATE_COMPOSITING"),
    "fixed": ("ABLATE_MARCH",),
}
# what makes a sample cheap, priced: each a build of the ray caster (addon/shaders/raycast.glsl)
# with another form of one thing, against the shipped build; name -> (#defines, what it is)
OTHER_FORMS: dict[str, tuple[tuple[str, ...], str]] = {
    "divisions": (("PER_SAMPLE_DIVISIONS",), "texture and table coordinates divided per sample, brick faces "
                                             "per brick (shipped: reciprocals once a ray or fragment)"),
    "incremental positions": (("INCREMENTAL_POSITIONS",), "each sample's point one step vector past the last, "
                                                          "re-anchored every 8 steps (shipped: the ray's at its distance)"),
    "coherence bookkeeping": (("COHERENCE",), "ray 0's extent kept by every segment with coherence off "
                                              "(shipped: compiled in only with coherence and several rays)"),
    "skipping code": (("EMPTY_SKIPPING",), "empty skipping's set-up compiled in and switched off "
                                           "(shipped: compiled in only with empty skipping on)"),
    "all three": (("PER_SAMPLE_DIVISIONS", "COHERENCE", "EMPTY_SKIPPING"),
                  "the divisions, the bookkeeping and the skipping code back at once: the program before them"),
}


def breakdown_settings(classification: str, empty_skipping: bool = False) -> RenderSettings:
    return side_by_side_settings(classification, empty_skipping, termination=1.0)


def _median_times(rc, fbo, dataset, jobs: dict, repeats: int, warmup: int) -> dict[str, float]:
    """Median ms of each job, round-robin; a job is (settings, variant) or the ceiling."""
    times: dict[str, list[float]] = {key: [] for key in jobs}
    requests = {key: make_request(dataset.volume, dataset.tf_solid, dataset.camera, settings)
                for key, (settings, variant) in jobs.items() if variant is not None}
    for round_ in range(warmup + repeats):
        for key, (settings, variant) in jobs.items():
            if variant is None:
                ms = ceiling_frame(rc, fbo, dataset.volume, dataset.camera, settings)
            else:
                ms = rc.draw_request(fbo, requests[key], instrumentation=instrumented(*variant))
            if round_ >= warmup:
                times[key].append(ms)
    return {key: statistics.median(t) for key, t in times.items()}


def run(ctx: BenchContext) -> Breakdown | SkippedSection:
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
                    **{part: (settings, defines) for part, defines in ABLATIONS.items()},
                    **{form: (settings, defines) for form, (defines, _) in OTHER_FORMS.items()}}
            ms = _median_times(rc, fbo, dataset, jobs, cfg.timing_repeats, cfg.warmup)
            full = ms["full"]
            parts = {part: full - ms[part] for part in ("fetch", "classification", "compositing")}
            loop = ms["loop"] - ms["fixed"]
            rows.append(PartRow(dataset=key, classification=classification, frame_ms=full, ceiling_ms=ms["ceiling"],
                                skipping_ms=ms["skip"] - full, part_ms=parts, loop_ms=loop, fixed_ms=ms["fixed"],
                                interaction_ms=full - sum(parts.values()) - loop - ms["fixed"],
                                other_form_ms={form: ms[form] for form in OTHER_FORMS}))
    if not rows:
        return SkippedSection(reason="no dataset: " + "; ".join(f"{k}: {why}" for k, why in skipped.items()))
    return Breakdown(size=list(size), samples=SAMPLES, repeats=cfg.timing_repeats, settings=SETTINGS_TEXT, rows=rows,
                     skipped=skipped, fixed=fixed_cost(ctx, rows[0].dataset))


FIXED_SAMPLES = 2  # the fewest samples a frame takes: what is left is its fixed cost


def _wall_ms(draw: Callable[[], object], finish: Callable[[], object]) -> float:
    start = time.perf_counter()
    draw()
    finish()
    return (time.perf_counter() - start) * 1e3


def fixed_cost(ctx: BenchContext, key: str) -> FixedCost:
    """The fixed per-frame cost at the breakdown's size on ``key``: the GL's empty frame (clear,
    glFinish, readback), our frame of FIXED_SAMPLES along the diagonal (what draw_request reports
    and the wall clock around it, with and without readback) and VTK's frame of the same
    samples, interleaved round-robin."""
    cfg, rc = ctx.config, ctx.raycaster
    size = cfg.timing_size
    dataset = ctx.dataset(key)
    fbo = rc.target(size)
    settings = breakdown_settings("preint").replace(samples=FIXED_SAMPLES)
    request = make_request(dataset.volume, dataset.tf_solid, dataset.camera, settings)

    def clear() -> None:
        rc.make_current()
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0)

    def read() -> None:
        read_target(fbo)

    frames: dict[str, Callable[[], float]] = {
        "gl_clear_ms": lambda: _wall_ms(clear, rc.ctx.finish),
        "gl_clear_read_ms": lambda: _wall_ms(clear, read),
        "ours_draw_ms": lambda: rc.draw_request(fbo, request),
        "ours_frame_ms": lambda: _wall_ms(lambda: rc.draw_request(fbo, request), rc.ctx.finish),
        "ours_frame_read_ms": lambda: _wall_ms(lambda: rc.draw_request(fbo, request), read),
        **{form: _draw_form(rc, fbo, request, defines) for form, (defines, _) in OTHER_FORMS.items()},
    }
    why_no_vtk = peer_vtk.vtk_missing(ctx)
    with peer_vtk.VTKProcess() as vtk:
        if why_no_vtk is None:
            try:
                vtk.open("fixed", dataset.volume, dataset.tf_solid, dataset.camera, tuple(size),
                         dataset.volume.diagonal / FIXED_SAMPLES)
                frames["vtk_ms"] = lambda: vtk.frame("fixed")
                frames["vtk_read_ms"] = lambda: vtk.frame_read("fixed")
            except peer_vtk.VTKError as e:
                why_no_vtk = f"VTK could not render here: {e}"
        timings = time_rounds(frames, cfg.timing_repeats, cfg.warmup)
    medians = {name: timing.median_ms for name, timing in timings.items()}
    return FixedCost(dataset=key, samples=FIXED_SAMPLES, vtk=why_no_vtk,
                     ours_other_form_draw_ms={form: medians.pop(form) for form in OTHER_FORMS}, **medians)


def _draw_form(rc, fbo, request, defines: tuple[str, ...]) -> Callable[[], float]:
    return lambda: rc.draw_request(fbo, request, instrumentation=instrumented(*defines))


def format_rows(result: Breakdown) -> str:
    """A plain-text table: ms and % of the full frame per part."""
    lines = [f"{result.size[0]}x{result.size[1]}, {result.samples} samples, {result.settings}; median of {result.repeats}"]
    for row in result.rows:
        cells = [f"{name} {ms:6.1f} ms {row.percent(ms):4.0f}%" for name, ms in
                 (*row.part_ms.items(), ("loop", row.loop_ms), ("fixed", row.fixed_ms),
                  ("rest", row.interaction_ms), ("skipping on", row.skipping_ms))]
        lines.append(f"{row.dataset:6s} {row.classification:7s} full {row.frame_ms:6.1f} ms, ceiling "
                     f"{row.ceiling_ms:6.1f} ms ({100 * row.ceiling_ms / row.frame_ms:3.0f}%) | " + " | ".join(cells))
    return "\n".join(lines)
