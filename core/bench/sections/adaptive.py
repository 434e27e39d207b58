"""Section 11: adaptive steps on and off: error against time and the segments classified
(core/bench/adaptive.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import adaptive, charts
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import AdaptiveSteps, Results, Section
from ..section import BenchSection


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(result, AdaptiveSteps) or not result.ok:
        return "\n".join(out + [not_measured(result, "The adaptive-steps section")])
    out.append(f"Pre-integration with `adaptive_steps` off and on ({result.settings}): bricks whose values meet "
               f"only a flat stretch of the TF take segments of several steps (core/occupancy.py). Error against "
               f"the converged float64 reference at {size_text(result.size)}, frame time at {size_text(result.timing_size)}, "
               f"off and on interleaved, median of {result.repeats}; segments: classified over the "
               f"{size_text(result.size)} image (the COUNT_WORK build).\n")
    rows = []
    for scene in result.scenes:
        for off, on in scene.pairs():
            rows.append([scene.title, scene.tf, str(off.samples), f"{figure(off.rmse)} / {figure(on.rmse)}",
                         f"{charts.fmt_ms(off.frame_ms)} / {charts.fmt_ms(on.frame_ms)}",
                         f"{on.frame_ms / off.frame_ms:.2f}", f"{on.segments / off.segments:.2f}"])
    out.append(table(["dataset", "TF", "samples", "RMSE off / on", "frame off / on, ms", "time on / off",
                       "segments on / off"], rows))
    for key in result.skipped:
        out.append(f"_{key} skipped: it could not be loaded (see the notes)._\n")
    out.append(caption(machine) + "\n")
    out.append(chart_link(charts_by_name, "adaptive", "error against time with and without adaptive steps"))
    return "\n".join(out)


def _charts(result: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(result, AdaptiveSteps) and result.ok and result.scenes):
        return {}
    return {"adaptive": charts.adaptive_steps(result, folder / "adaptive_steps.png")}


SECTION = BenchSection(
    name="adaptive", number=11, title='Adaptive steps',
    measure=lambda ctx, done: adaptive.run(ctx), text=_text, charts=_charts,
    chart_links={"adaptive": "adaptive steps"},
)
