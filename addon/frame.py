"""What one frame or one viewport draw ray-casts: each volume's (voxels, window, transfer
function, settings, placement), built once and handed down, and the camera that sees them.

Final frames read everything from the depsgraph being rendered (evaluated objects, cameras
and materials), so animation of any of it shows; the viewport passes its own objects.

Volumes whose world-space boxes overlap (transitively) are one :class:`VolumeGroup`, rendered
in one integral (core.scene.make_scene_request); the others are groups of one, rendered as
alone. :func:`groups` is the one rule for the viewport, final frames and composites: a cluster
the core (or this module) cannot render as one falls back to its volumes drawn whole, far to
near, with a warning naming them and why.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

import bpy
import numpy as np
from mathutils import Matrix

from ..core import (
    Camera,
    RenderSettings,
    SettingsError,
    TransferFunction,
    VolRayError,
    Volume,
    VolumeFormatError,
)
from ..core.channels import ChannelStyle
from ..core.cuts import Cuts
from ..core.labels import LabelTable
from ..core.lighting import Light
from ..core.request import RenderRequest, make_label_request, make_request
from ..core.sampling import resolve
from ..core.scene import PlacedVolume, SceneRequest, lights_in, make_scene_request, overlap_groups
from . import cache, channels, cutters, labels, lights, object_settings, objects, preferences, worker


@dataclass(frozen=True, eq=False)
class VolumeItem:
    """One volume as one frame sees it. ``box_to_world`` maps the core's box [0, extent] into
    the world, in double precision."""

    name: str
    volume: Volume
    window: tuple[float, float]
    tf: TransferFunction
    settings: RenderSettings
    box_to_world: np.ndarray
    lights: tuple[Light, ...] = ()  # in box space; none: the headlight
    cuts: Cuts = Cuts()  # in box space, from the volume's cutters
    channels: tuple[ChannelStyle, ...] = ()  # a multi-channel volume's (addon/channels.py)
    # a label map's (voxels, table, object's label mode: addon/labels.py), else None
    labels: tuple[Volume, LabelTable, str] | None = None
    bricked: bool = False  # the object's Bricked and Full Resolution options (worker.BrickOptions)
    full_resolution: bool = False

    @property
    def key(self) -> tuple:
        """Everything its image depends on besides the view (for change detection)."""
        return (self.name, self.box_to_world.tobytes(), id(self.volume), self.volume.version, self.window,
                self.tf.key, self.settings, self.lights, self.cuts,
                tuple((c.tf.key, c.window, c.visible, c.weight, c.blend) for c in self.channels),
                None if self.labels is None else (id(self.labels[0]), self.labels[0].version, *self.labels[1:]),
                self.bricked, self.full_resolution)

    def brick_options(self, progressive: float | None = None) -> worker.BrickOptions:
        """How its calls treat bricks: its options, the preferences' budgets, and
        ``progressive`` (None: every brick the frame needs, as final frames wait for)."""
        return preferences.brick_options(bricked=self.bricked, full_resolution=self.full_resolution,
                                         progressive=progressive)

    def camera(self, view: np.ndarray | Matrix, projection: np.ndarray | Matrix) -> Camera:
        return item_camera(self.box_to_world, view, projection)

    def request(self, view: np.ndarray | Matrix, projection: np.ndarray | Matrix, *,
                settings: RenderSettings | None = None, tf: TransferFunction | None = None) -> RenderRequest:
        """The core's request of the item seen through ``view`` and ``projection``, lit by the
        item's lights, cut by its cuts; settings and tf replace the item's own. A label map's
        item: core.request.make_label_request of its labels, table and mode (uncut)."""
        if self.labels is not None:
            label_volume, table, mode = self.labels
            core_mode, over_volume = labels.CORE_MODES[mode]
            if self.cuts:
                raise SettingsError(f"volume object {self.name}: cutters do not apply to a label map")
            return make_label_request(label_volume, table, self.camera(view, projection), settings or self.settings,
                                      mode=core_mode, intensity=self.volume if over_volume else None,
                                      tf=tf or self.tf, window=self.window, lights=self.lights)
        return make_request(self.volume, tf or self.tf, self.camera(view, projection), settings or self.settings,
                            window=self.window, lights=self.lights, cuts=self.cuts,
                            channels=self.channels or None)

    def render(self, view: np.ndarray | Matrix, projection: np.ndarray | Matrix, size: tuple[int, int],
               depth: np.ndarray | None = None, region: tuple[int, int, int, int] | None = None, *,
               settings: RenderSettings | None = None, tf: TransferFunction | None = None,
               progressive: float | None = None) -> np.ndarray:
        """Premultiplied RGBA (H, W, 4), row 0 at the top (see worker.render for region and
        depth); settings and tf replace the item's own. The item's lights light it, its cuts cut it;
        a final frame's bricks all (progressive: worker.BrickOptions)."""
        return worker.render(self.request(view, projection, settings=settings, tf=tf), size, depth, region,
                             self.brick_options(progressive))

    def depth_order(self, view: np.ndarray | Matrix) -> float:
        """Eye-space z of the box centre: smaller is farther (the eye looks down -z)."""
        centre = self.box_to_world @ np.array([*(self.volume.extent / 2), 1.0])
        return float((_f64(view) @ centre)[2])

    def corners(self) -> np.ndarray:
        """The box's 8 corners in the world, (8, 3)."""
        extent = self.volume.extent
        box = np.array([[x, y, z, 1.0] for x in (0.0, extent[0]) for y in (0.0, extent[1]) for z in (0.0, extent[2])])
        return (box @ self.box_to_world.T)[:, :3]

    def placed(self) -> PlacedVolume:
        """The item as one volume of a frame of several (core.scene), its label map aside."""
        return PlacedVolume(self.volume, self.tf, to_scene=self.box_to_world, window=self.window,
                            channels=self.channels or None, cuts=self.cuts, name=self.name)


@dataclass(frozen=True, eq=False)
class VolumeGroup:
    """What renders as one request: one item as alone, or items whose boxes overlap in one
    integral (core.scene.SceneRequest) with the frame's ``settings``."""

    items: tuple[VolumeItem, ...]
    settings: RenderSettings

    @property
    def name(self) -> str:
        return " + ".join(item.name for item in self.items)

    @property
    def key(self) -> tuple:
        """Everything its image depends on besides the view (for change detection)."""
        return (self.settings, *(item.key for item in self.items))

    def request(self, view: np.ndarray | Matrix, projection: np.ndarray | Matrix, *,
                settings: RenderSettings | None = None) -> RenderRequest | SceneRequest:
        """The core's request of the group seen through ``view`` and ``projection``; settings
        replace the group's own."""
        if len(self.items) == 1:
            return self.items[0].request(view, projection, settings=settings)
        # the items share the scene's lights: the first one's back from its box into the world
        first = self.items[0]
        return make_scene_request([item.placed() for item in self.items],
                                  Camera.from_matrices(_f64(view), _f64(projection)), settings or self.settings,
                                  lights=lights_in(first.lights, first.box_to_world) or None)

    def brick_options(self, progressive: float | None = None) -> worker.BrickOptions:
        """How its calls treat bricks (VolumeItem.brick_options; a frame of several volumes
        renders none bricked, only the budgets apply)."""
        if len(self.items) == 1:
            return self.items[0].brick_options(progressive)
        return preferences.brick_options(progressive=progressive)

    def render(self, view: np.ndarray | Matrix, projection: np.ndarray | Matrix, size: tuple[int, int],
               depth: np.ndarray | None = None, region: tuple[int, int, int, int] | None = None, *,
               settings: RenderSettings | None = None, progressive: float | None = None) -> np.ndarray:
        """Premultiplied RGBA (H, W, 4), row 0 at the top (see worker.render; progressive:
        worker.BrickOptions)."""
        return worker.render(self.request(view, projection, settings=settings), size, depth, region,
                             self.brick_options(progressive))

    def depth_order(self, view: np.ndarray | Matrix) -> float:
        """Eye-space z of the centre of the group's world bounding box: smaller is farther."""
        if len(self.items) == 1:
            return self.items[0].depth_order(view)
        corners = np.concatenate([item.corners() for item in self.items])
        centre = np.append((corners.min(axis=0) + corners.max(axis=0)) / 2, 1.0)
        return float((_f64(view) @ centre)[2])


def overlap(first: VolumeItem, second: VolumeItem) -> bool:
    """Whether two items' world-space boxes share volume (boxes that only touch do not):
    core.scene.overlap_groups' test."""
    return len(overlap_groups([first.placed(), second.placed()])) == 1


def clusters(items: Sequence[VolumeItem]) -> list[list[VolumeItem]]:
    """The items in clusters of overlapping boxes (transitively, core.scene.overlap_groups),
    each in the items' order."""
    return [[items[i] for i in group] for group in overlap_groups([item.placed() for item in items])]


def _cluster_settings(cluster: Sequence[VolumeItem], view: np.ndarray | Matrix,
                      projection: np.ndarray | Matrix) -> RenderSettings:
    """The settings of a frame of the overlapping ``cluster``: the settings they share, the
    most samples and the largest table of any. SettingsError for what keeps them from one
    integral here (the core checks the rest)."""
    for item in cluster:
        if item.labels is not None:
            raise SettingsError(f"{item.name!r} is a label map")
    own = [item.settings for item in cluster]
    compared = [settings.replace(samples=None, table_size=None).to_dict() for settings in own]
    differ = [name for name in compared[0] if any(other[name] != compared[0][name] for other in compared)]
    if differ:
        raise SettingsError(f"their render settings differ ({', '.join(differ)})")
    samples = [settings.samples for settings in own if settings.samples is not None]
    tables = [settings.table_size for settings in own if settings.table_size is not None]
    return own[0].replace(samples=max(samples, default=None), table_size=max(tables, default=None))


def groups(items: Sequence[VolumeItem], view: np.ndarray | Matrix,
           projection: np.ndarray | Matrix) -> tuple[list[VolumeGroup], list[str]]:
    """(groups, warnings): each cluster of overlapping items one group, rendered in one
    integral; an item that overlaps nothing a group of its own. A cluster that cannot be one
    integral falls back to groups of one (its volumes drawn whole, far to near), with a
    warning naming them and why."""
    out, warnings = [], []
    for cluster in clusters(items):
        if len(cluster) > 1:
            try:
                group = VolumeGroup(tuple(cluster), _cluster_settings(cluster, view, projection))
                group.request(view, projection)  # what the core refuses, it refuses here
            except VolRayError as e:  # an item's own error comes back when it renders alone
                names = ", ".join(repr(item.name) for item in cluster)
                warnings.append(f"volume objects {names} overlap but are drawn whole, far to near: {e}")
            else:
                out.append(group)
                continue
        out += [VolumeGroup((item,), item.settings) for item in cluster]
    return out, warnings


def _f64(matrix: Matrix | np.ndarray) -> np.ndarray:
    return np.array(matrix, dtype=np.float64)


def box_to_world(obj: bpy.types.Object, volume: Volume, matrix_world: Matrix | None = None) -> np.ndarray:
    """The core's box [0, extent] -> object -> world (``matrix_world``: an instance's; default
    the object's own), in double precision (mathutils works in single, which moves rays more
    than the core allows)."""
    world = obj.matrix_world if matrix_world is None else matrix_world
    return _f64(world) @ objects.box_to_local(obj, volume)


def item_camera(box_world: np.ndarray, view: np.ndarray | Matrix, projection: np.ndarray | Matrix) -> Camera:
    """The core camera of a Blender view of a box placed by ``box_world``: box -> world -> eye -> clip."""
    return Camera.from_matrices(_f64(view) @ box_world, _f64(projection))


def volume_item(obj: bpy.types.Object, matrix_world: Matrix | None = None,
                scene_lights: tuple[lights.SceneLight, ...] = (), *, frame: float | None = None,
                wait: bool = True) -> VolumeItem:
    """The item of ``obj`` (evaluated or original) placed at ``matrix_world`` (an instance's;
    default its own), lit by ``scene_lights`` (world space; none: the headlight), cut by its
    cutters as ``obj`` sees them (an evaluated volume: the same depsgraph's evaluated cutters).
    A time series shows the step of scene ``frame`` (None: the scene's; ``wait=False``: the
    viewport's, cache.series_volume). Raises VolumeFormatError or SettingsError naming the
    object (and the file)."""
    try:
        volume = _volume(obj, frame, wait)
        tf = objects.transfer_function(obj)
        window = object_settings.window(obj)
        styles = channels.styles(obj, volume) if volume.channel_count > 1 else ()
        label_volume = labels.label_volume(obj)
        label_map = None if label_volume is None else (label_volume, labels.table(obj, label_volume),
                                                       obj.volray.label_mode)
        # once a frame (make_request resolves a multi-channel volume's for its channels)
        settings = object_settings.settings_of(obj) if styles or label_map else resolve(object_settings.settings_of(obj), volume,
                                                                           tf, window)
        placement = box_to_world(obj, volume, matrix_world)
        box_lights = lights.in_box(scene_lights, placement)
        cuts = cutters.cuts_in_box(obj, placement)
    except VolumeFormatError as e:
        raise VolumeFormatError(e.path, f"{e.problem} (volume object {obj.name!r})") from None
    except VolRayError as e:
        message = str(e) if str(e).startswith(obj.name) else f"{obj.name}: {e}"
        raise SettingsError(f"volume object {message}") from None
    return VolumeItem(obj.name, volume, window, tf, settings, placement, box_lights, cuts, styles, label_map,
                      obj.volray.bricked, obj.volray.full_resolution)


def _volume(obj: bpy.types.Object, frame: float | None = None, wait: bool = True) -> Volume:
    if not obj.volray.source:
        raise SettingsError(f"{obj.name}: no volume file set")
    if obj.volray.is_series:
        return cache.series_volume(obj, frame, wait)
    return cache.object_volume(obj)


def build(pairs: Iterable[tuple[bpy.types.Object, Matrix]], *, skip: bool = True,
          scene_lights: tuple[lights.SceneLight, ...] = (), frame: float | None = None,
          wait: bool = True) -> tuple[list[VolumeItem], list[str]]:
    """(items, problems): the items of the (object, world matrix) pairs that can render, lit by
    ``scene_lights`` (world space; none: the headlight), time series at scene ``frame`` (see
    volume_item for ``wait``), and for the others what keeps them from it; with ``skip=False``
    the first problem raises. An object scaled to nothing has no item and no problem."""
    items, problems = [], []
    for obj, matrix_world in pairs:
        if not has_extent(obj.matrix_world if matrix_world is None else matrix_world):
            continue  # scaled to nothing: nothing to see, nothing to fail
        try:
            items.append(volume_item(obj, matrix_world, scene_lights, frame=frame, wait=wait))
        except VolRayError as e:
            if not skip:
                raise
            problems.append(str(e))
    return items, problems


def has_extent(matrix_world: Matrix | np.ndarray) -> bool:
    """Whether an object placed by ``matrix_world`` takes up space (a zero scale on any axis:
    no)."""
    return abs(float(np.linalg.det(_f64(matrix_world)[:3, :3]))) > 0.0


def depsgraph_volumes(depsgraph: bpy.types.Depsgraph) -> list[tuple[bpy.types.Object, Matrix]]:
    """Every volume a render of ``depsgraph`` shows, instances included, as evaluated."""
    return [(inst.object, inst.matrix_world.copy()) for inst in depsgraph.object_instances
            if objects.is_volume(inst.object)]


class _Ordered(Protocol):
    def depth_order(self, view: np.ndarray | Matrix) -> float: ...


Drawn = TypeVar("Drawn", bound=_Ordered)


def far_to_near(drawn: Iterable[Drawn], view: np.ndarray | Matrix) -> list[Drawn]:
    """Far items or groups first, so nearer ones go over them."""
    return sorted(drawn, key=lambda one: one.depth_order(view))


@dataclass(frozen=True)
class FrameCamera:
    """The camera of a final frame: view and projection (double precision) for the full frame
    of ``size`` (W, H) pixels."""

    view: np.ndarray
    projection: np.ndarray
    size: tuple[int, int]


def region(render: bpy.types.RenderSettings, size: tuple[int, int]) -> tuple[int, int, int, int]:
    """The pixels a render fills, (x, y, w, h) from the bottom left as Blender's render
    region truncates them; the full frame without one."""
    width, height = size
    if not render.use_border:
        return 0, 0, width, height
    x0, x1 = int(render.border_min_x * width), int(render.border_max_x * width)
    y0, y1 = int(render.border_min_y * height), int(render.border_max_y * height)
    return x0, y0, max(1, x1 - x0), max(1, y1 - y0)


def camera_problem(scene: bpy.types.Scene, camera: bpy.types.Object | None) -> str | None:
    """Why VolRay cannot render ``scene`` through ``camera``; None if it can."""
    if scene.render.use_multiview:
        return "VolRay renders one view: turn off Output > Stereoscopy (multi-view)"
    if camera is None:
        return "VolRay: the scene has no camera"
    if camera.type == "CAMERA" and camera.data.type == "PANO":
        return (f"VolRay: camera {camera.name!r} is panoramic; VolRay renders perspective and "
                "orthographic cameras only")
    return None


def frame_camera(depsgraph: bpy.types.Depsgraph, size: tuple[int, int],
                 camera_override: bpy.types.Object | None = None) -> FrameCamera:
    """The evaluated scene camera (matrix, lens, sensor, shift, ortho scale, clip) of this
    depsgraph's frame. Raises SettingsError without a camera or for stereo / multi-view."""
    scene = depsgraph.scene_eval
    camera = camera_override or scene.camera
    problem = camera_problem(scene, camera)
    if problem is not None:
        raise SettingsError(problem)
    camera = camera.evaluated_get(depsgraph)
    projection = camera.calc_matrix_camera(depsgraph, x=size[0], y=size[1], scale_x=scene.render.pixel_aspect_x,
                                           scale_y=scene.render.pixel_aspect_y)
    # inverted in double precision
    return FrameCamera(np.linalg.inv(_f64(camera.matrix_world)), _f64(projection), size)
