// Gradient lighting of classified segments and surfaces (SHADING): the gradient of the
// reconstructed field and the Lighting uniform (core.lighting.Shading.uniforms). The includer
// defines, before this file: u_volume, u_extent, u_window, scalar(p), Ray (ray.glsl), the
// compositing order (walk.glsl) and the ray being marched, marched_ray; with GRADIENT_TEXELS,
// scalar(p) calls keep_sample() below.
#include "shading.glsl"

uniform Lighting u_lighting;

#ifdef GRADIENT_TEXELS
// grad s at the latest scalar() (zero where the window clamps s, as core/reference.py) and,
// marching, the shading of the latest fetch and of the one before: the march classifies each
// segment right after fetching its two ends (walk.glsl's FRONT_FETCHED_LAST says which came
// last), so each sample is shaded once, for both segments it ends.
vec3 latest_gradient = vec3(0.0);
Shade latest_shade = Shade(vec3(1.0), vec3(0.0), 1.0), previous_shade = latest_shade;

void keep_sample(float s, vec3 p) {
    latest_gradient = s > 0.0 && s < 1.0 ? fetched_gradient * u_window.y : vec3(0.0);
#ifndef COMPOSITING_ISO  // iso shades its hit only
    previous_shade = latest_shade;
    latest_shade = shade(u_lighting, latest_gradient, marched_ray.d, p);
#endif
}
#endif

#ifndef CHANNELS  // (a multi-channel sample lights its channels itself: channels.glsl)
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
// (core/reference.py measures both). Empty segments stay empty whatever the shading.
vec4 lit_segment(vec4 c, Ray r, float t, float tn) {
    if (c.a <= 0.0) return c;
#if defined(FILTER_CUBIC)
#ifdef CLASSIFICATION_POST
    return shade_segment(c, shade_at(r, t));
#else
    return shade_segment(c, shade_at(r, 0.5 * (t + tn)));
#endif
#elif defined(CLASSIFICATION_POST)
    return shade_segment(c, FRONT_FETCHED_LAST ? latest_shade : previous_shade);  // (walk.glsl)
#else
    return shade_segment(c, Shade(0.5 * (latest_shade.scale + previous_shade.scale),
                                  0.5 * (latest_shade.offset + previous_shade.offset),
                                  0.5 * (latest_shade.factor + previous_shade.factor)));
#endif
}
#endif
