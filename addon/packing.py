"""Where a volume's files are stored: Image data-blocks, one per file it reads, so that tools
which move a .blend with its files find and rewrite them.

A render farm's packer (Blender Asset Tracer, which Flamenco's submission add-on runs) and
Blender's own File > External Data operators see a .blend's files through the data-blocks
Blender knows (images, libraries, OpenVDB volumes, sounds, caches): BAT 2 through Blender's
walk over their paths, the BAT that parses .blend files itself through the same data-blocks'
path fields. An add-on's string property is invisible to both. So each file a volume reads
(the file itself, the data file its header names, every file of a DICOM or TIFF/PNG folder
or of a numbered series) is the path of an Image data-block of source FILE that the object
points at (``obj.volray.source_files``); the images are never loaded, only their paths are
used. ``obj.volray.source`` is computed from them (the first image's path, its folder, or a
pattern in its folder: ``source_form``), so the path BAT or Blender rewrites (packing,
Save As with relative paths remapped, Make Paths Relative/Absolute, Find Missing Files) is
the path the add-on reads.
"""

from __future__ import annotations

import glob
import os
from pathlib import Path

import bpy

from ..core import VolRayError
from ..core.io import read_header
from ..core.series import numbered_siblings
from . import cache

IMAGE_PREFIX = ".VolRay file "  # a leading dot keeps the images out of Blender's image lists
FOLDER_FORM = "/"  # source_form of a folder source: the folder of the first file
_DICOM_SUFFIXES = (".dcm", ".dicom")
_GLOB_CHARACTERS = "*?["


class VolRayFile(bpy.types.PropertyGroup):
    image: bpy.props.PointerProperty(name="File", type=bpy.types.Image,
                                     description="An image data-block whose path is one file the volume reads")


def source_of(settings: bpy.types.PropertyGroup) -> str:
    """``obj.volray.source`` as the images say: a builtin's name, the first file, its folder,
    or a pattern in its folder; "" when none is set."""
    form = settings.source_form
    first = settings.source_files[0].image if len(settings.source_files) else None
    if first is None:
        return form if form.startswith(cache.BUILTIN_PREFIX) else ""
    path = first.filepath_raw
    if not form:
        return path
    prefix = "//" if path.startswith("//") else ""
    folder = prefix + os.path.dirname(path[len(prefix):])
    if form == FOLDER_FORM:
        return folder
    return folder + form if folder.endswith(("/", os.sep)) else folder + "/" + form


def set_source(settings: bpy.types.PropertyGroup, value: str) -> None:
    """Makes the images of ``value`` (a path as stored: '//' relative to the .blend, or
    absolute; or builtin:NAME): one per file it reads, each stored in the style of ``value``."""
    obj = settings.id_data
    if not value or value.startswith(cache.BUILTIN_PREFIX):
        form, paths = value, []
    else:
        form, found = files_of(cache.resolve(value, obj.library), settings.is_series)
        relative = value.startswith("//")
        paths = [_stored(path, relative, obj.library) for path in found] if found else [value]
    if (form, paths) == (settings.source_form, [f.image.filepath_raw if f.image else None
                                                 for f in settings.source_files]):
        return
    settings.source_form = form
    images = [f.image for f in settings.source_files if f.image is not None and f.image.users <= 1]
    settings.source_files.clear()
    for path in paths:
        image = images.pop(0) if images else _new_image(path)
        image.name = IMAGE_PREFIX + os.path.basename(path.rstrip("/\\")) if path else IMAGE_PREFIX
        image.filepath_raw = path
        settings.source_files.add().image = image
    for unused in images:
        if unused.users == 0:
            bpy.data.images.remove(unused)


def file_items(settings: bpy.types.PropertyGroup) -> list:
    """The file items (VolRayFile) of a volume's ``obj.volray``: its source's, then those of the
    files added to it as channels."""
    return [*settings.source_files, *(item for added in settings.added_channels for item in added.source_files)]


def _new_image(path: str) -> bpy.types.Image:
    image = bpy.data.images.new(IMAGE_PREFIX + os.path.basename(path), 1, 1)
    image.source = "FILE"
    return image


def _stored(path: str, relative: bool, library: bpy.types.Library | None) -> str:
    if not relative:
        return path
    start = os.path.dirname(cache.resolve(library.filepath) if library is not None else bpy.data.filepath)
    try:
        return bpy.path.relpath(path, start=start) if start else path
    except ValueError:  # another drive
        return path


def files_of(path: str, series: bool = False) -> tuple[str, list[str]]:
    """(source_form, files) of a resolved source ``path``: the files the volume there reads,
    the one named first (``series``: a numbered file stands for its siblings, all read). A
    missing source gives no files (its image then keeps the path itself, so that it is
    reported missing)."""
    if any(c in os.path.basename(path) for c in _GLOB_CHARACTERS) and not os.path.exists(path):
        matches = sorted(p for p in glob.glob(path) if os.path.isfile(p))
        return (os.path.basename(path), matches) if matches else ("", [])
    if os.path.isdir(path):
        return (FOLDER_FORM, _folder_files(path)) if _folder_files(path) else ("", [])
    if not os.path.isfile(path):
        return "", []
    if path.lower().endswith(_DICOM_SUFFIXES):  # one file of a series opens the whole series
        return "", [path] + [p for p in _folder_files(os.path.dirname(path)) if p != path]
    siblings = [str(p) for p in numbered_siblings(Path(path)) if p.is_file()] if series else []
    steps = [path, *(p for p in siblings if os.path.normpath(p) != os.path.normpath(path))]
    return "", list(dict.fromkeys(f for step in steps for f in _with_data_files(step)))


def _with_data_files(path: str) -> list[str]:
    """``path`` and the data files its header names (a raw file's sidecar, a detached header's
    data): the file alone where it has no header or cannot be read."""
    try:
        header = read_header(path)
        named = [header.path, *(layout.source for layout in header.layouts)]
    except (VolRayError, OSError, ValueError):
        named = []
    return [path, *(os.path.normpath(p) for p in named)]


def _folder_files(folder: str) -> list[str]:
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return []
    paths = [os.path.join(folder, name) for name in names if not name.startswith(".")]
    return [p for p in paths if os.path.isfile(p)]


CLASSES = (VolRayFile,)
