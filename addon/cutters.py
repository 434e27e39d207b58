"""Cutters: Blender objects that cut a volume, as the core's cuts (core.cuts) in its box space.

A volume's ``obj.volray.cutters`` lists them. The kind comes from the object: an Empty shown as
a Cube is a box (its cube spans [-size, size]^3 in its own frame, size its display size), an
Empty shown as a Single Arrow, Plain Axes, Circle or Image, or a mesh, is a plane through its
origin whose normal is its local +Z (a Circle's +Y: Blender draws the circle in its local XZ
plane, and the cut lies in it). A box keeps its inside (a crop); inverted it cuts its
inside away (a cutaway). A plane keeps the side its normal points to; inverted the other side.

Cutters are read from the object the frame gives: an evaluated volume (a final frame) points at
the evaluated cutters of the same depsgraph, so animated cutters cut every frame as it is; the
viewport's original objects hold the live transforms of the view being dragged in.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, PointerProperty

from ..core import SettingsError, VolRayError
from ..core.cuts import CAPS, ClipPlane, CutBox, Cuts
from . import cache, objects

BOX, PLANE = "box", "plane"
KINDS = (BOX, PLANE)
BOX_DISPLAYS = ("CUBE",)
# each plane display's normal in the Empty's frame: the axis its shape points along or lies across
PLANE_NORMALS = {"SINGLE_ARROW": (0.0, 0.0, 1.0), "PLAIN_AXES": (0.0, 0.0, 1.0), "CIRCLE": (0.0, 1.0, 0.0),
                 "IMAGE": (0.0, 0.0, 1.0)}
MESH_NORMAL = (0.0, 0.0, 1.0)
KIND_ICONS = {BOX: "MESH_CUBE", PLANE: "MESH_PLANE"}
USABLE = "an Empty shown as a Cube (a box) or as a Single Arrow, Plain Axes, Circle or Image, or a mesh (a plane)"
_CAP_LABELS = {
    "none": ("Hollow", "The cut shows what lies behind it"),
    "tf": ("Transfer Function", "The cut face shows the data on it through the transfer function, opaque"),
    "grey": ("Grey", "The cut face shows the data on it as an opaque grey slice over the value window"),
}
CAP_ITEMS = [(cap, *_CAP_LABELS.get(cap, (cap.title(), ""))) for cap in CAPS]


def kind_of(obj: bpy.types.Object | None) -> str | None:
    """"box" or "plane" for an object that can cut, None for any other (or none)."""
    if obj is None:
        return None
    if obj.type == "EMPTY":
        if obj.empty_display_type in BOX_DISPLAYS:
            return BOX
        return PLANE if obj.empty_display_type in PLANE_NORMALS else None
    return PLANE if obj.type == "MESH" and not objects.is_volume(obj) else None


def _may_cut(_item: bpy.types.PropertyGroup, obj: bpy.types.Object) -> bool:
    # an Empty of any display is offered: its display can still be changed to a usable one
    return obj.type == "EMPTY" or (obj.type == "MESH" and not objects.is_volume(obj))


class Cutter(bpy.types.PropertyGroup):
    object: PointerProperty(
        name="Object", type=bpy.types.Object, poll=_may_cut,
        description="The Empty or mesh that cuts: an Empty shown as a Cube is a box; one shown as a "
                    "Single Arrow, Plain Axes, Circle or Image, or a mesh, is a plane through its origin, "
                    "normal along its local Z (a Circle: across its circle, local Y)")
    invert: BoolProperty(
        name="Invert", default=False,
        description="A box: cut its inside away (a cutaway) instead of keeping only its inside (a crop); "
                    "a plane: keep the other side")
    cap: EnumProperty(name="Cap", items=CAP_ITEMS, default=CAPS[0], description="What the cut face shows")
    enabled: BoolProperty(name="Enabled", default=True, description="Cut with this cutter")

    @property
    def kind(self) -> str | None:
        return kind_of(self.object)


class CutterList(bpy.types.UIList):
    """A volume's cutters, each a row: the toggle, the object (its kind's icon) and invert."""

    bl_idname = "VOLRAY_UL_cutters"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "object", text="", icon=KIND_ICONS.get(item.kind, "ERROR"))
        row.prop(item, "invert", text="", icon="ARROW_LEFTRIGHT")


def draw(layout: bpy.types.UILayout, volume: bpy.types.Object) -> None:
    """The cutter list with add and remove buttons, and the active cutter's fields."""
    settings = volume.volray
    row = layout.row()
    row.template_list(CutterList.bl_idname, "", settings, "cutters", settings, "active_cutter", rows=3)
    buttons = row.column(align=True)
    buttons.operator_menu_enum("volray.add_cutter", "kind", text="", icon="ADD")
    buttons.operator("volray.remove_cutter", text="", icon="REMOVE")
    if not 0 <= settings.active_cutter < len(settings.cutters):
        return
    item = settings.cutters[settings.active_cutter]
    col = layout.column()
    col.prop(item, "object")
    kind = item.kind
    if item.object is not None and kind is None:
        col.label(text=f"This does not cut: use {USABLE}", icon="ERROR")
    elif kind is not None:
        col.label(text=_kind_text(kind, item.invert), icon=KIND_ICONS[kind])
    col.prop(item, "invert")
    col.prop(item, "cap")


def _kind_text(kind: str, invert: bool) -> str:
    if kind == BOX:
        return "Box: cuts its inside away (cutaway)" if invert else "Box: keeps its inside (crop)"
    return "Plane: keeps the side its normal points away from" if invert else "Plane: keeps the side its normal points to"


def cuts_in_box(volume: bpy.types.Object, box_to_world: np.ndarray) -> Cuts:
    """The cuts of ``volume``'s enabled cutters in the box space of a volume placed by
    ``box_to_world`` (box -> world, double precision): points map through its inverse,
    normals through the inverse transpose. A slot without an object, a disabled cutter and one
    hidden from renders cut nothing. Raises SettingsError naming the cutter for one that cannot
    cut (an Empty of another display, a zero scale), and for more cutters of a kind than the
    core takes."""
    try:
        world_to_box = np.linalg.inv(np.asarray(box_to_world, dtype=np.float64))
    except np.linalg.LinAlgError:
        raise SettingsError("a volume scaled to nothing (a zero scale) cannot be cut") from None
    planes, crops, cutaways = [], [], []
    for item in volume.volray.cutters:
        obj = item.object
        if obj is None or not item.enabled or obj.hide_render:
            continue
        try:
            cut = _cut(obj, item, world_to_box)
        except VolRayError as e:
            raise SettingsError(f"cutter {obj.name!r}: {e}") from None
        (planes if isinstance(cut, ClipPlane) else cutaways if item.invert else crops).append(cut)
    return Cuts(tuple(planes), tuple(crops), tuple(cutaways))


def _cut(obj: bpy.types.Object, item: Cutter, world_to_box: np.ndarray) -> ClipPlane | CutBox:
    kind = kind_of(obj)
    if kind is None:
        what = (f"an Empty shown as {obj.empty_display_type.replace('_', ' ').title()}" if obj.type == "EMPTY"
                else "a volume" if objects.is_volume(obj) else f"a {obj.type.lower()} object")
        raise SettingsError(f"{what} does not cut: use {USABLE}")
    to_box = world_to_box @ np.array(obj.matrix_world, dtype=np.float64)
    linear = to_box[:3, :3]
    if not abs(float(np.linalg.det(linear))) > 0.0:
        raise SettingsError("it is scaled to nothing (a zero scale on an axis), so it has no "
                            f"{kind} to cut with; give it a scale")
    origin = tuple(to_box[:3, 3])
    if kind == BOX:
        axes = linear * float(obj.empty_display_size)  # the cube is [-size, size]^3
        return CutBox(origin, tuple(tuple(axes[:, i]) for i in range(3)), item.cap)
    local = PLANE_NORMALS[obj.empty_display_type] if obj.type == "EMPTY" else MESH_NORMAL
    normal = np.linalg.inv(linear).T @ np.array(local)
    return ClipPlane(origin, tuple(-normal if item.invert else normal), item.cap)


def add(volume: bpy.types.Object, kind: str | None = None, *, obj: bpy.types.Object | None = None,
        invert: bool = False, cap: str = CAPS[0]) -> bpy.types.Object:
    """Adds a cutter to ``volume``'s list and returns its object: ``obj`` when given (an Empty
    or a mesh other than a volume), else a new Empty parented to the volume, so it moves with
    it: for ``kind`` "box" a Cube spanning the volume's box, for "plane" a Single Arrow through
    its centre along the volume's Z. Everything is checked first: a SettingsError leaves the
    scene as it was."""
    if not objects.is_volume(volume):
        raise SettingsError(f"{getattr(volume, 'name', volume)!r} is not a VolRay volume")
    if cap not in CAPS:
        raise SettingsError(f"cutter cap must be one of {', '.join(CAPS)}; got {cap!r}")
    if obj is not None:
        if kind_of(obj) is None:
            raise SettingsError(f"{obj.name!r} cannot cut: use {USABLE}")
        if kind is not None and kind != kind_of(obj):
            raise SettingsError(f"{obj.name!r} is a {kind_of(obj)} cutter, not a {kind}")
    elif kind not in KINDS:
        raise SettingsError(f"cutter kind must be one of {', '.join(KINDS)}; got {kind!r}")
    else:
        obj = _new_empty(volume, kind)
    item = volume.volray.cutters.add()
    item.object, item.invert, item.cap = obj, bool(invert), cap
    volume.volray.active_cutter = len(volume.volray.cutters) - 1
    return obj


def _new_empty(volume: bpy.types.Object, kind: str) -> bpy.types.Object:
    data, error = cache.lookup(volume)
    if data is None:
        raise VolRayError(error)
    size = objects.box_size(data, volume.volray.box_size)
    empty = bpy.data.objects.new(f"{volume.name} {'Crop' if kind == BOX else 'Clip'}", None)
    try:
        if kind == BOX:
            empty.empty_display_type, empty.empty_display_size = "CUBE", 1.0
            empty.scale = size / 2  # the cube spans [-1, 1]^3: the half sides
        else:
            empty.empty_display_type, empty.empty_display_size = "SINGLE_ARROW", max(size) / 2
        empty.parent = volume  # at the volume's origin, its box's centre
        collections = volume.users_collection or (bpy.context.scene.collection,)
        collections[0].objects.link(empty)
    except BaseException:
        bpy.data.objects.remove(empty)
        raise
    return empty


def remove(volume: bpy.types.Object, index: int) -> None:
    """Takes cutter ``index`` off ``volume``'s list (its object stays in the scene)."""
    cutters = volume.volray.cutters
    if not 0 <= index < len(cutters):
        raise SettingsError(f"{volume.name!r} has no cutter {index}")
    cutters.remove(index)
    volume.volray.active_cutter = max(0, min(index, len(cutters) - 1))


def cutter_objects() -> set[bpy.types.Object]:
    """The objects on any volume's cutter list."""
    return {item.object for volume in objects.volumes() for item in volume.volray.cutters
            if item.object is not None}


CLASSES = (Cutter, CutterList)
