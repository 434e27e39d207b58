"""Section 10: where a frame's time goes: the loop whole and with one part stubbed out each,
beside the fetch-only ceiling (core/bench/breakdown.py)."""

from __future__ import annotations

from collections.abc import Mapping

from .. import breakdown, charts
from ..machine import caption
from ..page import not_measured, size_text, table
from ..results import Breakdown, Results, Section
from ..section import BenchSection


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(result, Breakdown) or not result.ok:
        return "\n".join(out + [not_measured(result, "The breakdown")])
    parts = ", ".join(f"{part} ({' + '.join(d.removeprefix('ABLATE_').lower() for d in defines)} replaced)"
                      for part, defines in breakdown.ABLATIONS.items())
    out.append(f"The ray caster's loop timed whole and in ablation builds of `addon/shaders/raycast.glsl` (`core/bench/shaders/march_hooks.glsl`) with one "
               f"part replaced by a trivial stand-in each: {parts}; interleaved round-robin beside the fetch-only "
               f"ceiling, at {size_text(result.size)}, {result.samples} samples, {result.settings}; median of "
               f"{result.repeats}. A part's cost is the full frame less the frame without it; parts overlap, the "
               "rest is under \"interaction\". \"skipping on\" is the frame with empty skipping on less the "
               "frame without (negative: time saved).\n")
    rows = []
    for r in result.rows:
        cells = [f"{ms:.1f} ({r.percent(ms):.0f}%)" for ms in
                 (*r.part_ms.values(), r.loop_ms, r.fixed_ms, r.interaction_ms)]
        rows.append([r.dataset, r.classification, charts.fmt_ms(r.frame_ms),
                     f"{charts.fmt_ms(r.ceiling_ms)} ({r.percent(r.ceiling_ms):.0f}%)"] + cells +
                    [f"{r.skipping_ms:+.1f}"])
    names = list(result.rows[0].part_ms) if result.rows else []
    out.append(table(["dataset", "classification", "frame, ms", "ceiling, ms (% of frame)"] +
                      [f"{n}, ms (%)" for n in names] + ["loop control, ms (%)", "fixed, ms (%)",
                                                          "interaction, ms (%)", "skipping on, ms"], rows))
    for key, why in result.skipped.items():
        out.append(f"_{key} skipped: {why}._\n")
    out.append(_forms_text(result))
    if result.fixed is not None:
        out.append(_fixed_text(result))
    out.append(caption(machine) + "\n")
    return "\n".join(out)


def _forms_text(result: Breakdown) -> str:
    """What makes a sample cheap, priced: the frame of each other form over the shipped one."""
    forms = breakdown.OTHER_FORMS
    described = "; ".join(f"{name}: {what}" for name, (_, what) in forms.items())
    out = [f"What makes a sample cheap, each priced by a build with another form of it, interleaved in the same "
           f"rounds as the table above (its frame / the shipped frame; above 1: the shipped form is cheaper): "
           f"{described}.\n"]
    rows = [[r.dataset, r.classification, charts.fmt_ms(r.frame_ms)] +
            [f"{charts.fmt_ms(r.other_form_ms[name])} ({r.other_form_ms[name] / r.frame_ms:.2f}x)"
             if name in r.other_form_ms else "n/a" for name in forms] for r in result.rows]
    out.append(table(["dataset", "classification", "shipped frame, ms"] + [f"{name}, ms (/ shipped)" for name in forms],
                     rows))
    return "\n".join(out)


def _fixed_text(result: Breakdown) -> str:
    """The fixed per-frame cost beside the marching cost, and what of ours is above the GL's own."""
    fixed = result.fixed
    above = fixed.ours_frame_ms - fixed.gl_clear_ms
    out = [f"Fixed per-frame cost on {fixed.dataset} at {size_text(result.size)}, interleaved round-robin, median "
           f"of {result.repeats}, every figure wall clock: the GL's own empty frame (clear + glFinish of the "
           f"same float target, then with its readback), our frame of {fixed.samples} samples along the "
           f"diagonal (the draw as `draw_request` reports it, the whole call with its uploads and state, then "
           f"with the readback) and VTK's frame of {fixed.samples} samples (`Render()` + "
           f"`WaitForCompletion()`, then with its RGBA float readback).\n"]
    vtk_cells = ([charts.fmt_ms(fixed.vtk_ms), charts.fmt_ms(fixed.vtk_read_ms)] if fixed.vtk_ms is not None
                 else [f"n/a ({fixed.vtk})", "n/a"])
    out.append(table(["GL clear + finish, ms", "+ readback, ms", f"ours, {fixed.samples} samples: draw, ms",
                      "whole call, ms", "+ readback, ms", f"VTK, {fixed.samples} samples, ms", "+ readback, ms"],
                     [[charts.fmt_ms(fixed.gl_clear_ms), charts.fmt_ms(fixed.gl_clear_read_ms),
                       charts.fmt_ms(fixed.ours_draw_ms), charts.fmt_ms(fixed.ours_frame_ms),
                       charts.fmt_ms(fixed.ours_frame_read_ms)] + vtk_cells]))
    marching = "; ".join(f"{r.classification}: frame {charts.fmt_ms(r.frame_ms)} ms, marching (less our "
                         f"{fixed.samples}-sample frame) {charts.fmt_ms(r.frame_ms - fixed.ours_frame_ms)} ms, the "
                         f"build without a march (\"fixed\" above) {charts.fmt_ms(r.fixed_ms)} ms"
                         for r in result.rows if r.dataset == fixed.dataset)
    forms = "".join(f"; {name} {charts.fmt_ms(ms)} ms ({ms / fixed.ours_draw_ms:.2f}x)"
                    for name, ms in fixed.ours_other_form_draw_ms.items())
    if forms:
        out.append(f"Our {fixed.samples}-sample draw in the other forms above: shipped "
                   f"{charts.fmt_ms(fixed.ours_draw_ms)} ms{forms}.\n")
    vtk_above = ("" if fixed.vtk_ms is None else
                 f"; VTK's {fixed.samples}-sample frame is {charts.fmt_ms(fixed.vtk_ms - fixed.gl_clear_ms)} ms above it")
    out.append(f"Of our {fixed.samples}-sample frame, {charts.fmt_ms(above)} ms is above the GL's empty frame "
               f"(the whole call less the draw, uploads and state: "
               f"{charts.fmt_ms(fixed.ours_frame_ms - fixed.ours_draw_ms)} ms){vtk_above}. Beside it on "
               f"{fixed.dataset} at {result.samples} samples: {marching}.\n")
    return "\n".join(out)


SECTION = BenchSection(
    name="breakdown", number=10, title="Where a frame's time goes",
    measure=lambda ctx, done: breakdown.run(ctx), text=_text,
)
