"""Section 4: transfer-function editing. After an edit the 1D table is re-uploaded and the
pre-integration table rebuilt on the GPU (preint) or the two integral functions recomputed
(preint-approx); how long that takes, for 256^2 and 1024^2 tables, relative to one frame."""

from __future__ import annotations

import statistics

from ..transfer import ControlPoint, TransferFunction
from .context import BenchContext
from .table1 import paper_settings
from .timing import FrameJob, time_one

FRAME_DATASETS = ("daisy", "engine", "orange", "bucky")  # the first one present sets the frame


def _edited(tf: TransferFunction, i: int) -> TransferFunction:
    """The TF with its brightest point nudged: a new table key, the same image cost."""
    points = list(tf.points)
    k = max(range(len(points)), key=lambda j: points[j].alpha)
    p = points[k]
    points[k] = ControlPoint(p.s, p.color, max(0.0, min(1.0, p.alpha - 1e-3 * (i + 1))))
    return TransferFunction(points, unit=tf.unit, name=f"{tf.name} (edit {i})")


def _table_ms(rc, tf, unit, step, settings) -> tuple[float, float]:
    """GPU time of the pre-integration table build, and wall time of the whole edit (1D upload,
    table build) as the application sees it."""
    wall = rc.build_tables(tf, unit, step, settings)
    return rc.last_table_ms, wall


def _integral_ms(rc, tf, unit, step, settings) -> float:
    return rc.build_tables(tf, unit, step, settings.replace(classification="preint-approx"))


def run(ctx: BenchContext) -> dict:
    cfg, rc = ctx.config, ctx.raycaster
    ds = next((d for k in FRAME_DATASETS if (d := ctx.dataset(k)) is not None), None)
    if ds is None:
        return {"skipped": "no dataset available"}
    rows = []
    with ctx.progress(len(cfg.edit_table_sizes) * (3 * cfg.edit_repeats + 1 + cfg.warmup + cfg.table1_repeats),
                      "TF editing") as bar:
        for n in cfg.edit_table_sizes:
            settings = paper_settings("preint", "ftb", True).replace(table_size=n)
            unit = ds.tf_solid.resolve_unit(ds.volume.default_unit)
            step = settings.step(ds.volume.diagonal)
            gpu, wall, approx = [], [], []
            for i in range(cfg.edit_repeats):
                g, w = _table_ms(rc, _edited(ds.tf_solid, 2 * i), unit, step, settings)
                gpu.append(g)
                wall.append(w)
                bar.update(2)
                approx.append(_integral_ms(rc, _edited(ds.tf_solid, 2 * i + 1), unit, step, settings))
                bar.update()
            frame = time_one(rc, cfg.table1_size, FrameJob(n, ds.volume, ds.tf_solid, ds.camera, settings),
                             cfg.table1_repeats, cfg.warmup, bar.update)
            bar.update()
            table_ms = statistics.median(gpu)
            rows.append({"table_size": n, "table_ms": table_ms, "edit_wall_ms": statistics.median(wall),
                         "approx_ms": statistics.median(approx), "frame_ms": frame.median_ms,
                         "table_over_frame": table_ms / frame.median_ms,
                         "approx_over_frame": statistics.median(approx) / frame.median_ms})
    return {"dataset": ds.spec.key, "title": ds.spec.title, "size": list(cfg.table1_size),
            "frame_settings": "preint, FTB, coherence on, 5 rays x 120 samples", "repeats": cfg.edit_repeats,
            "rows": rows}
