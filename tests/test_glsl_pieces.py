"""The includable GLSL pieces (addon/shaders/shading.glsl, tricubic.glsl) compile and compute
what their float64 twins (core/lighting.py, core/tricubic.py, core/reference.py) compute."""

from __future__ import annotations

import numpy as np
import pytest

from core.lighting import MAX_LIGHTS, Light, Shading
from core.reference import TrilinearField
from core.shaders import GLSL_VERSION, SHADER_DIR
from core.tricubic import bspline_coefficients, tricubic
from core.volume import Volume

POINTS = 8

VERTEX = f"""{GLSL_VERSION}
void main() {{
    gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0);
}}
"""

HEADER = f"""{GLSL_VERSION}
#define MAX_LIGHTS {MAX_LIGHTS}
uniform sampler3D u_volume;
uniform vec3 u_extent;
uniform vec2 u_window;
uniform vec3 u_points[{POINTS}];
uniform vec3 u_ray;
uniform int u_output;
out vec4 frag_color;
float scalar(vec3 p) {{
    return clamp((texture(u_volume, p / u_extent).r - u_window.x) * u_window.y, 0.0, 1.0);
}}
// the gradient of the shader's trilinear field (as core/gradient.py's texels hold it), to feed shade()
vec3 central_gradient(vec3 p, vec3 voxel) {{
    vec3 dx = vec3(voxel.x, 0.0, 0.0), dy = vec3(0.0, voxel.y, 0.0), dz = vec3(0.0, 0.0, voxel.z);
    return vec3(scalar(p + dx) - scalar(p - dx), scalar(p + dy) - scalar(p - dy),
                scalar(p + dz) - scalar(p - dz)) / (2.0 * voxel);
}}
"""

SHADING_MAIN = """
uniform Lighting u_lighting;
void main() {
    vec3 p = u_points[int(gl_FragCoord.x)];
    vec3 g = central_gradient(p, u_extent / vec3(textureSize(u_volume, 0)));
    prepare_lights(u_lighting, u_ray);
    Shade s = shade(u_lighting, g, u_ray, p);
    frag_color = u_output == 0 ? vec4(g, scalar(p)) : u_output == 1 ? vec4(s.scale, s.factor)
                                                                 : vec4(s.offset, 0.0);
}
"""

TRICUBIC_MAIN = """
void main() {
    vec3 coord = u_points[int(gl_FragCoord.x)] / u_extent;
    frag_color = vec4(tricubic_gradient(u_volume, coord), tricubic_value(u_volume, coord));
}
"""


def piece(name: str) -> str:
    return (SHADER_DIR / f"{name}.glsl").read_text()


def compiled_in(shading: Shading) -> str:
    """The #defines that compile ``shading`` into shading.glsl."""
    return "".join(f"#define {define}\n" for define in shading.defines())


@pytest.fixture
def ctx(gl_context):
    """The session context, with GL errors checked around the test."""
    assert gl_context.error == "GL_NO_ERROR"
    yield gl_context
    assert gl_context.error == "GL_NO_ERROR"


def run(ctx, fragment: str, data: np.ndarray, points: np.ndarray, uniforms: dict,
        outputs: tuple[int, ...] = (0,)) -> list[np.ndarray]:
    import moderngl

    program = ctx.program(vertex_shader=VERTEX, fragment_shader=fragment)
    nz, ny, nx = data.shape
    texture = ctx.texture3d((nx, ny, nz), 1, np.ascontiguousarray(data, dtype=np.float32), dtype="f4")
    texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
    texture.repeat_x = texture.repeat_y = texture.repeat_z = False
    target = ctx.texture((POINTS, 1), 4, dtype="f4")
    framebuffer = ctx.framebuffer([target])
    vao = ctx.vertex_array(program, [])
    try:
        texture.use(0)
        values = {"u_volume": 0, "u_points": [tuple(p) for p in points], **uniforms}
        for name, value in values.items():
            if name in program:
                program[name].value = value
        results = []
        for output in outputs:
            if "u_output" in program:
                program["u_output"].value = output
            framebuffer.use()
            framebuffer.clear()
            vao.render(moderngl.TRIANGLES, vertices=3)
            results.append(np.frombuffer(target.read(), dtype=np.float32).reshape(POINTS, 4).astype(np.float64))
        return results
    finally:
        ctx.detect_framebuffer(0).use()  # unbind first: a released bound framebuffer breaks the next one
        for obj in (vao, framebuffer, target, texture, program):
            obj.release()


def test_shading_piece_matches_lighting_and_reference(ctx):
    rng = np.random.default_rng(3)
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in (10, 12, 14)), indexing="ij")
    data = (0.5 + 0.3 * np.sin(2 * x + y) * np.cos(1.5 * z)).astype(np.float32)
    volume = Volume(data, spacing=(1.0, 1.0, 1.6), window=(0.0, 1.0))
    extent = volume.extent
    points = extent * rng.uniform(0.2, 0.8, (POINTS, 3))
    ray = np.array([0.3, -0.5, -0.8]) / np.linalg.norm([0.3, -0.5, -0.8])
    lights = (Light(), Light("directional", (0.0, 1.0, -1.0), (1.0, 0.9, 0.8), 0.7),
              Light("point", (0.5, -1.0, 2.0), (0.5, 0.5, 1.0), 1.5))
    uniforms = {"u_extent": tuple(extent), "u_window": (0.0, 1.0), "u_ray": tuple(ray)}
    field = TrilinearField(volume)
    gradient = field.gradient(points)
    for model in ("phong", "gooch"):
        shading = Shading(model=model, lights=lights, fade=0.1, gradient_opacity=0.5)
        voxel = field.finest_voxel
        first, second, third = run(ctx, HEADER + compiled_in(shading) + piece("shading") + SHADING_MAIN, data,
                                   points, {**uniforms, **shading.uniforms(voxel)}, outputs=(0, 1, 2))
        np.testing.assert_allclose(first[:, 3], field(points), atol=1e-5)
        np.testing.assert_allclose(first[:, :3], gradient, atol=2e-3 * np.abs(gradient).max())
        scale, offset, factor = shading.affine(first[:, :3], ray, points, voxel)  # same gradient: the maths
        np.testing.assert_allclose(second[:, :3], scale, atol=1e-4)
        np.testing.assert_allclose(second[:, 3], factor, atol=1e-5)
        np.testing.assert_allclose(third[:, :3], offset, atol=1e-4)
        assert np.ptp(scale) > 0.05 and np.ptp(offset) > 1e-3  # the points differ: not a constant


def test_shading_piece_is_finite_without_a_gradient(ctx):
    data = np.full((4, 4, 4), 0.5, dtype=np.float32)
    points = np.full((POINTS, 3), 0.5)
    shading = Shading(model="phong", gradient_opacity=1.0)
    first, second, third = run(ctx, HEADER + compiled_in(shading) + piece("shading") + SHADING_MAIN, data, points,
                               {"u_extent": (1.0, 1.0, 1.0), "u_window": (0.0, 1.0), "u_ray": (0.0, 0.0, -1.0),
                                **shading.uniforms(0.25)}, outputs=(0, 1, 2))
    assert np.isfinite(np.concatenate([first, second, third])).all()
    np.testing.assert_array_equal(second[:, :3], 1.0)  # plain emission where there is no normal
    np.testing.assert_array_equal(third[:, :3], 0.0)
    np.testing.assert_array_equal(second[:, 3], 0.0)  # full gradient opacity hides it


def test_tricubic_piece_matches_numpy(ctx):
    rng = np.random.default_rng(5)
    coefficients = bspline_coefficients(rng.random((6, 7, 8)))
    extent = np.array([8.0, 7.0, 6.0]) / 8.0
    # interior points, edge points within half a voxel of the box face, and a texel centre
    points = extent * np.concatenate([rng.uniform(0.1, 0.9, (POINTS - 2, 3)),
                                      [[0.01, 0.5, 0.99], [0.5 / 8, 0.5 / 7, 0.5 / 6]]])
    (result,) = run(ctx, HEADER + piece("tricubic") + TRICUBIC_MAIN, coefficients, points,
                    {"u_extent": tuple(extent)})
    index = points / extent * np.array([8, 7, 6]) - 0.5
    value, gradient = tricubic(coefficients.astype(np.float32).astype(np.float64), index, gradient=True)
    # llvmpipe filters in float (errors ~1e-7 here); GPUs keep ~8 fractional bits in the
    # linear fetches' weights, an error of up to ~1/512 of the coefficients' span per fetch
    span = np.ptp(coefficients)
    np.testing.assert_allclose(result[:, 3], value, atol=4e-3 * span)
    np.testing.assert_allclose(result[:, :3], gradient, atol=8e-3 * span)
