"""The scene's opaque meshes as VolRay draws them in final frames: flat faces in their
material's base colour under the scene's lights, and their window depth, the one depth buffer
the volumes' rays stop at.

Drawn with Blender's gpu module into an offscreen buffer of the full frame (so a render region
is exactly the same pixels of it); the engine owns a GPU context while it renders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import bpy
import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader
from mathutils import Matrix

from . import objects

DEFAULT_BASE_COLOR = (0.8, 0.8, 0.8)  # Blender's default material


@dataclass(frozen=True)
class Light:
    kind: str                 # SUN, or a light at a position (POINT, SPOT, AREA)
    color: np.ndarray         # colour x energy: W/m^2 for a sun, W else
    vector: np.ndarray        # a sun's direction towards the light, else its position


@dataclass(frozen=True)
class Layer:
    """The drawn meshes of a full frame, row 0 at the top: ``color`` (H, W, 4) premultiplied
    (alpha 1 on a mesh, 0 elsewhere), ``depth`` (H, W) window depth (1 where nothing is)."""

    color: np.ndarray
    depth: np.ndarray


def buffer_array(buffer: gpu.types.Buffer, shape: tuple[int, ...]) -> np.ndarray:
    """A numpy view of a gpu Buffer's memory as ``shape`` (C order), for reading and writing.
    Blender before 5.2 states a Buffer's strides in Fortran order while its memory is in C
    order, so ``np.asarray(buffer)`` alone reads and writes the pixels scrambled there."""
    array = np.asarray(buffer)
    if not array.flags.c_contiguous:
        array = array.T  # the Fortran-order view's transpose walks the memory in C order
    return array.reshape(shape)


def base_color(material: bpy.types.Material | None) -> tuple[float, float, float]:
    """The Principled BSDF's Base Color where the material output shows one unlinked, else the
    material's viewport colour."""
    if material is None:
        return DEFAULT_BASE_COLOR
    tree = material.node_tree
    for node in tree.nodes if tree is not None else ():
        if node.bl_idname == "ShaderNodeBsdfPrincipled":
            socket = node.inputs["Base Color"]
            if not socket.is_linked:
                return tuple(socket.default_value)[:3]
    return tuple(material.diffuse_color)[:3]


def scene_lights(depsgraph: bpy.types.Depsgraph) -> list[Light]:
    lights = []
    for inst in depsgraph.object_instances:
        if inst.object.type != "LIGHT":
            continue
        light, matrix = inst.object.data, np.array(inst.matrix_world, np.float64)
        color = np.array(light.color, np.float64) * light.energy
        if light.type == "SUN":
            towards = matrix[:3, 2] / np.linalg.norm(matrix[:3, 2])  # a sun shines down its -Z
            lights.append(Light("SUN", color, towards))
        else:
            lights.append(Light(light.type, color, matrix[:3, 3].copy()))
    return lights


def _shade(albedo: np.ndarray, centres: np.ndarray, normals: np.ndarray, lights: list[Light],
           ambient: np.ndarray) -> np.ndarray:
    """Diffuse radiance: albedo / pi x irradiance of each light, plus albedo x the world's
    uniform radiance."""
    radiance = albedo * ambient
    for light in lights:
        if light.kind == "SUN":
            towards, irradiance = np.broadcast_to(light.vector, centres.shape), light.color
        else:
            offset = light.vector - centres
            distance2 = np.maximum((offset ** 2).sum(axis=1, keepdims=True), 1e-12)
            towards = offset / np.sqrt(distance2)
            irradiance = light.color / (4.0 * math.pi * distance2)
        cosine = np.clip((normals * towards).sum(axis=1, keepdims=True), 0.0, None)
        radiance = radiance + albedo / math.pi * irradiance * cosine
    return radiance


def _triangles(depsgraph: bpy.types.Depsgraph, eye: np.ndarray, lights: list[Light], ambient: np.ndarray,
               shade: bool) -> tuple[np.ndarray, np.ndarray]:
    """(corners (N, 3, 3) in the world, colours (N, 3)) of every visible mesh triangle."""
    corners, colors = [], []
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type != "MESH" or objects.is_volume(obj) or not obj.visible_camera:
            continue
        mesh = obj.data
        mesh.calc_loop_triangles()
        count = len(mesh.loop_triangles)
        if count == 0:
            continue
        coords = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", coords)
        indices = np.empty(count * 3, np.int32)
        mesh.loop_triangles.foreach_get("vertices", indices)
        matrix = np.array(inst.matrix_world, np.float64)
        world = coords.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
        tri = world[indices.reshape(-1, 3)]
        corners.append(tri)
        if not shade:
            colors.append(np.zeros((count, 3)))
            continue
        slots = [base_color(slot.material) for slot in obj.material_slots] or [DEFAULT_BASE_COLOR]
        material_index = np.empty(count, np.int32)
        mesh.loop_triangles.foreach_get("material_index", material_index)
        albedo = np.array(slots, np.float64)[np.clip(material_index, 0, len(slots) - 1)]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
        centres = tri.mean(axis=1)
        # both sides lit alike: the normal that faces the camera
        normals *= np.where(((eye - centres) * normals).sum(axis=1, keepdims=True) < 0, -1.0, 1.0)
        colors.append(_shade(albedo, centres, normals, lights, ambient))
    if not corners:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    return np.concatenate(corners), np.concatenate(colors)


def draw(depsgraph: bpy.types.Depsgraph, view: np.ndarray, projection: np.ndarray, size: tuple[int, int],
         ambient: np.ndarray, shade: bool = True) -> Layer | None:
    """The meshes of ``depsgraph`` seen through ``view`` and ``projection`` in a ``size``
    (W, H) frame; None when there are none. shade=False: depth only (colour black)."""
    eye = np.linalg.inv(view)[:3, 3]
    corners, colors = _triangles(depsgraph, eye, scene_lights(depsgraph) if shade else [],
                                 np.asarray(ambient[:3], np.float64), shade)
    if len(corners) == 0:
        return None
    width, height = size
    shader = gpu.shader.from_builtin("SMOOTH_COLOR")
    rgba = np.concatenate([np.repeat(colors, 3, axis=0), np.ones((len(colors) * 3, 1))], axis=1)
    batch = batch_for_shader(shader, "TRIS", {"pos": corners.reshape(-1, 3).astype(np.float32),
                                               "color": rgba.astype(np.float32)})
    offscreen = gpu.types.GPUOffScreen(width, height, format="RGBA32F")
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            gpu.state.depth_test_set("LESS_EQUAL")
            gpu.state.depth_mask_set(True)
            with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                gpu.matrix.load_matrix(Matrix(view.tolist()))
                gpu.matrix.load_projection_matrix(Matrix(projection.tolist()))
                batch.draw(shader)
            gpu.state.depth_test_set("NONE")
            gpu.state.depth_mask_set(False)
            color = buffer_array(framebuffer.read_color(0, 0, width, height, 4, 0, "FLOAT"), (height, width, 4)).copy()
            depth = buffer_array(framebuffer.read_depth(0, 0, width, height), (height, width)).copy()
    finally:
        offscreen.free()
    color[..., 3] = depth < 1.0  # opaque exactly (interpolating a vertex alpha of 1 can give 1 - 1e-7)
    return Layer(np.ascontiguousarray(color[::-1], np.float32), np.ascontiguousarray(depth[::-1], np.float32))
