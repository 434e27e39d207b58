"""Application handlers: file paths on save, missing files on load, redraws on ramp edits and
cutter moves."""

from __future__ import annotations

import os

import bpy
from bpy.app.handlers import persistent

from . import cache, cutters, objects, packing

_before_save: dict[str, str] = {}  # image name -> path, to undo for "Save Copy"


@persistent
def _save_pre(filepath: str = "", *_args) -> None:
    """Makes the volumes' absolute file paths relative where Blender's preferences ask for
    relative paths. Their paths are images' (packing.py), whose relative paths Blender itself
    re-bases on the new folder as it saves; so an absolute path is made relative to the
    file's current folder (re-based with the others), or in an unsaved file to the new one."""
    _before_save.clear()
    if not filepath or not bpy.context.preferences.filepaths.use_relative_paths:
        return
    start = os.path.dirname(bpy.data.filepath or filepath)
    for obj in objects.volumes():
        for item in packing.file_items(obj.volray) if obj.library is None else ():
            image = item.image
            if image is None or image.library is not None or not os.path.isabs(image.filepath_raw):
                continue
            try:
                relative = bpy.path.relpath(image.filepath_raw, start=start)
            except ValueError:  # another drive: stays absolute
                continue
            _before_save[image.name] = image.filepath_raw
            image.filepath_raw = relative


@persistent
def _save_post(filepath: str = "", *_args) -> None:
    """After "Save Copy" of an unsaved file the session has no folder: its paths go back as they were."""
    if not bpy.data.filepath:
        for name, path in _before_save.items():
            if name in bpy.data.images:
                bpy.data.images[name].filepath_raw = path
    _before_save.clear()


@persistent
def _load_post(*_args) -> None:
    """Says which volumes of the opened file cannot be read, and lets go of the others."""
    volumes = objects.volumes()
    cache.prune(key for obj in volumes for key in cache.keys_of(obj))
    for obj in volumes:
        problem = cache.lookup(obj)[1]
        if problem is not None:
            print(f"VolRay: volume object {obj.name!r} cannot be shown: {problem}")


@persistent
def _depsgraph_update_post(_scene: bpy.types.Scene, depsgraph: bpy.types.Depsgraph) -> None:
    """Ramp edits change a material, which 3D views do not always redraw for in solid mode; a
    moved cutter changes the volumes it cuts in every view, also those that do not show it
    (local view, a hidden cutter)."""
    changed = {u.id.original for u in depsgraph.updates if isinstance(u.id, bpy.types.Material)}
    if changed and any(obj.volray.transfer_material in changed for obj in objects.volumes()):
        tag_view3d_redraw()
        return
    moved = {u.id.original for u in depsgraph.updates if isinstance(u.id, bpy.types.Object)}
    if moved and not moved.isdisjoint(cutters.cutter_objects()):
        tag_view3d_redraw()


def tag_view3d_redraw() -> None:
    wm = bpy.context.window_manager
    for window in wm.windows if wm is not None else ():
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


_HANDLERS = ((bpy.app.handlers.save_pre, _save_pre), (bpy.app.handlers.save_post, _save_post),
             (bpy.app.handlers.save_post_fail, _save_post), (bpy.app.handlers.load_post, _load_post),
             (bpy.app.handlers.depsgraph_update_post, _depsgraph_update_post))
CLASSES = ()


def add_handlers(pairs) -> None:
    """Appends each (bpy.app.handlers list, function) pair; the add-on's modules register with it."""
    for handlers, fn in pairs:
        handlers.append(fn)


def remove_handlers(pairs) -> None:
    for handlers, fn in pairs:
        while fn in handlers:
            handlers.remove(fn)


def register() -> None:
    add_handlers(_HANDLERS)


def unregister() -> None:
    remove_handlers(_HANDLERS)
