"""Section 2: accuracy against time. For each classification (and the Taylor opacity), error
against the converged float64 reference over the level's samples per pixel, plotted against the
frame time of the same settings; the Pareto front; how many samples post-classification needs
to match pre-integration at the paper's 600; and (section 7) the fewest samples that reach the target
error, measured and as core.sampling estimates it."""

from __future__ import annotations

from ..sampling import TARGET_RMSE, estimate_samples
from .config import PAPER_SAMPLES
from .context import BenchContext
from .metrics import pareto_front, psnr, rmse, samples_to_reach
from .modes import EXACT_TEXT, exact_settings, label
from .references import RefJob
from .results import Accuracy, AccuracyPoint, AccuracyScene, Curve, ParetoPoint, PostMatch, Status
from .timing import FrameJob, time_interleaved


def run(ctx: BenchContext) -> Accuracy:
    cfg = ctx.config
    scenes = [(key, ds) for key in cfg.accuracy_scenes if (ds := ctx.dataset(key)) is not None]
    ctx.refs.prefetch([RefJob(ds.volume, ds.tf, ds.camera, cfg.accuracy_size) for _, ds in scenes])
    result = Accuracy(size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size), target_rmse=TARGET_RMSE,
                      repeats=cfg.timing_repeats, settings=EXACT_TEXT,
                      scenes=[_scene(ctx, key, ds) for key, ds in scenes],
                      skipped_datasets=[k for k in cfg.accuracy_scenes if ctx.skip_reason(k)])
    if not scenes:
        result.status, result.reason = Status.SKIPPED, "none of the accuracy datasets could be loaded"
    return result


def _scene(ctx: BenchContext, key: str, ds) -> AccuracyScene:
    cfg, rc = ctx.config, ctx.raycaster
    reference = ctx.refs.get(RefJob(ds.volume, ds.tf, ds.camera, cfg.accuracy_size))
    counts = {mode: list(cfg.samples) + (list(cfg.post_extra_samples) if mode == ("post", "exp") else [])
              for mode in cfg.accuracy_modes}
    every = sorted({s for c in counts.values() for s in c})
    frames = sum(len(c) for c in counts.values()) * (1 + cfg.warmup + cfg.timing_repeats)
    points: dict[tuple[str, str], list[AccuracyPoint]] = {mode: [] for mode in cfg.accuracy_modes}
    with ctx.progress(frames, f"accuracy {key}") as bar:
        for samples in every:
            modes = [m for m in cfg.accuracy_modes if samples in counts[m]]
            jobs = [FrameJob(m, ds.volume, ds.tf, ds.camera, exact_settings(*m, samples)) for m in modes]
            errors = {}
            for job in jobs:
                image = rc.render(ds.volume, ds.tf, ds.camera, cfg.accuracy_size, job.settings)
                errors[job.key] = rmse(image, reference)
                bar.update()
            timings = time_interleaved(rc, cfg.timing_size, jobs, cfg.timing_repeats, cfg.warmup, bar.update)
            for m in modes:
                points[m].append(AccuracyPoint(samples=samples, rmse=errors[m], psnr=psnr(errors[m]),
                                               frame_ms=timings[m].median_ms))
    curves = []
    for (classification, opacity), pts in points.items():
        settings = exact_settings(classification, opacity, 256)
        curves.append(Curve(label=label(classification, opacity), classification=classification, opacity=opacity,
                            points=pts,
                            measured_min_samples=samples_to_reach([p.samples for p in pts], [p.rmse for p in pts],
                                                                  TARGET_RMSE),
                            estimated_samples=estimate_samples(ds.volume, ds.tf, settings, TARGET_RMSE)))
    # the Pareto front over every mode's points that share the swept range (post's extra
    # counts included: they are real configurations)
    flat = [(c.label, p) for c in curves for p in c.points]
    front = pareto_front([(p.frame_ms, p.rmse) for _, p in flat])
    return AccuracyScene(dataset=key, title=ds.spec.title, tf=ds.tf.name, source=ds.source, curves=curves,
                         pareto=[ParetoPoint(label=flat[i][0], samples=flat[i][1].samples) for i in front],
                         post_to_match_preint600=_post_to_match({c.label: c for c in curves}))


def _post_to_match(by_label: dict[str, Curve]) -> PostMatch | None:
    if "post" not in by_label or "preint" not in by_label:
        return None
    preint = by_label["preint"].at(PAPER_SAMPLES)
    if preint is None:
        return None
    post = by_label["post"].points
    needed = samples_to_reach([p.samples for p in post], [p.rmse for p in post], preint.rmse)
    return PostMatch(preint_samples=PAPER_SAMPLES, preint_rmse=preint.rmse, post_samples=needed,
                     post_max_tried=max(p.samples for p in post),
                     factor=None if needed is None else needed / PAPER_SAMPLES)
