"""Section 8: the performance targets judged against VTK's GPU ray caster and the fetch-only
ceiling, side by side on the same rays (core/bench/peer_vtk.py, core/bench/targets.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts, peer_vtk
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import Results, Section, Versus
from ..section import BenchSection
from ..targets import evaluate, what_is_left


def _text(vs: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    targets = evaluate(vs, results.section("shading"))
    left = what_is_left(targets, vs, results.section("breakdown"))
    out: list[str] = []
    out.append("Each performance target against the measured ratio (the worst case over the scenes it covers), "
               "computed from this run's figures:\n")
    out.append(table(["target", "bound", "measured (worst case)", "where", "verdict"],
                      [[t.name, t.bound, t.measured_text(), t.where, f"**{t.verdict}**"] for t in targets]))
    if left:
        out.append("What is left, where a target is missed (from this run's side-by-side and breakdown):\n")
        out.append("\n".join(f"- {line}" for line in left) + "\n")
    if not isinstance(vs, Versus) or not vs.ok:
        return "\n".join(out + [caption(machine) + "\n", not_measured(vs, "The side-by-side")])
    vtk_note = f" VTK is absent from this run: {vs.vtk}." if vs.vtk else (
        " VTK is set up as in section 6 (same TF, sample distance, camera and box) and keeps its own early "
        "termination, which is not a setting of its mapper.")
    out.append(f"One interleaved run at {size_text(vs.size)}: {vs.settings}; VTK in its own process, its frames "
               f"round-robin with ours. \"every fetch\" is ours with early termination and skipping off, which "
               f"fetches exactly what the fetch-only ceiling program fetches, so ceiling / that frame is the "
               f"fraction of the ceiling's samples per second. Median of {vs.repeats} after warm-up.{vtk_note}\n")
    rows = []
    for r in vs.rows:
        if not r.ok:
            rows.append([r.dataset, f"skipped: {r.reason}"] + [""] * 8)
            continue
        rows.append([r.title, "on" if r.skipping else "off", charts.fmt_ms(r.vtk_ms) if r.vtk_ms else "n/a"] +
                    [charts.fmt_ms(r.frame_ms[c]) for c in r.frame_ms] +
                    [figure(r.over_vtk("preint")), figure(r.frame_ms["preint"] / r.frame_ms["post"]),
                     f"{r.fetches / 1e6:.2f} M", charts.fmt_ms(r.ceiling_ms)] +
                    [f"{r.of_ceiling(c):.0%}" for c in r.all_fetches_ms])
    modes = list(vs.measured[0].frame_ms) if vs.measured else []
    out.append(table(["dataset", "our skipping", "VTK, ms"] + [f"{c}, ms" for c in modes] +
                      ["preint / VTK", "preint / post", "fetches", "ceiling, ms"] +
                      [f"{c} of ceiling" for c in modes], rows))
    out.append(_counted_text(vs))
    out.append(caption(machine) + "\n")
    out.append(chart_link(charts_by_name, "versus", "frame times against VTK and the ceiling"))
    return "\n".join(out)


PER_SAMPLE_TARGET = 0.65  # our frame time per counted sample, at most this share of VTK's


def _counted_text(vs: Versus) -> str:
    """The samples each renderer took, counted, and the frame time per counted sample."""
    rows = [r for r in vs.measured if r.vtk_samples and r.samples]
    if not rows:
        return ("_Samples not counted: VTK is absent from this run._\n" if vs.vtk else
                "_Samples not counted in this run._\n")
    modes = list(rows[0].samples)
    out = [f"Samples counted over the frame at the same settings: VTK's by a fragment-shader replacement on its "
           f"ray caster (`//VTK::Base::Impl`, once per iteration of its ray loop, written out as the colour of a "
           f"counting render of its own, `core.bench.peer_vtk.count_shader`), ours by the COUNT_WORK build's "
           f"volume fetches. Per counted sample: (frame time / counted samples), ours over VTK's (target: at "
           f"most {PER_SAMPLE_TARGET}).\n"]
    body = []
    for r in rows:
        body.append([r.title, "on" if r.skipping else "off", f"{r.vtk_samples / 1e6:.2f} M"] +
                    [f"{r.samples[c] / 1e6:.2f} M" for c in modes] +
                    [f"{r.samples[c] / r.vtk_samples:.2f}" for c in modes] +
                    [f"**{r.per_counted_sample_over_vtk(c):.2f}**" for c in modes])
    out.append(table(["dataset", "our skipping", "VTK samples"] + [f"{c} samples" for c in modes] +
                     [f"{c} / VTK samples" for c in modes] + [f"{c} per counted sample / VTK's" for c in modes],
                     body))
    return "\n".join(out)


def _charts(vs: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(vs, Versus) and vs.ok and vs.measured):
        return {}
    return {"versus": charts.versus(vs, folder / "versus_vtk.png")}


SECTION = BenchSection(
    name="versus", number=8, title="VolRay against VTK's GPU ray caster and the fetch ceiling",
    measure=lambda ctx, done: peer_vtk.run_versus(ctx), text=_text, charts=_charts,
    chart_links={"versus": "against VTK and the ceiling"},
)
