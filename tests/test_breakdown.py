"""The bench's breakdown (core/bench/breakdown.py): every ABLATE_* build (core/bench/shaders/
march_hooks.glsl) compiles and takes its part out (the image changes), and a run reports each
part of a frame."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from core.bench import breakdown
from core.bench.config import SMOKE
from core.bench.context import BenchContext
from core.bench.datasets import BY_KEY, Dataset, transfer_function
from core.bench.instrumentation import instrumented, read_target
from core.bench.scenes import blobs
from core.camera import default_camera
from core.request import make_request

SIZE = (16, 16)


def stand_in(key: str) -> Dataset:
    volume = blobs((24, 24, 24))
    tf = transfer_function(key, solid=True)
    return Dataset(BY_KEY[key], volume, tf, default_camera(volume.extent), "test stand-in", tf)


def frame(gl, dataset, settings, defines=()) -> np.ndarray:
    fbo = gl.target(SIZE)
    gl.draw_request(fbo, make_request(dataset.volume, dataset.tf_solid, dataset.camera, settings),
                    instrumentation=instrumented(*defines) if defines else None)
    return read_target(fbo)


def test_each_ablation_takes_its_part_out(gl):
    dataset = stand_in("bucky")
    settings = breakdown.breakdown_settings("preint").replace(samples=64)
    full = frame(gl, dataset, settings)
    assert full.max() > 0.05
    for part, defines in breakdown.ABLATIONS.items():
        assert np.abs(frame(gl, dataset, settings, defines) - full).max() > 1e-3, part


def test_run_reports_every_part(gl, monkeypatch):
    monkeypatch.setattr(breakdown, "SAMPLES", 32)
    ctx = BenchContext(replace(SMOKE, timing_size=SIZE, timing_repeats=1), gl, {}, progress_enabled=False)
    monkeypatch.setattr(ctx, "dataset", stand_in)
    result = breakdown.run(ctx)
    assert result.ok and len(result.rows) == len(breakdown.DATASETS) * len(breakdown.CLASSIFICATIONS)
    for row in result.rows:
        assert row.frame_ms > 0 and row.ceiling_ms > 0 and set(row.part_ms) == {"fetch", "classification",
                                                                                 "compositing"}
        # every figure measured (the rest, interaction_ms, is the remainder by definition, and
        # smoke-sized frames are too short for bounds on the parts: what each ablation removes
        # is tested on the images and the fetch counts above)
        assert all(np.isfinite([*row.part_ms.values(), row.loop_ms, row.fixed_ms, row.interaction_ms]))
        assert set(row.other_form_ms) == set(breakdown.OTHER_FORMS) and min(row.other_form_ms.values()) > 0
    assert set(result.fixed.ours_other_form_draw_ms) == set(breakdown.OTHER_FORMS)
    assert "fetch" in breakdown.format_rows(result)
