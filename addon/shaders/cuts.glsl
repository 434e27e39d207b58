// Cuts (CUTS): the parts of a ray the frame keeps, exactly, as core.cuts.Cuts.kept computes them
// in float64 (the same half-spaces, the same intervals in ray order), and what a cut face shows
// where a kept interval starts on it. The includer defines Ray, NO_HIT, scalar(p), cap_colour(s, cap) and, with
// SHADING, lit.glsl. MAX_INTERVALS, MAX_CLIP_PLANES, MAX_CROPS, MAX_CUTAWAYS, FACE_MARGIN, NO_FACE, CAP_TF,
// CAP_GREY and FACE_GRADIENT come as #defines from core.cuts.glsl_defines.

uniform vec4 u_clip_planes[MAX_CLIP_PLANES];  // xyz unit normal n, w offset: keeps n . p >= w
uniform int u_clip_caps[MAX_CLIP_PLANES];     // each plane's cap (index in core.cuts.CAPS)
uniform int u_clip_count;
uniform vec4 u_crop_slabs[3 * MAX_CROPS];  // per box 3 slabs (as core.cuts.CutBox.slabs): inside
                                           // where |n . p - w| <= 1
uniform int u_crop_caps[MAX_CROPS];
uniform int u_crop_count;
uniform vec4 u_cutaway_slabs[3 * MAX_CUTAWAYS];  // per box 3 slabs: inside where |n . p - w| <= 1
uniform int u_cutaway_caps[MAX_CUTAWAYS];
uniform int u_cutaway_count;
uniform bool u_cut_shading;  // lit modes: light the first u_cut_depth of a cut face by its normal
uniform float u_cut_depth;   // box units: about a voxel

// What the cuts keep of one ray: the part the planes and crops keep, [start, end], with the face
// it starts on, and each cutaway's span on the ray (empty where x >= y) with the face the ray
// leaves it by (xyz its unit normal facing the ray's origin, w its cap; w = NO_FACE: none).
// Every loop here runs to a constant bound (the compiler unrolls it and the arrays stay in
// registers: indexed by a variable, llvmpipe keeps them in memory, at 3x the frame).
struct RayCuts { float start; float end; vec4 face; vec2 cutaway[MAX_CUTAWAYS]; vec4 cutaway_face[MAX_CUTAWAYS]; };

const vec4 NO_CUT_FACE = vec4(0.0, 0.0, 0.0, float(NO_FACE));

RayCuts ray_cuts(Ray r, float ta, float tb) {
    RayCuts cuts;
    cuts.start = ta;
    cuts.end = tb;
    cuts.face = NO_CUT_FACE;
    for (int i = 0; i < u_clip_count; ++i) {
        vec4 plane = u_clip_planes[i];
        float height = dot(plane.xyz, r.o) - plane.w;  // >= 0 where the origin is kept
        float rate = dot(plane.xyz, r.d);
        if (rate > 0.0) {
            float enter = -height / rate;
            if (enter > cuts.start) {
                cuts.start = enter;
                cuts.face = vec4(-plane.xyz, float(u_clip_caps[i]));
            }
        } else if (rate < 0.0) {
            cuts.end = min(cuts.end, -height / rate);
        } else if (height < 0.0) {
            cuts.end = -NO_HIT;  // parallel, outside: the plane keeps none of the ray
        }
    }
    // a crop box by its three slabs (a slab's two faces in one test, not two planes each)
    for (int j = 0; j < MAX_CROPS; ++j) {
        if (j >= u_crop_count) continue;
        for (int a = 0; a < 3; ++a) {
            vec4 slab = u_crop_slabs[3 * j + a];
            float height = dot(slab.xyz, r.o) - slab.w;
            float rate = dot(slab.xyz, r.d);
            if (rate == 0.0) {
                if (abs(height) > 1.0) cuts.end = -NO_HIT;
                continue;
            }
            float lo = (-1.0 - height) / rate, hi = (1.0 - height) / rate;
            float enter = min(lo, hi);
            if (enter > cuts.start) {
                cuts.start = enter;
                // the face the ray enters by, its normal out of the box
                cuts.face = vec4(normalize(rate > 0.0 ? -slab.xyz : slab.xyz), float(u_crop_caps[j]));
            }
            cuts.end = min(cuts.end, max(lo, hi));
        }
    }
#ifdef CUTAWAYS
    for (int j = 0; j < MAX_CUTAWAYS; ++j) {
        float c0 = -NO_HIT, c1 = NO_HIT;
        vec3 exit_normal = vec3(0.0);  // outward, of the face the ray leaves the box by
        for (int a = 0; a < 3; ++a) {
            vec4 slab = u_cutaway_slabs[3 * j + a];
            float height = dot(slab.xyz, r.o) - slab.w;
            float rate = dot(slab.xyz, r.d);
            if (rate == 0.0) {
                if (abs(height) > 1.0) c1 = -NO_HIT;
                continue;
            }
            float lo = (-1.0 - height) / rate, hi = (1.0 - height) / rate;
            c0 = max(c0, min(lo, hi));
            if (max(lo, hi) < c1) {
                c1 = max(lo, hi);
                exit_normal = rate > 0.0 ? slab.xyz : -slab.xyz;
            }
        }
        bool used = j < u_cutaway_count && c0 < c1;
        cuts.cutaway[j] = used ? vec2(c0, c1) : vec2(NO_HIT, -NO_HIT);
        cuts.cutaway_face[j] = used ? vec4(-normalize(exit_normal), float(u_cutaway_caps[j])) : NO_CUT_FACE;
    }
#endif
    return cuts;
}

// The next kept interval at or after cursor (false: none is left), and the face it starts on
// (face: the one cursor lies on); cursor moves to its end. A start within FACE_MARGIN of ta is
// the volume's own face or the near plane: no cut face.
bool next_interval(RayCuts cuts, float ta, inout float cursor, inout vec4 face, out vec2 span, out vec4 span_face) {
    float end = cuts.end;
#ifdef CUTAWAYS
    // a cursor inside a cutaway moves to where the ray leaves it, onto its face
    for (int pass = 0; pass < MAX_CUTAWAYS; ++pass) {
        for (int j = 0; j < MAX_CUTAWAYS; ++j) {
            vec2 c = cuts.cutaway[j];
            if (c.x <= cursor && cursor < c.y) {
                cursor = c.y;
                face = cuts.cutaway_face[j];
            }
        }
    }
    for (int j = 0; j < MAX_CUTAWAYS; ++j)
        if (cuts.cutaway[j].x > cursor) end = min(end, cuts.cutaway[j].x);
#endif
    span = vec2(cursor, end);
    span_face = cursor > ta + FACE_MARGIN ? face : NO_CUT_FACE;
    cursor = end;
    face = NO_CUT_FACE;
    return span.x < span.y;
}

bool on_cut_face(vec4 face) { return face.w >= 0.0; }

#ifdef SHADING
// The lighting of a cut face: its normal as the gradient, steep enough to light in full.
Shade face_shade(Ray r, float t, vec3 normal) {
    vec3 p = r.o + r.d * t;
    return shade(u_lighting, -normal * FACE_GRADIENT, r.d, p);
}

// Set by begin_interval for the interval being marched: segments that start before
// cut_shaded_until are lit by cut_shade (the face's), not by the data's gradient.
float cut_shaded_until = -NO_HIT;
Shade cut_shade = Shade(vec3(1.0), vec3(0.0), 1.0);
#endif

// Starts marching an interval from t on face: what its cap shows there, premultiplied (opaque
// where the face is capped: the cap's colour; transparent where it is uncapped, or a "tf" cap
// meets values the transfer function makes clear, and the interval is marched).
vec4 begin_interval(Ray r, float t, vec4 face) {
#ifdef SHADING
    bool lit_face = on_cut_face(face) && u_cut_shading;
    cut_shaded_until = lit_face ? t + u_cut_depth : -NO_HIT;
    if (lit_face) cut_shade = face_shade(r, t, face.xyz);
#endif
#ifndef CUT_CAPS
    return vec4(0.0);  // no cut of this frame is capped
#else
    int cap = int(face.w);
    if (cap != CAP_TF && cap != CAP_GREY) return vec4(0.0);
    vec4 shown = cap_colour(scalar(r.o + r.d * t), cap);
    if (shown.a <= 0.0) return vec4(0.0);
    vec3 rgb = shown.rgb;
#ifdef SHADING
    if (lit_face) rgb = rgb * cut_shade.scale + cut_shade.offset;
#endif
    return vec4(rgb, 1.0);
#endif
}
