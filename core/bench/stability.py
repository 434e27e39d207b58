"""Section 3: stability where methods fail. Three sweeps on a smooth synthetic field (so every
error is the method's, not the data's): transfer-function sharpness (peak half-width),
extinction (opacity per unit) and step length (samples per pixel), over the ranges of the
run's level (config.py), each method's error against the float64 reference, and where each one
breaks down (its error first exceeds the target)."""

from __future__ import annotations

from dataclasses import dataclass

from ..camera import default_camera
from ..sampling import TARGET_RMSE
from . import failures
from .config import PAPER_SAMPLES
from .context import BenchContext
from .metrics import rmse
from .modes import EXACT_TEXT, exact_settings
from .quantized import Table8Raycaster
from .references import RefJob
from .results import FailsAt, HoldsRange, MethodInfo, Skipped, Stability, Sweep
from .scenes import PEAK_ALPHA, STEP_WIDTH, blobs, extinction_tf, width_tf

SAMPLES = PAPER_SAMPLES  # the width sweep's samples per pixel
# The extinction sweep takes steps of about one voxel: the no-attenuation assumption of
# preint-approx is about what happens inside one segment, so segments must span some change
EXTINCTION_SAMPLES = 64
# Table sizes per sweep: the sharpness sweep uses 1024 entries (1024^2 pre-integration) so that
# sampling, not the table, is what fails first; its 256-entry variants show the table's limit.
SWEEP_TABLE = {"width": 1024, "extinction": 256, "steps": 256}


@dataclass(frozen=True)
class Method:
    label: str
    classification: str
    opacity: str = "exp"
    table_size: int | None = None  # None: the sweep's (SWEEP_TABLE)
    table8: bool = False
    sweeps: tuple[str, ...] = ("width", "extinction", "steps")
    note: str = ""

    def settings(self, samples: int, sweep: str):
        size = self.table_size or SWEEP_TABLE[sweep]
        return exact_settings(self.classification, self.opacity, samples, table_size=size)


METHODS = (
    Method("post", "post"),
    Method("preint", "preint"),
    Method("preint-approx", "preint-approx"),
    Method("post+taylor", "post", "taylor"),
    Method("preint+taylor", "preint", "taylor", sweeps=("extinction", "steps")),
    Method("preint 8-bit table", "preint", table8=True, sweeps=("extinction", "steps"),
           note="RGBA8 pre-integration table"),
    Method("post, 256 table", "post", table_size=256, sweeps=("width",), note="256-entry TF table"),
    Method("preint, 256\u00b2 table", "preint", table_size=256, sweeps=("width",),
           note="256 x 256 pre-integration table"),
)


def run(ctx: BenchContext) -> Stability:
    cfg = ctx.config
    volume = blobs()
    camera = default_camera(volume.extent)
    size = cfg.stability_size
    sweeps = {
        "width": [(w, width_tf(w), SAMPLES) for w in cfg.widths],
        "extinction": [(a, extinction_tf(a), EXTINCTION_SAMPLES) for a in cfg.extinctions],
        "steps": [(s, width_tf(STEP_WIDTH), s) for s in cfg.step_samples],
    }
    jobs = {name: [RefJob(volume, tf, camera, size) for _, tf, _ in points] for name, points in sweeps.items()}
    # the catalogue's scenes are the sweeps' failures, made small
    failure_jobs = {c.key: RefJob(failures.volume(), c.tf(), failures.camera(), failures.SIZE,
                                  failures.REFERENCE_TOLERANCE) for c in failures.CASES} \
        if cfg.failure_catalogue else {}
    ctx.refs.prefetch([j for js in jobs.values() for j in js] + list(failure_jobs.values()))
    table8 = Table8Raycaster(ctx.raycaster.ctx)
    try:
        total = sum(len(p) * sum(name in m.sweeps for m in METHODS) for name, p in sweeps.items())
        with ctx.progress(total, "stability") as bar:
            measured = {name: _sweep(ctx, table8, volume, camera, size, name, points, jobs[name], bar)
                        for name, points in sweeps.items()}
        if cfg.failure_catalogue:
            catalogue = failures.evaluate_catalogue(ctx.raycaster, table8,
                                                    {k: ctx.refs.get(j) for k, j in failure_jobs.items()})
        else:  # tests/test_bench_regressions.py measures it instead
            catalogue = Skipped(reason=f"not evaluated in a {cfg.level} run")
    finally:
        table8.release()
    return Stability(volume=volume.name, size=list(size), samples=SAMPLES, extinction_samples=EXTINCTION_SAMPLES,
                     peak_alpha=PEAK_ALPHA, tables=SWEEP_TABLE, target_rmse=TARGET_RMSE, settings=EXACT_TEXT,
                     methods=[MethodInfo(label=m.label, note=m.note) for m in METHODS], sweeps=measured,
                     failures=catalogue)


def _sweep(ctx, table8, volume, camera, size, name, points, ref_jobs, bar) -> Sweep:
    curves = {}
    for method in METHODS:
        if name not in method.sweeps:
            continue
        rc = table8 if method.table8 else ctx.raycaster
        errors = []
        for (_, tf, samples), job in zip(points, ref_jobs, strict=True):
            image = rc.render(volume, tf, camera, size, method.settings(samples, name))
            errors.append(rmse(image, ctx.refs.get(job)))
            bar.update()
        curves[method.label] = errors
    params = [p for p, _, _ in points]
    return Sweep(param=params, rmse=curves,
                 breakdown={label: breakdown(name, params, errs) for label, errs in curves.items()})


def breakdown(sweep: str, params: list[float], errors: list[float],
              target: float = TARGET_RMSE) -> FailsAt | HoldsRange:
    """Where a method stops meeting the target. Width and extinction sweeps run from easy to
    hard: the first failing value. The step sweep fails at both ends: the range that holds."""
    ok = [e <= target for e in errors]
    if sweep == "steps":
        good = [p for p, k in zip(params, ok, strict=True) if k]
        return HoldsRange(holds_from=min(good) if good else None, holds_to=max(good) if good else None)
    order = sorted(range(len(params)), key=lambda i: -params[i] if sweep == "width" else params[i])
    for i in order:
        if not ok[i]:
            return FailsAt(fails_at=params[i])
    return FailsAt(fails_at=None)
