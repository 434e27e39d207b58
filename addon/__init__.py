"""The Blender side of VolRay, kept thin: it maps Blender's scene onto core, which makes every pixel.

Each module has one job, a CLASSES tuple and, where it adds more than classes (properties on
Object, handlers, menus, the draw handler), register() and unregister(). Registration goes in
the order below and is undone in reverse, so nothing is left behind.
"""

import atexit
from collections.abc import Callable
from functools import partial

import bpy

from . import (
    cache,
    channels,
    composite,
    cutters,
    engine,
    handlers,
    labels,
    operators,
    overlay,
    packing,
    panels,
    preferences,
    presets,
    properties,
    scene_settings,
    series,
    sidebar,
    worker,
)

# cutters before properties: the settings hold a list of its items
_MODULES = (preferences, packing, cutters, properties, scene_settings, presets, operators, panels, series, channels, labels,
            sidebar,
            engine, composite, handlers, overlay)


def _steps() -> list[tuple[Callable[[], None], Callable[[], None]]]:
    steps = []
    for module in _MODULES:
        steps += [(partial(bpy.utils.register_class, cls), partial(bpy.utils.unregister_class, cls))
                  for cls in module.CLASSES]
        if hasattr(module, "register"):
            steps.append((module.register, module.unregister))
    return steps


def register() -> None:
    undo = []
    try:
        for do, undo_step in _steps():
            do()
            undo.append(undo_step)
    except BaseException:
        for step in reversed(undo):  # leave Blender as it was, then let the error show
            step()
        raise
    # the GL thread releases its context before Python's finalisation, whether or not Blender
    # disables add-ons as it quits (this runs before bpy's own atexit handler: see worker)
    atexit.register(worker.shutdown)


def unregister() -> None:
    for _, undo_step in reversed(_steps()):
        undo_step()
    atexit.unregister(worker.shutdown)
    worker.shutdown()  # the GL context and its thread
    cache.forget()     # the volumes (memory maps) themselves
