// The benchmark's ceiling (core/bench/ceiling.py): the ray caster's rays and segment boundaries
// (the shipped ray.glsl and boundary.glsl), fetching the 3D texture at every boundary, with no
// classification or compositing (and no coherence, skipping or early termination). r = sum of
// the fetched texels (so that no fetch can be optimised away), g = number of fetches; totals
// over the rays, not means.

#ifdef VERTEX_SHADER
#include "fullscreen.glsl"
#endif

#ifdef FRAGMENT_SHADER
#include "ray.glsl"
#include "boundary.glsl"

uniform sampler3D u_volume;

out vec4 frag_color;

vec2 fetch_all(Ray r, float ta, float tb, float phase) {
    int n = segment_count(ta, tb, phase);
    // as the ray caster's loops: the inner boundaries, then the end, peeled off
    // the same texture coordinates too (ray.glsl's TEXTURE_POINT: no division per sample)
    float sum = texture(u_volume, TEXTURE_POINT(r.o + r.d * ta)).r;
    for (int j = 1; j < n; ++j) sum += texture(u_volume, TEXTURE_POINT(r.o + r.d * inner_boundary(ta, phase, j))).r;
    sum += texture(u_volume, TEXTURE_POINT(r.o + r.d * tb)).r;
    return vec2(sum, float(n + 1));
}

void main() {
    vec2 frag = gl_FragCoord.xy;
    float u = u_jitter ? pixel_noise(frag) : 0.0;
    vec2 total = vec2(0.0);
    for (int k = 0; k < u_rays; ++k) {
        Ray r;
        if (make_ray(frag, u_subpixel[k], r)) total += fetch_all(r, r.t0, r.t1, ray_phase(r, k, u, r.t0));
    }
    frag_color = vec4(total, 0.0, 0.0);
}
#endif
