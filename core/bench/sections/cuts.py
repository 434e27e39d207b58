"""Section 12: cuts: an exact tilted cut's error against samples, and what a crop costs
(core/bench/cuts.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts
from ..cuts import CLASSIFICATIONS, run
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import CutsSection, Results, Section
from ..section import BenchSection


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    if not isinstance(result, CutsSection) or not result.ok:
        return not_measured(result, "The cuts section")
    point, normal = result.plane[:3], result.plane[3:]
    plane = f"through ({', '.join(f'{v:g}' for v in point)}), normal ({', '.join(f'{v:g}' for v in normal)})"
    converged = "" if result.reference_converged else " **A reference did not converge**; see the notes."
    out = [f"A clip plane {plane} (box space) through {result.title} with a sharp TF ({result.tf}): error against "
           f"the converged float64 reference with the same cut (core.reference, cuts integrated exactly from the cut) "
           f"at {size_text(result.size)}, {result.settings}.{converged}\n"]
    samples = [p.samples for p in result.curve("post", False)]
    columns = [(c, cut) for c in CLASSIFICATIONS for cut in (False, True)]
    rows = []
    for i, n in enumerate(samples):
        rows.append([str(n)] + [figure(result.curve(c, cut)[i].rmse) for c, cut in columns]
                    + [f"{result.curve(c, True)[i].rmse / result.curve(c, False)[i].rmse:.2f}" for c in CLASSIFICATIONS])
    out.append(table(["samples"] + [f"{c} {'cut' if cut else 'uncut'}" for c, cut in columns]
                     + [f"{c} cut / uncut" for c in CLASSIFICATIONS], rows))
    out.append(chart_link(charts_by_name, "cuts", "error against samples, cut and uncut"))
    worst = {c: max(result.curve(c, True)[i].rmse / result.curve(c, False)[i].rmse for i in range(len(samples)))
             for c in CLASSIFICATIONS}
    out.append(f"\nThe cut is exact (each kept interval's first segment starts at the cut, partial, classified from "
               f"the value there): its error is at most {max(worst.values()):.2f}x the uncut error at the same "
               f"samples (post {worst['post']:.2f}x, preint {worst['preint']:.2f}x; the cut also removes material).")
    by_crop = {c.crop: c for c in result.crops}
    octant, whole = by_crop.get("octant"), by_crop.get("whole box")
    if octant is not None and whole is not None:
        out.append(f"An octant crop fetches {octant.fetch_ratio:.2f} of the uncropped frame's voxels (cut-away "
                   f"bricks are never marched) in {octant.ratio:.2f} of its time (a frame also costs per pixel, "
                   f"whatever it fetches); a crop of the whole box removes nothing and is dropped "
                   f"(`core.cuts.Cuts.within`: the uncropped frame's program, {whole.ratio:.2f}x: the timing's "
                   f"noise), while a crop just inside the box runs the cut variant, its per-ray intervals included.")
    out.append(f"\nCrops against the uncropped frame ({result.timing_settings}), timed interleaved at "
               f"{size_text(result.timing_size)}, median of {result.repeats}; fetches counted at "
               f"{size_text(result.size)} (the COUNT_WORK build).\n")
    out.append(table(["crop", "frame, ms", "time / uncropped", "fetches / uncropped"],
                     [[c.crop, charts.fmt_ms(c.frame_ms), f"{c.ratio:.2f}", f"{c.fetch_ratio:.2f}"]
                      for c in result.crops]))
    out.append(caption(results.machine) + "\n")
    return "\n".join(out)


def _charts(result: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(result, CutsSection) and result.ok and result.points):
        return {}
    return {"cuts": charts.cut_accuracy(result, folder / "cuts.png")}


SECTION = BenchSection(
    name="cuts", number=12, title="Cutting: exact at the cut",
    measure=lambda ctx, done: run(ctx), text=_text,
    charts=_charts, chart_links={"cuts": "cuts"},
)
