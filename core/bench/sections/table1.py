"""Section 1: the paper's Table 1 (frames per second of the eight modes on six datasets, and the
ratios that carry over between machines), measured by core/bench/table1.py."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts, summary, table1
from ..config import PAPER_SIZE
from ..machine import caption
from ..page import chart_link, figure, fps_text, not_measured, size_text, table
from ..results import Results, Section, Table1, Table1Row
from ..section import BenchSection

MODE_COLUMNS = (("post", "ftb", "post FTB"), ("post", "btf", "post BTF"),
                ("preint", "ftb", "pre-int FTB"), ("preint", "btf", "pre-int BTF"))


def _text(t1: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(t1, Table1) or not t1.ok:
        return "\n".join(out + [not_measured(t1, "Table 1")])
    size = size_text(t1.size)
    paper = size_text(PAPER_SIZE)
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
             [v[0] for v in table1.EXTRA.values()]
    rows, paper_rows = [], []
    for r in t1.rows:
        if not isinstance(r, Table1Row):
            rows.append([r.dataset, "", "", f"skipped: {r.reason}"] + [""] * (len(MODE_COLUMNS) + 1))
            continue
        cells = [f"{fps_text(r.fps[table1.mode_key(c, m, False)])} / {fps_text(r.fps[table1.mode_key(c, m, True)])}"
                 for c, m, _ in MODE_COLUMNS]
        extra = [fps_text(r.fps[k]) for k in table1.EXTRA]
        dims = "x".join(map(str, r.dims))
        rows.append([r.title, dims, str(r.bits), r.source] + cells + extra)
        paper_rows.append([r.title, dims, str(r.bits)] +
                          [f"{fps_text(r.paper_fps[table1.mode_key(c, m, False)])} / "
                           f"{fps_text(r.paper_fps[table1.mode_key(c, m, True)])}" for c, m, _ in MODE_COLUMNS])
    out.append(table(header, rows))
    out.append(caption(machine, f"{t1.repeats} repeats after {t1.warmup} warm-up") + "\n")
    out.append("**The paper's figures, on another machine** (NVIDIA GeForce 560 1 GB, Ubuntu 10.10, "
               f"driver 275.36, {paper}; PAPER.md section 8), for the same rows. Absolute figures do not "
               "compare across machines:\n")
    out.append(table(["dataset", "dims", "bits"] + [c for _, _, c in MODE_COLUMNS], paper_rows))
    out.append("What carries over is the ratios. Each is the geometric mean of the four pairs that "
               "differ only in that choice (e.g. pre-int / post over FTB/BTF x coherence off/on), ours "
               "beside the paper's:\n")
    rat = t1.ratios
    rrows = []
    for r in t1.measured:
        rrows.append([r.title] + [f"{figure(rat[n].per_dataset[r.dataset].ours)} ({figure(rat[n].per_dataset[r.dataset].paper)})"
                                  for n in rat])
    rrows.append(["**all (geometric mean)**"] + [f"**{figure(rat[n].ours)}** ({figure(rat[n].paper)})" for n in rat])
    out.append(table(["dataset"] + [f"{rat[n].what}: ours (paper)" for n in rat], rrows))
    out.append(caption(machine, "paper figures in parentheses are from the GeForce 560") + "\n")
    out.append(chart_link(charts_by_name, "table1", "Table 1 ratios, ours against the paper's"))
    out.append(chart_link(charts_by_name, "gallery", "the datasets"))
    return "\n".join(out)


def _charts(t1: Section, folder: Path) -> dict[str, Path]:
    out: dict[str, Path] = {}
    if isinstance(t1, Table1) and t1.ok:
        images = {r.dataset: (r.title, r.image) for r in t1.measured if r.image is not None}
        if images:
            out["gallery"] = charts.gallery(images, folder / "datasets.png")
        if t1.ratios["preint_over_post"].per_dataset:
            out["table1"] = charts.table1_ratios(t1, folder / "table1_ratios.png")
    return out


SECTION = BenchSection(
    name="table1", number=1, title="The paper's Table 1",
    measure=lambda ctx, done: table1.run(ctx), text=_text, charts=_charts,
    chart_links={"gallery": "datasets", "table1": "Table 1 ratios"}, summary=summary.table1_rows,
)
