"""Section 7: how close ``--samples auto`` lands to the measured fewest samples, on the accuracy
section's curves and on scenes its constants were not fitted to (core/bench/sampling_check.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ...sampling import FITTED_ON
from .. import charts, sampling_check
from ..config import ESTIMATE_CLOSE, ESTIMATE_ROUGH
from ..page import chart_link, not_measured, samples_text, table
from ..results import Results, Sampling, Section
from ..section import BenchSection


def _text(samp: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    out: list[str] = []
    if not isinstance(samp, Sampling) or not samp.ok:
        return "\n".join(out + [not_measured(samp, "The samples estimate")])
    checks = list(dict.fromkeys(p.dataset.split(" ")[0] for p in samp.points if not p.fitted_on))
    out.append(f"`core.sampling.estimate_samples(volume, tf, settings, target_rmse)` (used by "
               f"`python -m core render --samples auto`) predicts the fewest samples per pixel for RMSE "
               f"{samp.target_rmse:g} from the TF's sharpness and the data's resolution. Against the "
               f"measured minimum (log-log interpolation of each accuracy curve's crossing): "
               f"**{samp.within_1_5x} of {samp.count} within {ESTIMATE_CLOSE:g}x, {samp.within_2x} within "
               f"{ESTIMATE_ROUGH:g}x**. "
               f"Its constants were fitted to the accuracy sweeps of {', '.join(FITTED_ON)} (role "
               f"'fitted'); the other rows ({', '.join(checks) or 'none'}) are scenes it was not fitted "
               f"to (role 'check', hollow markers).\n")
    out.append(chart_link(charts_by_name, "sampling", "estimate against measurement"))
    rows = [[p.dataset, p.label, samples_text(p.measured), str(p.estimated), f"{p.ratio:.2f}",
             "fitted" if p.fitted_on else "check"] for p in samp.points]
    out.append(table(["scene", "mode", "measured", "estimated", "estimated / measured", "role"], rows))
    return "\n".join(out)


def _charts(samp: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(samp, Sampling) and samp.ok and samp.points):
        return {}
    return {"sampling": charts.sampling_estimate(samp.points, folder / "samples_auto.png")}


SECTION = BenchSection(
    name="sampling", number=7, title='No more samples than the scene needs: `--samples auto`',
    measure=lambda ctx, done: sampling_check.run(ctx, done.get("accuracy")), text=_text, charts=_charts,
    chart_links={"sampling": "--samples auto"},
)
