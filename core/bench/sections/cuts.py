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
