"""Section 13: adaptive pre-integration (addon/shaders/adaptive.glsl) against linear
pre-integration: error against the converged float64 reference and frame time over 64..512
samples, on Bucky with a sharp and a soft two-peak transfer function and on Daisy with its
haze and shell. All frames of a scene are timed interleaved in one run; the share of segments
split is counted (the COUNT_WORK build: a split segment takes SPLIT_ITERATIONS loop iterations more,
a fetch each);
at MODEL_SAMPLES the float64 model of each scheme (core.reference.render_segments) is measured
too, so that the model's error and the implementation's are told apart; and how well the
per-pixel error indicator (Raycaster.render_split_error) tracks the adaptive image's true error
(their correlation over the pixels)."""

from __future__ import annotations

import numpy as np

from ..gpu.tables import SPLIT_ITERATIONS
from ..reference import render_segments
from ..request import make_request
from ..transfer import ControlPoint, TransferFunction, peak
from .adaptive import Scene
from .context import BenchContext
from .instrumentation import FETCHES, SEGMENTS, work_counts
from .metrics import rmse
from .modes import EXACT_TEXT, exact_settings
from .references import RefJob
from .results import AdaptivePreint, SplitPoint, SplitScene
from .timing import FrameJob, time_interleaved

SAMPLES = (64, 128, 256, 512)
SMOKE_SAMPLES = (64, 128)
MODEL_SAMPLES = 128  # where the float64 models are measured too (the headline comparison)
# Bucky's two peaks (s, colour, alpha), each of half-width SHARP_WIDTH or SOFT_WIDTH
PEAKS = ((0.45, (0.3, 0.55, 1.0), 0.6), (0.70, (1.0, 0.7, 0.3), 0.85))
SHARP_WIDTH, SOFT_WIDTH = 0.03, 0.15


def two_peaks(width: float, name: str) -> TransferFunction:
    points = [ControlPoint(0.0, (0.0, 0.0, 0.0), 0.0)]
    for s, colour, alpha in PEAKS:
        points += peak(s, width, colour, alpha)
    return TransferFunction([*points, ControlPoint(1.0, (0.0, 0.0, 0.0), 0.0)], name=name)


def scenes(ctx: BenchContext) -> list[Scene]:
    out = []
    bucky = ctx.dataset("bucky")
    if bucky is not None:
        for width, kind in ((SHARP_WIDTH, "sharp"), (SOFT_WIDTH, "soft")):
            out.append(Scene("bucky", bucky.spec.title, bucky.volume, two_peaks(width, f"bucky:{kind} two peaks"),
                             bucky.camera))
    daisy = ctx.dataset("daisy")
    if daisy is not None:
        out.append(Scene("daisy", daisy.spec.title, daisy.volume, daisy.tf, daisy.camera))
    return out


def run(ctx: BenchContext) -> AdaptivePreint:
    cfg, rc = ctx.config, ctx.raycaster
    samples = SMOKE_SAMPLES if cfg.level == "smoke" else SAMPLES
    todo = scenes(ctx)
    ctx.refs.prefetch([RefJob(sc.volume, sc.tf, sc.camera, cfg.accuracy_size) for sc in todo])
    result = AdaptivePreint(size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size),
                            repeats=cfg.timing_repeats, settings=f"preint, {EXACT_TEXT}, unlit", scenes=[],
                            skipped=[k for k in ("bucky", "daisy") if ctx.skip_reason(k)])
    frames = len(todo) * len(samples) * 2 * (cfg.warmup + cfg.timing_repeats)
    with ctx.progress(frames, "adaptive pre-integration") as bar:
        for sc in todo:
            reference = ctx.refs.get(RefJob(sc.volume, sc.tf, sc.camera, cfg.accuracy_size))
            jobs = [FrameJob((n, on), sc.volume, sc.tf, sc.camera,
                             exact_settings("preint", "exp", n, adaptive_preint=on))
                    for n in samples for on in (False, True)]
            timings = time_interleaved(rc, cfg.timing_size, jobs, cfg.timing_repeats, cfg.warmup, bar.update)
            counts = {}
            points = []
            for job in jobs:
                n, on = job.key
                request = make_request(sc.volume, sc.tf, sc.camera, job.settings)
                image = rc.render_request(request, cfg.accuracy_size)
                correlation = None
                if on:
                    image, indicator = rc.render_split_error(request, cfg.accuracy_size)
                    error = np.abs(image - reference).max(axis=-1)
                    correlation = float(np.corrcoef(indicator.ravel(), error.ravel())[0, 1])
                counts[job.key] = work_counts(rc, request, cfg.accuracy_size).sum(axis=(0, 1))
                model = None
                if n == MODEL_SAMPLES:
                    model = rmse(render_segments(sc.volume, sc.tf, sc.camera, tuple(cfg.accuracy_size), n,
                                                 adaptive=on), reference)
                linear = counts[(n, False)]
                split = (float(counts[job.key][FETCHES] - linear[FETCHES]) / SPLIT_ITERATIONS
                         / max(float(linear[SEGMENTS]), 1.0))
                points.append(SplitPoint(samples=n, adaptive=on, rmse=rmse(image, reference), model_rmse=model,
                                         frame_ms=timings[job.key].median_ms, split_share=split,
                                         indicator_correlation=correlation))
            result.scenes.append(SplitScene(dataset=sc.key, title=sc.title, tf=sc.tf.name, points=points))
    return result
