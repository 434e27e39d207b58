"""Section 5: the ceiling. A shader that only fetches the 3D texture along the renderer's rays
(raycast.glsl's FETCH_ONLY variant: same rays, same segment boundaries, same fetch count)
gives the samples per second no classification can beat on this machine; each classification's
samples per second is then a fraction of it. Both run without early termination, coherence or
empty-space skipping, so they fetch exactly the same samples; the count is read back from the
ceiling shader's output rather than estimated."""

from __future__ import annotations

import statistics

import numpy as np

from ..gpu.raycaster import _set_uniforms, _write_uniform, subpixel_offsets
from ..settings import MAX_SAMPLES, RenderSettings
from .config import PAPER_RAYS, PAPER_SAMPLES
from .context import BenchContext
from .timing import FrameJob, time_interleaved

CLASSIFICATIONS = ("post", "preint", "preint-approx")
CEILING_DEFINES = ("CLASSIFICATION_POST", "COMPOSITING_FTB", "FETCH_ONLY")


def same_fetches(classification: str) -> RenderSettings:
    """The paper's rays and samples, with everything that skips fetches switched off."""
    return RenderSettings(classification=classification, rays=PAPER_RAYS, samples=PAPER_SAMPLES, jitter=True,
                          coherence=False, termination=1.0, empty_skipping=False)


def _ceiling_frame(rc, fbo, volume, camera, settings: RenderSettings) -> float:
    program = rc._program("raycast", CEILING_DEFINES)
    texture, _ = rc._volume_texture(volume)
    texture.use(0)
    width, height = fbo.size
    diagonal = volume.diagonal
    step = max(settings.step(diagonal), diagonal / MAX_SAMPLES)  # as Raycaster.render_to
    _set_uniforms(program, {"u_volume": 0, "u_depth": 3, "u_extent": tuple(volume.extent),
                            "u_viewport": (float(width), float(height)), "u_step": step,
                            "u_rays": settings.rays, "u_max_segments": int(np.ceil(diagonal / step)) + 2,
                            "u_jitter": settings.jitter})
    for name, value in camera.ray_coefficients(width, height).items():
        _write_uniform(program, "u_" + name, value)
    _write_uniform(program, "u_subpixel", subpixel_offsets(settings.rays, settings.jitter))
    fbo.use()
    rc.ctx.disable(rc._mgl.BLEND | rc._mgl.DEPTH_TEST)
    return rc._timed_draw(program)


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
                ms = _ceiling_frame(rc, fbo, ds.volume, ds.camera, settings)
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
