"""The add-on's own OpenGL context and ray caster, on a thread of their own.

An OpenGL context is current per thread. Making a standalone context current on Blender's
drawing thread would unbind Blender's (and on a GLX or WGL desktop no EGL save/restore could
bring it back), so all GL work runs on one worker thread that Blender never draws from; callers
wait for the image. This also serialises the viewport and a render job running on another
thread. Nothing starts before the first render.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core import Camera, RenderSettings, TransferFunction, VolRayError, Volume


class _Worker:
    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._raycaster = None
        self._failure: VolRayError | None = None
        self._thread = threading.Thread(target=self._loop, name="VolRay GL", daemon=True)
        self._thread.start()

    def call(self, job: Callable[[Any], Any]) -> Any:
        done, out = threading.Event(), {}
        self._jobs.put((job, out, done))
        done.wait()
        if "error" in out:
            raise out["error"]
        return out["value"]

    def raycaster(self):
        if self._raycaster is None:
            if self._failure is not None:  # no GL here: do not retry every frame
                raise self._failure
            from ..core.gpu import Raycaster

            try:
                self._raycaster = Raycaster()
            except VolRayError as e:
                self._failure = e
                raise
        return self._raycaster

    def stop(self) -> None:
        self._jobs.put(None)
        self._thread.join(timeout=30)

    def _loop(self) -> None:
        while (item := self._jobs.get()) is not None:
            job, out, done = item
            try:
                out["value"] = job(self)
            except BaseException as e:  # handed to the caller, which re-raises it
                out["error"] = e
            finally:
                done.set()
        if self._raycaster is not None:
            self._raycaster.release()  # on the thread whose context it is


_worker: _Worker | None = None
_lock = threading.Lock()


def _get() -> _Worker:
    global _worker
    with _lock:
        if _worker is None:
            _worker = _Worker()
        return _worker


def render(volume: Volume, window: tuple[float, float], tf: TransferFunction, camera: Camera,
           size: tuple[int, int], settings: RenderSettings, depth: np.ndarray | None = None) -> np.ndarray:
    """Raycaster.render on the worker: premultiplied RGBA (H, W, 4), row 0 at the top."""

    def job(worker: _Worker) -> np.ndarray:
        # the window is a uniform, not part of the texture: objects that share a file (and its
        # upload) may each have their own
        return worker.raycaster().render(volume, tf, camera, size, settings, depth, window)

    return _get().call(job)


def stats() -> dict[str, int]:
    """The ray caster's counters (volume uploads, table builds, frames); empty before a render."""
    if _worker is None:
        return {}
    return _worker.call(lambda w: dict(w._raycaster.stats) if w._raycaster is not None else {})


def shutdown() -> None:
    """Releases the GL resources and stops the thread (unregister)."""
    global _worker
    with _lock:
        worker, _worker = _worker, None
    if worker is not None:
        worker.stop()
