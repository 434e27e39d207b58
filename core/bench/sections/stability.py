"""Section 3: where each method fails (TF sharpness, extinction and step sweeps), the failure
catalogue the regression tests pin, and which mode to use when (core/bench/stability.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts, stability, summary
from ..page import chart_link, figure, fraction, not_measured, size_text, table
from ..results import FailsAt, FailureCatalogue, HoldsRange, Results, Section, Stability
from ..scenes import STEP_WIDTH
from ..section import BenchSection


def _text(stab: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    out: list[str] = []
    if not isinstance(stab, Stability) or not stab.ok:
        return "\n".join(out + [not_measured(stab, "Stability")])
    sweeps = stab.sweeps
    widths = sweeps["width"].param if "width" in sweeps else []
    extinctions = sweeps["extinction"].param if "extinction" in sweeps else []
    out.append(f"Three sweeps on `{stab.volume}` (three smooth Gaussian blobs, no noise: every error "
               f"is the method's), {size_text(stab.size)}, {stab.settings}, against the float64 "
               f"reference. **TF sharpness**: one triangular peak at s = 0.5, half-width "
               f"{fraction(max(widths)) if widths else 'n/a'} down to "
               f"{fraction(min(widths)) if widths else 'n/a'}, opacity {stab.peak_alpha:g} per unit, "
               f"{stab.samples} samples, "
               f"{stab.tables['width']}-entry tables (so that sampling fails before the table; the "
               f"256-entry rows show the table's own limit). **Extinction**: a plateau whose colour "
               f"alternates red / blue every 0.05 in s (so attenuation inside a segment matters), opacity "
               f"per unit from {figure(min(extinctions)) if extinctions else 'n/a'} to "
               f"{figure(max(extinctions)) if extinctions else 'n/a'}, {stab.extinction_samples} samples (steps of about a "
               f"voxel). **Steps**: the {fraction(STEP_WIDTH)} peak from very few to very many samples. A method *breaks "
               f"down* where its RMSE first exceeds {stab.target_rmse:g} (X on the chart).\n")
    out.append(chart_link(charts_by_name, "stability", "stability sweeps"))
    rows = []
    for m in stab.methods:
        cells = [m.label + (f" ({m.note})" if m.note else "")]
        for name in ("width", "extinction"):
            b = sweeps[name].breakdown.get(m.label) if name in sweeps else None
            if not isinstance(b, FailsAt):
                cells.append("not swept")
            elif b.fails_at is None:
                cells.append("holds over the sweep")
            else:
                cells.append(fraction(b.fails_at) if name == "width" else figure(b.fails_at))
        b = sweeps["steps"].breakdown.get(m.label) if "steps" in sweeps else None
        cells.append("not swept" if not isinstance(b, HoldsRange) else "never" if b.holds_from is None
                     else f"{b.holds_from}..{b.holds_to}")
        rows.append(cells)
    out.append(table(["method", "breaks down at peak half-width", "breaks down at opacity per unit",
                       f"samples per pixel where RMSE <= {stab.target_rmse:g}"], rows))
    out.append("### Failure catalogue: each one is a regression test\n")
    failures = stab.failures
    if isinstance(failures, FailureCatalogue) and failures.ok:
        out.append("Each failure found above is pinned by a test in `tests/test_bench_regressions.py` that "
                   "asserts the bound below on a small scene (the same scene, measured here):\n")
        frows = [[f.title, f.regime, f.measured, f.bound, "yes" if f.holds else "**NO**", f"`{f.test}`"]
                 for f in failures.cases]
        out.append(table(["failure", "regime", "measured", "bound the test asserts", "holds", "test"], frows))
    else:
        out.append(not_measured(failures, "The failure catalogue"))
    out.append("### Which mode to use when\n")
    out.append("\n".join(f"- {line}" for line in summary.advice(stab)) + "\n")
    return "\n".join(out)


def _charts(stab: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(stab, Stability) and stab.ok):
        return {}
    return {"stability": charts.stability(stab, folder / "stability.png")}


SECTION = BenchSection(
    name="stability", number=3, title='Stability where methods fail',
    measure=lambda ctx, done: stability.run(ctx), text=_text, charts=_charts,
    chart_links={"stability": "stability sweeps"}, summary=summary.stability_rows,
)
