"""Several placed volumes in one frame, their boxes free to overlap: one integral along each ray.

A :class:`PlacedVolume` is a volume with its own box-to-scene transform (an affine: Blender
objects move, rotate and scale), transfer function or channel styles, window and cuts.
:func:`make_scene_request` validates a frame of them once: one volume alone is exactly today's
request (core.request.make_request, the camera moved into its box space); several make a
:class:`SceneRequest`.

The frame's space: the scene's bounding box of the placed boxes, moved to the origin and scaled
so that its longest side is 1 (the box space of a one-volume frame, so the ray caster's rays
and the camera code are the same). Each volume is present on a ray where the ray is inside its
box and kept by its cuts: the intersection of half-spaces (its box's six faces, its planes, its
crop boxes' faces: :attr:`SceneRequest.faces`), so one interval a ray. The ray is split at every
volume's entry and exit into pieces where the set of present volumes is constant; each piece is
marched on the ray's own grid (its first segment partial, as cut intervals are), and in each
only the present volumes' channels add to a sample, combined by core.channels' rule (media
extinctions add, additive channels emit). A volume's optical depth is taken in its own box
units, as a frame of it alone integrates it: a frame length l inside volume v counts
l |A_v d| of its box (A_v the linear part of frame -> box v, d the ray's unit direction), so a
volume renders as it would alone wherever nothing overlaps it.

Each volume has its own step in frame units (its resolved samples over its own diagonal, by the
smallest stretch of its placement); each piece is marched at the finest step of the volumes
present in it, so that a volume alone in a piece is sampled as it would be in its own frame and
only where volumes share a piece is the coarser one sampled more finely.

Limits, checked here once: at most MAX_SCENE_VOLUMES volumes, each of at most
MAX_PLACED_CHANNELS channels (one texture lane of the GPU), MAX_CHANNELS channels in all; frames
of several volumes are trilinear, ftb or btf (no mip, no iso-surface), with no cutaways,
caps or mip channels.

Lighting (docs/LIGHTING.md): the lights are given in scene space and lit in frame space; each
volume's channels are lit by the gradients of their own fields in the volume's own box, moved
into frame space (by the transpose of the frame -> box map, so a non-uniform scale bends the
normals as it bends the surfaces); the shading's fade is measured in each volume's finest voxel
in frame units (:attr:`SceneRequest.voxels`), as a volume's anisotropic spacing is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .camera import Camera
from .channels import ChannelStyle
from .cuts import Cuts
from .errors import SettingsError
from .lighting import Light, Shading, shading_of
from .request import RenderRequest, channel_styles, make_request
from .settings import RenderSettings
from .transfer import TransferFunction
from .volume import MAX_CHANNELS, Volume

MAX_SCENE_VOLUMES = 4
# one GPU texture lane a volume (core.gpu.volume_texture.LANE_CHANNELS components)
MAX_PLACED_CHANNELS = 4
# half-spaces a volume is kept by: its box's 6 faces, 6 clip planes, 2 crop boxes of 6 faces
MAX_SCENE_FACES = 6 + 6 + 2 * 6
# a placement whose box spans less than this (scene units cubed) is flat
MIN_PLACED_VOLUME = 1e-12
# coordinates beyond this (scene units) are a mistake
MAX_SCENE_COORDINATE = 1e6
SCENE_COMPOSITING = ("ftb", "btf")

Matrix = np.ndarray


def placement(corner: Sequence[float], size: Sequence[float], volume: Volume) -> Matrix:
    """The box-to-scene affine that puts ``volume``'s box at ``corner`` with ``size`` (scene
    units, each side > 0): the CLI's --place X Y Z SX SY SZ."""
    corner_v, size_v = (_finite_vector(v, what) for v, what in ((corner, "corner"), (size, "size")))
    if not np.all(size_v > 0.0):
        raise SettingsError(f"place: size must be positive on every axis, got {tuple(size_v.tolist())}")
    matrix = np.eye(4)
    matrix[:3, :3] = np.diag(size_v / volume.extent)
    matrix[:3, 3] = corner_v
    return matrix


def _finite_vector(value: object, what: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SettingsError(f"place: {what} must be 3 numbers, got {value!r}") from None
    if array.size != 3 or not np.all(np.isfinite(array)) or np.any(np.abs(array) > MAX_SCENE_COORDINATE):
        raise SettingsError(f"place: {what} must be 3 finite numbers within {MAX_SCENE_COORDINATE:g}, got {value!r}")
    return array


@dataclass(frozen=True, eq=False)
class PlacedVolume:
    """One volume of a frame: ``to_scene`` (4x4 affine, None: the identity) maps its box space
    [0, extent] into the scene; ``tf`` or ``channels`` (core.channels.ChannelStyle per channel),
    ``window`` and ``cuts`` (in its own box space) as core.request.make_request takes them."""

    volume: Volume
    tf: TransferFunction | None = None
    to_scene: Matrix | None = None
    window: tuple[float, float] | None = None
    channels: Sequence[ChannelStyle] | None = None
    cuts: Cuts | None = None
    name: str = field(default="")

    @property
    def label(self) -> str:
        return self.name or self.volume.name

    def matrix(self) -> Matrix:
        """``to_scene`` checked: a finite invertible affine (SettingsError naming the volume)."""
        if self.to_scene is None:
            return np.eye(4)
        try:
            matrix = np.array(self.to_scene, dtype=np.float64)
        except (TypeError, ValueError):
            raise SettingsError(f"{self.label}: to_scene must be a 4x4 matrix") from None
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise SettingsError(f"{self.label}: to_scene must be a finite 4x4 matrix")
        if not np.allclose(matrix[3], (0.0, 0.0, 0.0, 1.0)):
            raise SettingsError(f"{self.label}: to_scene must be affine (its last row 0 0 0 1)")
        if np.any(np.abs(matrix[:3, 3]) > MAX_SCENE_COORDINATE):
            raise SettingsError(f"{self.label}: to_scene moves the box beyond {MAX_SCENE_COORDINATE:g} scene units")
        if not abs(np.linalg.det(matrix[:3, :3])) * float(np.prod(self.volume.extent)) > MIN_PLACED_VOLUME:
            raise SettingsError(f"{self.label}: to_scene flattens the box (its determinant is about 0)")
        return matrix


def camera_in(camera: Camera, matrix: Matrix) -> Camera:
    """``camera`` seen from the space that ``matrix`` maps into the camera's world: the same
    rays, as points and directions of that space."""
    if not isinstance(camera, Camera):
        raise SettingsError(f"camera must be a core.camera.Camera, got {type(camera).__name__}")
    inverse = np.linalg.inv(matrix)
    moved = {}
    for key, w in (("eye", 1.0), ("target", 1.0), ("up", 0.0)):
        value = getattr(camera, key)
        if value is not None:
            moved[key] = (inverse @ np.append(value, w))[:3]
    return replace(camera, view=camera.view @ matrix, **moved)


@dataclass(frozen=True, eq=False)
class SceneRequest:
    """A validated frame of several volumes (made by :func:`make_scene_request`).

    parts: each volume's own request (its channel styles, windows and settings, its cuts in its
    box space; its camera the frame's seen from its box). to_frame: each volume's box -> frame
    affine (4x4). extent: the frame box [0, extent], longest side 1. camera: in frame space.
    settings: the frame's (samples of the frame's diagonal at ``step``). steps: each volume's
    own step, frame units (a piece is marched at the least of its present volumes'). step: the
    least of them. scene_to_frame: the affine from scene into frame space. shading: the frame's
    lighting, its lights in frame space (None: unlit).
    """

    parts: tuple[RenderRequest, ...]
    to_frame: tuple[Matrix, ...]
    extent: np.ndarray
    camera: Camera
    settings: RenderSettings
    steps: tuple[float, ...]
    scene_to_frame: Matrix
    shading: Shading | None = None

    @property
    def step(self) -> float:
        return min(self.steps)

    @property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.extent))

    @property
    def to_box(self) -> tuple[Matrix, ...]:
        """Each volume's frame -> box affine."""
        return tuple(np.linalg.inv(m) for m in self.to_frame)

    @property
    def to_texture(self) -> tuple[Matrix, ...]:
        """Each volume's frame -> texture coordinates ([0, 1] over its box) affine."""
        return tuple(np.diag([*(1.0 / part.volume.extent), 1.0]) @ box
                     for part, box in zip(self.parts, self.to_box, strict=True))

    @property
    def faces(self) -> tuple[np.ndarray, ...]:
        """Per volume the half-spaces (F, 4: unit normal n, offset w; n . p >= w) of frame space
        where it is present: its box's faces, then its clip planes' and crop boxes' faces."""
        out = []
        for part, box in zip(self.parts, self.to_box, strict=True):
            extent = part.volume.extent
            own = [(tuple(axis), 0.0) for axis in np.eye(3)] + [(tuple(-axis), -float(extent[i]))
                                                              for i, axis in enumerate(np.eye(3))]
            own += [(normal, offset) for normal, offset, _ in part.cuts.keep_faces]
            rows = []
            for normal, offset in own:
                # n . (A p + b) >= w  <=>  (A^T n) . p >= w - n . b
                n = np.asarray(normal, dtype=np.float64)
                moved = box[:3, :3].T @ n
                length = float(np.linalg.norm(moved))
                rows.append((*(moved / length), (offset - float(n @ box[:3, 3])) / length))
            out.append(np.array(rows))
        return tuple(out)

    def spans(self, origin: np.ndarray, direction: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        """Where each volume is present on rays origin + t direction over [t0, t1]: (..., V, 2),
        empty where start >= end (addon/shaders/scene.glsl computes the same)."""
        origin, direction = np.asarray(origin, np.float64), np.asarray(direction, np.float64)
        out = []
        for faces in self.faces:
            start, end = np.array(t0, dtype=np.float64, copy=True), np.array(t1, dtype=np.float64, copy=True)
            for row in faces:
                height = origin @ row[:3] - row[3]
                rate = direction @ row[:3]
                with np.errstate(divide="ignore", invalid="ignore"):
                    crossing = -height / rate
                start = np.where(rate > 0, np.maximum(start, crossing), start)
                end = np.where(rate < 0, np.minimum(end, crossing), end)
                end = np.where((rate == 0) & (height < 0), -np.inf, end)
            out.append(np.stack([start, end], axis=-1))
        return np.stack(out, axis=-2)

    @property
    def voxels(self) -> tuple[float, ...]:
        """Each volume's finest voxel in frame units: the unit of its shading's fade."""
        return tuple(float(np.min(np.linalg.norm(m[:3, :3], axis=0) * part.volume.extent / np.array(part.volume.dims)))
                     for part, m in zip(self.parts, self.to_frame, strict=True))

    def lengths(self, direction: np.ndarray) -> np.ndarray:
        """Box units of each volume per frame unit along unit ``direction`` (..., 3): (..., V)."""
        return np.stack([np.linalg.norm(np.asarray(direction) @ box[:3, :3].T, axis=-1) for box in self.to_box], axis=-1)


def lights_in(lights: Sequence[Light], matrix: Matrix) -> tuple[Light, ...]:
    """``lights`` moved by the affine ``matrix``: positions as points, directions as vectors."""
    out = []
    for light in lights:
        if not isinstance(light, Light):
            raise SettingsError(f"lights must be core.lighting.Light, got {type(light).__name__}")
        if light.kind == "directional":
            vector = matrix[:3, :3] @ np.array(light.vector)
        else:
            vector = (matrix @ np.array([*light.vector, 1.0]))[:3]
        out.append(Light(light.kind, tuple(float(v) for v in vector), light.color, light.strength))
    return tuple(out)


def make_scene_request(volumes: Sequence[PlacedVolume], camera: Camera,
                       settings: RenderSettings | None = None, *,
                       lights: Sequence[Light] | None = None) -> RenderRequest | SceneRequest:
    """The validated request of a frame of ``volumes`` seen by ``camera`` and lit by ``lights``
    (scene space; None: the headlight) as the settings' shading says: one volume alone is
    make_request's (the camera and lights moved into its box), several a SceneRequest.
    Raises SettingsError naming the volume for what a frame of several cannot render."""
    volumes = list(volumes)
    if not 1 <= len(volumes) <= MAX_SCENE_VOLUMES:
        raise SettingsError(f"a frame holds 1 to {MAX_SCENE_VOLUMES} volumes, got {len(volumes)}")
    for placed in volumes:
        if not isinstance(placed, PlacedVolume):
            raise SettingsError(f"a frame's volumes must be core.scene.PlacedVolume, got {type(placed).__name__}")
    matrices = [placed.matrix() for placed in volumes]
    settings = settings or RenderSettings()
    if len(volumes) == 1:
        placed = volumes[0]
        return make_request(placed.volume, placed.tf, camera_in(camera, matrices[0]), settings,
                            window=placed.window, cuts=placed.cuts, channels=placed.channels,
                            lights=lights_in(lights, np.linalg.inv(matrices[0])) if lights else None)
    total = sum(placed.volume.channel_count for placed in volumes)
    if total > MAX_CHANNELS:
        raise SettingsError(f"a frame of several volumes holds at most {MAX_CHANNELS} channels in all, got {total}")
    if settings.compositing not in SCENE_COMPOSITING:
        raise SettingsError(f"a frame of several volumes composites {' or '.join(SCENE_COMPOSITING)}, "
                            f"not {settings.compositing}")
    scene_to_frame, extent = scene_frame(volumes)
    shading = shading_of(settings, lights_in(lights, scene_to_frame) if lights else None)
    frame_camera = camera_in(camera, np.linalg.inv(scene_to_frame))
    parts, to_frame = [], []
    for placed, matrix in zip(volumes, matrices, strict=True):
        parts.append(_part(placed, camera_in(camera, matrix), settings))
        to_frame.append(scene_to_frame @ matrix)
    # each volume's step in frame units: its own, by the least its placement stretches a length
    steps = tuple(part.step * float(np.linalg.svd(m[:3, :3], compute_uv=False).min())
                  for part, m in zip(parts, to_frame, strict=True))
    step = min(steps)
    diagonal = float(np.linalg.norm(extent))
    frame_settings = settings.replace(samples=max(1, int(np.ceil(settings.rays * diagonal / step))),
                                      table_size=max(part.settings.table_size for part in parts))
    return SceneRequest(tuple(parts), tuple(to_frame), extent, frame_camera, frame_settings, steps, scene_to_frame,
                        shading)



def overlap_groups(volumes: Sequence[PlacedVolume]) -> list[list[int]]:
    """The indices of ``volumes`` in groups whose placed boxes overlap (transitively), each in
    index order, the groups by their first index: each group is one frame's integral (a group
    of one renders as today); volumes in different groups composite as separate frames. Boxes
    that only touch do not overlap. Exact for any affine placement (the separating-axis test
    of two parallelepipeds)."""
    boxes = [_box_corners(placed) for placed in volumes]
    group = list(range(len(volumes)))

    def root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    for i in range(len(volumes)):
        for j in range(i + 1, len(volumes)):
            if _boxes_overlap(boxes[i], boxes[j]):
                group[max(root(i), root(j))] = min(root(i), root(j))
    out: dict[int, list[int]] = {}
    for i in range(len(volumes)):
        out.setdefault(root(i), []).append(i)
    return list(out.values())


def _box_corners(placed: PlacedVolume) -> np.ndarray:
    """The 8 scene-space corners (8, 3) of a placed volume's box."""
    extent = placed.volume.extent
    box = np.array([[x, y, z, 1.0] for x in (0.0, extent[0]) for y in (0.0, extent[1]) for z in (0.0, extent[2])])
    return (box @ placed.matrix().T)[:, :3]


def _boxes_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two parallelepipeds (their corners, in _box_corners' order) share an inside: no
    separating axis among their face normals and the cross products of their edges."""
    def edges(corners: np.ndarray) -> np.ndarray:  # corner 0 to corners 4 (x), 2 (y), 1 (z)
        return corners[[4, 2, 1]] - corners[0]

    ea, eb = edges(a), edges(b)
    axes = [np.cross(ea[1], ea[2]), np.cross(ea[2], ea[0]), np.cross(ea[0], ea[1]),
            np.cross(eb[1], eb[2]), np.cross(eb[2], eb[0]), np.cross(eb[0], eb[1])]
    axes += [np.cross(u, v) for u in ea for v in eb]
    scale = max(float(np.abs(a).max()), float(np.abs(b).max()), 1.0)
    for axis in axes:
        length = float(np.linalg.norm(axis))
        if length <= 1e-12 * scale * scale:
            continue  # parallel edges: no axis
        pa, pb = a @ (axis / length), b @ (axis / length)
        if pa.max() <= pb.min() + 1e-12 * scale or pb.max() <= pa.min() + 1e-12 * scale:
            return False
    return True

def _part(placed: PlacedVolume, camera: Camera, settings: RenderSettings) -> RenderRequest:
    """The request of one volume of a frame of several, checked for what such a frame renders."""
    volume, name = placed.volume, placed.label
    if volume.channel_count > MAX_PLACED_CHANNELS:
        raise SettingsError(f"{name}: a volume of a frame of several holds at most {MAX_PLACED_CHANNELS} "
                            f"channels, it has {volume.channel_count}")
    cuts = placed.cuts or Cuts()
    if not isinstance(cuts, Cuts):
        raise SettingsError(f"{name}: cuts must be a core.cuts.Cuts or None, got {type(cuts).__name__}")
    if cuts.cutaways:
        raise SettingsError(f"{name}: cutaways do not apply to a volume of a frame of several (planes and crops do)")
    if any(cut.cap != "none" for cut in (*cuts.planes, *cuts.crops)):
        raise SettingsError(f"{name}: caps do not apply to a volume of a frame of several")
    styles = channel_styles(volume, placed.tf, placed.window, placed.channels)
    if any(style.shown and style.blend == "mip" for style in styles):
        raise SettingsError(f"{name}: mip channels do not apply to a frame of several volumes")
    try:
        return make_request(volume, styles[0].tf, camera, settings, cuts=cuts, channels=styles)
    except SettingsError as e:
        raise SettingsError(f"{name}: {e}") from None


def scene_frame(volumes: Sequence[PlacedVolume]) -> tuple[Matrix, np.ndarray]:
    """(scene -> frame affine, frame extent) of ``volumes``: their placed boxes' bounding box
    moved to the origin, its longest side 1 (a default camera there frames them all)."""
    points = np.concatenate([_box_corners(placed) for placed in volumes])
    lo, hi = points.min(axis=0), points.max(axis=0)
    longest = float((hi - lo).max())
    scene_to_frame = np.diag([1.0 / longest] * 3 + [1.0])
    scene_to_frame[:3, 3] = -lo / longest
    return scene_to_frame, (hi - lo) / longest
