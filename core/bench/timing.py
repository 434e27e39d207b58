"""Frame timing: the Raycaster's own clock (GL timer queries on a GPU, wall clock around
glFinish on llvmpipe), a warm-up that absorbs compiles, uploads and table builds, and the
median of repeats. Modes that are compared run interleaved, round-robin, so that drift of a
shared noisy machine lands on all of them alike and their ratios stay meaningful."""

from __future__ import annotations

import statistics
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import asdict, dataclass

from ..camera import Camera
from ..cuts import Cuts
from ..request import make_request
from ..settings import RenderSettings
from ..transfer import TransferFunction
from ..volume import Volume


@dataclass(frozen=True)
class Timing:
    median_ms: float
    min_ms: float
    max_ms: float
    repeats: int
    warmup: int

    @property
    def fps(self) -> float:
        return 1e3 / self.median_ms if self.median_ms > 0 else float("inf")

    def to_dict(self) -> dict:
        return {**asdict(self), "fps": self.fps}


def summarize(times_ms: Sequence[float], warmup: int) -> Timing:
    return Timing(statistics.median(times_ms), min(times_ms), max(times_ms), len(times_ms), warmup)


@dataclass(frozen=True)
class FrameJob:
    """One configuration to time: the parts of its render request."""

    key: Hashable
    volume: Volume
    tf: TransferFunction
    camera: Camera
    settings: RenderSettings
    cuts: Cuts = Cuts()


def target(raycaster, size: tuple[int, int]):
    """A float framebuffer of ``size`` from the ray caster's own cache (no readback timed)."""
    return raycaster.target(size)


def time_rounds(frames: Mapping[Hashable, Callable[[], float]], repeats: int, warmup: int = 1,
                tick: Callable[[], None] | None = None) -> dict[Hashable, Timing]:
    """Median time of each frame (a callable that draws one and returns its ms: ours, the
    ceiling program, VTK in its process); all are warmed up, then timed round-robin.
    ``tick`` is called once per frame drawn (progress bars)."""
    times: dict[Hashable, list[float]] = {key: [] for key in frames}
    for round_ in range(warmup + repeats):
        for key, frame in frames.items():
            ms = frame()
            if round_ >= warmup:
                times[key].append(ms)
            if tick:
                tick()
    return {key: summarize(t, warmup) for key, t in times.items()}


def frame_of(raycaster, fbo, job: FrameJob) -> Callable[[], float]:
    """One of our frames of ``job`` into ``fbo``, for time_rounds; the request is made once,
    outside the timed frames."""
    request = make_request(job.volume, job.tf, job.camera, job.settings, cuts=job.cuts)
    return lambda: raycaster.draw_request(fbo, request)


def time_interleaved(raycaster, size: tuple[int, int], jobs: Sequence[FrameJob], repeats: int,
                     warmup: int = 1, tick: Callable[[], None] | None = None) -> dict[Hashable, Timing]:
    """Median frame time of each job; all jobs are warmed up, then timed round-robin."""
    fbo = target(raycaster, size)
    return time_rounds({job.key: frame_of(raycaster, fbo, job) for job in jobs}, repeats, warmup, tick)


def time_one(raycaster, size: tuple[int, int], job: FrameJob, repeats: int, warmup: int = 1,
             tick: Callable[[], None] | None = None) -> Timing:
    return time_interleaved(raycaster, size, [job], repeats, warmup, tick)[job.key]
