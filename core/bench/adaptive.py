"""Section 11: adaptive steps. Pre-integration's error against the converged
float64 reference and its frame time, with adaptive steps off and on, over the level's samples:
on scenes with a flat stretch of the TF (a uniform fog over the material, where bricks inside
it take long segments: the Engine stand-in, Daisy; a haze over smooth synthetic blobs) and on
dense Bucky with its sharp shell, where no brick is flat and the setting must cost nothing. Off and on are timed interleaved; the segments classified (the
COUNT_WORK build) show the work removed."""

from __future__ import annotations

from dataclasses import dataclass

from ..camera import Camera, default_camera
from ..request import make_request
from ..transfer import ControlPoint, TransferFunction, peak
from ..volume import Volume
from .context import BenchContext
from .instrumentation import SEGMENTS, work_counts
from .metrics import rmse
from .modes import EXACT_TEXT, exact_settings
from .references import RefJob
from .results import AdaptivePoint, AdaptiveScene, AdaptiveSteps
from .scenes import blobs
from .timing import FrameJob, time_interleaved

# dataset -> which TF: "fog" (flat over the material) or "solid" (the timing sections' haze,
# sharp shell and opaque interior); first the smooth blobs (core/bench/scenes.py) in a haze
SCENES = (("engine", "fog"), ("daisy", "fog"), ("bucky", "solid"))
BLOBS_DIMS = (96, 96, 96)
# the fog: transparent below FOG_FROM (the scans' background), a ramp to FOG_ALPHA at FOG_FULL,
# then flat to s = 1
FOG_FROM, FOG_FULL, FOG_ALPHA = 0.10, 0.15, 0.05
FOG_COLOUR = (0.15, 0.35, 0.85)
# the blobs' haze: FOG_ALPHA over s in [0, HAZE_TO], a sharp shell at SHELL (half-width SHELL_WIDTH)
HAZE_TO, SHELL, SHELL_WIDTH = 0.6, 0.85, 0.05
SHELL_COLOUR, SHELL_ALPHA = (1.0, 0.6, 0.2), 0.8


@dataclass(frozen=True)
class Scene:
    key: str
    title: str
    volume: Volume
    tf: TransferFunction
    camera: Camera


def fog(name: str) -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, FOG_COLOUR, 0.0), ControlPoint(FOG_FROM, FOG_COLOUR, 0.0),
                             ControlPoint(FOG_FULL, FOG_COLOUR, FOG_ALPHA), ControlPoint(1.0, FOG_COLOUR, FOG_ALPHA)],
                            name=f"{name}:fog")


def haze_and_shell() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, FOG_COLOUR, FOG_ALPHA), ControlPoint(HAZE_TO, FOG_COLOUR, FOG_ALPHA),
                             *peak(SHELL, SHELL_WIDTH, SHELL_COLOUR, SHELL_ALPHA), ControlPoint(1.0, SHELL_COLOUR, 0.0)],
                            name="blobs:haze+shell")


def scenes(ctx: BenchContext) -> list[Scene]:
    volume = blobs(BLOBS_DIMS)
    out = [Scene("blobs", "Smooth blobs (synthetic)", volume, haze_and_shell(), default_camera(volume.extent))]
    for key, kind in SCENES:
        ds = ctx.dataset(key)
        if ds is not None:
            out.append(Scene(key, ds.spec.title, ds.volume, fog(key) if kind == "fog" else ds.tf_solid or ds.tf,
                             ds.camera))
    return out


def run(ctx: BenchContext) -> AdaptiveSteps:
    cfg, rc = ctx.config, ctx.raycaster
    todo = scenes(ctx)
    ctx.refs.prefetch([RefJob(sc.volume, sc.tf, sc.camera, cfg.accuracy_size) for sc in todo])
    result = AdaptiveSteps(size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size),
                           repeats=cfg.adaptive_repeats, settings=f"preint, {EXACT_TEXT}, empty skipping on",
                           scenes=[], skipped=[k for k, _ in SCENES if ctx.skip_reason(k)])
    frames = len(todo) * len(cfg.samples) * 2 * (cfg.warmup + cfg.adaptive_repeats)
    with ctx.progress(frames, "adaptive steps") as bar:
        for sc in todo:
            reference = ctx.refs.get(RefJob(sc.volume, sc.tf, sc.camera, cfg.accuracy_size))
            points = []
            for samples in cfg.samples:
                jobs = [FrameJob(on, sc.volume, sc.tf, sc.camera,
                                 exact_settings("preint", "exp", samples, adaptive_steps=on)) for on in (False, True)]
                timings = time_interleaved(rc, cfg.timing_size, jobs, cfg.adaptive_repeats, cfg.warmup, bar.update)
                for job in jobs:
                    request = make_request(sc.volume, sc.tf, sc.camera, job.settings)
                    image = rc.render_request(request, cfg.accuracy_size)
                    work = work_counts(rc, request, cfg.accuracy_size)
                    points.append(AdaptivePoint(samples=samples, adaptive=job.key, rmse=rmse(image, reference),
                                                frame_ms=timings[job.key].median_ms,
                                                segments=float(work[..., SEGMENTS].sum())))
            result.scenes.append(AdaptiveScene(dataset=sc.key, title=sc.title, tf=sc.tf.name, points=points))
    return result
