"""Section: the cost of lighting and tricubic reconstruction. Frame time of Blinn-Phong, Gooch
and tricubic (unlit and lit) as ratios to the unshaded trilinear frame, all timed interleaved
in one run (as core/bench/timing.py does for the other sections), with the paper's settings;
and the error against the converged shaded float64 reference against frame time, for shaded
post-classification and pre-integration over the configuration's samples.

``run(ctx)`` returns a :class:`core.bench.results.ShadingSection`."""

from __future__ import annotations

import statistics
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..lighting import Shading
from ..reference import render_reference
from ..request import make_request
from .context import BenchContext
from .metrics import rmse
from .modes import exact_settings
from .results import ShadedPoint, ShadingCost, ShadingCostRow, ShadingSection, SkippedSection
from .table1 import paper_settings

# (shading model, filter) -> label; the first is the baseline every ratio divides by
COST_MODES = {("none", "linear"): "unshaded", ("phong", "linear"): "phong", ("gooch", "linear"): "gooch",
              ("none", "cubic"): "tricubic", ("phong", "cubic"): "phong+tricubic"}
ACCURACY_MODEL = "phong"
ACCURACY_CLASSIFICATIONS = ("post", "preint")


@dataclass(frozen=True)
class ShadedJob:
    """One configuration to time: the parts of its render request, with its shading and filter."""

    key: object
    volume: object
    tf: object
    camera: object
    settings: object
    shading: Shading | None
    filter: str = "linear"


def _shading(model: str) -> Shading | None:
    return None if model == "none" else Shading(model=model)


def time_shaded(rc, size: tuple[int, int], jobs: Sequence[ShadedJob], repeats: int, warmup: int = 1,
                tick: Callable[[], None] | None = None) -> dict[object, float]:
    """Median frame time in ms of each job: all warmed up, then timed round-robin."""
    fbo = rc.target(size)
    requests = [make_request(job.volume, job.tf, job.camera, job.settings, shading=job.shading, filter=job.filter)
                for job in jobs]
    times: dict[object, list[float]] = {job.key: [] for job in jobs}
    for round_ in range(warmup + repeats):
        for job, request in zip(jobs, requests, strict=True):
            ms = rc.draw_request(fbo, request)
            if round_ >= warmup:
                times[job.key].append(ms)
            if tick:
                tick()
    return {key: statistics.median(t) for key, t in times.items()}


def run(ctx: BenchContext) -> ShadingSection | SkippedSection:
    cfg, rc = ctx.config, ctx.raycaster
    settings = paper_settings("preint", "ftb", coherence=True)
    result = ShadingSection(size=list(cfg.table1_size), repeats=cfg.table1_repeats, costs=[],
                            settings="preint, ftb, 5 jittered rays x 120 samples, coherence, early termination",
                            accuracy_model=ACCURACY_MODEL)
    keys = [k for k in cfg.ceiling_datasets if ctx.dataset(k) is not None]
    per = len(COST_MODES) * (cfg.warmup + cfg.table1_repeats)
    with ctx.progress(len(keys) * per, "shading") as bar:
        for key in keys:
            ds = ctx.dataset(key)
            tf = ds.tf_solid or ds.tf
            jobs = [ShadedJob(label, ds.volume, tf, ds.camera, settings, _shading(model), filter)
                    for (model, filter), label in COST_MODES.items()]
            ms = time_shaded(rc, cfg.table1_size, jobs, cfg.table1_repeats, cfg.warmup, bar.update)
            base = ms[COST_MODES[("none", "linear")]]
            result.costs.append(ShadingCostRow(dataset=key, title=ds.spec.title, modes={
                k: ShadingCost(frame_ms=v, ratio=v / base) for k, v in ms.items()}))
    scene = next(((k, d) for k in cfg.accuracy_scenes if (d := ctx.dataset(k)) is not None), None)
    if scene is not None:
        key, ds = scene
        shading = Shading(model=ACCURACY_MODEL)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reference = render_reference(ds.volume, ds.tf, ds.camera, cfg.accuracy_size, shading=shading)
        if caught:
            result.reference_converged = False
            ctx.note(f"shading: the shaded reference of {key} did not converge ({caught[0].message})")
        result.accuracy_dataset, result.accuracy_size = key, list(cfg.accuracy_size)
        result.timing_size = list(cfg.timing_size)
        jobs = [ShadedJob((c, n), ds.volume, ds.tf, ds.camera, exact_settings(c, "exp", n), shading)
                for c in ACCURACY_CLASSIFICATIONS for n in cfg.samples]
        ms = time_shaded(rc, cfg.timing_size, jobs, cfg.timing_repeats, cfg.warmup)
        for job in jobs:
            image = rc.render(job.volume, job.tf, job.camera, cfg.accuracy_size, job.settings, shading=shading)
            c, n = job.key
            result.accuracy.setdefault(c, []).append(ShadedPoint(samples=n, rmse=rmse(image, reference),
                                                                 frame_ms=ms[job.key]))
    if not keys and scene is None:
        return SkippedSection(reason="none of the datasets could be loaded")
    return result
