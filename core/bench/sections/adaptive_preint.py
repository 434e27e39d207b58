"""Section 13: adaptive against linear pre-integration: error against time, the share of
segments split and the float64 models (core/bench/adaptive_preint.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ...gpu.tables import SPLIT_ITERATIONS
from ...settings import SETTINGS
from .. import adaptive_preint, charts
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import AdaptivePreint, Results, Section, SplitPoint, SplitScene
from ..section import BenchSection


def linear_at_time(scene: SplitScene, frame_ms: float) -> float | None:
    """Linear preint's error at ``frame_ms``, log-log interpolated on its curve (None outside it)."""
    curve = sorted(scene.curve(False), key=lambda p: p.frame_ms)
    times = np.log([p.frame_ms for p in curve])
    if not curve or not times[0] <= np.log(frame_ms) <= times[-1]:
        return None
    return float(np.exp(np.interp(np.log(frame_ms), times, np.log([p.rmse for p in curve]))))


def _verdict(result: AdaptivePreint) -> str:
    """What the rows say: where adaptive beats linear at equal frame time, and its accuracy
    and time against linear at MODEL_SAMPLES."""
    beaten = total = 0
    for scene in result.scenes:
        for point in scene.curve(True):
            equal = linear_at_time(scene, point.frame_ms)
            if equal is not None:
                total += 1
                beaten += point.rmse < equal
    at = [(scene, linear, adaptive) for scene in result.scenes for linear, adaptive in scene.pairs()
          if linear.samples == adaptive_preint.MODEL_SAMPLES]
    ratios = "; ".join(f"{scene.tf}: {linear.rmse / adaptive.rmse:.2f}x as accurate in {adaptive.frame_ms / linear.frame_ms:.2f}x "
                       f"the time" for scene, linear, adaptive in at)
    why = "" if beaten == total else (
        f" (a split segment costs {SPLIT_ITERATIONS} more march iterations, which every lane of a SIMD group "
        f"waits for on a software renderer; `adaptive_preint` is "
        f"{'on' if SETTINGS['adaptive_preint'].default else 'off'} by default)")
    return (f"At {adaptive_preint.MODEL_SAMPLES} samples adaptive against linear: {ratios}. At equal frame time "
            f"(where the linear curve reaches) adaptive is the more accurate at {beaten} of {total} points{why}.\n")


def _model(point: SplitPoint) -> str:
    return "" if point.model_rmse is None else figure(point.model_rmse)


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    out: list[str] = []
    if not isinstance(result, AdaptivePreint) or not result.ok:
        return "\n".join(out + [not_measured(result, "The adaptive pre-integration section")])
    out.append(f"Pre-integration with `adaptive_preint` off (linear: s linear along each segment) and on "
               f"({result.settings}): a segment whose value range meets a sharp cell of the TF "
               f"(core.preintegration.sharp_cells) takes the value at its midpoint and is two half steps. "
               f"Error against the converged float64 reference at {size_text(result.size)}; frame time at "
               f"{size_text(result.timing_size)}, every frame of a scene interleaved in one run, median of "
               f"{result.repeats}; split: segments split / segments classified over the {size_text(result.size)} "
               f"image (the COUNT_WORK build: a split segment takes {SPLIT_ITERATIONS} loop iterations more, a "
               f"fetch each). Model: the float64 model of "
               f"each scheme (core.reference.render_segments) against the same reference, at "
               f"{adaptive_preint.MODEL_SAMPLES} samples. Linear at equal time: linear preint's error at the "
               f"adaptive frame's time (interpolated on its curve). Indicator: the correlation over the pixels "
               f"of the error indicator (`--error-out`: each split segment's |split - unsplit|, accumulated "
               f"along the ray) with the adaptive image's true error (largest channel of |image - reference|).\n")
    rows = []
    for scene in result.scenes:
        for linear, adaptive in scene.pairs():
            equal = linear_at_time(scene, adaptive.frame_ms)
            rows.append([scene.title, scene.tf, str(linear.samples), f"{figure(linear.rmse)} / {figure(adaptive.rmse)}",
                         f"{linear.rmse / adaptive.rmse:.2f}",
                         f"{charts.fmt_ms(linear.frame_ms)} / {charts.fmt_ms(adaptive.frame_ms)}",
                         f"{adaptive.frame_ms / linear.frame_ms:.2f}", "" if equal is None else figure(equal),
                         f"{adaptive.split_share:.1%}", f"{adaptive.indicator_correlation:.2f}",
                         f"{_model(linear)} / {_model(adaptive)}" if linear.model_rmse is not None else ""])
    out.append(_verdict(result))
    out.append(table(["dataset", "TF", "samples", "RMSE linear / adaptive", "linear / adaptive error",
                      "frame linear / adaptive, ms", "time adaptive / linear", "linear at equal time", "split", "indicator",
                      "model RMSE linear / adaptive"], rows))
    for key in result.skipped:
        out.append(f"_{key} skipped: it could not be loaded (see the notes)._\n")
    out.append(caption(results.machine) + "\n")
    out.append(chart_link(charts_by_name, "adaptive_preint", "error against time, linear and adaptive preint"))
    return "\n".join(out)


def _charts(result: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(result, AdaptivePreint) and result.ok and result.scenes):
        return {}
    return {"adaptive_preint": charts.adaptive_preint(result, folder / "adaptive_preint.png")}


SECTION = BenchSection(
    name="adaptive_preint", number=13, title="Adaptive pre-integration",
    measure=lambda ctx, done: adaptive_preint.run(ctx), text=_text, charts=_charts,
    chart_links={"adaptive_preint": "adaptive pre-integration"},
)
