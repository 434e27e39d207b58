// The stored value at a box-space point: trilinear (GL_LINEAR on the volume texture; with
// GRADIENT_TEXELS its alpha, beside the gradient) or, with
// FILTER_CUBIC, the tricubic B-spline of the prefiltered coefficients the same sampler then
// holds (core/tricubic.py; core/gpu/volume_texture.py uploads them), or, with BRICKED, trilinear
// through the page table of a brick pool (bricks.glsl). The includer declares u_volume and u_extent
// and TEXTURE_POINT(p) (ray.glsl).
#ifdef FILTER_CUBIC
#include "tricubic.glsl"
#endif
#ifdef BRICKED
#include "bricks.glsl"
#endif

#ifdef GRADIENT_TEXELS
// Lit trilinear frames (core/gradient.py): rgb holds the voxels' central differences, a the
// value; interpolated, rgb is the central difference of the trilinear field, with no more fetches.
uniform float u_gradient_zero;   // rgb -> d(a) per box unit: (rgb - u_gradient_zero) * u_gradient_scale
uniform vec3 u_gradient_scale;
vec3 fetched_gradient;           // d(a) per box unit at the latest stored_value()
#endif

float stored_value(vec3 p) {
#if defined(BRICKED) && defined(GRADIENT_TEXELS)
    return bricked_value_and_gradient(p, fetched_gradient);
#elif defined(BRICKED)
    return bricked_value(p);
#elif defined(FILTER_CUBIC)
    return tricubic_value(u_volume, TEXTURE_POINT(p));
#elif defined(GRADIENT_TEXELS)
    vec4 texel = texture(u_volume, TEXTURE_POINT(p));
    fetched_gradient = (texel.rgb - u_gradient_zero) * u_gradient_scale;
    return texel.a;
#else
    return texture(u_volume, TEXTURE_POINT(p)).r;
#endif
}
