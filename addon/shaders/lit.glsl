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
    // central differences of one voxel per axis, from the texel's rgb (GRADIENT_TEXELS)
    scalar(p);
    return latest_gradient;
#endif
}

Shade shade_at(Ray r, float t) {
    vec3 p = r.o + r.d * t;
    return shade(u_lighting, field_gradient(p), r.d, p);
}

// A classified segment [t, tn] lit: post-classification by the gradient at its front sample;
// pre-integration by the mean of its two ends' shading, from the gradients the march has just
// fetched with their values, or, tricubic, by the spline's gradient at its midpoint
// (core/reference.py measures both). Empty segments stay empty whatever the shading, so they cost no shading.
vec4 lit_segment(vec4 c, Ray r, float t, float tn) {
    if (c.a <= 0.0) return c;
#if defined(FILTER_CUBIC)
#ifdef CLASSIFICATION_POST
    return shade_segment(c, shade_at(r, t));
#else
    return shade_segment(c, shade_at(r, 0.5 * (t + tn)));
#endif
#elif defined(CLASSIFICATION_POST)
#ifdef COMPOSITING_BTF
    vec3 front = latest_gradient;
#else
    vec3 front = previous_gradient;
#endif
    return shade_segment(c, shade(u_lighting, front, r.d, r.o + r.d * t));
#else
#ifdef COMPOSITING_BTF
    Shade front = shade(u_lighting, latest_gradient, r.d, r.o + r.d * t);
    Shade back = shade(u_lighting, previous_gradient, r.d, r.o + r.d * tn);
#else
    Shade front = shade(u_lighting, previous_gradient, r.d, r.o + r.d * t);
    Shade back = shade(u_lighting, latest_gradient, r.d, r.o + r.d * tn);
#endif
    return shade_segment(c, Shade(0.5 * (front.scale + back.scale), 0.5 * (front.offset + back.offset),
                                  0.5 * (front.factor + back.factor)));
#endif
}
