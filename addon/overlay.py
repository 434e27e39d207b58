"""The viewport: a SpaceView3D draw handler ray-casts each visible volume and draws the image
(volumes whose boxes overlap in one integral: frame.groups).

Rays stop at the scene's opaque surfaces (the viewport's depth buffer goes to the core), the
image goes through the scene's view transform as final frames do (display.py) and over the
scene with premultiplied alpha. While the view or a volume changes, frames
are cast at a lower resolution and sample count; a timer asks for a full frame once it rests.
The lights visible in the view light the volumes (lights.py; none: the headlight).

A bricked volume (core/bricks.py) is drawn at once with the bricks resident, coarse first: each
draw uploads its plan's missing bricks for at most PROGRESSIVE_SECONDS (on the GL thread, worker.py)
and, while some are still missing and the last draw loaded more, a timer redraws the view,
until the frame is the one a final frame would show.

What keeps a volume from being drawn (a GPU error, an unreadable file) and the warnings of its
render (a reduced level of detail) are the region's problems: drawn as text lines in the view's
corner (a POST_PIXEL handler, with blf) and printed to the console once each.
"""

import time
import zlib
from dataclasses import dataclass, field

import blf
import bpy
import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader
from mathutils import Matrix

from ..core import RenderSettings, VolRayError
from . import display, frame, handlers, lights, meshes, objects, series, worker

REST_SECONDS = 0.3      # no change for this long: cast the full frame
COARSE_SCALE = 0.5      # resolution while moving
COARSE_SAMPLES = 0.25   # fraction of the samples while moving
FORGET_SECONDS = 60.0   # a region not drawn for this long has closed: free its textures
WARNING_PREFIX = "warning: "  # a problem that is a render's warning (the volume is still drawn)
TEXT_SIZE = 12          # points, of the problems drawn in the view
TEXT_MARGIN = 10        # pixels from the view's lower left corner
MAX_TEXT_LINES = 4
ERROR_COLOR = (1.0, 0.35, 0.3, 1.0)
WARNING_COLOR = (1.0, 0.8, 0.3, 1.0)
PROGRESSIVE_SECONDS = 0.05   # of brick uploads per draw past the coarsest level (progressive refinement)


@dataclass
class _Region:
    key: tuple = ()
    changed_at: float = 0.0
    seen_at: float = 0.0
    coarse: bool = False
    # (group name, n) -> (content key, GPUTexture, warnings, bricks drawn while some are missing, else None)
    textures: dict = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)  # of the last draw, shown in the view


_regions: dict[int, _Region] = {}
_reported: set[str] = set()
_handle = None
_text_handle = None


def interactive(settings: RenderSettings) -> RenderSettings:
    """The cheaper settings of a frame cast while the view moves."""
    rays = max(1, settings.rays // 2)
    return settings.replace(rays=rays, samples=max(rays, round(settings.samples * COARSE_SAMPLES)))


def _matrix_key(m: Matrix) -> tuple:
    return tuple(tuple(row) for row in m)


def _resample(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour depth at the pixel centres of a smaller image."""
    h, w = depth.shape
    ys = ((np.arange(size[1]) + 0.5) * h / size[1]).astype(int)
    xs = ((np.arange(size[0]) + 0.5) * w / size[0]).astype(int)
    return depth[np.ix_(ys, xs)]


def _texture(image: np.ndarray) -> gpu.types.GPUTexture:
    h, w = image.shape[:2]
    # filling a Buffer through numpy is ~6x faster than handing the array to Buffer()
    buffer = gpu.types.Buffer("FLOAT", (h, w * 4))
    meshes.buffer_array(buffer, (h, w * 4))[...] = image[::-1].reshape(h, w * 4)  # GL textures start at the bottom row
    return gpu.types.GPUTexture((w, h), format="RGBA32F", data=buffer)


_shader = None
_batch = None


def _draw_texture(texture: gpu.types.GPUTexture) -> None:
    """Draws ``texture`` over the whole framebuffer with premultiplied alpha."""
    global _shader, _batch
    if _batch is None:
        _shader = gpu.shader.from_builtin("IMAGE")
        _batch = batch_for_shader(_shader, "TRIS", {"pos": ((-1, -1), (1, -1), (1, 1), (-1, 1)),
                                                     "texCoord": ((0, 0), (1, 0), (1, 1), (0, 1))},
                                  indices=((0, 1, 2), (0, 2, 3)))
    with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
        gpu.matrix.load_identity()
        gpu.matrix.load_projection_matrix(Matrix.Identity(4))
        _shader.uniform_sampler("image", texture)
        _batch.draw(_shader)


def _digest(depth: np.ndarray | None) -> int | None:
    return None if depth is None else zlib.crc32(np.ascontiguousarray(depth))


def draw_volumes(pairs: list[tuple[bpy.types.Object, Matrix]], view: Matrix, projection: Matrix,
                 size: tuple[int, int], depth: np.ndarray | None = None, *,
                 scene_lights: tuple[lights.SceneLight, ...] = (), **options) -> list[str]:
    """Ray-casts the (object, world matrix) pairs, lit by ``scene_lights`` (world space; none:
    the headlight), and draws them into the bound framebuffer (see draw_items for the
    options); returns what kept volumes from being drawn and the warnings of their renders."""
    items, problems = frame.build(pairs, scene_lights=scene_lights)
    return problems + draw_items(items, view, projection, size, depth, **options)


def draw_items(items: list[frame.VolumeItem], view: Matrix, projection: Matrix, size: tuple[int, int],
               depth: np.ndarray | None = None, *, coarse: bool = False, textures: dict | None = None,
               depth_digest: int | None = None, transform: display.ViewTransform | None = None) -> list[str]:
    """Ray-casts ``items`` (built once per draw, frame.build) and draws them into the bound
    framebuffer, through the view ``transform`` (scene-linear to display) when given; items
    whose boxes overlap in one integral (frame.groups, whose fallback warnings it returns).

    depth: the framebuffer's (H, W) window depth, row 0 at the top. coarse: the cheaper
    interactive frame. textures: a cache of last frames by group (reused when nothing changed).
    depth_digest: the depth's digest if the caller has it already. Returns what kept volumes
    from being drawn, and the VolRayWarnings of their renders as ``warning: <object>: ...``
    (kept with the cached frame, so a warning stays shown while its frame is). A bricked
    volume's frame still missing bricks is cast again at the next draw (refining()).
    """
    textures = {} if textures is None else textures
    view_key = (_matrix_key(view), _matrix_key(projection), tuple(size), coarse,
                _digest(depth) if depth_digest is None else depth_digest, None if transform is None else transform.key)
    cast_size = tuple(max(1, round(v * COARSE_SCALE)) for v in size) if coarse else tuple(size)
    cast_depth = None if depth is None else (_resample(depth, cast_size) if coarse else depth)
    groups, fallbacks = frame.groups(items, view, projection)
    problems, drawn = [f"{WARNING_PREFIX}{warning}" for warning in fallbacks], set()
    slots: dict[str, int] = {}  # instances of one object are groups of one name: each its own texture
    blend, depth_test, depth_mask = gpu.state.blend_get(), gpu.state.depth_test_get(), gpu.state.depth_mask_get()
    gpu.state.blend_set("ALPHA_PREMULT")
    gpu.state.depth_test_set("NONE")  # occlusion already happened in the rays
    gpu.state.depth_mask_set(False)
    try:
        for group in frame.far_to_near(groups, view):
            try:
                slot = (group.name, slots.setdefault(group.name, 0))
                slots[group.name] += 1
                key = (view_key, group.key)
                cached = textures.get(slot)
                if cached is None or cached[0] != key or cached[3] is not None:
                    settings = interactive(group.settings) if coarse else group.settings
                    image = group.render(view, projection, cast_size, cast_depth, settings=settings,
                                         progressive=PROGRESSIVE_SECONDS)
                    found = [f"{WARNING_PREFIX}{item.name}: {_one_line(message)}"
                             for item in group.items for message in worker.volume_warnings(item.volume)]
                    if transform is not None:
                        image = transform.apply(image)
                    cached = textures[slot] = (key, _texture(image), found, _missing(group, cached, key))
            except VolRayError as e:
                problems.append(str(e))
                continue
            drawn.add(slot)
            problems += cached[2]
            _draw_texture(cached[1])
    finally:
        gpu.state.blend_set(blend)
        gpu.state.depth_test_set(depth_test)
        gpu.state.depth_mask_set(depth_mask)
    for name in set(textures) - drawn:
        del textures[name]
    return problems


def _missing(group: frame.VolumeGroup, before: tuple | None, key: tuple) -> int | None:
    """The bricks a bricked group's frame drew from their own voxels (not previews) while some of its plan are still to load, or
    None: complete, or no further along than the last cast of the same view (bricks that keep
    pushing each other out of one pool), so the view stops asking for redraws."""
    bricks = worker.brick_frame(group.items[0].volume) if len(group.items) == 1 else None
    if bricks is None or bricks.complete:
        return None
    if before is not None and before[0] == key and before[3] is not None and bricks.exact <= before[3]:
        return None
    return bricks.exact


def refining(textures: dict) -> bool:
    """Whether a frame of ``textures`` (draw_items' cache) is still missing bricks it is loading."""
    return any(cached[3] is not None for cached in textures.values())


def _visible_volumes(context: bpy.types.Context) -> list[tuple[bpy.types.Object, Matrix]]:
    """The volumes the view shows: the view layer's own and the instances of its visible
    instancers (collection instances, as the view layer's evaluated depsgraph holds them)."""
    view_layer, space = context.view_layer, context.space_data
    # visible_get(viewport=...) honours hidden objects, collections and local view
    pairs = [(o, o.matrix_world) for o in objects.volumes(view_layer.objects)
             if o.visible_get(view_layer=view_layer, viewport=space)]
    for instance in view_layer.depsgraph.object_instances:
        if (instance.is_instance and objects.is_volume(instance.object)
                and instance.parent.original.visible_get(view_layer=view_layer, viewport=space)):
            pairs.append((instance.object, instance.matrix_world.copy()))
    return pairs


def _draw() -> None:
    context = bpy.context
    region, rv3d = context.region, context.region_data
    if rv3d is None or region is None:
        return
    pairs = _visible_volumes(context)
    if not pairs:
        state = _regions.get(region.as_pointer())
        if state is not None:
            state.problems = []  # nothing drawn: nothing to say
        return
    transform = display.cached(context.scene)
    if transform is None:  # made outside drawing, then this view is drawn again
        if not bpy.app.timers.is_registered(_make_view_transform):
            bpy.app.timers.register(_make_view_transform)
        return
    # once per draw: the key and the casts share them
    items, problems = frame.build(pairs, scene_lights=lights.view_lights(context),
                                  frame=context.scene.frame_current_final, wait=False)
    problems += series.viewport_status(obj for obj, _ in pairs)  # a time series' step being read
    now = time.monotonic()
    state = _regions.setdefault(region.as_pointer(), _Region())
    state.seen_at = now
    size = (region.width, region.height)
    depth = meshes.buffer_array(gpu.state.active_framebuffer_get().read_depth(0, 0, *size), size[::-1])[::-1]
    digest = _digest(depth)
    # a change of the view, a volume or the geometry in front of it (a mesh being moved) starts
    # coarse frames
    key = (_matrix_key(rv3d.view_matrix), _matrix_key(rv3d.window_matrix), size, digest,
           tuple(item.key for item in items), tuple(problems))
    if key != state.key:
        state.key, state.changed_at = key, now
    state.coarse = now - state.changed_at < REST_SECONDS
    if state.coarse and not bpy.app.timers.is_registered(_refine):
        bpy.app.timers.register(_refine, first_interval=REST_SECONDS)
    problems += draw_items(items, rv3d.view_matrix, rv3d.window_matrix, size, depth,
                            coarse=state.coarse, textures=state.textures, depth_digest=digest, transform=transform)
    state.problems = problems
    if refining(state.textures) and not bpy.app.timers.is_registered(_load_bricks):
        bpy.app.timers.register(_load_bricks, first_interval=0.0)
    for problem in set(problems) - _reported:  # once each, not every frame
        print(f"VolRay: {problem}")
        _reported.add(problem)
    for pointer in [p for p, r in _regions.items() if now - r.seen_at > FORGET_SECONDS]:
        del _regions[pointer]


def _one_line(message: object) -> str:
    return " ".join(str(message).split())


def problem_lines(problems: list[str]) -> list[tuple[str, tuple[float, float, float, float]]]:
    """The (text, colour) lines the view shows for ``problems``, errors first, at most
    MAX_TEXT_LINES (the last one says how many more there are)."""
    ordered = sorted(dict.fromkeys(problems), key=lambda p: p.startswith(WARNING_PREFIX))
    lines = [(f"VolRay {p}" if p.startswith(WARNING_PREFIX) else f"VolRay error: {p}",
              WARNING_COLOR if p.startswith(WARNING_PREFIX) else ERROR_COLOR) for p in ordered]
    if len(lines) > MAX_TEXT_LINES:
        lines = lines[:MAX_TEXT_LINES - 1] + [(f"... and {len(lines) - MAX_TEXT_LINES + 1} more (see the console)",
                                               lines[MAX_TEXT_LINES - 1][1])]
    return lines


def region_problems(region: bpy.types.Region) -> list[str]:
    """The problems of the last draw of ``region`` (a 3D view's window region)."""
    state = _regions.get(region.as_pointer())
    return list(state.problems) if state is not None else []


def _draw_text() -> None:
    """POST_PIXEL: the region's problems as text lines in its lower left corner."""
    region = bpy.context.region
    if region is None:
        return
    draw_problem_text(problem_lines(region_problems(region)), bpy.context.preferences.system.ui_scale)


def draw_problem_text(lines: list[tuple[str, tuple[float, float, float, float]]], scale: float = 1.0) -> None:
    """Draws ``lines`` (problem_lines) into the bound framebuffer, the last at the bottom left."""
    font = 0
    blf.size(font, TEXT_SIZE * scale)
    step = blf.dimensions(font, "Xg")[1] * 1.5
    for i, (text, color) in enumerate(reversed(lines)):
        blf.color(font, *color)
        blf.position(font, TEXT_MARGIN, TEXT_MARGIN + i * step, 0)
        blf.draw(font, text)


def _make_view_transform() -> None:
    display.view_transform(bpy.context.scene)
    handlers.tag_view3d_redraw()


def _load_bricks() -> None:
    """Timer: redraws the views whose bricked volumes are still loading bricks (a draw handler
    cannot tag its own region)."""
    _tag_regions(lambda state: refining(state.textures))


def _tag_regions(wanted) -> None:
    wm = bpy.context.window_manager
    for window in wm.windows if wm is not None else ():
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                for region in area.regions:
                    state = _regions.get(region.as_pointer()) if region.type == "WINDOW" else None
                    if state is not None and wanted(state):
                        region.tag_redraw()


def _refine() -> float | None:
    """Timer: redraws views whose last frame was coarse once they have rested."""
    now = time.monotonic()
    waiting = [r for r in _regions.values() if r.coarse]
    if not waiting:
        return None
    if any(now - r.changed_at < REST_SECONDS for r in waiting):
        return REST_SECONDS  # still moving somewhere: look again later
    _tag_regions(lambda state: True)
    return None


CLASSES = ()


def register() -> None:
    global _handle, _text_handle
    _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_VIEW")
    _text_handle = bpy.types.SpaceView3D.draw_handler_add(_draw_text, (), "WINDOW", "POST_PIXEL")


def unregister() -> None:
    global _handle, _text_handle, _shader, _batch
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    if _text_handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_text_handle, "WINDOW")
        _text_handle = None
    for timer in (_refine, _make_view_transform, _load_bricks):
        if bpy.app.timers.is_registered(timer):
            bpy.app.timers.unregister(timer)
    _regions.clear()
    _reported.clear()
    _shader = _batch = None
