"""The Blender object of a volume: a box of the volume's proportions, centred on its origin.

The mesh has the box's 8 corners and 12 edges but no faces, so no other engine renders it; it
is displayed as bounds. Its material holds the transfer function as a Color Ramp node, which
makes the ramp editable in the Shader Editor as well as in the VolRay panel.
"""

from __future__ import annotations

from collections.abc import Iterator
from itertools import product

import bpy
import numpy as np
from mathutils import Vector

from ..core import SettingsError, TransferFunction, Volume
from ..core.transfer import MIN_UNIT
from . import cache, ramp

RAMP_NODE = "VolRay Transfer Function"
_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def is_volume(obj: bpy.types.ID | None) -> bool:
    return isinstance(obj, bpy.types.Object) and obj.type == "MESH" and obj.volray.is_volume


def volumes(objects: Iterator[bpy.types.Object] | None = None) -> list[bpy.types.Object]:
    return [o for o in (bpy.data.objects if objects is None else objects) if is_volume(o)]


def box_size(volume: Volume, longest: float) -> Vector:
    """The box in object space: the volume's proportions, longest side ``longest``."""
    return Vector(volume.extent * longest)


def box_to_local(obj: bpy.types.Object, volume: Volume) -> np.ndarray:
    """Maps the core's box [0, extent] (data x, y, z) onto the object's centred local box."""
    longest = obj.volray.box_size
    matrix = np.diag([longest, longest, longest, 1.0])
    matrix[:3, 3] = -volume.extent * longest / 2
    return matrix


def ramp_node(obj: bpy.types.Object) -> bpy.types.ShaderNodeValToRGB | None:
    mat = obj.volray.transfer_material
    if mat is None or mat.node_tree is None:
        return None
    node = mat.node_tree.nodes.get(RAMP_NODE)
    return node if node is not None and node.bl_idname == "ShaderNodeValToRGB" else None


def transfer_function(obj: bpy.types.Object) -> TransferFunction:
    """The volume's ramp as a core transfer function (its opacity unit included)."""
    node = ramp_node(obj)
    if node is None:
        raise SettingsError(f"{obj.name}: the transfer function node {RAMP_NODE!r} is missing; "
                            "apply a preset to make a new one")
    return ramp.to_transfer_function(node.color_ramp, unit=opacity_unit(obj), name=f"{obj.name} transfer function")


def opacity_unit(obj: bpy.types.Object) -> float | None:
    """The object's opacity unit as the core takes it: None for 0 (one voxel), else at least
    the core's MIN_UNIT. The property allows any value from 0 to MAX_UNIT, and Blender keeps
    it in float32, where 1e-6 is 9.99999997e-07: a positive value below the minimum is the
    minimum, so every value the property allows renders."""
    value = obj.volray.opacity_unit
    return max(float(value), MIN_UNIT) if value > 0 else None


def set_transfer_function(obj: bpy.types.Object, tf: TransferFunction) -> None:
    """Writes ``tf`` into the volume's ramp (making the material or node anew if deleted)."""
    node = ramp_node(obj)
    if node is None:
        mat = obj.volray.transfer_material
        if mat is None or mat.node_tree is None:
            mat = obj.volray.transfer_material = _new_material(f"{obj.name} Transfer")
            if obj.data.materials:
                obj.data.materials[0] = mat
            else:
                obj.data.materials.append(mat)
        node = _new_ramp_node(mat)
    ramp.set_from_transfer_function(node.color_ramp, tf)
    obj.volray.opacity_unit = tf.unit or 0.0


def _corners(size: Vector) -> np.ndarray:
    """The box's 8 corners (8, 3) float32, as the mesh stores them."""
    return (np.array(list(product((-0.5, 0.5), repeat=3))) * np.array(size)).astype(np.float32)


def _set_corners(mesh: bpy.types.Mesh, size: Vector) -> None:
    coords = _corners(size)
    if len(mesh.vertices) != 8:
        mesh.clear_geometry()
        mesh.from_pydata(coords.tolist(), _EDGES, [])
    else:
        mesh.vertices.foreach_set("co", coords.ravel())
    mesh.update()


def _new_material(name: str) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.x: node trees are opt-in
        mat.use_nodes = True
    mat.node_tree.nodes.clear()  # no surface shader: the ramp is all there is
    return mat


def _new_ramp_node(mat: bpy.types.Material) -> bpy.types.ShaderNodeValToRGB:
    node = mat.node_tree.nodes.new("ShaderNodeValToRGB")
    node.name, node.label = RAMP_NODE, "Transfer Function"
    return node


def create(volume: Volume, source: str, hints: cache.Hints, tf: TransferFunction, *, name: str,
           longest: float, collection: bpy.types.Collection,
           location: Vector | None = None) -> bpy.types.Object:
    """A new volume object linked to ``collection``; on any failure nothing is left behind."""
    created: list[tuple[bpy.types.bpy_prop_collection, bpy.types.ID]] = []
    try:
        mesh = bpy.data.meshes.new(name)
        created.append((bpy.data.meshes, mesh))
        mat = _new_material(f"{name} Transfer")
        created.append((bpy.data.materials, mat))
        ramp.set_from_transfer_function(_new_ramp_node(mat).color_ramp, tf)
        obj = bpy.data.objects.new(name, mesh)
        created.append((bpy.data.objects, obj))
        _set_corners(mesh, box_size(volume, longest))
        mesh.materials.append(mat)
        obj.display_type = "BOUNDS"
        if location is not None:
            obj.location = location
        s = obj.volray
        # before is_volume: the update callbacks do nothing until the object is complete
        s.source = source
        s.dims = hints.dims or (0, 0, 0)
        s.dtype = hints.dtype or s.dtype
        s.byte_order = hints.byte_order or s.byte_order
        s.spacing = hints.spacing or (0.0, 0.0, 0.0)
        s.header_bytes = hints.header_bytes or 0
        s.box_size = longest
        s.window = volume.window
        s.opacity_unit = tf.unit or 0.0
        s.transfer_material = mat
        s.is_volume = True
        collection.objects.link(obj)
    except BaseException:
        for data, block in reversed(created):
            data.remove(block)
        raise
    return obj


def refresh(obj: bpy.types.Object) -> None:
    """Fits the box to what the source now holds (after a new path, new hints or box size).

    The source and box size are the object's own, the mesh may not be: a linked duplicate
    (Alt+D) shares it. A box that must change gets a mesh of its own first, so the other
    objects keep theirs."""
    if not is_volume(obj) or obj.library is not None:
        return
    volume, _ = cache.lookup(obj)
    if volume is None:  # a missing file keeps the box it had
        return
    size = box_size(volume, obj.volray.box_size)
    if _has_corners(obj.data, size):
        return
    if obj.data.users > 1:
        obj.data = obj.data.copy()
    _set_corners(obj.data, size)


def _has_corners(mesh: bpy.types.Mesh, size: Vector) -> bool:
    if len(mesh.vertices) != 8 or len(mesh.edges) != len(_EDGES):
        return False
    coords = np.empty(8 * 3, np.float32)
    mesh.vertices.foreach_get("co", coords)
    return bool(np.array_equal(coords, _corners(size).ravel()))


def remove(obj: bpy.types.Object) -> None:
    """Deletes a volume object with its box mesh and ramp material (when nothing else uses them)."""
    mesh, mat = obj.data, obj.volray.transfer_material
    bpy.data.objects.remove(obj)
    if mesh is not None and mesh.users == 0:
        bpy.data.meshes.remove(mesh)
    if mat is not None and mat.users == 0:
        bpy.data.materials.remove(mat)
