"""Converged float64 references (core.reference), cached for the run and computed two at a
time in worker processes: they are the slow part of every accuracy figure, and NumPy uses one
core, so a pool of the machine's cores runs them side by side."""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np

from ..camera import Camera
from ..cuts import Cuts
from ..reference import render_reference
from ..transfer import TransferFunction
from ..volume import Volume
from .config import REFERENCE_MAX_STEPS, REFERENCE_TOLERANCE


@dataclass(frozen=True)
class RefJob:
    volume: Volume
    tf: TransferFunction
    camera: Camera
    size: tuple[int, int]
    tolerance: float = REFERENCE_TOLERANCE
    cuts: Cuts = Cuts()

    def key(self) -> tuple:
        return (self.volume.name, self.volume.version, self.tf.key,
                json.dumps(self.camera.to_dict(), sort_keys=True), tuple(self.size), self.tolerance, self.cuts)


def _compute(job: RefJob) -> tuple[np.ndarray, bool]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        image = render_reference(job.volume, job.tf, job.camera, job.size, tolerance=job.tolerance,
                                 max_steps=REFERENCE_MAX_STEPS, cuts=job.cuts)
    return image, not any("not converged" in str(w.message) for w in caught)


class ReferenceCache:
    """References by (volume, TF, camera, size), for one bench run."""

    def __init__(self, workers: int | None = None) -> None:
        self._images: dict[tuple, np.ndarray] = {}
        self.unconverged: list[str] = []
        self.workers = workers or max(1, min(os.cpu_count() or 1, 4))

    def get(self, job: RefJob) -> np.ndarray:
        key = job.key()
        if key not in self._images:
            self._store(job, *_compute(job))
        return self._images[key]

    def prefetch(self, jobs: Sequence[RefJob], tick: Callable[[], None] | None = None) -> None:
        todo = {job.key(): job for job in jobs if job.key() not in self._images}
        if not todo:
            return
        if self.workers == 1 or len(todo) == 1:
            for job in todo.values():
                self.get(job)
                if tick:
                    tick()
            return
        # spawn, not fork: the parent holds a live GL context and llvmpipe threads
        with ProcessPoolExecutor(max_workers=min(self.workers, len(todo)), mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(_compute, job): job for job in todo.values()}
            for future in as_completed(futures):
                self._store(futures[future], *future.result())
                if tick:
                    tick()

    def _store(self, job: RefJob, image: np.ndarray, converged: bool) -> None:
        self._images[job.key()] = image
        if not converged:
            looser = "" if job.tolerance == REFERENCE_TOLERANCE else f" (tolerance {job.tolerance:g})"
            self.unconverged.append(f"{job.volume.name} / {job.tf.name} at {job.size[0]}x{job.size[1]}{looser}")
