"""The headline: error against frame time for VTK's GPU ray caster and our post, preint and
adaptive preint, on the scenes of adaptive pre-integration (Bucky with a sharp and a soft
two-peak transfer function, Daisy with its haze and shell), every frame of every scene timed
interleaved round-robin in one run; and the time at VTK's quality, the frame time at which each
of our modes reaches VTK's error at VTK_SAMPLES, as a ratio to VTK's frame there."""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable

from ..settings import RenderSettings
from .adaptive_preint import scenes
from .config import VERSUS_TERMINATION, render_settings
from .context import BenchContext
from .metrics import rmse
from .peer_vtk import VTKError, VTKProcess, vtk_missing
from .references import RefJob
from .results import Headline, HeadlinePoint, HeadlineScene, Status
from .timing import FrameJob, frame_of, time_rounds

VTK_SAMPLES = 600  # VTK's quality: its error at the side-by-side's sample count
SAMPLES = {"VTK": (150, 300, 600, 1200), "post": (64, 128, 256, 600, 1200),
           "preint": (32, 64, 128, 256, 600), "adaptive preint": (32, 64, 128, 256, 600)}
SMOKE_SAMPLES = {"VTK": (VTK_SAMPLES,), "post": (64, 600), "preint": (32, 128), "adaptive preint": (32, 128)}
OURS = ("post", "preint", "adaptive preint")
SETTINGS_TEXT = (f"1 ray per pixel, no jitter, FTB, early termination at {VERSUS_TERMINATION} (VTK its own), "
                 f"no coherence, no empty skipping, unlit")


def headline_settings(renderer: str, samples: int) -> RenderSettings:
    """Our side of the headline: the side-by-side's rays at ``samples``, adaptive or not."""
    classification = "post" if renderer == "post" else "preint"
    return render_settings(classification=classification, compositing="ftb", rays=1, samples=samples, jitter=False,
                           coherence=False, termination=VERSUS_TERMINATION, empty_skipping=False,
                           adaptive_preint=renderer == "adaptive preint")


def time_at_error(curve: list[HeadlinePoint], target: float) -> tuple[float | None, bool]:
    """The frame time where ``curve`` (by samples) first reaches ``target`` error, interpolated
    log-log between the points on either side; (the first point's time, True) where its first
    point is already there, (None, False) where no point is."""
    if not curve:
        return None, False
    if curve[0].rmse <= target:
        return curve[0].frame_ms, True
    for before, after in zip(curve, curve[1:], strict=False):
        if after.rmse <= target < before.rmse:
            share = (math.log(before.rmse) - math.log(target)) / (math.log(before.rmse) - math.log(after.rmse))
            return math.exp(math.log(before.frame_ms) + share * (math.log(after.frame_ms) -
                                                                 math.log(before.frame_ms))), False
    return None, False


def run(ctx: BenchContext) -> Headline:
    cfg, rc = ctx.config, ctx.raycaster
    samples = SMOKE_SAMPLES if cfg.level == "smoke" else SAMPLES
    todo = scenes(ctx)
    why_no_vtk = vtk_missing(ctx)
    result = Headline(size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size), repeats=cfg.timing_repeats,
                      settings=SETTINGS_TEXT, vtk_samples=VTK_SAMPLES, vtk=why_no_vtk, scenes=[])
    if not todo:
        result.status, result.reason = Status.SKIPPED, "neither Bucky nor Daisy could be loaded"
        return result
    ctx.refs.prefetch([RefJob(sc.volume, sc.tf, sc.camera, cfg.accuracy_size) for sc in todo])
    fbo = rc.target(cfg.timing_size)
    frames: dict[Hashable, Callable[[], float]] = {}
    errors: dict[Hashable, float] = {}
    with VTKProcess() as vtk:
        for index, sc in enumerate(todo):
            reference = ctx.refs.get(RefJob(sc.volume, sc.tf, sc.camera, cfg.accuracy_size))
            for renderer in OURS:
                for n in samples[renderer]:
                    job = FrameJob((index, renderer, n), sc.volume, sc.tf, sc.camera, headline_settings(renderer, n))
                    frames[job.key] = frame_of(rc, fbo, job)
                    image = rc.render(sc.volume, sc.tf, sc.camera, cfg.accuracy_size, job.settings)
                    errors[job.key] = rmse(image, reference, slice(0, 3))
            if result.vtk is None:
                try:
                    for n in samples["VTK"]:
                        step = sc.volume.diagonal / n
                        name = f"{index}:{n}"
                        vtk.open("error " + name, sc.volume, sc.tf, sc.camera, tuple(cfg.accuracy_size), step)
                        errors[(index, "VTK", n)] = rmse(vtk.read("error " + name), reference, slice(0, 3))
                        vtk.close("error " + name)
                        vtk.open(name, sc.volume, sc.tf, sc.camera, tuple(cfg.timing_size), step)
                        frames[(index, "VTK", n)] = lambda name=name: vtk.frame(name)
                except VTKError as e:
                    result.vtk = f"VTK could not render here: {e}"
                    frames = {k: f for k, f in frames.items() if k[1] != "VTK"}
        with ctx.progress(len(frames) * (cfg.warmup + cfg.timing_repeats), "headline") as bar:
            timings = time_rounds(frames, cfg.timing_repeats, cfg.warmup, bar.update)
    for index, sc in enumerate(todo):
        points = [HeadlinePoint(renderer=renderer, samples=n, rmse=errors[key], frame_ms=timing.median_ms)
                  for key, timing in timings.items() if key[0] == index for _, renderer, n in [key]]
        scene = HeadlineScene(dataset=sc.key, title=sc.title, tf=sc.tf.name, points=points)
        vtk_point = next((p for p in scene.curve("VTK") if p.samples == VTK_SAMPLES), None)
        if vtk_point is not None:
            scene.vtk_quality, scene.vtk_quality_ms = vtk_point.rmse, vtk_point.frame_ms
            for renderer in OURS:
                ms, first = time_at_error(scene.curve(renderer), vtk_point.rmse)
                scene.time_at_vtk_quality[renderer] = ms
                scene.reached_at_first[renderer] = first
        result.scenes.append(scene)
    return result
