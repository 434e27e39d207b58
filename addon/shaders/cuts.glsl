// Cuts (CUTS): the parts of a ray the frame keeps, exactly, as core.cuts.Cuts.kept computes them
// in float64 (the same half-spaces in the same order), and what a cut face shows where a kept
// interval starts on it. The includer defines Ray, NO_HIT, scalar(p), transfer(s) and, with
// SHADING, lit.glsl. MAX_INTERVALS, MAX_KEEP_FACES, MAX_CUTAWAYS, FACE_MARGIN, NO_FACE, CAP_TF,
// CAP_GREY and FACE_GRADIENT come as #defines from core.cuts.glsl_defines.

uniform vec4 u_keep_faces[MAX_KEEP_FACES];  // clip planes, then crop boxes' faces: xyz unit normal
                                            // n, w offset: keeps n . p >= w
uniform int u_keep_caps[MAX_KEEP_FACES];    // each face's cap (index in core.cuts.CAPS)
uniform int u_keep_count;
uniform vec4 u_cutaway_slabs[3 * MAX_CUTAWAYS];  // per box 3 slabs: inside where |n . p - w| <= 1
uniform int u_cutaway_caps[MAX_CUTAWAYS];
uniform int u_cutaway_count;
uniform bool u_cut_shading;  // lit modes: light the first u_cut_depth of a cut face by its normal
uniform float u_cut_depth;   // box units: about a voxel

// The kept intervals of [ta, tb] in ray order (their count, at most MAX_INTERVALS) and the
// face each starts on: xyz its unit normal facing the ray's origin, w its cap (NO_FACE: none;
// a start within FACE_MARGIN of ta is the volume's own face or the near plane).
int kept_intervals(Ray r, float ta, float tb, out vec2 spans[MAX_INTERVALS], out vec4 faces[MAX_INTERVALS]) {
    const vec4 none = vec4(0.0, 0.0, 0.0, float(NO_FACE));
    for (int i = 0; i < MAX_INTERVALS; ++i) {
        spans[i] = vec2(0.0);
        faces[i] = none;
    }
    float start = ta, end = tb;
    vec4 face = none;
    for (int i = 0; i < u_keep_count; ++i) {
        vec4 plane = u_keep_faces[i];
        float height = dot(plane.xyz, r.o) - plane.w;  // >= 0 where the origin is kept
        float rate = dot(plane.xyz, r.d);
        if (rate > 0.0) {
            float enter = -height / rate;
            if (enter > start) {
                start = enter;
                face = vec4(-plane.xyz, float(u_keep_caps[i]));
            }
        } else if (rate < 0.0) {
            end = min(end, -height / rate);
        } else if (height < 0.0) {
            end = -NO_HIT;  // parallel, outside: the plane keeps none of the ray
        }
    }
    int count = 0;
    if (start < end) {
        spans[0] = vec2(start, end);
        faces[0] = face;
        count = 1;
    }
    for (int j = 0; j < u_cutaway_count; ++j) {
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
        if (c0 >= c1) continue;
        vec4 behind_face = vec4(-normalize(exit_normal), float(u_cutaway_caps[j]));
        vec2 before_spans[MAX_INTERVALS] = spans;
        vec4 before_faces[MAX_INTERVALS] = faces;
        int before = count;
        count = 0;
        for (int i = 0; i < MAX_INTERVALS; ++i) {
            if (i >= before) break;
            vec2 span = before_spans[i];
            vec2 front = vec2(span.x, min(span.y, c0)), back = vec2(max(span.x, c1), span.y);
            if (front.x < front.y && count < MAX_INTERVALS) {
                spans[count] = front;
                faces[count++] = before_faces[i];
            }
            if (back.x < back.y && count < MAX_INTERVALS) {
                spans[count] = back;
                faces[count++] = c1 > span.x ? behind_face : before_faces[i];
            }
        }
    }
    for (int i = 0; i < MAX_INTERVALS; ++i)
        if (!(spans[i].x > ta + FACE_MARGIN)) faces[i] = none;
    return count;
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
    int cap = int(face.w);
    if (cap != CAP_TF && cap != CAP_GREY) return vec4(0.0);
    float s = scalar(r.o + r.d * t);
    vec3 rgb = vec3(s);
    if (cap == CAP_TF) {
        vec4 e = transfer(s);
        if (e.a <= 0.0) return vec4(0.0);
        rgb = e.rgb;
    }
#ifdef SHADING
    if (lit_face) rgb = rgb * cut_shade.scale + cut_shade.offset;
#endif
    return vec4(rgb, 1.0);
}
