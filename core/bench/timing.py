"""Frame timing: the Raycaster's own clock (GL timer queries on a GPU, wall clock around
glFinish on llvmpipe), a warm-up that absorbs compiles, uploads and table builds, and the
median of repeats. Modes that are compared run interleaved, round-robin, so that drift of a
shared noisy machine lands on all of them alike and their ratios stay meaningful."""

from __future__ import annotations

import statistics
from collections.abc import Callable, Hashable, Sequence
from dataclasses import asdict, dataclass

from ..camera import Camera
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
    """One configuration to time: what render_to draws."""

    key: Hashable
    volume: Volume
    tf: TransferFunction
    camera: Camera
    settings: RenderSettings


def target(raycaster, size: tuple[int, int]):
    """A float framebuffer of ``size`` from the ray caster's own cache (no readback timed)."""
    return raycaster.target(size)


def time_interleaved(raycaster, size: tuple[int, int], jobs: Sequence[FrameJob], repeats: int,
                     warmup: int = 1, tick: Callable[[], None] | None = None) -> dict[Hashable, Timing]:
    """Median frame time of each job; all jobs are warmed up, then timed round-robin.
    ``tick`` is called once per frame drawn (progress bars)."""
    fbo = target(raycaster, size)
    times: dict[Hashable, list[float]] = {job.key: [] for job in jobs}
    for round_ in range(warmup + repeats):
        for job in jobs:
            ms = raycaster.render_to(fbo, job.volume, job.tf, job.camera, job.settings)
            if round_ >= warmup:
                times[job.key].append(ms)
            if tick:
                tick()
    return {key: summarize(t, warmup) for key, t in times.items()}


def time_one(raycaster, size: tuple[int, int], job: FrameJob, repeats: int, warmup: int = 1,
             tick: Callable[[], None] | None = None) -> Timing:
    return time_interleaved(raycaster, size, [job], repeats, warmup, tick)[job.key]
