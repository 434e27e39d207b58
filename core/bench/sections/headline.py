"""Section 17: the headline, error against frame time for VTK and our post, preint and adaptive
preint, and each mode's time at VTK's quality (core/bench/headline.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts, headline
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import Headline, Results, Section
from ..section import BenchSection


def time_text(scene, renderer: str) -> str:
    """A mode's frame time at VTK's quality, ms and as a ratio to VTK's frame."""
    ms = scene.time_at_vtk_quality.get(renderer)
    if ms is None:
        return "not reached"
    bound = "<= " if scene.reached_at_first.get(renderer) else ""
    return f"{bound}{charts.fmt_ms(ms)} ({bound}{ms / scene.vtk_quality_ms:.2f}x)"


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    if not isinstance(result, Headline) or not result.ok:
        return not_measured(result, "The headline")
    out = [f"Error against frame time on the scenes of section 13: VTK's GPU ray caster (set up as in section 6) "
           f"and ours at {result.settings}; error (premultiplied RGB, VTK's 8-bit readback included) against the "
           f"converged float64 reference at {size_text(result.size)}, frame time at {size_text(result.timing_size)}; "
           f"every frame of every scene timed in one interleaved round-robin run, median of {result.repeats}. "
           f"Time at VTK's quality: the frame time at which a mode's curve reaches VTK's error at "
           f"{result.vtk_samples} samples (log-log interpolation between the points either side; \"<=\": already "
           f"there at its fewest samples), as a ratio to VTK's {result.vtk_samples}-sample frame.\n"]
    if result.vtk:
        out.append(f"_VTK is absent from this run: {result.vtk}._\n")
    rows = []
    for scene in result.scenes:
        if scene.vtk_quality is None:
            continue
        rows.append([scene.title, scene.tf, figure(scene.vtk_quality), charts.fmt_ms(scene.vtk_quality_ms)] +
                    [time_text(scene, renderer) for renderer in headline.OURS])
    if rows:
        out.append(table(["dataset", "TF", f"VTK's error at {result.vtk_samples}",
                          f"VTK's frame at {result.vtk_samples}, ms"] +
                         [f"{renderer} at VTK's error, ms (/ VTK)" for renderer in headline.OURS], rows))
    points = []
    for scene in result.scenes:
        for renderer in ("VTK", *headline.OURS):
            points += [[scene.tf, renderer, str(p.samples), figure(p.rmse), charts.fmt_ms(p.frame_ms)]
                       for p in scene.curve(renderer)]
    out.append(table(["TF", "renderer", "samples", "RMSE RGB", "frame, ms"], points))
    out.append(caption(machine) + "\n")
    out.append(chart_link(charts_by_name, "headline", "error against frame time, VTK and ours"))
    return "\n".join(out)


def _charts(result: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(result, Headline) and result.ok and result.scenes):
        return {}
    return {"headline": charts.headline(result, folder / "headline.png")}


SECTION = BenchSection(
    name="headline", number=17, title="The headline: error against frame time, VTK and VolRay",
    measure=lambda ctx, done: headline.run(ctx), text=_text, charts=_charts,
    chart_links={"headline": "error against frame time, VTK and ours"},
)
