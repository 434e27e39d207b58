"""`python -m core bench`: the outputs are complete and well-formed (not their timings). Runs
the smallest level (--smoke, every section on tiny sizes) into a temporary folder, in a child
process as a user would; plus unit checks of the pieces the report's claims rest on."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core.bench.metrics import pareto_front, psnr, rmse, samples_to_reach

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"
SECTIONS = ("## Which mode wins on what", "## 1. The paper's Table 1", "## 2. Accuracy against time",
            "## 3. Stability where methods fail", "## 4. Transfer-function editing", "## 5. The ceiling",
            "## 6. A peer on the same machine", "## 7. No more samples than the scene needs",
            "## 8. VolRay against VTK", "## 9. The cost of lighting", "## 10. Where a frame's time goes",
            "## Notes")
JSON_KEYS = {"meta", "machine", "errors", "table1", "accuracy", "stability", "editing", "ceiling", "peer",
             "sampling", "versus", "shading", "breakdown", "adaptive", "channels", "notes"}


@pytest.fixture(scope="module")
def bench_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    proc = subprocess.run([sys.executable, "-m", "core", "bench", "--smoke", "--no-progress",
                           "--out-dir", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out


def test_writes_markdown_json_and_charts(bench_out):
    md = (bench_out / "BENCHMARKS.md").read_text()
    for heading in SECTIONS:
        assert heading in md, heading
    data = json.loads((bench_out / "bench" / "results.json").read_text())
    assert JSON_KEYS <= set(data)
    assert data["errors"] == {}
    for key in ("cpu", "cores", "gl_renderer", "timing_method"):
        assert data["machine"][key]
    assert data["meta"]["wall_s"] > 0 and "bench" in data["meta"]["command"]
    # every referenced chart exists and is a PNG; every chart written is referenced
    charts = re.findall(r"\]\((bench/[^)]+\.png)\)", md)
    assert charts
    for rel in charts:
        assert (bench_out / rel).read_bytes()[:8] == PNG, rel
    written = {p.relative_to(bench_out).as_posix() for p in (bench_out / "bench").glob("*.png")}
    assert written == set(charts)
    assert "bench/results.json" in md


def test_every_table_states_machine_and_renderer(bench_out):
    md = (bench_out / "BENCHMARKS.md").read_text()
    data = json.loads((bench_out / "bench" / "results.json").read_text())
    blocks = re.split(r"\n(?=## )", md)
    for block in blocks:
        if "\n|---" in block and not block.startswith(("## Which", "## 7", "## 3")):
            assert data["machine"]["gl_renderer"] in block and data["machine"]["cpu"] in block, block[:60]


def test_every_section_has_a_status(bench_out):
    data = json.loads((bench_out / "bench" / "results.json").read_text())
    for name in JSON_KEYS - {"meta", "machine", "errors", "notes"}:
        assert data[name]["status"] in ("ok", "skipped"), (name, data[name])  # "failed" would be in errors
        assert (data[name]["reason"] is None) == (data[name]["status"] == "ok"), (name, data[name])
        assert data[name]["wall_s"] >= 0
    # what this smoke run cannot measure says why, in the same two fields
    assert data["stability"]["failures"] == {"status": "skipped", "reason": "not evaluated in a smoke run"}


def test_sections_hold_figures(bench_out):
    data = json.loads((bench_out / "bench" / "results.json").read_text())
    rows = [r for r in data["table1"]["rows"] if r["status"] == "ok"]
    assert rows, data["table1"]
    for r in rows:
        assert len(r["fps"]) == 9 and all(v > 0 for v in r["fps"].values())
        assert set(r["paper_fps"]) <= set(r["fps"])
    for ratio in data["table1"]["ratios"].values():
        assert ratio["ours"] > 0 and ratio["paper"] > 0
    for scene in data["accuracy"]["scenes"]:
        for curve in scene["curves"]:
            assert all(p["rmse"] >= 0 and p["frame_ms"] > 0 for p in curve["points"])
            assert isinstance(curve["estimated_samples"], int)
        assert scene["pareto"]
    assert set(data["stability"]["sweeps"]) == {"width", "extinction", "steps"}
    assert data["editing"]["rows"] and data["ceiling"]["rows"]
    for row in data["ceiling"]["rows"]:
        if row["status"] == "ok":
            assert row["fetches"] > 0 and all(0 < m["fraction"] for m in row["modes"].values())
    assert data["peer"]["rows"] if data["peer"]["status"] == "ok" else data["peer"]["reason"]
    for row in data["versus"]["rows"]:
        if row["status"] != "ok":  # a shared volume absent here
            assert row["reason"]
            continue
        assert row["fetches"] > 0 and row["ceiling_ms"] > 0
        assert set(row["frame_ms"]) == set(row["all_fetches_ms"]) == {"post", "preint"}
        assert (row["vtk_ms"] is None) == (data["versus"]["vtk"] is not None)
    assert [r["dataset"] for r in data["versus"]["rows"]] == ["bucky", "daisy", "daisy"]
    assert [r["skipping"] for r in data["versus"]["rows"] if r["dataset"] == "daisy" and r["status"] == "ok"] in (
        [False, True], [])
    shading, parts = data["shading"], data["breakdown"]
    assert shading["status"] == "ok" or "could be loaded" in shading["reason"]  # its datasets are shared files
    if shading["status"] == "ok":
        assert set(shading["accuracy"]) == {"post", "preint"}
        for row in shading["costs"]:
            assert row["modes"]["unshaded"]["ratio"] == 1.0 and all(m["frame_ms"] > 0 for m in row["modes"].values())
    assert parts["status"] == "ok" or "absent" in parts["reason"]
    for row in parts.get("rows", []):
        assert row["frame_ms"] > 0 and set(row["part_ms"]) == {"fetch", "classification", "compositing"}
    for frame in data["channels"]["frames"]:  # the same image and segments; a table read per shown channel
        assert frame["frame_ms"] > 0 and frame["difference"] < 1e-4 and frame["segments"] > 0
        assert frame["table_reads"] == frame["segments"] * (frame["channels"] - frame["hidden"])


def test_performance_targets_are_judged_from_the_results(bench_out):
    """Each target's verdict follows from the ratio the page prints beside it."""
    md = (bench_out / "BENCHMARKS.md").read_text()
    section = md.split("## 8. VolRay against VTK", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and ("<=" in line or ">=" in line)]
    assert len(rows) == 5, section[:400]
    for line in rows:
        _, bound, measured, _, verdict = (cell.strip() for cell in line.strip("|").split("|"))
        if measured == "n/a":
            assert verdict == "**not measured**"
            continue
        op, limit = bound.split()
        met = float(measured) <= float(limit) if op == "<=" else float(measured) >= float(limit)
        assert verdict == ("**met**" if met else "**missed**"), line


def test_summary_table_and_readme_snippet(bench_out):
    md = (bench_out / "BENCHMARKS.md").read_text()
    top = md.split("## Which mode wins on what", 1)[1].split("\n## ", 1)[0]
    assert "| criterion | winner | measured (this run) |" in top
    assert top.count("\n| ") >= 4
    snippet = (bench_out / "bench" / "README_SNIPPET.md").read_text()
    assert "| criterion | winner | measured |" in snippet
    assert "BENCHMARKS.md" in snippet


def test_results_json_leaves_out_images_and_non_finite_numbers():
    from core.bench.results import Skipped, Status, Table1Row, to_json

    row = Table1Row(dataset="d", title="D", dims=[1, 2, 3], bits=8, source="s", tf="t", timings={},
                    fps={"post-ftb-off": float("inf"), "post-ftb-on": np.float32(2.5)}, paper_fps={},
                    image=np.zeros((2, 2, 4)))
    data = to_json(row)
    assert "image" not in data and data["status"] == "ok" and data["reason"] is None
    assert data["fps"] == {"post-ftb-off": None, "post-ftb-on": 2.5}
    assert json.loads(json.dumps(data)) == data
    assert to_json(Skipped(reason="why")) == {"status": "skipped", "reason": "why"}
    assert not Skipped(reason="why").ok and Skipped(reason="why").status is Status.SKIPPED


def test_metrics():
    a = np.zeros((2, 2, 4))
    b = np.full((2, 2, 4), 0.1)
    assert rmse(a, b) == pytest.approx(0.1)
    assert psnr(0.1) == pytest.approx(20.0)
    assert pareto_front([(1, 5), (2, 3), (3, 4), (4, 1)]) == [0, 1, 3]
    # crossing between 100 (err 0.04) and 400 (err 0.0025): log-log, exactly 200 for err 0.01
    assert samples_to_reach([100, 400, 800], [0.04, 0.0025, 0.002], 0.01) == pytest.approx(200.0)
    assert samples_to_reach([100, 400], [0.04, 0.02], 0.01) is None


def test_estimate_samples_follows_sharpness_and_mode():
    from core.bench.scenes import blobs, width_tf
    from core.sampling import estimate_samples
    from core.settings import RenderSettings

    volume = blobs((32, 32, 32))
    post = RenderSettings(classification="post", rays=1)
    preint = RenderSettings(classification="preint", rays=1)
    wide, sharp = width_tf(1 / 8), width_tf(1 / 128)
    assert estimate_samples(volume, sharp, post) > 2 * estimate_samples(volume, wide, post)
    assert estimate_samples(volume, sharp, post) > estimate_samples(volume, sharp, preint)
    assert estimate_samples(volume, sharp, post, 1e-3) > estimate_samples(volume, sharp, post, 1e-2)
    four = estimate_samples(volume, sharp, RenderSettings(classification="post", rays=4))
    assert four % 4 == 0
    with pytest.raises(ValueError):
        estimate_samples(volume, sharp, post, 0.0)


def test_render_samples_auto(tmp_path):
    out = tmp_path / "image.npy"
    proc = subprocess.run([sys.executable, "-m", "core", "render", "--samples", "auto", "--size", "24", "24",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    match = re.search(r"--samples auto: (\d+) samples per pixel", proc.stdout)
    assert match and int(match.group(1)) % 4 == 0  # a multiple of the default 4 rays
    assert np.load(out).shape == (24, 24, 4)
    bad = subprocess.run([sys.executable, "-m", "core", "render", "--samples", "many", "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "integer or 'auto'" in bad.stderr


def test_targets_take_the_worst_case_and_say_what_was_not_measured():
    from dataclasses import replace

    from core.bench.results import SkippedSection, Versus, VersusRow
    from core.bench.targets import evaluate

    def row(dataset, skipping, vtk_ms, post, preint):
        return VersusRow(dataset=dataset, title=dataset.title(), skipping=skipping, vtk_ms=vtk_ms,
                         frame_ms={"post": post, "preint": preint}, all_fetches_ms={"post": 10.0, "preint": 20.0},
                         ceiling_ms=8.0, fetches=1000)

    versus = Versus(size=[8, 8], samples=600, termination=0.998, repeats=1, settings="", vtk=None,
                    rows=[row("bucky", False, 10.0, 4.0, 4.0), row("daisy", False, 10.0, 4.0, 5.0),
                          row("daisy", True, 10.0, 2.0, 2.0)])
    # in their order: preint / VTK on Bucky, on Daisy with skipping, preint / post, of ceiling, phong
    targets = evaluate(versus, SkippedSection(reason="not run (--sections)"))
    assert [t.verdict for t in targets] == ["met", "met", "missed", "missed", "not measured"]
    assert targets[1].measured == 0.2 and targets[1].where == "Daisy, skipping on"
    assert targets[2].measured == 1.25 and targets[2].where == "Daisy, skipping off"  # the worst of three
    assert targets[3].measured == 0.4  # preint: ceiling 8 ms / 20 ms with the same fetches
    assert targets[4].where == "not run (--sections)"
    edge = replace(targets[2], measured=1.0504)  # printed as 1.05 it would read as met
    assert edge.verdict == "missed" and edge.measured_text() == "1.0504"
    versus.vtk = "VTK is not installed"
    versus.rows = [row("bucky", False, None, 4.0, 4.0)]
    judged = evaluate(versus, SkippedSection(reason="x"))
    assert judged[0].met is None and judged[0].where == "VTK is not installed"


def test_what_is_left_is_computed_for_missed_targets_only():
    from dataclasses import replace

    from core.bench.results import Breakdown, PartRow, SkippedSection, Versus, VersusRow
    from core.bench.targets import evaluate, what_is_left

    def row(dataset, skipping, preint):
        return VersusRow(dataset=dataset, title=dataset.title(), skipping=skipping, vtk_ms=10.0,
                         frame_ms={"post": 4.0, "preint": preint}, all_fetches_ms={"post": 10.0, "preint": 20.0},
                         ceiling_ms=8.0, fetches=1000)

    def part(dataset, classification, classify_ms):
        return PartRow(dataset=dataset, classification=classification, frame_ms=20.0, ceiling_ms=8.0,
                       skipping_ms=0.0, part_ms={"fetch": 10.0, "classification": classify_ms, "compositing": 2.0},
                       loop_ms=1.0, fixed_ms=0.5, interaction_ms=0.0)

    versus = Versus(size=[8, 8], samples=600, termination=0.998, repeats=1, settings="", vtk=None,
                    rows=[row("bucky", False, 7.0), row("daisy", True, 2.0)])
    breakdown = Breakdown(size=[8, 8], samples=600, repeats=1, settings="",
                          rows=[part("bucky", "post", 3.0), part("bucky", "preint", 5.0)])
    targets = evaluate(versus, SkippedSection(reason="x"))
    assert [t.verdict for t in targets][:4] == ["missed", "met", "missed", "missed"]
    missed_skipping = what_is_left([replace(targets[1], limit=0.15)], versus, breakdown)
    assert "lose 0.5 of its 2.0 ms; skipping leaves it 10% of the 20.0 ms" in missed_skipping[0]
    left = what_is_left(targets, versus, breakdown)
    assert len(left) == 3  # dense, preint / post, ceiling; the met Daisy target says nothing
    assert "lose 2.0 of its 7.0 ms" in left[0] and "0.80 of VTK's frame" in left[0]
    assert "classification 25%" in left[0]  # 5 of the breakdown's 20 ms
    assert "5.0 ms pre-integrated" in left[1] and "3.0 ms post-classified" in left[1]
    assert left[2].startswith("samples per second / the fetch ceiling's, Bucky: 60% of preint's frame")
    assert what_is_left(targets, versus, SkippedSection(reason="not run"))[0].endswith(
        "the breakdown did not measure this scene.")


THROWAWAY_SECTION = '''
from dataclasses import dataclass

from core.bench.results import Section
from core.bench.section import BenchSection


@dataclass(kw_only=True)
class Throwaway(Section):
    answer: int


def measure(ctx, done):
    return Throwaway(answer=42)


def text(result, results, charts_by_name):
    return f"The answer is {result.answer}.\\n"


SECTION = BenchSection(name="throwaway", number=99, title="A throwaway section", measure=measure, text=text,
                       summary=lambda result: [("Throwaway criterion", "everyone", str(result.answer))])
'''


def test_a_section_is_one_file(tmp_path, monkeypatch):
    """A section module dropped into core/bench/sections/ is run by name, written on the page
    (heading, text, summary row) and into results.json, with no other file touched."""
    from core.bench import report, sections
    from core.bench.results import Machine, Meta, Results
    from core.bench.section import names, registered

    extra = tmp_path / "more_sections"
    extra.mkdir()
    (extra / "zz_throwaway.py").write_text(THROWAWAY_SECTION)
    monkeypatch.setattr(sections, "__path__", [*sections.__path__, str(extra)])
    registered.cache_clear()
    try:
        assert names()[-1] == "throwaway" and "table1" in names()
        section = registered()[-1]
        machine = Machine(cpu="cpu", cores=1, os="os", python="3", gl_renderer="gl", gl_version="4.5",
                          gl_vendor="v", software_renderer=True, timing_method="wall", packages={})
        results = Results(meta=Meta(command="python -m core bench", level="smoke", paper_size=False, date="today",
                                    config={}, wall_s=1.0),
                          errors={}, machine=machine, sections={"throwaway": section.measure(None, {})}, notes=[],
                          unconverged_references=[])
        report.write_report(results, tmp_path / "docs")
    finally:
        registered.cache_clear()
        sys.modules.pop("core.bench.sections.zz_throwaway", None)
    md = (tmp_path / "docs" / "BENCHMARKS.md").read_text()
    assert "## 99. A throwaway section\n_Lighting: unlit" in md and "The answer is 42." in md
    assert "| Throwaway criterion | everyone | 42 |" in md
    assert "_Table 1 was not measured in this run: not run._" in md  # the sections this run did not hold
    data = json.loads((tmp_path / "docs" / "bench" / "results.json").read_text())
    assert data["throwaway"] == {"status": "ok", "reason": None, "wall_s": None, "answer": 42}
    assert "table1" not in data and list(data)[:3] == ["meta", "errors", "machine"]
