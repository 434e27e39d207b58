"""Section 12: cuts. The error against samples of a tilted clip plane through Bucky with a
sharp transfer function, cut and uncut, post and preint, each against the converged float64
reference with the same cut (an exact cut is as accurate as the uncut volume); and what a crop
costs: an octant crop and a crop of the whole box against the uncropped frame, timed
interleaved, with their volume fetches (the COUNT_WORK build)."""

from __future__ import annotations

import numpy as np

from ..cuts import ClipPlane, CutBox, Cuts
from ..request import make_request
from ..transfer import ControlPoint, TransferFunction, peak
from .config import render_settings
from .context import BenchContext
from .instrumentation import FETCHES, work_counts
from .metrics import rmse
from .modes import EXACT_TEXT, exact_settings
from .references import RefJob
from .results import CropTiming, CutPoint, CutsSection, Section, SkippedSection
from .timing import FrameJob, time_interleaved

DATASET = "bucky"
# the clip plane through the box's centre, tilted against every axis, its kept side away from
# the dataset's camera (so the rays enter the material through the cut)
PLANE_NORMAL = (-0.35, 0.25, -1.0)
# one thin, nearly opaque shell at Bucky's shell value: where a cut shows rings
SHELL, SHELL_WIDTH, SHELL_COLOUR, SHELL_ALPHA = 0.7, 0.02, (1.0, 0.6, 0.2), 0.8
MAX_SAMPLES = 1024  # the level's sample counts up to this
CLASSIFICATIONS = ("post", "preint")
TIMING_SAMPLES = 512
CLASSIFICATION_OF_TIMING = "preint"


def sharp_tf() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (0, 0, 0), 0.0), *peak(SHELL, SHELL_WIDTH, SHELL_COLOUR, SHELL_ALPHA),
                             ControlPoint(1.0, (0, 0, 0), 0.0)], name=f"{DATASET}:sharp shell")


def tilted_plane(extent) -> Cuts:
    return Cuts(planes=(ClipPlane(tuple(np.asarray(extent) / 2.0), PLANE_NORMAL),))


def crops(extent) -> dict[str, Cuts]:
    """The crops timed against the uncropped frame: one octant, the whole box (which removes
    nothing: the ray caster drops it, Cuts.within) and nearly the whole box (which the cut
    variant marches: what a crop's intervals cost)."""
    return {"none": Cuts(),
            "octant": Cuts(crops=(CutBox.from_fractions((0, 0, 0), (0.5, 0.5, 0.5), extent),)),
            "whole box": Cuts(crops=(CutBox.from_fractions((0, 0, 0), (1, 1, 1), extent),)),
            "1% in from each face": Cuts(crops=(CutBox.from_fractions((0.01,) * 3, (0.99,) * 3, extent),))}


def run(ctx: BenchContext) -> Section:
    cfg, rc = ctx.config, ctx.raycaster
    dataset = ctx.dataset(DATASET)
    if dataset is None:
        return SkippedSection(reason=f"{DATASET} could not be loaded: {ctx.skip_reason(DATASET)}")
    volume, camera, tf = dataset.volume, dataset.camera, sharp_tf()
    plane = tilted_plane(volume.extent)
    jobs = {cut: RefJob(volume, tf, camera, cfg.accuracy_size, cuts=plane if cut else Cuts()) for cut in (False, True)}
    unconverged = len(ctx.refs.unconverged)
    ctx.refs.prefetch(list(jobs.values()))
    samples = [n for n in cfg.samples if n <= MAX_SAMPLES]
    points = []
    for cut, job in jobs.items():
        reference = ctx.refs.get(job)
        for classification in CLASSIFICATIONS:
            for n in samples:
                request = make_request(volume, tf, camera, exact_settings(classification, "exp", n), cuts=job.cuts)
                points.append(CutPoint(samples=n, classification=classification, cut=cut,
                                       rmse=rmse(rc.render_request(request, cfg.accuracy_size), reference)))
    settings = render_settings(classification=CLASSIFICATION_OF_TIMING, samples=TIMING_SAMPLES, empty_skipping=True)
    by_crop = crops(volume.extent)
    frame_jobs = [FrameJob(name, volume, dataset.tf_solid or dataset.tf, camera, settings, cuts)
                  for name, cuts in by_crop.items()]
    with ctx.progress(len(frame_jobs) * (cfg.warmup + cfg.timing_repeats), "cuts") as bar:
        timings = time_interleaved(rc, cfg.timing_size, frame_jobs, cfg.timing_repeats, cfg.warmup, bar.update)
    fetches = {job.key: float(work_counts(rc, make_request(volume, job.tf, camera, settings, cuts=job.cuts),
                                          cfg.accuracy_size)[..., FETCHES].sum()) for job in frame_jobs}
    full_ms = timings["none"].median_ms
    timed = [CropTiming(crop=job.key, frame_ms=timings[job.key].median_ms, ratio=timings[job.key].median_ms / full_ms,
                        fetch_ratio=fetches[job.key] / fetches["none"]) for job in frame_jobs]
    point = plane.planes[0]
    return CutsSection(dataset=DATASET, title=dataset.spec.title, tf=tf.name, plane=[*point.point, *point.normal],
                       size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size), repeats=cfg.timing_repeats,
                       settings=EXACT_TEXT, timing_settings=f"{CLASSIFICATION_OF_TIMING}, {TIMING_SAMPLES} samples, "
                       f"{settings.rays} rays, empty skipping on, the timing sections' TF "
                       f"({(dataset.tf_solid or dataset.tf).name})",
                       points=points, crops=timed, reference_converged=len(ctx.refs.unconverged) == unconverged)
