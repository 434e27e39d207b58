"""docs/BENCHMARKS.md, its charts, the raw JSON and the README snippet, from one run's typed
results (core/bench/results.py). Every number and every claim below is computed from them, and
every limit and range is read from the results or the config; the wording around them is fixed
text."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from ..sampling import FITTED_ON
from . import charts
from .breakdown import ABLATIONS
from .config import (
    BENCH_SHADING,
    ESTIMATE_CLOSE,
    ESTIMATE_ROUGH,
    PAPER_SAMPLES,
    PAPER_SIZE,
    REFERENCE_MAX_STEPS,
    REFERENCE_TOLERANCE,
)
from .machine import caption
from .modes import EXACT_TEXT
from .results import (
    Accuracy,
    AdaptiveSteps,
    Breakdown,
    Ceiling,
    Editing,
    FailsAt,
    FailureCatalogue,
    HoldsRange,
    Machine,
    Outcome,
    Peer,
    Results,
    Sampling,
    ShadingSection,
    Stability,
    Status,
    Table1,
    Table1Row,
    Versus,
    to_json,
)
from .scenes import STEP_WIDTH
from .shading import COST_MODES
from .summary import advice, summary_rows
from .table1 import EXTRA, mode_key
from .targets import Target, evaluate, what_is_left

ROOT = Path(__file__).resolve().parents[2]
MODE_COLUMNS = (("post", "ftb", "post FTB"), ("post", "btf", "post BTF"),
                ("preint", "ftb", "pre-int FTB"), ("preint", "btf", "pre-int BTF"))


def write_report(results: Results, out_dir: Path) -> dict[str, Path]:
    """Writes everything; returns the files by name."""
    out_dir = Path(out_dir)
    bench = out_dir / "bench"
    bench.mkdir(parents=True, exist_ok=True)
    written = _charts(results, bench)
    for stale in bench.glob("*.png"):  # charts of an earlier, bigger run would mislead
        if stale not in written.values():
            stale.unlink()
    md = markdown(results, {k: p.relative_to(out_dir).as_posix() for k, p in written.items()})
    (out_dir / "BENCHMARKS.md").write_text(md)
    (bench / "README_SNIPPET.md").write_text(readme_snippet(results, out_dir))
    (bench / "results.json").write_text(json.dumps(to_json(results), indent=1, allow_nan=False) + "\n")
    return {**written, "markdown": out_dir / "BENCHMARKS.md", "snippet": bench / "README_SNIPPET.md",
            "json": bench / "results.json"}


def _charts(results: Results, bench: Path) -> dict[str, Path]:
    out: dict[str, Path] = {}
    t1 = results.table1
    if isinstance(t1, Table1) and t1.ok:
        images = {r.dataset: (r.title, r.image) for r in t1.measured if r.image is not None}
        if images:
            out["gallery"] = charts.gallery(images, bench / "datasets.png")
        if t1.ratios["preint_over_post"].per_dataset:
            out["table1"] = charts.table1_ratios(t1, bench / "table1_ratios.png")
    acc = results.accuracy
    if isinstance(acc, Accuracy) and acc.ok:
        for scene in acc.scenes:
            out[f"accuracy_{scene.dataset}"] = charts.accuracy_scene(
                scene, acc.target_rmse, acc.size, acc.timing_size, bench / f"accuracy_{scene.dataset}.png")
    stab = results.stability
    if isinstance(stab, Stability) and stab.ok:
        out["stability"] = charts.stability(stab, bench / "stability.png")
    samp = results.sampling
    if isinstance(samp, Sampling) and samp.ok and samp.points:
        out["sampling"] = charts.sampling_estimate(samp.points, bench / "samples_auto.png")
    edit = results.editing
    if isinstance(edit, Editing) and edit.ok and edit.rows:
        out["editing"] = charts.editing(edit, bench / "tf_editing.png")
    ceil = results.ceiling
    if isinstance(ceil, Ceiling) and ceil.ok and ceil.measured:
        out["ceiling"] = charts.ceiling(ceil, bench / "ceiling.png")
    peer = results.peer
    if isinstance(peer, Peer) and peer.ok and peer.images:
        out["peer"] = charts.peer(peer, peer.images, bench / "peer_vtk.png")
    vs = results.versus
    if isinstance(vs, Versus) and vs.ok and vs.measured:
        out["versus"] = charts.versus(vs, bench / "versus_vtk.png")
    shading = results.shading
    if isinstance(shading, ShadingSection) and shading.ok and shading.accuracy:
        out["shading"] = charts.shaded_accuracy(shading, bench / "shaded_accuracy.png")
    adaptive = results.adaptive
    if isinstance(adaptive, AdaptiveSteps) and adaptive.ok and adaptive.scenes:
        out["adaptive"] = charts.adaptive_steps(adaptive, bench / "adaptive_steps.png")
    return out


# -- formatting ------------------------------------------------------------------------------
def _g(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _fps(x: float) -> str:
    return f"{x:.3g}" if x < 100 else f"{x:.0f}"


def _samples(x: float | None, limit: int | None = None) -> str:
    if x is None:
        return f"> {limit}" if limit else "not reached"
    return f"{x:.0f}"


def _size(s) -> str:
    return f"{s[0]}x{s[1]}"


def _img(charts_by_name: dict[str, str], name: str, alt: str) -> str:
    return f"![{alt}]({charts_by_name[name]})\n" if name in charts_by_name else ""


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _why(outcome: Outcome) -> str:
    return f"failed: {outcome.reason}" if outcome.status is Status.FAILED else outcome.reason or "not run"


def _skipped(outcome: Outcome, name: str) -> str:
    return f"_{name} was not measured in this run: {_why(outcome)}._\n"


def _sci(x: float) -> str:
    """2e-4 for 0.0002: the reference tolerance as the docs write it."""
    mantissa, exponent = f"{x:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _fraction(x: float) -> str:
    """1/4 for 0.25: the sharpness sweep's peak half-widths."""
    return f"1/{round(1 / x)}"


# -- the page --------------------------------------------------------------------------------
def markdown(results: Results, charts_by_name: dict[str, str]) -> str:
    meta, machine = results.meta, results.machine
    targets = evaluate(results)
    minutes, seconds = divmod(int(round(meta.wall_s)), 60)
    parts = [
        "# Benchmarks\n",
        f"Generated by `{meta.command}` on {meta.date} in {minutes} min {seconds} s "
        f"(level: {meta.level}{', paper size' if meta.paper_size else ''}). Every number, table and "
        "chart on this page comes from that run; the raw figures are in "
        "[bench/results.json](bench/results.json). Nothing here is typed by hand: rerun the command to "
        "regenerate it (`--quick` for a few-minute subset, `--paper-size` to time every frame at the "
        f"paper's {_size(PAPER_SIZE)} with more repeats, e.g. on a real GPU; `--out-dir` to write elsewhere).\n",
        f"{caption(machine)}  \n_Load average (1 min) at the start and end of the run: "
        f"{_g(machine.load_start)} / {_g(machine.load_end)}; absolute times on a shared "
        "software renderer are noisy, so modes are compared as ratios measured in the same run, "
        "interleaved frame by frame._\n",
        "## Which mode wins on what\n",
        _summary(results),
        _targets_line(targets),
        _links(charts_by_name),
        _lit(_table1(results.table1, machine, charts_by_name)),
        _lit(_accuracy(results.accuracy, machine, charts_by_name)),
        _lit(_stability(results.stability, charts_by_name)),
        _lit(_editing(results.editing, machine, charts_by_name)),
        _lit(_ceiling(results.ceiling, machine, charts_by_name)),
        _lit(_peer(results.peer, machine, charts_by_name)),
        _lit(_sampling(results.sampling, charts_by_name)),
        _lit(_versus(results.versus, targets, what_is_left(targets, results.versus, results.breakdown), machine,
                     charts_by_name)),
        _shading(results.shading, machine, charts_by_name),
        _lit(_breakdown(results.breakdown, machine)),
        _lit(_adaptive(results.adaptive, machine, charts_by_name)),
        _notes(results),
    ]
    return "\n".join(p for p in parts if p)


def _summary(results: Results) -> str:
    rows = summary_rows(results)
    if not rows:
        return "_No section produced figures to compare._\n"
    return _table(["criterion", "winner", "measured (this run)"], [[a, b, c] for a, b, c in rows])


def _links(charts_by_name: dict[str, str]) -> str:
    if not charts_by_name:
        return ""
    names = {"gallery": "datasets", "table1": "Table 1 ratios", "stability": "stability sweeps",
             "sampling": "--samples auto", "editing": "TF editing", "ceiling": "ceiling", "peer": "VTK peer",
             "versus": "issue 13: against VTK", "shading": "shaded accuracy", "adaptive": "adaptive steps"}
    links = [f"[{names.get(k, k.replace('accuracy_', 'accuracy: '))}]({v})" for k, v in charts_by_name.items()]
    return "Charts: " + " · ".join(links) + "\n"


def _table1(t1: Table1 | Outcome, machine: Machine, charts_by_name: dict[str, str]) -> str:
    out = ["## 1. The paper's Table 1\n"]
    if not isinstance(t1, Table1) or not t1.ok:
        return "\n".join(out + [_skipped(t1, "Table 1")])
    size = _size(t1.size)
    paper = _size(PAPER_SIZE)
    shrunk = "" if t1.paper_size else (
        f" **The image is {size}, not the paper's {paper}**, to keep this run short on a software "
        f"renderer; `--paper-size` restores {paper}.")
    out.append(f"Frames per second at {size}, {t1.rays} rays x {t1.samples // t1.rays} samples "
               f"({t1.samples} per pixel), early termination at 0.99 (FTB), each cell "
               f"**without / with coherence**; median of {t1.repeats} frames after {t1.warmup} warm-up, "
               f"all modes of a dataset interleaved.{shrunk} Transfer function: a faint haze, a sharp "
               "bright shell and an opaque interior (`datasets.transfer_function(key, solid=True)`), so "
               "that rays end inside objects as in surface-like renderings. The last column is ours only: the paper's best "
               "mode plus the renderer's brick empty-space skipping (on by default; off in the paper's "
               "eight columns, which the paper did not have).\n")
    header = ["dataset", "dims", "bits", "volume"] + [c for _, _, c in MODE_COLUMNS] + \
             [v[0] for v in EXTRA.values()]
    rows, paper_rows = [], []
    for r in t1.rows:
        if not isinstance(r, Table1Row):
            rows.append([r.dataset, "", "", f"skipped: {r.reason}"] + [""] * (len(MODE_COLUMNS) + 1))
            continue
        cells = [f"{_fps(r.fps[mode_key(c, m, False)])} / {_fps(r.fps[mode_key(c, m, True)])}"
                 for c, m, _ in MODE_COLUMNS]
        extra = [_fps(r.fps[k]) for k in EXTRA]
        dims = "x".join(map(str, r.dims))
        rows.append([r.title, dims, str(r.bits), r.source] + cells + extra)
        paper_rows.append([r.title, dims, str(r.bits)] +
                          [f"{_fps(r.paper_fps[mode_key(c, m, False)])} / "
                           f"{_fps(r.paper_fps[mode_key(c, m, True)])}" for c, m, _ in MODE_COLUMNS])
    out.append(_table(header, rows))
    out.append(caption(machine, f"{t1.repeats} repeats after {t1.warmup} warm-up") + "\n")
    out.append("**The paper's figures, on another machine** (NVIDIA GeForce 560 1 GB, Ubuntu 10.10, "
               f"driver 275.36, {paper}; PAPER.md section 8), for the same rows. Absolute figures do not "
               "compare across machines:\n")
    out.append(_table(["dataset", "dims", "bits"] + [c for _, _, c in MODE_COLUMNS], paper_rows))
    out.append("What carries over is the ratios. Each is the geometric mean of the four pairs that "
               "differ only in that choice (e.g. pre-int / post over FTB/BTF x coherence off/on), ours "
               "beside the paper's:\n")
    rat = t1.ratios
    rrows = []
    for r in t1.measured:
        rrows.append([r.title] + [f"{_g(rat[n].per_dataset[r.dataset].ours)} ({_g(rat[n].per_dataset[r.dataset].paper)})"
                                  for n in rat])
    rrows.append(["**all (geometric mean)**"] + [f"**{_g(rat[n].ours)}** ({_g(rat[n].paper)})" for n in rat])
    out.append(_table(["dataset"] + [f"{rat[n].what}: ours (paper)" for n in rat], rrows))
    out.append(caption(machine, "paper figures in parentheses are from the GeForce 560") + "\n")
    out.append(_img(charts_by_name, "table1", "Table 1 ratios, ours against the paper's"))
    out.append(_img(charts_by_name, "gallery", "the datasets"))
    return "\n".join(out)


def _accuracy(acc: Accuracy | Outcome, machine: Machine, charts_by_name: dict[str, str]) -> str:
    out = ["## 2. Accuracy against time\n"]
    if not isinstance(acc, Accuracy) or not acc.ok:
        return "\n".join(out + [_skipped(acc, "Accuracy")])
    fewest = min(p.samples for s in acc.scenes for c in s.curves for p in c.points)
    out.append(f"Error against the converged float64 reference (`core.reference`: midpoint steps with "
               f"exact attenuation, doubled until no pixel moves by {_sci(REFERENCE_TOLERANCE)}) as RMSE and PSNR of "
               f"premultiplied RGBA at {_size(acc.size)} (what the reference can afford), over "
               f"samples per pixel from {fewest} "
               f"upward, against the frame time of the same settings at {_size(acc.timing_size)} (median of "
               f"{acc.repeats}). Settings: {acc.settings} (what the reference models). The thick grey "
               "line is the Pareto front: the settings no other beats in both time and error.\n")
    match_rows = []
    at = PAPER_SAMPLES
    for scene in acc.scenes:
        out.append(f"### {scene.title} ({scene.tf}; {scene.source})\n")
        out.append(_img(charts_by_name, f"accuracy_{scene.dataset}", f"accuracy against time, {scene.title}"))
        rows = []
        for c in scene.curves:
            p = c.at(at)
            rows.append([c.label, _g(p.rmse) if p else "n/a", _g(p.psnr) if p else "n/a",
                         charts.fmt_ms(p.frame_ms) if p else "n/a",
                         _samples(c.measured_min_samples, max(q.samples for q in c.points)),
                         str(c.estimated_samples)])
        out.append(_table(["mode", f"RMSE at {at}", f"PSNR at {at}, dB", f"frame ms at {at}",
                           f"fewest samples for RMSE {acc.target_rmse:g} (measured)",
                           "estimate (`--samples auto`)"], rows))
        m = scene.post_to_match_preint600
        if m:
            needed = _samples(m.post_samples, m.post_max_tried)
            factor = f"{m.factor:.2f}x" if m.factor else f"more than {m.post_max_tried / m.preint_samples:.0f}x"
            out.append(f"Post-classification needs **{needed} samples per pixel ({factor})** to match "
                       f"pre-integration's RMSE {_g(m.preint_rmse)} at {m.preint_samples}.\n")
            match_rows.append([scene.title, _g(m.preint_rmse), needed, factor])
    if match_rows:
        out.append(f"**Samples to reach an error: post-classification against pre-integration at {at}**\n")
        out.append(_table(["scene", f"preint RMSE at {at}", "post samples for the same RMSE", "factor"], match_rows))
    out.append(caption(machine) + "\n")
    return "\n".join(out)


def _stability(stab: Stability | Outcome, charts_by_name: dict[str, str]) -> str:
    out = ["## 3. Stability where methods fail\n"]
    if not isinstance(stab, Stability) or not stab.ok:
        return "\n".join(out + [_skipped(stab, "Stability")])
    sweeps = stab.sweeps
    widths = sweeps["width"].param if "width" in sweeps else []
    extinctions = sweeps["extinction"].param if "extinction" in sweeps else []
    out.append(f"Three sweeps on `{stab.volume}` (three smooth Gaussian blobs, no noise: every error "
               f"is the method's), {_size(stab.size)}, {stab.settings}, against the float64 "
               f"reference. **TF sharpness**: one triangular peak at s = 0.5, half-width "
               f"{_fraction(max(widths)) if widths else 'n/a'} down to "
               f"{_fraction(min(widths)) if widths else 'n/a'}, opacity {stab.peak_alpha:g} per unit, "
               f"{stab.samples} samples, "
               f"{stab.tables['width']}-entry tables (so that sampling fails before the table; the "
               f"256-entry rows show the table's own limit). **Extinction**: a plateau whose colour "
               f"alternates red / blue every 0.05 in s (so attenuation inside a segment matters), opacity "
               f"per unit from {_g(min(extinctions)) if extinctions else 'n/a'} to "
               f"{_g(max(extinctions)) if extinctions else 'n/a'}, {stab.extinction_samples} samples (steps of about a "
               f"voxel). **Steps**: the {_fraction(STEP_WIDTH)} peak from very few to very many samples. A method *breaks "
               f"down* where its RMSE first exceeds {stab.target_rmse:g} (X on the chart).\n")
    out.append(_img(charts_by_name, "stability", "stability sweeps"))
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
                cells.append(_fraction(b.fails_at) if name == "width" else _g(b.fails_at))
        b = sweeps["steps"].breakdown.get(m.label) if "steps" in sweeps else None
        cells.append("not swept" if not isinstance(b, HoldsRange) else "never" if b.holds_from is None
                     else f"{b.holds_from}..{b.holds_to}")
        rows.append(cells)
    out.append(_table(["method", "breaks down at peak half-width", "breaks down at opacity per unit",
                       f"samples per pixel where RMSE <= {stab.target_rmse:g}"], rows))
    out.append("### Failure catalogue: each one is a regression test\n")
    failures = stab.failures
    if isinstance(failures, FailureCatalogue) and failures.ok:
        out.append("Each failure found above is pinned by a test in `tests/test_bench_regressions.py` that "
                   "asserts the bound below on a small scene (the same scene, measured here):\n")
        frows = [[f.title, f.regime, f.measured, f.bound, "yes" if f.holds else "**NO**", f"`{f.test}`"]
                 for f in failures.cases]
        out.append(_table(["failure", "regime", "measured", "bound the test asserts", "holds", "test"], frows))
    else:
        out.append(_skipped(failures, "The failure catalogue"))
    out.append("### Which mode to use when\n")
    out.append("\n".join(f"- {line}" for line in advice(stab)) + "\n")
    return "\n".join(out)


def _editing(edit: Editing | Outcome, machine: Machine, charts_by_name: dict[str, str]) -> str:
    out = ["## 4. Transfer-function editing\n"]
    if not isinstance(edit, Editing) or not edit.ok:
        return "\n".join(out + [_skipped(edit, "TF editing")])
    out.append(f"After an edit the full pre-integration table is rebuilt on the GPU (one pass of "
               f"`preintegrate.glsl`, GPU time) and preint-approx recomputes its two 1D integral functions "
               f"on the CPU and uploads them (wall time); one frame is {edit.frame_settings} on "
               f"{edit.title} at {_size(edit.size)}. Median of {edit.repeats} edits.\n")
    rows = [[f"{r.table_size}\u00b2", charts.fmt_ms(r.table_ms), charts.fmt_ms(r.edit_wall_ms),
             charts.fmt_ms(r.frame_ms), _g(r.table_over_frame), charts.fmt_ms(r.approx_ms),
             _g(r.approx_over_frame)] for r in edit.rows]
    out.append(_table(["table", "preint rebuild, ms (GPU)", "whole edit, ms (wall)", "frame, ms",
                       "rebuild / frame", "preint-approx rebuild, ms", "approx rebuild / frame"], rows))
    out.append(caption(machine) + "\n")
    out.append(_img(charts_by_name, "editing", "table rebuild relative to a frame"))
    return "\n".join(out)


def _ceiling(ceil: Ceiling | Outcome, machine: Machine, charts_by_name: dict[str, str]) -> str:
    out = ["## 5. The ceiling\n"]
    if not isinstance(ceil, Ceiling) or not ceil.ok:
        return "\n".join(out + [_skipped(ceil, "The ceiling")])
    out.append(f"The ceiling program `core/bench/shaders/ceiling.glsl` casts the ray caster's rays with the same segment boundaries "
               f"and only fetches the 3D texture; its fetch count is read back from its output. Both it "
               f"and the renderer run {ceil.settings} at {_size(ceil.size)}, so they fetch exactly "
               f"the same samples. Median of {ceil.repeats}.\n")
    rows = []
    for r in ceil.rows:
        if not r.ok:
            rows.append([r.dataset, f"skipped: {r.reason}", "", "", "", ""])
            continue
        rows.append([r.title, f"{r.fetches / 1e6:.1f} M", f"{r.ceiling_samples_per_s / 1e6:.0f}"] +
                    [f"{m.samples_per_s / 1e6:.0f} ({m.fraction:.0%})" for m in r.modes.values()])
    modes = list(ceil.measured[0].modes) if ceil.measured else []
    out.append(_table(["dataset", "fetches per frame", "fetch-only, Msamples/s"] +
                      [f"{m}, Msamples/s (of ceiling)" for m in modes], rows))
    out.append(caption(machine) + "\n")
    out.append(_img(charts_by_name, "ceiling", "samples per second against the fetch-only ceiling"))
    return "\n".join(out)


def _peer(peer: Peer | Outcome, machine: Machine, charts_by_name: dict[str, str]) -> str:
    out = ["## 6. A peer on the same machine: VTK's GPU ray caster\n"]
    if not isinstance(peer, Peer) or not peer.ok:
        out.append(_skipped(peer, "The VTK peer"))
        out.append("VTK is a benchmark extra: `pip install -r requirements-bench.txt`.\n")
        return "\n".join(out)
    out.append(f"VTK {peer.vtk_version} (`{peer.vtk_window}`, renderer {peer.vtk_renderer}), "
               f"`vtkGPUVolumeRayCastMapper` in a child process, on {peer.title}: the same camera, "
               f"sample distance {peer.sample_distance:.5g} box units ({peer.samples} samples along "
               f"the diagonal, 1 ray, no jitter), early termination at VTK's default, the same transfer "
               f"function as colour and scalar-opacity points with `ScalarOpacityUnitDistance` = our unit "
               f"(VTK's opacity correction 1 - (1 - a)^(d / unit) is our 1 - exp(-tau d)), voxels as "
               f"points at our cell centres plus one edge-replicated layer and six clipping planes on "
               f"our box (our clamp-to-edge reconstruction). Error at {_size(peer.error_size)} against "
               f"the same float64 reference, frame time at {_size(peer.timing_size)} (wall clock "
               f"around `Render()` + `WaitForCompletion()`, median of {peer.repeats} after warm-up). "
               f"VTK reads back an 8-bit framebuffer, which alone costs about 0.001 RMSE"
               f"{'' if peer.vtk_alpha_valid else '; its alpha channel did not match, so compare RGB'}.\n")
    rows = [[r.renderer, charts.fmt_ms(r.frame_ms), _g(r.rmse_rgb), _g(r.psnr_rgb), _g(r.rmse_rgba)]
            for r in peer.rows]
    out.append(_table(["renderer", "frame, ms", "RMSE (premultiplied RGB)", "PSNR RGB, dB", "RMSE RGBA"], rows))
    out.append(caption(machine) + "\n")
    out.append(_img(charts_by_name, "peer", "VTK beside ours"))
    return "\n".join(out)


def _lit(section: str) -> str:
    """A section's text with the lighting of its frames under its heading (sections lit
    otherwise say so themselves)."""
    heading, rest = section.split("\n", 1)
    lighting = "unlit" if BENCH_SHADING == "none" else BENCH_SHADING
    return f"{heading}\n_Lighting: {lighting} (`{BENCH_SHADING}`, every frame of this section)._\n{rest}"


def _targets_line(targets: list[Target]) -> str:
    judged = [t for t in targets if t.met is not None]
    if not judged:
        return "_Issue 13's targets were not measured in this run (section 8 says why)._\n"
    met = sum(t.met for t in judged)
    return (f"**Issue 13's targets: {met} of {len(judged)} measured met** "
            f"({len(targets) - len(judged)} not measured); see section 8.\n")


def _versus(vs: Versus | Outcome, targets: list[Target], left: list[str], machine: Machine,
            charts_by_name: dict[str, str]) -> str:
    out = ["## 8. Issue 13: VolRay against VTK's GPU ray caster and the fetch ceiling\n"]
    out.append("Each target of the issue against the measured ratio (the worst case over the scenes it covers), "
               "computed from this run's figures:\n")
    out.append(_table(["target", "bound", "measured (worst case)", "where", "verdict"],
                      [[t.name, t.bound, t.measured_text(), t.where, f"**{t.verdict}**"] for t in targets]))
    if left:
        out.append("What is left, where a target is missed (from this run's side-by-side and breakdown):\n")
        out.append("\n".join(f"- {line}" for line in left) + "\n")
    if not isinstance(vs, Versus) or not vs.ok:
        return "\n".join(out + [caption(machine) + "\n", _skipped(vs, "The side-by-side")])
    vtk_note = f" VTK is absent from this run: {vs.vtk}." if vs.vtk else (
        " VTK is set up as in section 6 (same TF, sample distance, camera and box) and keeps its own early "
        "termination, which is not a setting of its mapper.")
    out.append(f"One interleaved run at {_size(vs.size)}: {vs.settings}; VTK in its own process, its frames "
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
                    [_g(r.over_vtk("preint")), _g(r.frame_ms["preint"] / r.frame_ms["post"]),
                     f"{r.fetches / 1e6:.2f} M", charts.fmt_ms(r.ceiling_ms)] +
                    [f"{r.of_ceiling(c):.0%}" for c in r.all_fetches_ms])
    modes = list(vs.measured[0].frame_ms) if vs.measured else []
    out.append(_table(["dataset", "our skipping", "VTK, ms"] + [f"{c}, ms" for c in modes] +
                      ["preint / VTK", "preint / post", "fetches", "ceiling, ms"] +
                      [f"{c} of ceiling" for c in modes], rows))
    out.append(caption(machine) + "\n")
    out.append(_img(charts_by_name, "versus", "frame times against VTK and the ceiling"))
    return "\n".join(out)


def _shading(result: ShadingSection | Outcome, machine: Machine, charts_by_name: dict[str, str]) -> str:
    out = ["## 9. The cost of lighting and tricubic reconstruction\n"]
    if not isinstance(result, ShadingSection) or not result.ok:
        return "\n".join(out + [_skipped(result, "The shading section")])
    labels = {label: f"{model}, {'trilinear' if filter == 'linear' else 'tricubic'}"
              for (model, filter), label in COST_MODES.items()}
    out.append(f"_Lighting: per column, as its heading names it (shading model, filter); the accuracy curves "
               f"are lit with `{result.accuracy_model}`._\n")
    out.append(f"Frame time of each mode as a ratio to the unlit trilinear frame, all interleaved, at "
               f"{_size(result.size)}: {result.settings}; median of {result.repeats}.\n")
    modes = list(result.costs[0].modes) if result.costs else []
    rows = [[r.title] + [f"{charts.fmt_ms(r.modes[m].frame_ms)} ({r.modes[m].ratio:.2f}x)" for m in modes]
            for r in result.costs]
    out.append(_table(["dataset"] + [f"{labels.get(m, m)}, ms (ratio)" for m in modes], rows))
    out.append(caption(machine) + "\n")
    if result.accuracy:
        converged = "" if result.reference_converged else " **The shaded reference did not converge**; see the notes."
        out.append(f"Shaded ({result.accuracy_model}) error against the converged shaded float64 reference on "
                   f"{result.accuracy_dataset} at {_size(result.accuracy_size)}, against frame time at "
                   f"{_size(result.timing_size)} ({EXACT_TEXT}).{converged}\n")
        samples = [p.samples for p in next(iter(result.accuracy.values()))]
        out.append(_table(["samples"] + [f"{c} RMSE / ms" for c in result.accuracy],
                          [[str(n)] + [f"{_g(points[i].rmse)} / {charts.fmt_ms(points[i].frame_ms)}"
                                       for points in result.accuracy.values()] for i, n in enumerate(samples)]))
        out.append(_img(charts_by_name, "shading", "shaded accuracy against time"))
    return "\n".join(out)


def _breakdown(result: Breakdown | Outcome, machine: Machine) -> str:
    out = ["## 10. Where a frame's time goes\n"]
    if not isinstance(result, Breakdown) or not result.ok:
        return "\n".join(out + [_skipped(result, "The breakdown")])
    parts = ", ".join(f"{part} ({' + '.join(d.removeprefix('ABLATE_').lower() for d in defines)} replaced)"
                      for part, defines in ABLATIONS.items())
    out.append(f"The ray caster's loop timed whole and in ablation builds of `addon/shaders/raycast.glsl` (`core/bench/shaders/march_hooks.glsl`) with one "
               f"part replaced by a trivial stand-in each: {parts}; interleaved round-robin beside the fetch-only "
               f"ceiling, at {_size(result.size)}, {result.samples} samples, {result.settings}; median of "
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
    out.append(_table(["dataset", "classification", "frame, ms", "ceiling, ms (% of frame)"] +
                      [f"{n}, ms (%)" for n in names] + ["loop control, ms (%)", "fixed, ms (%)",
                                                          "interaction, ms (%)", "skipping on, ms"], rows))
    for key, why in result.skipped.items():
        out.append(f"_{key} skipped: {why}._\n")
    out.append(caption(machine) + "\n")
    return "\n".join(out)


def _adaptive(result: AdaptiveSteps | Outcome, machine: Machine, charts_by_name: dict[str, str]) -> str:
    out = ["## 11. Adaptive steps\n"]
    if not isinstance(result, AdaptiveSteps) or not result.ok:
        return "\n".join(out + [_skipped(result, "The adaptive-steps section")])
    out.append(f"Pre-integration with `adaptive_steps` off and on ({result.settings}): bricks whose values meet "
               f"only a flat stretch of the TF take segments of several steps (core/occupancy.py). Error against "
               f"the converged float64 reference at {_size(result.size)}, frame time at {_size(result.timing_size)}, "
               f"off and on interleaved, median of {result.repeats}; segments: classified over the "
               f"{_size(result.size)} image (the COUNT_WORK build).\n")
    rows = []
    for scene in result.scenes:
        for off, on in scene.pairs():
            rows.append([scene.title, scene.tf, str(off.samples), f"{_g(off.rmse)} / {_g(on.rmse)}",
                         f"{charts.fmt_ms(off.frame_ms)} / {charts.fmt_ms(on.frame_ms)}",
                         f"{on.frame_ms / off.frame_ms:.2f}", f"{on.segments / off.segments:.2f}"])
    out.append(_table(["dataset", "TF", "samples", "RMSE off / on", "frame off / on, ms", "time on / off",
                       "segments on / off"], rows))
    for key in result.skipped:
        out.append(f"_{key} skipped: it could not be loaded (see the notes)._\n")
    out.append(caption(machine) + "\n")
    out.append(_img(charts_by_name, "adaptive", "error against time with and without adaptive steps"))
    return "\n".join(out)


def _sampling(samp: Sampling | Outcome, charts_by_name: dict[str, str]) -> str:
    out = ["## 7. No more samples than the scene needs: `--samples auto`\n"]
    if not isinstance(samp, Sampling) or not samp.ok:
        return "\n".join(out + [_skipped(samp, "The samples estimate")])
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
    out.append(_img(charts_by_name, "sampling", "estimate against measurement"))
    rows = [[p.dataset, p.label, _samples(p.measured), str(p.estimated), f"{p.ratio:.2f}",
             "fitted" if p.fitted_on else "check"] for p in samp.points]
    out.append(_table(["scene", "mode", "measured", "estimated", "estimated / measured", "role"], rows))
    return "\n".join(out)


def _notes(results: Results) -> str:
    notes = list(results.notes)
    notes.append("Stand-ins: the paper's Engine, Bonsai, Stanford Bunny and Orange are not available "
                 "here; `core/bench/datasets.py` makes deterministic volumes with their dims and bit depth "
                 "(solid shapes with soft CT-like edges over a noisy near-empty background) so that "
                 "empty space, early termination and texture traffic behave plausibly. Their images are "
                 "not the real scans'.")
    if results.meta.level != "full":
        notes.append(f"This is a reduced run (level {results.meta.level}): fewer datasets, sizes, sample counts "
                     "and repeats than the committed full run.")
    for ref in results.unconverged_references:
        notes.append(f"Reference not converged to {_sci(REFERENCE_TOLERANCE)} within {REFERENCE_MAX_STEPS} steps: {ref}.")
    for name, tb in results.errors.items():
        notes.append(f"Section {name} failed: {tb.strip().splitlines()[-1]}")
    return "## Notes\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"


def readme_snippet(results: Results, out_dir: Path) -> str:
    """A few lines for README.md: the summary table and links, relative to the repository root."""
    try:
        base = Path(os.path.relpath(Path(out_dir).resolve(), ROOT)).as_posix()
    except ValueError:  # another drive
        base = Path(out_dir).name
    if base.startswith(".."):
        base = Path(out_dir).name
    rows = summary_rows(results)
    text = ["### Which mode wins on what\n",
            f"Measured by `{results.meta.command}` ({results.machine.gl_renderer}); details, "
            f"charts and the paper's figures in [{base}/BENCHMARKS.md]({base}/BENCHMARKS.md).\n",
            _table(["criterion", "winner", "measured"], [[a, b, c] for a, b, c in rows]) if rows else "",
            "Charts: " + " · ".join(
                f"[{name}]({base}/bench/{file})" for name, file in
                (("accuracy against time", _first_accuracy(results)), ("stability", "stability.png"),
                 ("Table 1 ratios", "table1_ratios.png"), ("--samples auto", "samples_auto.png"))
                if file and (Path(out_dir) / "bench" / file).exists()) + "\n"]
    return "\n".join(t for t in text if t)


def _first_accuracy(results: Results) -> str | None:
    acc = results.accuracy
    if isinstance(acc, Accuracy) and acc.ok and acc.scenes:
        return f"accuracy_{acc.scenes[0].dataset}.png"
    return None
