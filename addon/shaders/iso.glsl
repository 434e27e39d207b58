// Iso-surface mode (COMPOSITING_ISO): the first point along a ray where s reaches u_iso (the
// entry point itself where s is already there), found with steps of u_iso_step and refined by
// bisection, as core.reference.render_isosurface. The includer defines scalar(p), Ray, NO_HIT
// and, with SHADING, lit.glsl.

uniform float u_iso;          // windowed s in (0, 1)
uniform float u_iso_step;     // core.isosurface.ISO_STEP_VOXELS of the finest voxel, box units
uniform int u_iso_max_steps;  // bounds the search over the longest ray
uniform int u_iso_bisections;
uniform vec3 u_iso_color;

// Premultiplied colour (opacity 1 on a hit, 0 else); depth: the ray distance of the hit from
// the ray's origin on the near plane, NO_HIT where the ray misses. face: the cut face ta lies
// on (cuts.glsl; w < 0: none): where s is past the iso value there, the face is the surface,
// lit by its normal where cut shading is on.
vec4 iso_surface(Ray r, float ta, float tb, vec4 face, out float depth) {
    depth = NO_HIT;
    float lo = ta, hi = ta;
    bool found = scalar(r.o + r.d * ta) >= u_iso;
    bool at_entry = found;
    if (!found) {
        float previous = ta;
        for (int j = 1; j <= u_iso_max_steps; ++j) {
            float t = min(ta + float(j) * u_iso_step, tb);
            if (scalar(r.o + r.d * t) >= u_iso) {
                lo = previous;
                hi = t;
                found = true;
                break;
            }
            if (t >= tb) break;
            previous = t;
        }
        if (!found) return vec4(0.0);
        for (int i = 0; i < u_iso_bisections; ++i) {
            float mid = 0.5 * (lo + hi);
            if (scalar(r.o + r.d * mid) >= u_iso) hi = mid; else lo = mid;
        }
    }
    depth = hi;
    vec3 rgb = u_iso_color;
#ifdef SHADING
    Shade s = shade_at(r, hi);
#ifdef CUTS
    if (at_entry && on_cut_face(face) && u_cut_shading) s = face_shade(r, ta, face.xyz);
#endif
    rgb = rgb * s.scale + s.offset;
#endif
    return vec4(rgb, 1.0);
}
