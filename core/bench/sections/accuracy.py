"""Section 2: error against the converged float64 reference against frame time, per scene and
mode, and the samples post-classification needs to match pre-integration (core/bench/accuracy.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import accuracy, charts, summary
from ..config import PAPER_SAMPLES, REFERENCE_TOLERANCE
from ..machine import caption
from ..page import chart_link, figure, not_measured, samples_text, sci, size_text, table
from ..results import Accuracy, Results, Section
from ..section import BenchSection


def _text(acc: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(acc, Accuracy) or not acc.ok:
        return "\n".join(out + [not_measured(acc, "Accuracy")])
    fewest = min(p.samples for s in acc.scenes for c in s.curves for p in c.points)
    out.append(f"Error against the converged float64 reference (`core.reference`: midpoint steps with "
               f"exact attenuation, doubled until no pixel moves by {sci(REFERENCE_TOLERANCE)}) as RMSE and PSNR of "
               f"premultiplied RGBA at {size_text(acc.size)} (what the reference can afford), over "
               f"samples per pixel from {fewest} "
               f"upward, against the frame time of the same settings at {size_text(acc.timing_size)} (median of "
               f"{acc.repeats}). Settings: {acc.settings} (what the reference models). The thick grey "
               "line is the Pareto front: the settings no other beats in both time and error.\n")
    match_rows = []
    at = PAPER_SAMPLES
    for scene in acc.scenes:
        out.append(f"### {scene.title} ({scene.tf}; {scene.source})\n")
        out.append(chart_link(charts_by_name, f"accuracy_{scene.dataset}", f"accuracy against time, {scene.title}"))
        rows = []
        for c in scene.curves:
            p = c.at(at)
            rows.append([c.label, figure(p.rmse) if p else "n/a", figure(p.psnr) if p else "n/a",
                         charts.fmt_ms(p.frame_ms) if p else "n/a",
                         samples_text(c.measured_min_samples, max(q.samples for q in c.points)),
                         str(c.estimated_samples)])
        out.append(table(["mode", f"RMSE at {at}", f"PSNR at {at}, dB", f"frame ms at {at}",
                           f"fewest samples for RMSE {acc.target_rmse:g} (measured)",
                           "estimate (`--samples auto`)"], rows))
        m = scene.post_to_match_preint600
        if m:
            needed = samples_text(m.post_samples, m.post_max_tried)
            factor = f"{m.factor:.2f}x" if m.factor else f"more than {m.post_max_tried / m.preint_samples:.0f}x"
            out.append(f"Post-classification needs **{needed} samples per pixel ({factor})** to match "
                       f"pre-integration's RMSE {figure(m.preint_rmse)} at {m.preint_samples}.\n")
            match_rows.append([scene.title, figure(m.preint_rmse), needed, factor])
    if match_rows:
        out.append(f"**Samples to reach an error: post-classification against pre-integration at {at}**\n")
        out.append(table(["scene", f"preint RMSE at {at}", "post samples for the same RMSE", "factor"], match_rows))
    out.append(caption(machine) + "\n")
    return "\n".join(out)


def _charts(acc: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(acc, Accuracy) and acc.ok):
        return {}
    return {f"accuracy_{scene.dataset}": charts.accuracy_scene(scene, acc.target_rmse, acc.size, acc.timing_size,
                                                              folder / f"accuracy_{scene.dataset}.png")
            for scene in acc.scenes}


SECTION = BenchSection(
    name="accuracy", number=2, title='Accuracy against time',
    measure=lambda ctx, done: accuracy.run(ctx), text=_text, charts=_charts,
    summary=summary.accuracy_rows,
)
