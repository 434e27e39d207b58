"""How big each run is. Three levels: full (the committed docs), quick (a few minutes) and
smoke (the test suite's check that every output is written; its numbers mean nothing).
--paper-size puts every timed frame at the paper's 512 x 512 with more repeats (for a real GPU).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..settings import RenderSettings

PAPER_SIZE = (512, 512)
PAPER_RAYS, PAPER_SAMPLES = 5, 600  # 5 rays x 120 samples per pixel (PAPER.md section 8)
# Converged float64 references (core.reference): the tolerance is core.reference's default;
# thin TF peaks need many steps to converge, and its default cap (16384) is too low for 1/1024.
REFERENCE_TOLERANCE = 2e-4
REFERENCE_MAX_STEPS = 65536
# The side-by-side with VTK's GPU ray caster (core/bench/peer_vtk.py): one unjittered ray
# per pixel, PAPER_SAMPLES along the diagonal, early termination at VERSUS_TERMINATION, perspective.
VERSUS_SIZE = (256, 256)
VERSUS_TERMINATION = 0.998
# Lighting: every bench frame is unlit unless its section says otherwise (the shading section).
BENCH_SHADING = "none"
# How close --samples auto must land to the measured minimum to count as "within" (section 7).
ESTIMATE_CLOSE, ESTIMATE_ROUGH = 1.5, 2.0


@dataclass(frozen=True)
class BenchConfig:
    level: str
    # Table 1
    table1_size: tuple[int, int]
    table1_repeats: int
    table1_datasets: tuple[str, ...]
    # accuracy against time
    accuracy_scenes: tuple[str, ...]  # dataset keys; each with its own TF
    accuracy_size: tuple[int, int]  # error is measured here (the reference's cost)
    timing_size: tuple[int, int]  # frame time is measured here
    timing_repeats: int
    samples: tuple[int, ...]
    post_extra_samples: tuple[int, ...]  # post only: how far it has to go to match preint
    accuracy_modes: tuple[tuple[str, str], ...]
    # stability
    stability_size: tuple[int, int]
    widths: tuple[float, ...]
    extinctions: tuple[float, ...]
    step_samples: tuple[int, ...]
    failure_catalogue: bool  # measure the failure catalogue (tests/test_bench_regressions.py does anyway)
    # --samples auto on scenes its constants were not fitted to: the stability volume's peaks
    check_widths: tuple[float, ...]
    check_samples: tuple[int, ...]
    # TF editing, ceiling, peer
    edit_table_sizes: tuple[int, ...]
    edit_repeats: int
    ceiling_datasets: tuple[str, ...]
    versus_size: tuple[int, int] = VERSUS_SIZE
    peer: bool = True
    paper_size: bool = False
    warmup: int = 1
    adaptive_repeats: int = 7  # the adaptive-steps section's frames are short: more repeats, less noise

    def with_paper_size(self) -> BenchConfig:
        return replace(self, table1_size=PAPER_SIZE, timing_size=PAPER_SIZE, paper_size=True,
                       table1_repeats=max(self.table1_repeats, 10), timing_repeats=max(self.timing_repeats, 5),
                       edit_repeats=max(self.edit_repeats, 5))


def render_settings(**fields) -> RenderSettings:
    """Every bench frame's settings are made here: the fields a section names, the rest the
    renderer's defaults, except the lighting: BENCH_SHADING (unlit) unless a section names one
    (the shading section passes its Shading to the renderer itself)."""
    return RenderSettings(**{"shading": BENCH_SHADING, **fields})


def side_by_side_settings(classification: str, empty_skipping: bool = False,
                   termination: float = VERSUS_TERMINATION) -> RenderSettings:
    """The side-by-side's rays: one unjittered ray per pixel, PAPER_SAMPLES along the diagonal, FTB, no
    coherence (the side-by-side with VTK; the breakdown with termination 1, no early end)."""
    return render_settings(classification=classification, compositing="ftb", rays=1, samples=PAPER_SAMPLES,
                           jitter=False, coherence=False, termination=termination, empty_skipping=empty_skipping)


ALL_MODES = (("post", "exp"), ("preint", "exp"), ("preint-approx", "exp"),
             ("post", "taylor"), ("preint", "taylor"), ("preint-approx", "taylor"))
ALL_DATASETS = ("bucky", "daisy", "engine", "bonsai", "bunny", "orange")

FULL = BenchConfig(
    level="full",
    table1_size=PAPER_SIZE, table1_repeats=7, table1_datasets=ALL_DATASETS,
    accuracy_scenes=("bucky", "daisy", "engine", "bonsai", "bunny", "orange"), accuracy_size=(64, 64),
    timing_size=(256, 256), timing_repeats=5,
    samples=(16, 32, 64, 128, 256, 512, 600, 1024, 2048, 4096), post_extra_samples=(8192, 16384),
    accuracy_modes=ALL_MODES,
    stability_size=(48, 48),
    widths=(1 / 4, 1 / 8, 1 / 16, 1 / 32, 1 / 64, 1 / 128, 1 / 256, 1 / 512, 1 / 1024),
    extinctions=(0.01, 0.03, 0.1, 0.3, 0.6, 0.9, 0.99, 0.999),
    step_samples=(8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384),
    failure_catalogue=True,
    check_widths=(1 / 8, 1 / 32, 1 / 128),
    check_samples=(16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384),
    edit_table_sizes=(256, 1024), edit_repeats=3,
    ceiling_datasets=("bucky", "daisy", "engine", "orange"),
)

QUICK = BenchConfig(
    level="quick",
    table1_size=(256, 256), table1_repeats=3,
    table1_datasets=("bucky", "daisy", "engine", "bonsai", "orange"),
    accuracy_scenes=("bucky",), accuracy_size=(40, 40), timing_size=(128, 128), timing_repeats=2,
    samples=(16, 64, 256, 600, 1024, 4096), post_extra_samples=(16384,),
    accuracy_modes=(("post", "exp"), ("preint", "exp"), ("preint-approx", "exp"), ("preint", "taylor")),
    stability_size=(32, 32),
    widths=(1 / 4, 1 / 32, 1 / 256, 1 / 1024), extinctions=(0.01, 0.3, 0.9, 0.999),
    step_samples=(8, 64, 512, 4096, 16384),
    failure_catalogue=True,
    check_widths=(1 / 8, 1 / 32), check_samples=(16, 64, 256, 1024, 4096, 16384),
    edit_table_sizes=(256, 1024), edit_repeats=2,
    ceiling_datasets=("bucky", "orange"), adaptive_repeats=5,
)

SMOKE = replace(
    QUICK, level="smoke", table1_size=(64, 64), table1_repeats=1, table1_datasets=("bucky", "orange"),
    accuracy_size=(24, 24), timing_size=(64, 64), timing_repeats=1, samples=(16, 128, 600),
    post_extra_samples=(2048,), stability_size=(16, 16), widths=(1 / 8, 1 / 256),
    extinctions=(0.1, 0.999), step_samples=(16, 1024), failure_catalogue=False,
    check_widths=(1 / 32,), check_samples=(64, 1024, 16384), edit_table_sizes=(256,), edit_repeats=1,
    ceiling_datasets=("bucky",), versus_size=(32, 32), adaptive_repeats=1,
)

LEVELS = {"full": FULL, "quick": QUICK, "smoke": SMOKE}
