"""Section 2: accuracy against time. For each classification (and the Taylor opacity), error
against the converged float64 reference over 16..4096 samples per pixel, plotted against the
frame time of the same settings; the Pareto front; how many samples post-classification needs
to match pre-integration at 600; and (section 7) the fewest samples that reach the target
error, measured and as core.sampling estimates it."""

from __future__ import annotations

from ..sampling import TARGET_RMSE, estimate_samples
from .context import BenchContext
from .metrics import pareto_front, psnr, rmse, samples_to_reach
from .modes import exact_settings, label
from .references import RefJob
from .timing import FrameJob, time_interleaved

MATCH_SAMPLES = 600  # the paper's budget per pixel


def run(ctx: BenchContext) -> dict:
    cfg = ctx.config
    scenes = [(key, ds) for key in cfg.accuracy_scenes if (ds := ctx.dataset(key)) is not None]
    ctx.refs.prefetch([RefJob(ds.volume, ds.tf, ds.camera, cfg.accuracy_size) for _, ds in scenes])
    out = {"size": list(cfg.accuracy_size), "timing_size": list(cfg.timing_size), "target_rmse": TARGET_RMSE,
           "repeats": cfg.timing_repeats, "settings": "rays=1, jitter off, coherence off, no early termination",
           "scenes": [], "skipped_datasets": [k for k in cfg.accuracy_scenes if ctx.skip_reason(k)]}
    for key, ds in scenes:
        out["scenes"].append(_scene(ctx, key, ds))
    if not scenes:
        out["skipped"] = "none of the accuracy datasets could be loaded"
    return out


def _scene(ctx: BenchContext, key: str, ds) -> dict:
    cfg, rc = ctx.config, ctx.raycaster
    reference = ctx.refs.get(RefJob(ds.volume, ds.tf, ds.camera, cfg.accuracy_size))
    counts = {mode: list(cfg.samples) + (list(cfg.post_extra_samples) if mode == ("post", "exp") else [])
              for mode in cfg.accuracy_modes}
    every = sorted({s for c in counts.values() for s in c})
    frames = sum(len(c) for c in counts.values()) * (1 + cfg.warmup + cfg.timing_repeats)
    points: dict[tuple[str, str], list[dict]] = {mode: [] for mode in cfg.accuracy_modes}
    with ctx.progress(frames, f"accuracy {key}") as bar:
        for samples in every:
            modes = [m for m in cfg.accuracy_modes if samples in counts[m]]
            jobs = [FrameJob(m, ds.volume, ds.tf, ds.camera, exact_settings(*m, samples)) for m in modes]
            for job in jobs:
                image = rc.render(ds.volume, ds.tf, ds.camera, cfg.accuracy_size, job.settings)
                e = rmse(image, reference)
                points[job.key].append({"samples": samples, "rmse": e, "psnr": psnr(e)})
                bar.update()
            timings = time_interleaved(rc, cfg.timing_size, jobs, cfg.timing_repeats, cfg.warmup, bar.update)
            for m in modes:
                points[m][-1]["frame_ms"] = timings[m].median_ms
    curves = []
    for (classification, opacity), pts in points.items():
        mode_label = label(classification, opacity)
        settings = exact_settings(classification, opacity, 256)
        measured = samples_to_reach([p["samples"] for p in pts], [p["rmse"] for p in pts], TARGET_RMSE)
        curves.append({"label": mode_label, "classification": classification, "opacity": opacity,
                       "points": pts, "measured_min_samples": measured,
                       "estimated_samples": estimate_samples(ds.volume, ds.tf, settings, TARGET_RMSE)})
    # the Pareto front over every mode's points that share the swept range (post's extra
    # counts included: they are real configurations)
    flat = [(c["label"], p) for c in curves for p in c["points"]]
    front = pareto_front([(p["frame_ms"], p["rmse"]) for _, p in flat])
    by_label = {c["label"]: c for c in curves}
    match = _post_to_match(by_label)
    return {"dataset": key, "title": ds.spec.title, "tf": ds.tf.name, "source": ds.source,
            "curves": curves, "pareto": [{"label": flat[i][0], "samples": flat[i][1]["samples"]} for i in front],
            "post_to_match_preint600": match}


def _at(curve: dict, samples: int) -> float | None:
    for p in curve["points"]:
        if p["samples"] == samples:
            return p["rmse"]
    return None


def _post_to_match(by_label: dict) -> dict | None:
    if "post" not in by_label or "preint" not in by_label:
        return None
    target = _at(by_label["preint"], MATCH_SAMPLES)
    if target is None:
        return None
    post = by_label["post"]["points"]
    needed = samples_to_reach([p["samples"] for p in post], [p["rmse"] for p in post], target)
    return {"preint_samples": MATCH_SAMPLES, "preint_rmse": target, "post_samples": needed,
            "post_max_tried": max(p["samples"] for p in post),
            "factor": None if needed is None else needed / MATCH_SAMPLES}
