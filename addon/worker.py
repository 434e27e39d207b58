"""The add-on's own OpenGL context and ray caster, on a thread of their own.

An OpenGL context is current per thread. Making a standalone context current on Blender's
drawing thread would unbind Blender's (and on a GLX or WGL desktop no EGL save/restore could
bring it back), so all GL work runs on one worker thread that Blender never draws from; callers
wait for the image, but no longer than WAIT_SECONDS: a hung driver becomes a GpuError for
the caller (and a fresh thread and context for the next call) instead of a frozen Blender. This
also serialises the viewport and a render job running on another thread. Nothing starts
before the first render.

The context is the thread's own: made there, and released there when the thread stops, at
defined moments: unregister (Blender disables add-ons as it quits: the program before Python
ends, the bpy module from an ``atexit`` handler) and the add-on's own ``atexit`` handler,
registered later and so run first. Never by a garbage collector's finalizer, which would run on
whatever thread collects it, before the thread has released its objects in that context. The
thread is a daemon, so it never keeps Python alive; ``atexit`` handlers run before Python
freezes daemon threads, so shutdown lets a running job finish and the context go first.
"""

from __future__ import annotations

import os
import queue
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import VolRayError, Volume
from ..core.bricks import attach, detach, pyramid_of, set_host_budget
from ..core.errors import GpuError
from ..core.gpu.lod import CACHE_ENV, build_pyramid, cache_folder
from ..core.gpu.variants import texture_form
from ..core.request import RenderRequest

# Longer than any one call should take (a band of a final frame, a viewport frame, the first
# upload of a large volume on a software renderer); past it the driver is taken to be hung.
WAIT_SECONDS = 120.0
# How long shutdown waits for the thread to finish its job and release the context; past it
# (a hung driver) the thread is left to the process's end rather than holding up Blender's exit.
STOP_SECONDS = 5.0


# the cache folder the environment names (VOLRAY_CACHE), where the preferences name none
_ENVIRONMENT_CACHE = os.environ.get(CACHE_ENV)


@dataclass(frozen=True)
class BrickOptions:
    """How a call treats bricked volumes (core/bricks.py). ``bricked``: through the brick pool
    even where one texture would fit; ``full_resolution``: level 0 wherever the view sees the
    volume (bricked, as the CLI's --full-resolution); ``progressive``: seconds of bricks built and uploaded past
    the coarsest level for at most this long a call, the rest left to the next calls (the
    viewport's progressive refinement); None: every brick the frame needs (final frames).
    The budgets (None: the core's defaults) and the pyramid cache (folder, None: the core's;
    ``disk_cache``: bytes it may hold, None: no limit) are the preferences'."""

    bricked: bool = False
    full_resolution: bool = False
    progressive: float | None = None
    gpu_budget: int | None = None
    host_budget: int | None = None
    cache_folder: str | None = None
    disk_cache: int | None = None


# the volumes (by their voxels) given a pyramid for their Bricked option, so turning it off
# detaches it again; and the latest bricked frame of each volume
_forced: dict[int, weakref.ref] = {}
_brick_frames: dict[int, tuple[weakref.ref, Any]] = {}
_build_lock = threading.Lock()


class HungDriverError(GpuError):
    """The GL thread did not answer in time; the next call starts another."""


class _Worker:
    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._context = None  # made on the thread, released there as it ends
        self._raycaster = None
        self._failure: VolRayError | None = None
        self._thread = threading.Thread(target=self._loop, name="VolRay GL", daemon=True)
        self._thread.start()

    def call(self, job: Callable[[Any], Any], timeout: float) -> Any:
        done, out = threading.Event(), {}
        self._jobs.put((job, out, done))
        if not done.wait(timeout):
            self._jobs.put(None)  # should the job ever return, the thread ends and releases its context
            raise HungDriverError(f"the GPU driver has not answered for {timeout:g} s (hung?); "
                             "VolRay starts a new OpenGL context for the next frame")
        if "error" in out:
            raise out["error"]
        return out["value"]

    def raycaster(self):
        if self._raycaster is None:
            if self._failure is not None:  # no GL here: do not retry every frame
                raise self._failure
            from ..core.gpu import Raycaster
            from ..core.gpu.context import create_context

            try:
                if self._context is None:
                    self._context = create_context()
                self._raycaster = Raycaster(self._context)  # given a context: no finalizer of its own
            except VolRayError as e:
                self._failure = e
                raise
        return self._raycaster

    def stop(self) -> None:
        self._jobs.put(None)
        self._thread.join(timeout=STOP_SECONDS)

    def _loop(self) -> None:
        while (item := self._jobs.get()) is not None:
            job, out, done = item
            try:
                out["value"] = job(self)
            except BaseException as e:  # handed to the caller, which re-raises it
                out["error"] = e
            finally:
                done.set()
        self._release()

    def _release(self) -> None:
        """Releases the ray caster's objects, then the context: on this thread, whose context
        it is (another thread's release would leave this one a dead context)."""
        if self._raycaster is not None:
            self._raycaster.release()
        if self._context is not None:
            self._context.release()
        self._raycaster = self._context = None


_worker: _Worker | None = None
_lock = threading.Lock()


def _get() -> _Worker:
    global _worker
    with _lock:
        if _worker is None:
            _worker = _Worker()
        return _worker


def call(job: Callable[[_Worker], Any], timeout: float | None = None) -> Any:
    """Runs ``job(worker)`` on the GL thread and returns what it returns (or raises what it
    raised); GpuError once ``timeout`` (default WAIT_SECONDS) has passed, and that thread is
    abandoned."""
    global _worker
    worker = _get()
    try:
        return worker.call(job, WAIT_SECONDS if timeout is None else timeout)
    except HungDriverError:  # a job's own GpuError (a size, the budget) leaves the thread as it is
        with _lock:
            if _worker is worker:
                _worker = None  # it may never come back: the next call starts afresh
        raise


def render(request: RenderRequest, size: tuple[int, int], depth: np.ndarray | None = None,
           region: tuple[int, int, int, int] | None = None, bricks: BrickOptions | None = None) -> np.ndarray:
    """Raycaster.render_request on the worker: premultiplied RGBA (H, W, 4), row 0 at the top.

    region (x, y, w, h), from the bottom left of the ``size`` frame: only those pixels are
    cast and returned, (h, w, 4), each exactly as in the full frame (the rays and their
    per-pixel noise follow the frame's pixel coordinates). depth is the full frame's. The
    request's window is a uniform, not part of the texture: objects that share a file (and
    its upload) may each have their own.

    A volume that does not fit the GPU budget as one texture renders through a brick pool as
    ``bricks`` says (default: BrickOptions()); its frame is brick_frame(volume).
    What was lost on the way (a reduced level of detail) comes from volume_warnings().
    """
    options = bricks or BrickOptions()
    volume = _prepare_bricks(request, options)

    def job(worker: _Worker) -> np.ndarray:
        raycaster = worker.raycaster()
        _configure(raycaster, options)
        raycaster.last_bricks = None
        try:
            if region is None:
                return raycaster.render_request(request, size, depth)
            x, y, w, h = region
            target = raycaster.target(size)
            target.scissor = region
            try:
                raycaster.draw_request(target, request, depth)
            finally:
                target.scissor = None
            pixels = np.frombuffer(target.read(viewport=region, components=4, dtype="f4"), dtype=np.float32)
            return pixels.reshape(h, w, 4)[::-1].copy()
        finally:
            if volume is not None:
                _note_bricks(volume, raycaster.last_bricks)

    return call(job)


def _configure(raycaster, options: BrickOptions) -> None:
    """Sets the ray caster's budgets and brick options for one call (on the GL thread)."""
    raycaster.bricked = True  # beyond the budget: the detail the view needs, not all of it coarser
    raycaster.full_resolution = options.full_resolution
    raycaster.memory.override = options.gpu_budget
    raycaster.bricks.progressive = options.progressive
    set_host_budget(options.host_budget)


def _prepare_bricks(request, options: BrickOptions) -> Volume | None:
    """The request's one volume (None for a frame of several), its pyramid attached where it
    renders bricked: beyond the GPU budget as one texture, or by its Bricked or Full
    Resolution option (detached again once both are off, where it fits). Built here, on the
    calling thread, not the GL thread, whose wait is for a driver: a large file's pyramid
    takes minutes the first time (a progress bar on the console), then comes from the cache
    folder, which is pruned to its size after each build."""
    folder = options.cache_folder or _ENVIRONMENT_CACHE
    if folder:
        os.environ[CACHE_ENV] = folder  # the core's one knob for the folder its pyramids go to
    else:
        os.environ.pop(CACHE_ENV, None)
    volume = getattr(request, "volume", None)
    if not isinstance(request, RenderRequest) or volume is None:
        return None
    form = texture_form(request.shading, request.settings.filter, volume.channel_count)
    if request.channels or volume.channel_count != 1 or form == "cubic":
        return volume  # frames the brick pool does not take
    key = id(volume.data)
    forced = _forced.get(key)
    if forced is not None and forced() is not volume.data:
        del _forced[key]
        forced = None
    wanted = options.bricked or options.full_resolution
    if pyramid_of(volume) is None:
        beyond = call(lambda worker: _beyond_one_texture(worker.raycaster(), volume, form, options.gpu_budget))
        if not (wanted or beyond):
            return volume
        with _build_lock:  # the viewport and a render job may ask at once
            if pyramid_of(volume) is None:
                attach(volume, build_pyramid(volume.data, volume.name, progress=True))
                if not beyond:
                    _forced[key] = weakref.ref(volume.data)
                _prune_pyramids(options.disk_cache)
    elif forced is not None and not wanted:
        detach(volume)
        del _forced[key]
    return volume


def _beyond_one_texture(raycaster, volume: Volume, form: str, gpu_budget: int | None) -> bool:
    """Whether ``volume``'s texture of ``form`` would be coarser than level 0 within the budget."""
    raycaster.memory.override = gpu_budget
    try:
        return raycaster.volumes.choose_level(volume, 0, form) > 0
    except GpuError:  # not even its coarsest level fits: the brick pool says how it stands
        return True


def _note_bricks(volume: Volume, frame) -> None:
    """Keeps ``frame`` as the volume's latest bricked frame (None: it rendered through one texture)."""
    for key, (ref, _) in list(_brick_frames.items()):
        if ref() is None:
            del _brick_frames[key]
    if frame is None:
        _brick_frames.pop(id(volume), None)
    else:
        _brick_frames[id(volume)] = (weakref.ref(volume), frame)


def _prune_pyramids(limit: int | None) -> None:
    """Removes the least recently written pyramids of the cache folder (core.gpu.lod.cache_folder)
    until it holds at most ``limit`` bytes on disk (a lazily built level is a sparse file: what
    is built); the newest always stays (it is in use)."""
    root = cache_folder()
    if limit is None or not root.is_dir():
        return
    entries = []
    for folder in root.iterdir():
        files = [file.stat() for file in folder.iterdir()] if folder.is_dir() else []
        if files:
            entries.append((max(stat.st_mtime for stat in files), sum(_disk_bytes(stat) for stat in files), folder))
    entries.sort()
    total = sum(size for _, size, _ in entries)
    for _, size, folder in entries[:-1]:
        if total <= limit:
            break
        try:
            for file in folder.iterdir():
                file.unlink()
            folder.rmdir()
        except OSError:  # in use elsewhere (a memory map on Windows): left for later
            continue
        total -= size


def brick_frame(volume: Volume):
    """The latest bricked frame of ``volume`` (core.gpu.bricks.BrickFrame: its plan, the bricks
    it drew and those still to load), or None where it rendered through one texture."""
    entry = _brick_frames.get(id(volume))
    if entry is None or entry[0]() is not volume:
        return None
    return entry[1]


def volume_warnings(volume: Volume) -> list[str]:
    """What was lost in rendering ``volume`` (a reduced level of detail), for the viewport and
    the final frame to report. Asked of the GL thread's ray caster rather than caught with
    warnings.catch_warnings, whose filters are process-wide: the viewport, a final frame and
    the GL thread run at once."""
    if _worker is None:
        return []
    found = call(lambda w: w._raycaster.volumes.warnings_of(volume) if w._raycaster is not None else [])
    bricked = brick_frame(volume)
    return found + ([bricked.warning] if bricked is not None and bricked.warning else [])


def stats() -> dict[str, int]:
    """The ray caster's counters (volume uploads, table builds, frames); empty before a render."""
    if _worker is None:
        return {}
    return call(lambda w: dict(w._raycaster.stats) if w._raycaster is not None else {})


def shutdown() -> None:
    """Stops the thread, which releases its GL objects and context (unregister, and ``atexit``:
    see the module's text). Waits up to STOP_SECONDS; the next call starts a new thread."""
    global _worker
    with _lock:
        worker, _worker = _worker, None
    if worker is not None:
        worker.stop()


def _disk_bytes(stat: os.stat_result) -> int:
    """The bytes a file takes on disk: its blocks where the system counts them (sparse files)."""
    blocks = getattr(stat, "st_blocks", None)
    return stat.st_size if blocks is None else min(stat.st_size, blocks * 512)
