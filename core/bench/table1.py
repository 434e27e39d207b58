"""Section 1: the paper's Table 1 in its layout. Frames per second for post / pre-integrated x
front-to-back / back-to-front x coherence off / on, 5 rays x 120 samples per pixel, on each
dataset; the paper's GeForce 560 figures beside ours, and the ratios that carry over from one
machine to another."""

from __future__ import annotations

import math

from ..settings import RenderSettings
from .config import PAPER_RAYS, PAPER_SAMPLES, PAPER_SIZE, render_settings
from .context import BenchContext
from .results import Ratio, RatioOnDataset, SkippedDataset, Table1, Table1Row
from .timing import FrameJob, time_interleaved

CLASSIFICATIONS = ("post", "preint")
COMPOSITINGS = ("ftb", "btf")
COHERENCE = (False, True)


def paper_settings(classification: str, compositing: str, coherence: bool,
                   empty_skipping: bool = False) -> RenderSettings:
    """The paper's configuration: 5 jittered rays per pixel, at most 120 segments each, early
    termination at 0.99 in FTB; no brick empty-space skipping (the paper had none: coherence
    is its way of skipping empty space), unless asked for."""
    return render_settings(classification=classification, compositing=compositing, coherence=coherence,
                          rays=PAPER_RAYS, samples=PAPER_SAMPLES, jitter=True, empty_skipping=empty_skipping)


def mode_key(classification: str, compositing: str, coherence: bool) -> str:
    return f"{classification}-{compositing}-{'on' if coherence else 'off'}"


# Ours only, beside the paper's eight: the shipped default on top of the paper's best mode.
EXTRA = {"preint-ftb-on+skip": ("pre-int FTB, coherence + empty-space skipping",
                                paper_settings("preint", "ftb", True, empty_skipping=True))}
THUMBNAIL = (192, 192)


def run(ctx: BenchContext) -> Table1:
    cfg = ctx.config
    rows = []
    modes = [(c, m, h) for c in CLASSIFICATIONS for m in COMPOSITINGS for h in COHERENCE]
    present = list(cfg.table1_datasets)
    per = (len(modes) + len(EXTRA)) * (cfg.warmup + cfg.table1_repeats)
    frames = len(present) * per
    with ctx.progress(frames, "table 1") as bar:
        for key in present:
            ds = ctx.dataset(key)
            if ds is None:
                rows.append(SkippedDataset(dataset=key, reason=ctx.skip_reason(key)))
                bar.update(per)
                continue
            tf = ds.tf_solid
            jobs = [FrameJob(mode_key(*m), ds.volume, tf, ds.camera, paper_settings(*m)) for m in modes]
            jobs += [FrameJob(k, ds.volume, tf, ds.camera, s) for k, (_, s) in EXTRA.items()]
            timings = time_interleaved(ctx.raycaster, cfg.table1_size, jobs, cfg.table1_repeats, cfg.warmup,
                                       bar.update)
            spec = ds.spec
            rows.append(Table1Row(
                dataset=key, title=spec.title, dims=list(spec.dims), bits=spec.bits, source=ds.source, tf=tf.name,
                timings={k: t.to_dict() for k, t in timings.items()},
                fps={k: t.fps for k, t in timings.items()},
                paper_fps={mode_key(c, m, h): spec.paper_fps[(c, m)][int(h)] for c, m, h in modes},
                # what the dataset looks like (for the gallery; not in the JSON)
                image=ctx.raycaster.render(ds.volume, tf, ds.camera, THUMBNAIL, paper_settings("preint", "ftb", True)),
            ))
            del ds, jobs
            if spec.full_only:
                ctx.forget(key)  # ~190 MB: not kept for later sections
    return Table1(size=list(cfg.table1_size), rays=PAPER_RAYS, samples=PAPER_SAMPLES, repeats=cfg.table1_repeats,
                  warmup=cfg.warmup, paper_size=tuple(cfg.table1_size) == PAPER_SIZE, rows=rows,
                  ratios=ratios([r for r in rows if isinstance(r, Table1Row)]))


# -- the ratios that carry over ----------------------------------------------------------------
RATIOS = {
    # name: (what it compares, pairs of (numerator mode, denominator mode))
    "preint_over_post": ("pre-integrated / post fps",
                         [(mode_key("preint", m, h), mode_key("post", m, h)) for m in COMPOSITINGS for h in COHERENCE]),
    "coherence_on_over_off": ("coherence on / off fps",
                              [(mode_key(c, m, True), mode_key(c, m, False)) for c in CLASSIFICATIONS for m in COMPOSITINGS]),
    "ftb_over_btf": ("front-to-back / back-to-front fps",
                     [(mode_key(c, "ftb", h), mode_key(c, "btf", h)) for c in CLASSIFICATIONS for h in COHERENCE]),
}


def geomean(values: list[float]) -> float:
    return math.exp(sum(math.log(v) for v in values) / len(values)) if values else float("nan")


def ratios(rows: list[Table1Row]) -> dict[str, Ratio]:
    """Each ratio per dataset (geometric mean of its four pairs) and over all datasets, for our
    figures and the paper's."""
    out = {}
    for name, (what, pairs) in RATIOS.items():
        per = {}
        for r in rows:
            ours = [r.fps[a] / r.fps[b] for a, b in pairs]
            paper = [r.paper_fps[a] / r.paper_fps[b] for a, b in pairs]
            per[r.dataset] = RatioOnDataset(ours=geomean(ours), paper=geomean(paper),
                                            ours_pairs=dict(zip([a for a, _ in pairs], ours, strict=True)),
                                            paper_pairs=dict(zip([a for a, _ in pairs], paper, strict=True)))
        out[name] = Ratio(what=what, per_dataset=per, ours=geomean([v.ours for v in per.values()]),
                          paper=geomean([v.paper for v in per.values()]))
    return out
