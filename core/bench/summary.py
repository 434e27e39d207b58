"""'Which mode wins on what': each row's winner and evidence computed from the measured
figures of one run (the criteria are fixed; the winners are not). One function per section
that adds rows (its BenchSection's ``summary``), and the stability section's advice."""

from __future__ import annotations

from collections import Counter

from .config import PAPER_SAMPLES
from .results import (
    Accuracy,
    Editing,
    FailsAt,
    FailureCatalogue,
    HoldsRange,
    Peer,
    Section,
    Stability,
    Sweep,
    Table1,
)
from .section import SummaryRow


def _g(x: float) -> str:
    return f"{x:.3g}"


def _count_winners(winners: list[str]) -> tuple[str, str]:
    """The most frequent winner and 'N of M'."""
    counts = Counter(winners)
    best, n = counts.most_common(1)[0]
    return best, f"{n} of {len(winners)}"


NAMES = {"post-ftb": "post, FTB", "post-btf": "post, BTF", "preint-ftb": "pre-int, FTB", "preint-btf": "pre-int, BTF"}


def table1_rows(t1: Section) -> list[SummaryRow]:
    return _speed_rows(t1) if isinstance(t1, Table1) and t1.ok else []


def accuracy_rows(acc: Section) -> list[SummaryRow]:
    return _accuracy_rows(acc) if isinstance(acc, Accuracy) and acc.ok and acc.scenes else []


def stability_rows(stab: Section) -> list[SummaryRow]:
    return _stability_rows(stab) if isinstance(stab, Stability) and stab.ok else []


def editing_rows(edit: Section) -> list[SummaryRow]:
    if not (isinstance(edit, Editing) and edit.ok and edit.rows):
        return []
    r = min(edit.rows, key=lambda r: r.table_size)
    big = max(edit.rows, key=lambda r: r.table_size)
    winner = "preint-approx" if r.approx_ms < r.table_ms else "preint"
    return [("Interactive TF editing", winner,
             f"rebuild per edit, in frames: preint-approx {_g(r.approx_over_frame)}, preint "
             f"{r.table_size}\u00b2 {_g(r.table_over_frame)}"
             + (f", {big.table_size}\u00b2 {_g(big.table_over_frame)}" if big is not r else ""))]


def peer_rows(peer: Section) -> list[SummaryRow]:
    if not (isinstance(peer, Peer) and peer.ok and len(peer.rows) >= 2):
        return []
    vtk, ours = peer.rows[0], peer.rows[1:]
    best = min(ours, key=lambda r: r.rmse_rgb)
    fastest = min(peer.rows, key=lambda r: r.frame_ms)
    return [("Accuracy against VTK's GPU ray caster (same scene and samples)",
             best.renderer if best.rmse_rgb < vtk.rmse_rgb else "VTK",
             f"RGB RMSE: VTK {_g(vtk.rmse_rgb)}, " + ", ".join(f"{r.renderer} {_g(r.rmse_rgb)}" for r in ours)),
            ("Speed against VTK's GPU ray caster", "VTK" if fastest is vtk else fastest.renderer,
             "frame: " + ", ".join(f"{r.renderer.split(' (')[0]} {r.frame_ms:.0f} ms" for r in peer.rows))]


def _speed_rows(t1: Table1) -> list[tuple[str, str, str]]:
    rows = []
    measured = t1.measured
    if not measured:
        return rows
    for coherence in ("off", "on"):
        winners = []
        for r in measured:
            fps = {k: r.fps[f"{k}-{coherence}"] for k in NAMES}
            winners.append(max(fps, key=fps.get))
        best, of = _count_winners(winners)
        paper = []
        for r in measured:
            fps = {k: r.paper_fps[f"{k}-{coherence}"] for k in NAMES}
            paper.append(max(fps, key=fps.get))
        pbest, pof = _count_winners(paper)
        rows.append((f"Speed, coherence {coherence} (Table 1)", NAMES[best],
                     f"fastest on {of} datasets (paper's GeForce 560: {NAMES[pbest]} on {pof})"))
    c = t1.ratios["coherence_on_over_off"]
    rows.append(("Coherence (rays 2..5 start where ray 1 found matter)", "on" if c.ours > 1 else "off",
                 f"on/off fps x{_g(c.ours)} (paper x{_g(c.paper)}), geometric mean"))
    p = t1.ratios["preint_over_post"]
    rows.append(("Cost of pre-integration", "pre-int" if p.ours >= 0.95 else "post",
                 f"pre-int/post fps x{_g(p.ours)} (paper x{_g(p.paper)})"))
    f = t1.ratios["ftb_over_btf"]
    rows.append(("Compositing order", "FTB" if f.ours > 1 else "BTF",
                 f"FTB/BTF fps x{_g(f.ours)} (paper x{_g(f.paper)})"))
    return rows


def _accuracy_rows(acc: Accuracy) -> list[tuple[str, str, str]]:
    rows = []
    best_at_paper, factors, fronts = [], [], Counter()
    for scene in acc.scenes:
        at_paper = {c.label: p.rmse for c in scene.curves if (p := c.at(PAPER_SAMPLES))}
        if at_paper:
            best_at_paper.append(_joint_best(at_paper))
        m = scene.post_to_match_preint600
        if m and m.factor:
            factors.append(m.factor)
        for f in scene.pareto:
            fronts[f.label] += 1
    n = len(acc.scenes)
    if best_at_paper:
        best, of = _count_winners(best_at_paper)
        rows.append((f"Quality at the paper's {PAPER_SAMPLES} samples per pixel", best, f"lowest RMSE on {of} scenes"))
    if factors:
        rows.append((f"Samples post-classification needs to match pre-int at {PAPER_SAMPLES}", "pre-int",
                     f"post needs x{min(factors):.2f} to x{max(factors):.2f} the samples ({len(factors)} scenes)"))
    if fronts:
        label, k = fronts.most_common(1)[0]
        rows.append(("Best error per millisecond (Pareto front)", label,
                     f"{k} of {sum(fronts.values())} Pareto-optimal settings over {n} scenes"))
    return rows


def _joint_best(values: dict[str, float], tolerance: float = 0.02) -> str:
    """The lowest, with every other within ``tolerance`` of it (a tie is no win)."""
    low = min(values.values())
    return " = ".join(k for k, v in values.items() if v <= low * (1 + tolerance))  # in the modes' order


def _stability_rows(stab: Stability) -> list[tuple[str, str, str]]:
    rows = []
    sweeps = stab.sweeps
    if "width" in sweeps:
        rows.append(_hardest("Sharp transfer functions", sweeps["width"], smaller_is_harder=True,
                             fmt=lambda w: f"1/{round(1 / w)}", what="peak half-width"))
    if "extinction" in sweeps:
        rows.append(_hardest("High extinction", sweeps["extinction"], smaller_is_harder=False,
                             fmt=_g, what="opacity per unit"))
    if "steps" in sweeps:
        holds = {k: v for k, v in _ranges(sweeps["steps"]).items() if v.holds_from is not None}
        if holds:
            best = min(holds, key=lambda k: (holds[k].holds_from, -holds[k].holds_to))
            widest = ", ".join(f"{k} {v.holds_from}..{v.holds_to}" for k, v in holds.items() if "taylor" not in k)
            rows.append(("Very few and very many samples", best, f"samples per pixel within target: {widest}"))
    return rows


def _fails(sweep: Sweep) -> dict[str, float | None]:
    """A one-sided sweep's first failing value per method."""
    return {k: b.fails_at for k, b in sweep.breakdown.items() if isinstance(b, FailsAt)}


def _ranges(sweep: Sweep) -> dict[str, HoldsRange]:
    """A two-sided sweep's range that holds, per method."""
    return {k: b for k, b in sweep.breakdown.items() if isinstance(b, HoldsRange)}


def _hardest(criterion: str, sweep: Sweep, smaller_is_harder: bool, fmt, what: str) -> tuple[str, str, str]:
    """The method that holds furthest into the hard end of a sweep; ties go to the lower error
    at the hardest value."""
    params = sweep.param
    hardest = params.index(min(params) if smaller_is_harder else max(params))
    fails_at = _fails(sweep)

    def reach(label: str):
        fail = fails_at[label]
        if fail is None:
            return (1, -sweep.rmse[label][hardest])
        return (0, -fail if smaller_is_harder else fail)

    best = max(sweep.rmse, key=reach)
    held = [k for k, v in fails_at.items() if v is None]
    winners = sorted(held, key=lambda k: sweep.rmse[k][hardest]) if held else [best]
    fails = [f"{k} at {fmt(v)}" for k, v in fails_at.items() if v is not None]
    verb = "holds" if len(winners) == 1 else "hold"
    return (criterion, ", ".join(winners),
            (f"{verb} to {what} {fmt(params[hardest])} (RMSE {_g(sweep.rmse[winners[0]][hardest])}); "
             "fails: " + (", ".join(fails) if fails else "none"))
            if held else (f"{best} holds longest; fails: " + ", ".join(fails)))


def advice(stab: Stability) -> list[str]:
    """'Which mode to use when', each line carrying the figure it rests on."""
    lines = []
    sw = stab.sweeps
    width = sw.get("width")
    if width:
        fails_at = _fails(width)
        post_fail = fails_at.get("post")
        small = fails_at.get("preint, 256\u00b2 table")
        lines.append("Sharp transfer functions: use **preint**. "
                     + (f"Post-classification breaks down at peak half-width 1/{round(1 / post_fail)} at "
                        f"{stab.samples} samples (slab artefacts), " if post_fail else "")
                     + (f"and any 256-entry table fails at 1/{round(1 / small)} whatever the method: "
                        "use `--table-size 1024` for peaks narrower than a few table cells." if small else ""))
    ext = sw.get("extinction")
    if ext:
        pre = ext.rmse.get("preint", [])
        approx = ext.rmse.get("preint-approx", [])
        if pre and approx:
            k = len(pre) - 1
            lines.append(f"High extinction: use **preint**, not preint-approx: at opacity {_g(ext.param[k])} "
                         f"per unit and {stab.extinction_samples} samples preint-approx's RMSE is "
                         f"{_g(approx[k])} against preint's {_g(pre[k])} (it neglects attenuation inside a "
                         "segment); at low extinction the two agree and preint-approx rebuilds much faster.")
        tay = _fails(ext).get("preint+taylor")
        if tay:
            lines.append(f"Taylor opacity (tau d instead of 1 - exp(-tau d)): only with many samples; it breaks "
                         f"down from opacity {_g(tay)} per unit at {stab.extinction_samples} samples.")
    steps = sw.get("steps")
    if steps:
        ranges = _ranges(steps)
        b8, bf = ranges.get("preint 8-bit table"), ranges.get("preint")
        if b8 and bf and b8.holds_to is not None and bf.holds_to is not None:
            lines.append(f"Many samples: keep pre-integration tables in float. An 8-bit table holds only "
                         f"up to {b8.holds_to} samples per pixel (float: {bf.holds_to}), and fails on "
                         "faint TFs, where per-step opacities fall below 1/255.")
        bp = ranges.get("post")
        if bp and bf and bp.holds_from and bf.holds_from:
            lines.append(f"Few samples: pre-integration keeps the error within target from "
                         f"{bf.holds_from} samples per pixel, post-classification from {bp.holds_from}.")
    if isinstance(stab.failures, FailureCatalogue) and stab.failures.ok:
        broken = [f.title for f in stab.failures.cases if not f.holds]
        if broken:
            lines.append("**Bounds violated in this run:** " + ", ".join(broken))
    return lines
