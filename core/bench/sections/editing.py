"""Section 4: the cost of a transfer-function edit (table rebuilds) against a frame
(core/bench/editing.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts, editing, summary
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import Editing, Results, Section, editing_result
from ..section import BenchSection


def _text(edit: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(edit, Editing) or not edit.ok:
        return "\n".join(out + [not_measured(edit, "TF editing")])
    out.append(f"After an edit the full pre-integration table is rebuilt on the GPU (one pass of "
               f"`preintegrate.glsl`, GPU time) and preint-approx recomputes its two 1D integral functions "
               f"on the CPU and uploads them (wall time); one frame is {edit.frame_settings} on "
               f"{edit.title} at {size_text(edit.size)}. Median of {edit.repeats} edits.\n")
    rows = [[f"{r.table_size}\u00b2", charts.fmt_ms(r.table_ms), charts.fmt_ms(r.edit_wall_ms),
             charts.fmt_ms(r.frame_ms), figure(r.table_over_frame), charts.fmt_ms(r.approx_ms),
             figure(r.approx_over_frame)] for r in edit.rows]
    out.append(table(["table", "preint rebuild, ms (GPU)", "whole edit, ms (wall)", "frame, ms",
                       "rebuild / frame", "preint-approx rebuild, ms", "approx rebuild / frame"], rows))
    out.append(caption(machine) + "\n")
    out.append(chart_link(charts_by_name, "editing", "table rebuild relative to a frame"))
    return "\n".join(out)


def _charts(edit: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(edit, Editing) and edit.ok and edit.rows):
        return {}
    return {"editing": charts.editing(edit, folder / "tf_editing.png")}


SECTION = BenchSection(
    name="editing", number=4, title='Transfer-function editing',
    measure=lambda ctx, done: editing_result(editing.run(ctx)), text=_text, charts=_charts,
    chart_links={"editing": "TF editing"}, summary=summary.editing_rows,
)
