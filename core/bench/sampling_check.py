"""Section 7: --samples auto against measurement. For every accuracy scene and mode, the
measured fewest samples per pixel that reach the target (from the accuracy sweep) beside
core.sampling.estimate_samples; and, as a check on data the constants were not fitted to, the
same on the stability volume across the TF-sharpness sweep."""

from __future__ import annotations

from ..camera import default_camera
from ..sampling import FITTED_ON, TARGET_RMSE, estimate_samples
from .config import ESTIMATE_CLOSE, ESTIMATE_ROUGH
from .context import BenchContext
from .metrics import rmse, samples_to_reach
from .modes import exact_settings, label
from .references import RefJob
from .results import Accuracy, EstimatePoint, Sampling, SkippedSection
from .scenes import blobs, width_tf

CHECK_MODES = (("post", "exp"), ("preint", "exp"))


def run(ctx: BenchContext, accuracy: Accuracy | SkippedSection | None) -> Sampling:
    """``accuracy``: the accuracy section's result, whose measured minima are checked too."""
    points = [EstimatePoint(dataset=scene.dataset, label=c.label, fitted_on=scene.dataset in FITTED_ON,
                            measured=c.measured_min_samples, estimated=c.estimated_samples)
              for scene in (accuracy.scenes if isinstance(accuracy, Accuracy) else [])
              for c in scene.curves if c.measured_min_samples]
    points += _out_of_sample(ctx)
    return Sampling(target_rmse=TARGET_RMSE, fitted_on=list(FITTED_ON), points=points,
                    within_1_5x=sum(1 for p in points if within(p, ESTIMATE_CLOSE)),
                    within_2x=sum(1 for p in points if within(p, ESTIMATE_ROUGH)), count=len(points))


def within(point: EstimatePoint, factor: float) -> bool:
    return 1 / factor <= point.ratio <= factor


def _out_of_sample(ctx: BenchContext) -> list[EstimatePoint]:
    cfg = ctx.config
    widths, samples = cfg.check_widths, cfg.check_samples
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
                    out.append(EstimatePoint(
                        dataset=f"blobs w=1/{round(1 / w)}", label=label(*mode), fitted_on=False,
                        measured=measured,
                        estimated=estimate_samples(volume, tf, exact_settings(*mode, 256), TARGET_RMSE)))
    return out
