"""Section: adaptive steps (issue 13, item 4). Pre-integration's error against the converged
float64 reference and its frame time, with adaptive steps off and on, over the level's samples:
on scenes with a flat stretch of the TF (a uniform fog over the material, where bricks inside
it take long segments) and on dense Bucky with its sharp shell, where no brick is flat and the
setting must cost nothing. Off and on are timed interleaved; the segments classified (the
COUNT_WORK build) show the work removed."""

from __future__ import annotations

from ..transfer import ControlPoint, TransferFunction
from .context import BenchContext
from .datasets import Dataset
from .metrics import rmse
from .modes import EXACT_TEXT, exact_settings
from .references import RefJob
from .results import AdaptivePoint, AdaptiveScene, AdaptiveSteps, SkippedSection
from .timing import FrameJob, time_interleaved

# dataset -> which TF: "fog" (flat over the material) or "solid" (the timing sections' haze,
# sharp shell and opaque interior)
SCENES = (("engine", "fog"), ("daisy", "fog"), ("bucky", "solid"))
SEGMENTS = 2  # the COUNT_WORK channel of segments classified
# the fog: transparent below FOG_FROM (the scans' background), a ramp to FOG_ALPHA at FOG_FULL,
# then flat to s = 1
FOG_FROM, FOG_FULL, FOG_ALPHA = 0.10, 0.15, 0.05
FOG_COLOUR = (0.15, 0.35, 0.85)


def fog(name: str) -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, FOG_COLOUR, 0.0), ControlPoint(FOG_FROM, FOG_COLOUR, 0.0),
                             ControlPoint(FOG_FULL, FOG_COLOUR, FOG_ALPHA), ControlPoint(1.0, FOG_COLOUR, FOG_ALPHA)],
                            name=f"{name}:fog")


def _tf(ds: Dataset, kind: str) -> TransferFunction:
    return fog(ds.spec.key) if kind == "fog" else ds.tf_solid or ds.tf


def run(ctx: BenchContext) -> AdaptiveSteps | SkippedSection:
    cfg, rc = ctx.config, ctx.raycaster
    scenes = [(key, ds, _tf(ds, kind)) for key, kind in SCENES if (ds := ctx.dataset(key)) is not None]
    if not scenes:
        return SkippedSection(reason="none of the datasets could be loaded")
    ctx.refs.prefetch([RefJob(ds.volume, tf, ds.camera, cfg.accuracy_size) for _, ds, tf in scenes])
    result = AdaptiveSteps(size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size),
                           repeats=cfg.timing_repeats, settings=f"preint, {EXACT_TEXT}, empty skipping on", scenes=[],
                           skipped=[k for k, _ in SCENES if ctx.skip_reason(k)])
    frames = len(scenes) * len(cfg.samples) * 2 * (cfg.warmup + cfg.timing_repeats)
    with ctx.progress(frames, "adaptive steps") as bar:
        for key, ds, tf in scenes:
            reference = ctx.refs.get(RefJob(ds.volume, tf, ds.camera, cfg.accuracy_size))
            points = []
            for samples in cfg.samples:
                jobs = [FrameJob(on, ds.volume, tf, ds.camera, exact_settings("preint", "exp", samples, adaptive_steps=on))
                        for on in (False, True)]
                timings = time_interleaved(rc, cfg.timing_size, jobs, cfg.timing_repeats, cfg.warmup, bar.update)
                for job in jobs:
                    image = rc.render(ds.volume, tf, ds.camera, cfg.accuracy_size, job.settings)
                    work = rc.work_counts(ds.volume, tf, ds.camera, cfg.accuracy_size, job.settings)
                    points.append(AdaptivePoint(samples=samples, adaptive=job.key, rmse=rmse(image, reference),
                                                frame_ms=timings[job.key].median_ms,
                                                segments=float(work[..., SEGMENTS].sum())))
            result.scenes.append(AdaptiveScene(dataset=key, title=ds.spec.title, tf=tf.name, points=points))
    return result
