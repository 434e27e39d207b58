"""Section 5: the ceiling. A shader that only fetches the 3D texture along the renderer's rays
(core/bench/shaders/ceiling.glsl: the ray caster's ray code, same segment boundaries, same fetch count)
gives the samples per second no classification can beat on this machine; each classification's
samples per second is then a fraction of it. Both run without early termination, coherence or
empty-space skipping, so they fetch exactly the same samples; the count is read back from the
ceiling shader's output rather than estimated."""

from __future__ import annotations

import statistics

import numpy as np

from ..settings import RenderSettings
from .config import PAPER_RAYS, PAPER_SAMPLES, render_settings
from .context import BenchContext
from .instrumentation import PROGRAMS
from .timing import FrameJob, time_interleaved

CLASSIFICATIONS = ("post", "preint", "preint-approx")
CEILING_PROGRAM = "ceiling"


def same_fetches(classification: str) -> RenderSettings:
    """The paper's rays and samples, with everything that skips fetches switched off."""
    return render_settings(classification=classification, rays=PAPER_RAYS, samples=PAPER_SAMPLES, jitter=True,
                          coherence=False, termination=1.0, empty_skipping=False)


def ceiling_frame(rc, fbo, volume, camera, settings: RenderSettings) -> float:
    """One draw of the ceiling program with the ray caster's rays; its time in ms."""
    return rc.draw_program(fbo, CEILING_PROGRAM, volume, camera, settings, PROGRAMS)


def fetch_count(fbo) -> int:
    pixels = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(-1, 4)
    return int(np.round(pixels[:, 1].astype(np.float64).sum()))


def run(ctx: BenchContext) -> dict:
    cfg, rc = ctx.config, ctx.raycaster
    size = cfg.table1_size
    fbo = rc.target(size)
    rows = []
    keys = list(cfg.ceiling_datasets)
    per = (1 + len(CLASSIFICATIONS)) * (cfg.warmup + cfg.table1_repeats)
    with ctx.progress(len(keys) * per, "ceiling") as bar:
        for key in keys:
            ds = ctx.dataset(key)
            if ds is None:
                rows.append({"dataset": key, "skipped": ctx.skip_reason(key)})
                bar.update(per)
                continue
            settings = same_fetches("post")
            times = []
            for i in range(cfg.warmup + cfg.table1_repeats):
                ms = ceiling_frame(rc, fbo, ds.volume, ds.camera, settings)
                if i >= cfg.warmup:
                    times.append(ms)
                bar.update()
            count = fetch_count(fbo)
            ceiling_ms = statistics.median(times)
            jobs = [FrameJob(c, ds.volume, ds.tf_solid, ds.camera, same_fetches(c)) for c in CLASSIFICATIONS]
            timings = time_interleaved(rc, size, jobs, cfg.table1_repeats, cfg.warmup, bar.update)
            ceiling_rate = count / (ceiling_ms * 1e-3)
            modes = {c: {"frame_ms": t.median_ms, "samples_per_s": count / (t.median_ms * 1e-3),
                         "fraction": (count / (t.median_ms * 1e-3)) / ceiling_rate} for c, t in timings.items()}
            rows.append({"dataset": key, "title": ds.spec.title, "fetches": count, "ceiling_ms": ceiling_ms,
                         "ceiling_samples_per_s": ceiling_rate, "modes": modes})
    return {"size": list(size), "rays": PAPER_RAYS, "samples": PAPER_SAMPLES, "repeats": cfg.table1_repeats,
            "settings": "5 rays x 120 samples, jitter on; no early termination, coherence or empty skipping",
            "rows": rows}
