"""The failure catalogue: each way a method breaks down that the stability sweeps found, as a
small scene and a documented error bound. tests/test_bench_regressions.py asserts every bound;
the bench measures the same scenes and prints measured value beside bound in BENCHMARKS.md.

Scenes are deliberately small (a 48^3 field, 24 x 24 pixels) so that the tests stay fast;
the effects they pin are the sweeps' (section 3), not artefacts of the size.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..camera import default_camera
from ..reference import render_reference
from ..settings import RenderSettings
from ..transfer import TransferFunction
from ..volume import Volume
from .config import REFERENCE_MAX_STEPS
from .metrics import rmse
from .modes import exact_settings
from .results import FailureCase, FailureCatalogue
from .scenes import blobs, extinction_tf, width_tf

SIZE = (24, 24)
DIMS = (48, 48, 48)
# The effects pinned here are ~1e-2; a reference converged to 1e-3 (not the sweeps' 2e-4) is
# plenty and several times cheaper on thin peaks.
REFERENCE_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Run:
    """One render of a case: settings, and whether the pre-integration table is 8-bit."""

    classification: str
    samples: int
    opacity: str = "exp"
    table_size: int = 256
    table8: bool = False

    def settings(self) -> RenderSettings:
        return exact_settings(self.classification, self.opacity, self.samples, table_size=self.table_size)


@dataclass(frozen=True)
class Case:
    key: str
    title: str
    regime: str
    test: str
    tf: Callable[[], TransferFunction]
    runs: dict[str, Run]
    # bounds: (metric, ">" or "<", value); a metric is a run's RMSE against the reference, or
    # "a-b" for the RMSE between runs a and b, or "a/b" for the ratio of two runs' RMSE
    bounds: tuple[tuple[str, str, float], ...]


CASES: tuple[Case, ...] = (
    Case("post-slab", "slab artefacts of post-classification",
         "sharp TF (peak half-width 1/128), 300 samples, 512-entry tables", "test_post_slab_artefacts",
         lambda: width_tf(1 / 128), {"post": Run("post", 300, table_size=512),
                                     "preint": Run("preint", 300, table_size=512)},
         (("post", ">", 0.008), ("preint", "<", 0.004), ("post/preint", ">", 4.0))),
    Case("table-limit", "TF table resolution limit",
         "peak half-width 1/512 (narrower than a 256-entry table's spacing)", "test_table_resolution_limit",
         lambda: width_tf(1 / 512), {"preint 256": Run("preint", 600, table_size=256),
                                      "preint 1024": Run("preint", 600, table_size=1024)},
         (("preint 256", ">", 0.015), ("preint 1024", "<", 0.006))),
    Case("approx-extinction", "no-attenuation assumption of preint-approx",
         "opacity 0.999 per unit, steps of ~1 voxel, colour varying inside a segment",
         "test_preint_approx_high_extinction",
         lambda: extinction_tf(0.999), {"preint": Run("preint", 96), "preint-approx": Run("preint-approx", 96)},
         (("preint-approx-preint", ">", 0.005), ("preint", "<", 0.003))),
    Case("table8-low-extinction", "8-bit pre-integration table, faint TF",
         "opacity 0.01 per unit: per-step opacities below 1/255", "test_table8_low_extinction",
         lambda: extinction_tf(0.01), {"8-bit": Run("preint", 600, table8=True), "float": Run("preint", 600)},
         (("8-bit", ">", 0.02), ("8-bit/float", ">", 100.0))),
    Case("table8-small-steps", "8-bit pre-integration table, very small steps",
         "16384 samples per pixel, peak half-width 1/32", "test_table8_small_steps",
         lambda: width_tf(1 / 32), {"8-bit": Run("preint", 16384, table8=True), "float": Run("preint", 16384)},
         (("8-bit", ">", 0.008), ("float", "<", 0.002))),
    Case("taylor-large-steps", "Taylor opacity at large steps",
         "64 samples per pixel on an opaque shell (tau d ~ 1)", "test_taylor_large_steps",
         lambda: width_tf(1 / 32), {"preint+taylor": Run("preint", 64, opacity="taylor"),
                                    "preint": Run("preint", 64)},
         (("preint+taylor", ">", 0.009), ("preint", "<", 0.002))),
    Case("few-samples", "very large steps: the linear-segment assumption",
         "8 samples per pixel: segments of ~14 voxels", "test_very_large_steps",
         lambda: width_tf(1 / 32), {"post": Run("post", 8), "preint": Run("preint", 8)},
         (("post", ">", 0.07), ("preint", ">", 0.009), ("post/preint", ">", 3.0))),
)
BY_KEY = {c.key: c for c in CASES}


@lru_cache(maxsize=1)
def volume() -> Volume:
    return blobs(DIMS)


def camera():
    return default_camera(volume().extent)


_references: dict[tuple, np.ndarray] = {}  # by TF key


def reference(case: Case) -> np.ndarray:
    """The case's float64 reference, cached per process."""
    tf = case.tf()
    key = tf.key
    if key not in _references:
        _references[key] = render_reference(volume(), tf, camera(), SIZE, tolerance=REFERENCE_TOLERANCE,
                                            max_steps=REFERENCE_MAX_STEPS)
    return _references[key]


def measure(case: Case, raycaster, table8_raycaster=None, ref: np.ndarray | None = None) -> dict[str, float]:
    """Every run's RMSE against the reference, and the metrics the bounds name."""
    ref = reference(case) if ref is None else ref
    tf, vol, cam = case.tf(), volume(), camera()
    images, errors = {}, {}
    for name, run in case.runs.items():
        rc = table8_raycaster if run.table8 else raycaster
        if rc is None:
            raise ValueError(f"case {case.key} needs an 8-bit-table ray caster")
        images[name] = rc.render(vol, tf, cam, SIZE, run.settings())
        errors[name] = rmse(images[name], ref)
    out = dict(errors)
    for metric, _, _ in case.bounds:
        if metric in out:
            continue
        if "/" in metric:
            a, b = metric.split("/")
            out[metric] = errors[a] / max(errors[b], 1e-12)
        else:
            a, b = _split_difference(metric, images)
            out[metric] = rmse(images[a], images[b])
    return out


def _split_difference(metric: str, images: dict) -> tuple[str, str]:
    for name in images:
        if metric.startswith(name + "-") and metric[len(name) + 1:] in images:
            return name, metric[len(name) + 1:]
    raise KeyError(f"metric {metric!r} names no two runs")


def holds(case: Case, values: dict[str, float]) -> bool:
    return all((values[m] > v) if op == ">" else (values[m] < v) for m, op, v in case.bounds)


def describe_bounds(case: Case) -> str:
    return "; ".join(f"{metric_name(case, m)} {op} {v:g}" for m, op, v in case.bounds)


def metric_name(case: Case, metric: str) -> str:
    """'RMSE(post)', 'RMSE(post) / RMSE(preint)' or 'RMSE(preint-approx vs preint)'."""
    if metric in case.runs:
        return f"RMSE({metric})"
    if "/" in metric:
        a, b = metric.split("/")
        return f"RMSE({a}) / RMSE({b})"
    a, b = _split_difference(metric, case.runs)
    return f"RMSE({a} vs {b})"


def evaluate_catalogue(raycaster, table8_raycaster, references: dict[str, np.ndarray] | None = None,
                       tick: Callable[[], None] | None = None) -> FailureCatalogue:
    """Measures every case (for the report): values, bounds and whether each holds."""
    cases = []
    for case in CASES:
        ref = references.get(case.key) if references else None
        values = measure(case, raycaster, table8_raycaster, ref)
        cases.append(FailureCase(
            key=case.key, title=case.title, regime=case.regime, test=case.test, values=values,
            bounds=[list(b) for b in case.bounds], bound=describe_bounds(case), holds=holds(case, values),
            measured="; ".join(f"{metric_name(case, m)} = {values[m]:.3g}" for m, _, _ in case.bounds)))
        if tick:
            tick()
    return FailureCatalogue(size=list(SIZE), volume=volume().name, cases=cases)
