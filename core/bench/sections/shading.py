"""Section 9: the cost of lighting and tricubic reconstruction, and the shaded error against
the shaded reference (core/bench/shading.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts, shading
from ..machine import caption
from ..modes import EXACT_TEXT
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import Results, Section, ShadingSection
from ..section import BenchSection


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(result, ShadingSection) or not result.ok:
        return "\n".join(out + [not_measured(result, "The shading section")])
    labels = {label: f"{model}, {'trilinear' if filter == 'linear' else 'tricubic'}"
              for (model, filter), label in shading.COST_MODES.items()}
    out.append(f"_Lighting: per column, as its heading names it (shading model, filter); the accuracy curves "
               f"are lit with `{result.accuracy_model}`._\n")
    out.append(f"Frame time of each mode as a ratio to the unlit trilinear frame, all interleaved, at "
               f"{size_text(result.size)}: {result.settings}; median of {result.repeats}.\n")
    modes = list(result.costs[0].modes) if result.costs else []
    rows = [[r.title] + [f"{charts.fmt_ms(r.modes[m].frame_ms)} ({r.modes[m].ratio:.2f}x)" for m in modes]
            for r in result.costs]
    out.append(table(["dataset"] + [f"{labels.get(m, m)}, ms (ratio)" for m in modes], rows))
    out.append(caption(machine) + "\n")
    if result.accuracy:
        converged = "" if result.reference_converged else " **The shaded reference did not converge**; see the notes."
        out.append(f"Shaded ({result.accuracy_model}) error against the converged shaded float64 reference on "
                   f"{result.accuracy_dataset} at {size_text(result.accuracy_size)}, against frame time at "
                   f"{size_text(result.timing_size)} ({EXACT_TEXT}).{converged}\n")
        samples = [p.samples for p in next(iter(result.accuracy.values()))]
        out.append(table(["samples"] + [f"{c} RMSE / ms" for c in result.accuracy],
                          [[str(n)] + [f"{figure(points[i].rmse)} / {charts.fmt_ms(points[i].frame_ms)}"
                                       for points in result.accuracy.values()] for i, n in enumerate(samples)]))
        out.append(chart_link(charts_by_name, "shading", "shaded accuracy against time"))
    return "\n".join(out)


def _charts(result: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(result, ShadingSection) and result.ok and result.accuracy):
        return {}
    return {"shading": charts.shaded_accuracy(result, folder / "shaded_accuracy.png")}


SECTION = BenchSection(
    name="shading", number=9, title='The cost of lighting and tricubic reconstruction',
    measure=lambda ctx, done: shading.run(ctx), text=_text, charts=_charts,
    chart_links={"shading": "shaded accuracy"}, lit=False,
)
