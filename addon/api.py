"""The add-on's Python API: what the operators, the overlay, the engine and scripts call.

    from bl_ext.user_default.volray.addon import api
    obj = api.import_volume("/data/head.raw", api.Hints(dims=(256, 256, 113), dtype="uint16"))
    api.configure(obj, compositing="mip", samples="auto")
    api.add_cutter(obj, "box", invert=True)   # an Empty cube that cuts the volume's inside away
    api.add_channel(obj, "/data/head_mask.nii.gz")  # another field on the same grid, as a channel
    image = api.render(obj, view_matrix, projection_matrix, (512, 512))

The render settings' keywords (configure, render's ``settings``) are the core's schema,
core.settings.SETTINGS: every setting there is one here.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..core import (
    Camera,
    RenderSettings,
    SettingsError,
    TransferFunction,
    VolRayError,
    Volume,
    VolumeFormatError,
)
from ..core.channels import first_look_styles
from ..core.io import SUFFIXES, volume_sources
from ..core.io.zarr_store import STORE_SUFFIXES, is_url
from ..core.series import Playback, step_at, volume_at
from ..core.volume import stack_channels
from . import cache, channels, cutters, frame, object_settings, objects, packing, presets

transfer_function = objects.transfer_function
render_settings = object_settings.render_settings
settings_of = object_settings.settings_of
configure = object_settings.configure
window = object_settings.window
set_transfer_function = objects.set_transfer_function
# a cutter: add_cutter(volume, "box" or "plane", obj=None, invert=False, cap="none"); see cutters.add
add_cutter = cutters.add
remove_cutter = cutters.remove
# how to read a file: dims, dtype, byte_order, header_bytes (raw files) and a spacing override
Hints = cache.Hints
DEFAULT_PRESET = "default"
# real size: Blender units per spacing unit (spacing is usually in millimetres, scenes in metres)
DEFAULT_SPACING_UNIT = 0.001


def _stored_path(path: str) -> str:
    """What the object keeps: relative to the .blend where Blender's preferences want that."""
    if path.startswith(cache.BUILTIN_PREFIX) or is_url(path) or not bpy.data.is_saved:
        return path  # an unsaved file is made relative when it is saved (handlers.py)
    if bpy.context.preferences.filepaths.use_relative_paths:
        try:
            return bpy.path.relpath(path)
        except ValueError:  # another drive (Windows): stays absolute
            pass
    return path


def _stem(path: str) -> str:
    """A file's (or store's, or URL's) name less its volume suffix, two-part ones (.nii.gz,
    .ome.zarr) included."""
    name = os.path.basename(path.rstrip("/\\") if is_url(path) else os.path.normpath(path))
    suffix = max((s for s in (*SUFFIXES, *STORE_SUFFIXES) if name.lower().endswith(s)), key=len, default=None)
    return name[: -len(suffix)] if suffix else os.path.splitext(name)[0]


def import_volumes(paths: Sequence[str | os.PathLike], hints: Hints | None = None, *, real_size: bool = False,
                   spacing_unit: float = DEFAULT_SPACING_UNIT, collection: bpy.types.Collection | None = None,
                   location: Vector | None = None, series: bool = False) -> list[bpy.types.Object]:
    """One volume object per volume the paths name; all or nothing: every file is read before
    any object is made. Files of one DICOM series are one volume (core.io.volume_sources), so
    selecting every file of a series makes one object.

    series: the paths are one time series, one object: a 4D file, a numbered file (standing for
    its siblings; of several chosen, the first), a folder or pattern of volume files. Only the
    step the current frame shows is read; the series starts at the scene's first frame.

    hints (:data:`Hints`): dims (W, H, D), dtype, byte_order and header_bytes (bytes before the
    voxels) are for raw files; spacing overrides the file's; None: none. The
    box's longest side is 1 unit, or with ``real_size`` the volume's size (dims x spacing) times
    ``spacing_unit``. A file's value window and starting ramp are its first look
    (core.histogram.first_look, presets.apply_first_look); a built-in volume's the default
    preset, made for it. Raises VolRayError naming the file and what is wrong.
    """
    if hints is not None and not isinstance(hints, Hints):
        raise SettingsError(f"hints must be an api.Hints (dims=, dtype=, byte_order=, header_bytes=, spacing=), "
                            f"got {type(hints).__name__}")
    hints = (hints or Hints()).normalised()
    if series:
        return [_import_series(os.fspath(paths[0]) if paths else "", hints, real_size=real_size,
                               spacing_unit=spacing_unit, collection=collection, location=location)]
    sources = [os.fspath(p) for p in volume_sources(list(paths))]
    loaded = [(src, cache.load(cache.resolve(src), hints)) for src in sources]
    context = bpy.context
    collection = collection or context.collection or context.scene.collection
    location = context.scene.cursor.location.copy() if location is None else location
    made: list[bpy.types.Object] = []
    try:
        for src, volume in loaded:
            longest = _real_longest(volume, spacing_unit) if real_size else 1.0
            name = src[len(cache.BUILTIN_PREFIX):] if src.startswith(cache.BUILTIN_PREFIX) \
                else _stem(src)
            made.append(objects.create(volume, _stored_path(cache.resolve(src)), hints,
                                       presets.preset(DEFAULT_PRESET), name=name, longest=longest,
                                       collection=collection, location=location))
            if not src.startswith(cache.BUILTIN_PREFIX):
                presets.apply_first_look(made[-1])
    except BaseException:
        for obj in made:
            objects.remove(obj)
        raise
    _select(made)
    return made


def _import_series(source: str, hints: Hints, *, real_size: bool, spacing_unit: float,
                   collection: bpy.types.Collection | None, location: Vector | None) -> bpy.types.Object:
    """The volume object of the time series ``source``: its steps listed, the step of the
    current frame read, the window and ramp from that step's first look."""
    if not source:
        raise SettingsError("no time series chosen: choose a 4D file, a numbered file or a folder")
    context = bpy.context
    path = cache.resolve(source)
    entry = cache.load_series(path, hints)
    start = context.scene.frame_start
    first = volume_at(step_at(context.scene.frame_current, len(entry.series), Playback(start=start)),
                      entry.steps.get)
    longest = _real_longest(first, spacing_unit) if real_size else 1.0
    name = _stem(source).rstrip("0123456789_-. ") or _stem(source)
    obj = objects.create(first, _stored_path(path), hints, presets.preset(DEFAULT_PRESET), name=name,
                         longest=longest, collection=collection or context.collection or context.scene.collection,
                         location=context.scene.cursor.location.copy() if location is None else location)
    try:
        obj.volray.series_start = start
        obj.volray.is_series = True
        presets.apply_first_look(obj)
    except BaseException:
        objects.remove(obj)
        raise
    _select([obj])
    return obj


def import_volume(path: str | os.PathLike, hints: Hints | None = None, **options) -> bpy.types.Object:
    """A volume object for ``path``: see :func:`import_volumes` for the hints and options."""
    return import_volumes([path], hints, **options)[0]


def add_channel(obj: bpy.types.Object, path: str | os.PathLike) -> list[str]:
    """Adds the channels of the volume file ``path`` after those of volume object ``obj``, as
    the CLI's ``--add-channel`` does (core.volume.stack_channels: read with the object's hints,
    on its grid: the same voxel counts, spacing and placement). Each new channel gets its own
    ramp and window from its first look and the file's name; the path is kept as the object's
    own is (in Image data-blocks, so packers carry it). Returns the new channels' names.
    Raises VolRayError naming the file and what differs, ``obj`` and the scene left as they were."""
    settings = obj.volray
    if not objects.is_volume(obj):
        raise SettingsError(f"{obj.name} is not a VolRay volume")
    if obj.library is not None:
        raise SettingsError(f"{obj.name} is linked from a library: add its channels in the file it comes from")
    if settings.is_series:
        raise SettingsError(f"{obj.name} is a time series: channels are added to a volume of one file")
    resolved = cache.resolve(os.fspath(path))
    volume = cache.object_volume(obj)
    if volume.channel_count > 1:
        channels.styles(obj, volume)  # a list that no longer matches its volume is reported, not extended
    try:
        stacked = stack_channels([volume, cache.load(resolved, cache.key_of(obj)[1])])
    except VolumeFormatError as e:
        raise VolumeFormatError(resolved, f"{e.problem} (adding it to {obj.name!r})") from None
    looks = first_look_styles(stacked)  # before the object changes: a failure leaves it as it was
    item = settings.added_channels.add()
    packing.set_source(item, _stored_path(resolved))
    channels.add_first_looks(obj, stacked, volume.channel_count, looks)
    return [channel.name for channel in stacked.channels[volume.channel_count:]]


def add_builtin(name: str, **options) -> bpy.types.Object:
    """A volume object of a built-in volume ('marschner-lobb', 'sphere', 'tori')."""
    return import_volume(cache.BUILTIN_PREFIX + name, **options)


def _real_longest(volume: Volume, spacing_unit: float) -> float:
    if not spacing_unit > 0:
        raise SettingsError(f"spacing unit must be positive, got {spacing_unit}")
    return float(max(np.array(volume.dims) * np.array(volume.spacing))) * spacing_unit


def _select(made: list[bpy.types.Object]) -> None:
    view_layer = bpy.context.view_layer
    if view_layer is None or not made:
        return
    for obj in view_layer.objects.selected:
        if obj is not None:  # an object removed a moment ago still has a slot here
            obj.select_set(False)
    for obj in made:
        if obj.name in view_layer.objects:
            obj.select_set(True)
    view_layer.objects.active = made[-1]


def problem(obj: bpy.types.Object) -> str | None:
    """What keeps ``obj`` from rendering (a missing or unreadable file, an impossible setting),
    or None."""
    try:
        frame.volume_item(obj, wait=False)  # a time series: the step shown, never a read here
    except VolRayError as e:
        return str(e)
    return None


def volume_of(obj: bpy.types.Object) -> Volume:
    volume, error = cache.lookup(obj)
    if volume is None:
        raise VolRayError(error)
    return volume


def reload(obj: bpy.types.Object) -> None:
    """Reads the file again (after it changed in place) and refits the box."""
    cache.forget(cache.keys_of(obj))
    objects.refresh(obj)


def default_window(obj: bpy.types.Object) -> None:
    """Sets the value window to the data's own (the full range for uint8, min .. max else); a
    time series' to that of a few of its steps (core.series.VolumeSeries.look_volume)."""
    if obj.volray.is_series:
        entry = cache.load_series(*cache.key_of(obj))
        obj.volray.window = entry.series.look_volume(read=entry.steps.get).default_window()
        return
    obj.volray.window = volume_of(obj).default_window()


def camera(obj: bpy.types.Object, volume: Volume, view: Matrix | np.ndarray, projection: Matrix | np.ndarray,
           matrix_world: Matrix | None = None) -> Camera:
    """The core camera of a Blender view: box space -> object -> world -> eye -> clip, multiplied
    in double precision (mathutils works in single, which moves rays more than the core allows)."""
    return frame.item_camera(frame.box_to_world(obj, volume, matrix_world), view, projection)


def render(obj: bpy.types.Object, view: Matrix | np.ndarray, projection: Matrix | np.ndarray,
           size: tuple[int, int], *,
           matrix_world: Matrix | None = None, depth: np.ndarray | None = None,
           settings: RenderSettings | None = None, tf: TransferFunction | None = None) -> np.ndarray:
    """Ray-casts ``obj`` as seen through Blender's view and projection matrices.

    Returns premultiplied RGBA float32 (H, W, 4), row 0 at the top. matrix_world: an instance's
    (default the object's own); depth: (H, W) window depth of opaque geometry, row 0 at the top.
    settings and tf replace the object's own (the object's Auto settings are then chosen for
    ``tf``). The settings' shading is lit by the headlight (the viewport and final frames light
    volumes with the scene's lights, addon/lights.py).
    """
    item = frame.volume_item(obj, matrix_world)
    if tf is not None and settings is None:
        settings = object_settings.settings_of(obj)
    return item.render(view, projection, size, depth, settings=settings, tf=tf)
