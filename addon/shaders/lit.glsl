// Gradient lighting of classified segments and surfaces (SHADING): the gradient of the
// reconstructed field and the Lighting uniform (core.lighting.Shading.uniforms). The includer
// defines, before this file: u_volume, u_extent, u_window, scalar(p), and Ray (ray.glsl).
#include "shading.glsl"

uniform Lighting u_lighting;

// grad s per box unit at p.
vec3 field_gradient(vec3 p) {
#ifdef FILTER_CUBIC
    // the spline's own derivative; zero where the window clamps s (as core/reference.py)
    float s = (stored_value(p) - u_window.x) * u_window.y;
    if (s <= 0.0 || s >= 1.0) return vec3(0.0);
    vec3 size = vec3(textureSize(u_volume, 0));
    return tricubic_gradient(u_volume, p / u_extent) * size / u_extent * u_window.y;
#else
    // central differences of one voxel per axis: anisotropic spacing is in the voxel
    return central_gradient(p, u_extent / vec3(textureSize(u_volume, 0)));
#endif
}

Shade shade_at(Ray r, float t) {
    vec3 p = r.o + r.d * t;
    return shade(u_lighting, field_gradient(p), r.d, p);
}

// A classified segment [t, tn] lit: post-classification by the gradient at its front sample,
// pre-integration at its midpoint (core/reference.py measures why). Empty segments stay empty
// whatever the shading, so they cost no gradient.
vec4 lit_segment(vec4 c, Ray r, float t, float tn) {
    if (c.a <= 0.0) return c;
#ifdef CLASSIFICATION_POST
    return shade_segment(c, shade_at(r, t));
#else
    return shade_segment(c, shade_at(r, 0.5 * (t + tn)));
#endif
}
