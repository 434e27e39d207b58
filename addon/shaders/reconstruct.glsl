// The stored value at a box-space point: trilinear (GL_LINEAR on the volume texture) or, with
// FILTER_CUBIC, the tricubic B-spline of the prefiltered coefficients the same sampler then
// holds (core/tricubic.py; core/gpu/volume_texture.py uploads them). The includer declares
// u_volume and u_extent.
#ifdef FILTER_CUBIC
#include "tricubic.glsl"
#endif

float stored_value(vec3 p) {
#ifdef FILTER_CUBIC
    return tricubic_value(u_volume, p / u_extent);
#else
    return texture(u_volume, p / u_extent).r;
#endif
}
