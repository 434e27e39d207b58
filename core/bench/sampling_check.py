"""Section 7: --samples auto against measurement. For every accuracy scene and mode, the
measured fewest samples per pixel that reach the target (from the accuracy sweep) beside
core.sampling.estimate_samples; and, as a check on data the constants were not fitted to, the
same on the stability volume across the TF-sharpness sweep."""

from __future__ import annotations

from ..camera import default_camera
from ..sampling import FITTED_ON, TARGET_RMSE, estimate_samples
from .context import BenchContext
from .datasets import blobs
from .metrics import rmse, samples_to_reach
from .modes import exact_settings, label
from .references import RefJob
from .stability import width_tf

CHECK_WIDTHS = (1 / 8, 1 / 32, 1 / 128)  # out-of-sample scenes: the stability volume's peaks
CHECK_SAMPLES = (16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384)
CHECK_MODES = (("post", "exp"), ("preint", "exp"))


def run(ctx: BenchContext, results: dict) -> dict:
    points = []
    for scene in results.get("accuracy", {}).get("scenes", []):
        for c in scene["curves"]:
            if c["measured_min_samples"]:
                points.append({"dataset": scene["dataset"], "label": c["label"],
                               "fitted_on": scene["dataset"] in FITTED_ON,
                               "measured": c["measured_min_samples"], "estimated": c["estimated_samples"]})
    points += _out_of_sample(ctx)
    ratios = [p["estimated"] / p["measured"] for p in points]
    within = sum(1 for r in ratios if 1 / 1.5 <= r <= 1.5)
    within2 = sum(1 for r in ratios if 1 / 2 <= r <= 2)
    return {"target_rmse": TARGET_RMSE, "fitted_on": list(FITTED_ON), "points": points, "within_1_5x": within, "within_2x": within2,
            "count": len(points)}


def fitted(point: dict) -> bool:
    """Whether core.sampling's constants were fitted to this point's scene."""
    return point["dataset"] in FITTED_ON


def _out_of_sample(ctx: BenchContext) -> list[dict]:
    cfg = ctx.config
    if cfg.level == "smoke":
        widths, samples = CHECK_WIDTHS[1:2], (64, 1024, 16384)
    elif cfg.level == "quick":
        widths, samples = CHECK_WIDTHS[:2], CHECK_SAMPLES[::2]
    else:
        widths, samples = CHECK_WIDTHS, CHECK_SAMPLES
    volume = blobs()
    camera = default_camera(volume.extent)
    size = cfg.stability_size
    tfs = [width_tf(w) for w in widths]
    ctx.refs.prefetch([RefJob(volume, tf, camera, size) for tf in tfs])
    out = []
    with ctx.progress(len(tfs) * len(CHECK_MODES) * len(samples), "samples auto") as bar:
        for w, tf in zip(widths, tfs, strict=True):
            reference = ctx.refs.get(RefJob(volume, tf, camera, size))
            for mode in CHECK_MODES:
                errors = []
                for s in samples:
                    image = ctx.raycaster.render(volume, tf, camera, size, exact_settings(*mode, s))
                    errors.append(rmse(image, reference))
                    bar.update()
                measured = samples_to_reach(samples, errors, TARGET_RMSE)
                # within target already at the fewest samples tried: only an upper bound, left out
                if measured and measured > min(samples):
                    out.append({"dataset": f"blobs w=1/{round(1 / w)}", "label": label(*mode), "fitted_on": False,
                                "measured": measured,
                                "estimated": estimate_samples(volume, tf, exact_settings(*mode, 256), TARGET_RMSE)})
    return out
