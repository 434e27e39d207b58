"""Section 5: samples per second against a fetch-only program on the same rays
(core/bench/ceiling.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import ceiling, charts
from ..machine import caption
from ..page import chart_link, not_measured, size_text, table
from ..results import Ceiling, Results, Section, ceiling_result
from ..section import BenchSection


def _text(ceil: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(ceil, Ceiling) or not ceil.ok:
        return "\n".join(out + [not_measured(ceil, "The ceiling")])
    out.append(f"The ceiling program `core/bench/shaders/ceiling.glsl` casts the ray caster's rays with the same segment boundaries "
               f"and only fetches the 3D texture; its fetch count is read back from its output. Both it "
               f"and the renderer run {ceil.settings} at {size_text(ceil.size)}, so they fetch exactly "
               f"the same samples. Median of {ceil.repeats}.\n")
    rows = []
    for r in ceil.rows:
        if not r.ok:
            rows.append([r.dataset, f"skipped: {r.reason}", "", "", "", ""])
            continue
        rows.append([r.title, f"{r.fetches / 1e6:.1f} M", f"{r.ceiling_samples_per_s / 1e6:.0f}"] +
                    [f"{m.samples_per_s / 1e6:.0f} ({m.fraction:.0%})" for m in r.modes.values()])
    modes = list(ceil.measured[0].modes) if ceil.measured else []
    out.append(table(["dataset", "fetches per frame", "fetch-only, Msamples/s"] +
                      [f"{m}, Msamples/s (of ceiling)" for m in modes], rows))
    out.append(caption(machine) + "\n")
    out.append(chart_link(charts_by_name, "ceiling", "samples per second against the fetch-only ceiling"))
    return "\n".join(out)


def _charts(ceil: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(ceil, Ceiling) and ceil.ok and ceil.measured):
        return {}
    return {"ceiling": charts.ceiling(ceil, folder / "ceiling.png")}


SECTION = BenchSection(
    name="ceiling", number=5, title='The ceiling',
    measure=lambda ctx, done: ceiling_result(ceiling.run(ctx)), text=_text, charts=_charts,
    chart_links={"ceiling": "ceiling"},
)
