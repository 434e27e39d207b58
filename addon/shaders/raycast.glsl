// Ray casting with post- or pre-integrated classification (PAPER.md sections 3-7).
// One source; variants by #define, prepended by core/shaders.py:
//   CLASSIFICATION_POST | CLASSIFICATION_PREINT | CLASSIFICATION_PREINT_APPROX
//   COMPOSITING_FTB | COMPOSITING_BTF (walk.glsl: the order is a strategy of one march) |
//   COMPOSITING_MIP | COMPOSITING_ISO (iso.glsl: the first hit of u_iso, its depth in a second
//   output),  OPACITY_TAYLOR (else 1 - exp)
//   SHADING: gradient lighting (lit.glsl; MIP stays unlit), with GRADIENT_TEXELS (trilinear: the
//   value and its gradient in one texel, reconstruct.glsl) or FILTER_CUBIC: tricubic B-spline
//   reconstruction (reconstruct.glsl), for the scalar and its gradient
//   CUTS: clip planes, crop and cutaway boxes (cuts.glsl): each kept interval of a ray is
//   marched on the ray's own grid, the results composited in ray order
//   CHANNELS N: a volume of N (2..8) channels in CHANNEL_LANES textures of up to 4 components
//   (channels.glsl): a sample is a vec4 (a mat2x4 for 5..8) of the channels' s, each classified
//   by its own tables and combined (core/channels.py); trilinear, lit per channel. Without it a
//   sample is one float, as it always was.
//   SCENE V: a frame of V (2..4) placed volumes, their channels the sample's (channels.glsl,
//   scene.glsl): the ray is split where volumes enter and leave, pieces marched in ray order.
//   EMPTY_SKIPPING: the code of empty-space skipping (u_skip_empty switches it per frame)
//   COHERENCE: ray 0's non-empty extent is kept for the rays after it (u_coherence switches
//   its use); without it no segment keeps it.
// march_hooks.glsl lists the points where a build may watch the march; here they are empty.
// The bench prices what makes a sample cheap (core/bench/breakdown.py) by builds with another
// form: PER_SAMPLE_DIVISIONS (texture, table and brick coordinates divided per sample or brick,
// as ray.glsl, table_coord.glsl and brick_texel() avoid), INCREMENTAL_POSITIONS (march_base_run below).
// Everything is in box space: the volume fills [0, u_extent], distances are box units.

#ifdef VERTEX_SHADER
#include "fullscreen.glsl"
#endif

#ifdef FRAGMENT_SHADER
#include "ray.glsl"
#include "boundary.glsl"
#include "table_coord.glsl"
#include "partial_step.glsl"

#ifdef CHANNELS
#if CHANNEL_LANES > 1
#define SAMPLE mat2x4
#else
#define SAMPLE vec4
#endif
#else
#define SAMPLE float
#endif

uniform sampler3D u_volume;
uniform sampler2D u_tf;        // tf_size x 1: rgb = emission L, a = extinction tau per box unit
uniform sampler2D u_table;     // preint: (s_f, s_b) -> premultiplied rgb, alpha for one step
                               // preint-approx: tf_size x 1, rgb = K(s), a = T(s)
uniform vec2 u_window;         // s = (texel value - x) * y, clamped to [0, 1]
uniform float u_termination;
uniform float u_tf_size;
uniform float u_table_size;
uniform float u_unit;
uniform bool u_coherence;
uniform sampler3D u_occupancy; // per brick: r = 1 visible, 0.5 empty, 0 free; g = step multiplier
                               // / 255 (core/occupancy.py)
uniform bool u_skip_empty;
uniform bool u_adaptive;       // preint with skipping: bricks of multiplier k > 1 take k-step segments
// Without EMPTY_SKIPPING (the settings' empty skipping off) the skipping's set-up compiles out:
// llvmpipe runs the body of a branch that a uniform switches off in every lane all the same.
#ifdef EMPTY_SKIPPING
#define SKIP_EMPTY u_skip_empty
#else
#define SKIP_EMPTY false
#endif
uniform vec3 u_brick_scale;    // box space -> brick index: floor(p * u_brick_scale)
uniform vec3 u_brick_count;

#include "reconstruct.glsl"

// u_occupancy below this: the brick is empty
const float VISIBLE_LEVEL = 0.75;
// a free brick's jump needs segments no longer than a brick: steps up to this fraction of one
const float MAX_FREE_STEP = 0.99;

// a segment this close to a full step reads the table as it is
const float FULL_STEP = 0.99999;

// the transfer function's and the pre-integration table's axes (table_coord.glsl), set once
// a fragment in main()
vec2 tf_axis, preint_axis;
vec3 brick_size;  // 1 / u_brick_scale, set in main() alike
#ifdef PER_SAMPLE_DIVISIONS
#define TF_AXIS u_tf_size
#define PREINT_AXIS u_table_size
#else
#define TF_AXIS tf_axis
#define PREINT_AXIS preint_axis
#endif

layout(location = 0) out vec4 frag_color;
#ifdef COMPOSITING_ISO
layout(location = 1) out vec4 frag_depth;  // r: ray 0's hit distance, NO_HIT where it misses
#endif

#include "march_hooks.glsl"

// One segment [t, tn] from s_f to s_b (below); walk.glsl hands it the segments in ray order.
vec4 classify(SAMPLE sf, SAMPLE sb, float t, float tn, inout vec2 hit, bool partial, int steps);
#include "walk.glsl"

#ifdef SHADING
// the ray march() integrates, so that classify() can light its segments (set in main)
Ray marched_ray;
#endif
#ifdef GRADIENT_TEXELS
// lit.glsl: what a fetch keeps of its texel's gradient, with s unclamped
void keep_sample(float s, vec3 p);
#endif

#ifdef CHANNELS
#include "channels.glsl"
#else
float scalar(vec3 p) {
    ON_FETCH(p);
    float s = (stored_value(p) - u_window.x) * u_window.y;
#ifdef GRADIENT_TEXELS
    keep_sample(s, p);
#endif
    return clamp(s, 0.0, 1.0);
}

float sample_max(float a, float b) { return max(a, b); }
#define NO_PEAK -1.0
#endif

vec4 transfer(float s) { return texture(u_tf, vec2(table_coord(s, TF_AXIS), 0.5)); }

#if defined(CUT_CAPS) && !defined(CHANNELS)
// cuts.glsl: a cap's colour at s (a > 0: shown; channels.glsl has the mixture's)
vec4 cap_colour(float s, int cap) { return cap == CAP_GREY ? vec4(vec3(s), 1.0) : transfer(s); }
#endif

#ifdef SHADING
#include "lit.glsl"
#endif
#if defined(SHADING) && defined(CHANNELS)
#include "channel_lit.glsl"
#endif
#ifdef CUTS
#include "cuts.glsl"
#endif
#ifdef COMPOSITING_ISO
#include "iso.glsl"
#endif

float opacity(float optical_depth) {
#ifdef OPACITY_TAYLOR
    return min(optical_depth, 1.0);
#else
    return 1.0 - exp(-optical_depth);
#endif
}

#ifdef ADAPTIVE_PREINT
#include "adaptive.glsl"
#else
#define SEGMENT_PENDING false
#endif

// Premultiplied colour and opacity of the segment of length len from s_f to s_b; partial: it
// may be shorter than a step (the march passes a constant: full steps then cost no pow).
// (A multi-channel sample's segment is channel_mix() of channels.glsl.)
vec4 segment(float sf, float sb, float len, bool partial) {
    ON_TABLE_READ();
#if defined(CLASSIFICATION_POST)
    vec4 e = transfer(sf);
    float a = opacity(e.a * len);
    return vec4(e.rgb * a, a);
#elif defined(CLASSIFICATION_PREINT)
#ifdef ADAPTIVE_PREINT
    return piece_segment(sf, sb, len, partial);
#endif
    vec4 c = texture(u_table, vec2(table_coord(sf, PREINT_AXIS), table_coord(sb, PREINT_AXIS)));
    return partial && len < u_step * FULL_STEP ? partial_step(c, len / u_step) : c;
#elif defined(CLASSIFICATION_PREINT_APPROX)
    float ds = sb - sf;
    vec4 mean;  // rgb: mean of L tau, a: mean of tau over [s_f, s_b]
    if (abs(ds) * (u_tf_size - 1.0) < 1.0) {
        // s_f ~ s_b: the quotients tend to L tau and tau; read them directly (no 0 / 0,
        // no cancellation of nearly equal integrals)
        vec4 e = transfer(0.5 * (sf + sb));
        mean = vec4(e.rgb * e.a, e.a);
    } else {
        mean = max((texture(u_table, vec2(table_coord(sb, TF_AXIS), 0.5))
                  - texture(u_table, vec2(table_coord(sf, TF_AXIS), 0.5))) / ds, vec4(0.0));
    }
#ifdef OPACITY_TAYLOR
    float depth = mean.a * len;
    float k = depth > 1.0 ? 1.0 / depth : 1.0;
    return vec4(mean.rgb * len * k, depth * k);
#else
    float a = 1.0 - exp(-mean.a * len);
    return vec4(mean.a > 0.0 ? mean.rgb * (a / mean.a) : vec3(0.0), a);
#endif
#endif
}

// Empty-space skipping: the occupancy texel of the brick of the point at t (r: its level,
// VISIBLE_LEVEL and above: visible, 0: free; g: its step multiplier / 255) and where the ray
// enters and leaves that brick.
vec2 brick_texel(Ray r, float t, out float t_in, out float t_out) {
    vec3 q = clamp(floor((r.o + r.d * t) * u_brick_scale), vec3(0.0), u_brick_count - 1.0);
#ifdef PER_SAMPLE_DIVISIONS
    slab(r.o, r.d, q / u_brick_scale, (q + 1.0) / u_brick_scale, t_in, t_out);
#else
    slab_inverse(r.o, r.inverse_d, q * brick_size, (q + 1.0) * brick_size, t_in, t_out);
#endif
    return texelFetch(u_occupancy, ivec3(q), 0).rg;
}

float brick_level(Ray r, float t, out float t_in, out float t_out) { return brick_texel(r, t, t_in, t_out).x; }

// whether long segments may start in the brick of texel: u_adaptive, a multiplier above 1 and
// a longest multiplier above 1
bool long_steps(vec2 texel, int longest) { return u_adaptive && longest > 1 && texel.y * 255.0 > 1.5; }

// the multiplier of the long segments that start in a brick of texel where long_steps(): its
// own, at most longest (both powers of two)
int brick_multiplier(vec2 texel, int longest) { return min(int(round(texel.y * 255.0)), longest); }

// lit long segments are at most this many (finest) voxels long: each is lit by its two ends
// only, so the lighting is sampled at least once a voxel (longer ones lose the lit image:
// tests/test_adaptive_steps.py bounds the error at this length)
const float LIT_VOXELS = 1.0;

// the longest multiplier whose segments stay shorter than a brick on every axis, so that one
// that starts in a brick ends in its neighbourhood (the range its multiplier was made for); a
// power of two, as the multipliers are
int longest_multiplier() {
    float brick_steps = MAX_FREE_STEP / (u_step * max(max(u_brick_scale.x, u_brick_scale.y), u_brick_scale.z));
#ifdef SHADING
    // a long segment is lit by its ends: the gradient is sampled LIT_VOXELS apart at most
    vec3 voxel = u_extent / vec3(textureSize(u_volume, 0));
    brick_steps = min(brick_steps, LIT_VOXELS * min(min(voxel.x, voxel.y), voxel.z) / u_step);
#endif
    // (brick_steps has MAX_FREE_STEP's margin for log2's rounding; the texel's byte caps m)
    return int(exp2(floor(log2(clamp(brick_steps, 1.0, 255.0)))));
}

// a probe this fraction of a brick past a brick's face lies in the next brick
const float BRICK_NUDGE = 1e-3;
// bricks a run looks ahead at most
const int MAX_RUN = 2;

// The far face of the visible bricks (MAX_RUN at most) that follow the brick face at t_face
// along dir (+1: ahead, -1: back), so that march_run() marches them in one go: lanes run in
// lockstep, and a lane that left its run at every brick face would wait for its
// neighbours (23% of the frame on dense Bucky). Probing only lengthens a march (the segments of
// a brick it steps over by mistake are marched, never skipped), so it cannot change an image.
// long_run: the run is of bricks where long segments may start (else of bricks where they may not:
// the others are left to the next plan_run()).
float visible_run(Ray r, float t_face, float dir, float ta, float tb, int longest, bool long_run) {
    float nudge = BRICK_NUDGE / max(max(u_brick_scale.x, u_brick_scale.y), u_brick_scale.z);
    for (int b = 0; b < MAX_RUN && t_face < tb && t_face > ta; ++b) {
        float t_in, t_out;
        vec2 texel = brick_texel(r, t_face + dir * nudge, t_in, t_out);
        if (texel.x < VISIBLE_LEVEL || long_steps(texel, longest) != long_run) break;
        t_face = dir > 0.0 ? max(t_out, t_face + nudge) : min(t_in, t_face - nudge);
    }
    return t_face;
}

// whether free bricks may be jumped whole: a segment is shorter than a brick on every axis
bool free_jumps() { return u_step * max(max(u_brick_scale.x, u_brick_scale.y), u_brick_scale.z) <= MAX_FREE_STEP; }

// whether the march starts in a free brick at t: its first iteration then jumps past the
// peeled-off segment, which is left to it
bool starts_free(Ray r, float t, bool free_jump) {
    float t_in, t_out;
    return free_jump && brick_level(r, t, t_in, t_out) <= 0.0;
}

// steps (a power of two) one-step segments of the same table entry c composited over each
// other: their opacity 1 - (1 - alpha)^steps by repeated squaring (no pow), their colour alike
// (the sum "over" makes, for either opacity form)
vec4 repeated_step(vec4 c, int steps) {
    float transmittance = max(1.0 - c.a, 0.0);
    for (int i = 1; i < steps; i *= 2) transmittance *= transmittance;
    float a = 1.0 - transmittance;
    return vec4(c.a > MIN_TABLE_ALPHA ? c.rgb * (a / c.a) : c.rgb * float(steps), a);
}

// One segment [t, tn] from s_f to s_b, of steps full steps where steps > 1 (adaptive steps: the
// table entry is the same for each); hit collects the extent of the segments that are not empty.
vec4 classify(SAMPLE sf, SAMPLE sb, float t, float tn, inout vec2 hit, bool partial, int steps) {
    ON_SEGMENT(sf, sb);
#if defined(CHANNELS) && defined(SHADING) && defined(CUTS)
    // each channel lit by its own gradient (channels.glsl), or the mixture by a cut face
    channels_by_gradient = t >= cut_shaded_until;
    vec4 c = channel_mix(sf, sb, tn - t, partial);
    if (!channels_by_gradient) c = shade_segment(c, cut_shade);
#elif defined(CHANNELS)
    vec4 c = channel_mix(sf, sb, tn - t, partial);  // lit per channel where SHADING (channels.glsl)
#else
    vec4 c = segment(sf, sb, tn - t, partial);
#endif
    if (steps > 1) c = repeated_step(c, steps);
#if defined(SHADING) && defined(CUTS) && !defined(CHANNELS)
    c = t < cut_shaded_until ? shade_segment(c, cut_shade) : lit_segment(c, marched_ray, t, tn);
#elif defined(SHADING) && !defined(CHANNELS)
    c = lit_segment(c, marched_ray, t, tn);
#endif
#ifdef COHERENCE
    if (c.a > 0.0) hit = vec2(min(hit.x, t), max(hit.y, tn));
#endif
    return c;
}

// The next run of segments the march takes from walk position w: w .. last; from walk position
// aligned on (m > 1) they are m steps long while they end by long_stop, the others base steps.
struct Run { int last; int m; int aligned; int long_stop; };

// what plan_run() tells the march: go on with the run, stop (nothing left adds to the image), or
// take only the last segment
const int RUN_ON = 0, RUN_NONE = 1, RUN_LAST = 2;

// Moves the walk to position w without fetching there.
void jump(inout Walk walk, Span span, int w) {
    ON_JUMP();
    walk.w = w;
    walk.t = walk_boundary(span, w);
    walk.stale = true;
}

// Empty-space skipping, once a brick: from the walk's brick, free bricks are jumped in a small
// loop that fetches nothing (a branch's body costs every lane); in an empty brick the walk goes
// on from the last boundary inside it, with the one segment that leaves it (segments with both
// ends in an empty brick add nothing); the run then holds the segments of the brick and of the
// visible ones after it, in long steps where the brick is on a flat part of the TF: base steps
// up to a multiple of m, then m-step segments while they start in such bricks (each ends in its
// first brick's neighbourhood, where every step of it reads the same table entry:
// core/occupancy.py). Their boundaries are the base grid's wherever the ray enters, so images
// do not shift at brick faces.
int plan_run(Ray r, Span span, bool free_jump, int longest, inout Walk walk, out Run run) {
    run = Run(span.n - 2, 1, 0, 0);
    if (!SKIP_EMPTY) return RUN_ON;
    int bricks = int(u_brick_count.x + u_brick_count.y + u_brick_count.z);  // along any ray, at most
    float t_in, t_out;
    vec2 texel = brick_texel(r, walk.t, t_in, t_out);
    for (int b = 0; b < bricks && free_jump && texel.x <= 0.0; ++b) {
        int past = last_within(span, exit_face(t_in, t_out)) + 1;
        if (past >= span.n) return RUN_NONE;
        jump(walk, span, max(past, walk.w + 1));
        texel = brick_texel(r, walk.t, t_in, t_out);
    }
    if (walk.w >= span.n - 1) return RUN_LAST;
    float face = exit_face(t_in, t_out);
    if (texel.x < VISIBLE_LEVEL) {
        if (reaches_end(span, face)) return RUN_NONE;
        int last = min(last_within(span, face), span.n - 1);
        if (last > walk.w) jump(walk, span, last);
        run.last = min(walk.w, span.n - 2);
    } else if (long_steps(texel, longest)) {
        run.m = brick_multiplier(texel, longest);
        int last = last_within(span, visible_run(r, face, WALK, span.ta, span.tb, longest, true));
        run.aligned = aligned_position(span, walk.w, run.m);
        run.long_stop = min(last + run.m, span.n - 1);
        run.last = clamp(last, walk.w, span.n - 2);
    } else {
        // the segments of this brick and of the visible ones after it
        int last = last_within(span, visible_run(r, face, WALK, span.ta, span.tb, longest, false));
        run.last = clamp(last, walk.w, span.n - 2);
    }
    return RUN_ON;
}

// One segment of the walk, from where it stands to t_next, at the point p_next of the ray;
// true once the ray may stop. (Adaptive pre-integration: a sharp segment takes three calls,
// SEGMENT_PENDING, each fetching at its own point.)
bool walk_to_point(Ray r, float t_next, vec3 p_next, bool partial, int steps, inout Walk walk, inout vec2 hit) {
#ifdef ADAPTIVE_PREINT
    return adaptive_walk_to(r, t_next, partial, steps, walk, hit);
#else
    SAMPLE s_next = scalar(p_next);
    vec4 c = walked_segment(walk.s, s_next, vec2(walk.t, t_next), hit, partial, steps);
    walk.s = s_next;
    walk.t = t_next;
    return composite_segment(walk.acc, c);
#endif
}

bool walk_to(Ray r, float t_next, bool partial, int steps, inout Walk walk, inout vec2 hit) {
    return walk_to_point(r, t_next, r.o + r.d * t_next, partial, steps, walk, hit);
}

// walk_to() until its segment is composited
bool walk_through(Ray r, float t_next, bool partial, inout Walk walk, inout vec2 hit) {
    bool stop = walk_to(r, t_next, partial, 1, walk, hit);
    for (int piece = 0; piece < 2 && SEGMENT_PENDING; ++piece) stop = walk_to(r, t_next, partial, 1, walk, hit);
    return stop;
}

// The segments of run, full steps (one loop for the base and the long ones: lanes stay in
// step); true once the ray may stop.
bool march_run(Ray r, Span span, Run run, inout Walk walk, inout vec2 hit) {
    while (walk.w <= run.last) {
        int steps = walk.w >= run.aligned && walk.w + run.m <= run.long_stop ? run.m : 1;
        if (walk_to(r, walk_boundary(span, walk.w + steps), false, steps, walk, hit)) return true;
        if (!SEGMENT_PENDING) walk.w += steps;
    }
    return false;
}

// The base steps of a run, to walk position last; true once the ray may stop. Each sample's
// point is the ray's at its distance: INCREMENTAL_POSITIONS (a bench build) instead adds one
// step vector a sample, re-anchored on the ray every ANCHOR_STEPS: llvmpipe runs it no faster
// (the extra loop), and its points' rounding moves images where trilinear weights are quantised.
bool march_base_run(Ray r, Span span, int last, inout Walk walk, inout vec2 hit) {
#ifdef INCREMENTAL_POSITIONS
    // float rounding of the step vector added this many times drifts less than a millionth of the box
    const int ANCHOR_STEPS = 8;
    vec3 step_vector = r.d * (WALK * u_step);
    while (walk.w <= last) {
        vec3 p = r.o + r.d * walk_boundary(span, walk.w + 1);
        for (int i = 0; i < ANCHOR_STEPS && walk.w <= last; ++i) {
            if (walk_to_point(r, walk_boundary(span, walk.w + 1), p, false, 1, walk, hit)) return true;
            if (!SEGMENT_PENDING) {
                walk.w += 1;
                p += step_vector;
            }
        }
    }
    return false;
#else
    return march_run(r, span, Run(last, 1, 0, 0), walk, hit);
#endif
}

#ifdef COMPOSITING_MIP
// The maximum of s over the boundaries of [ta, tb].
SAMPLE march_max(Ray r, float ta, float tb, float phase) {
    int n = segment_count(ta, tb, phase);
    SAMPLE m = scalar(r.o + r.d * tb);
    for (int j = 0; j < n; ++j) m = sample_max(m, scalar(r.o + r.d * boundary(ta, tb, phase, j, n)));
    return m;
}

#ifndef CHANNELS
// The maximum m classified by the TF's own opacity (none where m is NO_PEAK: no interval kept).
vec4 mip_colour(float m) {
    if (m < 0.0) return vec4(0.0);
    vec4 e = transfer(m);
    float a = 1.0 - exp(-e.a * u_unit);
    return vec4(e.rgb * a, a);
}
#endif
#elif defined(COMPOSITING_FTB) || defined(COMPOSITING_BTF)  // (iso.glsl marches its own way)
// Integrates [ta, tb] over the segments of boundary.glsl in the compositing order (walk.glsl),
// run by run (plan_run): the first and last segment are peeled off, so that the runs'
// boundaries need no selects and their segments are full steps. front: what lies in front of
// ta on the ray, composited already; returns it with [ta, tb] composited behind.
vec4 march(Ray r, float ta, float tb, float phase, vec4 front, inout vec2 hit) {
    Span span = Span(ta, tb, phase, segment_count(ta, tb, phase));
    ON_MARCH(span.n);
    bool free_jump = SKIP_EMPTY && free_jumps();
    int longest = SKIP_EMPTY && u_adaptive ? longest_multiplier() : 1;  // (u_adaptive: only with skipping)
    vec2 ends = walk_ends(span);
    Walk walk = Walk(0, ends.x, scalar(r.o + r.d * ends.x), false, walk_start(front));
    // a march that starts in a free brick leaves its first segment to the first jump
    if (span.n > 1 && !starts_free(r, ends.x, free_jump)) {
        if (walk_through(r, walk_boundary(span, 1), true, walk, hit)) { hit.y = NO_HIT; return walk_result(front, walk.acc); }
        walk.w = 1;
    }
    while (walk.w < span.n - 1) {
        Run run;
        int next = plan_run(r, span, free_jump, longest, walk, run);
        if (next == RUN_NONE) return walk_result(front, walk.acc);
        if (next == RUN_LAST) break;
        if (walk.stale) { walk.s = scalar(r.o + r.d * walk.t); walk.stale = false; }
        // base steps only: their own loop, without the long steps' selects
        if (run.m > 1 ? march_run(r, span, run, walk, hit) : march_base_run(r, span, run.last, walk, hit)) {
            hit.y = NO_HIT;  // early ray termination
            return walk_result(front, walk.acc);
        }
    }
    if (walk.stale) walk.s = scalar(r.o + r.d * walk.t);
    if (walk_through(r, ends.y, true, walk, hit)) hit.y = NO_HIT;
    return walk_result(front, walk.acc);
}
#endif

#ifdef SCENE
#include "scene.glsl"
#endif

#ifdef CUTS
// The kept intervals of [ta, tb] on ray k (cuts.glsl), each on the ray's own grid (ray_phase),
// composited in ray order; depth (iso): the hit's distance.
vec4 march_intervals(Ray r, int k, float u, float ta, float tb, inout vec2 hit, out float depth) {
    RayCuts cuts = ray_cuts(r, ta, tb);
    float cursor = cuts.start;
    vec4 face = cuts.face;
    vec2 span;
    vec4 span_face;
    depth = NO_HIT;
#if defined(COMPOSITING_ISO)
    for (int i = 0; i < MAX_INTERVALS; ++i) {
        if (!next_interval(cuts, ta, cursor, face, span, span_face)) break;
        vec4 c = iso_surface(r, span.x, span.y, span_face, depth);
        if (c.a > 0.0) return c;
    }
    return vec4(0.0);
#elif defined(COMPOSITING_MIP)
    SAMPLE m = NO_PEAK;  // no interval yet
    for (int i = 0; i < MAX_INTERVALS; ++i) {
        if (!next_interval(cuts, ta, cursor, face, span, span_face)) break;
        m = sample_max(m, march_max(r, span.x, span.y, ray_phase(r, k, u, span.x)));
    }
    return mip_colour(m);
#elif !defined(CUTAWAYS)
    // one interval: marched as an uncut ray's
    if (!next_interval(cuts, ta, cursor, face, span, span_face)) return vec4(0.0);
    vec4 cap = begin_interval(r, span.x, span_face);
    if (cap.a > 0.0) {
        hit = vec2(min(hit.x, span.x), NO_HIT);  // an opaque cap hides the rest of the ray
        return cap;
    }
    return march(r, span.x, span.y, ray_phase(r, k, u, span.x), vec4(0.0), hit);
#else
    vec4 acc = vec4(0.0);
    for (int i = 0; i < MAX_INTERVALS; ++i) {
        if (!next_interval(cuts, ta, cursor, face, span, span_face)) break;
        float a = span.x, b = span.y;
        vec4 cap = begin_interval(r, a, span_face);
        if (cap.a > 0.0) {
            // an opaque cap hides the rest of the ray
            hit = vec2(min(hit.x, a), NO_HIT);
            return acc + (1.0 - acc.a) * cap;
        }
        acc = march(r, a, b, ray_phase(r, k, u, a), acc, hit);
#ifdef COMPOSITING_FTB
        if (acc.a >= u_termination) break;
#endif
    }
    return acc;
#endif
}
#endif

void main() {
    tf_axis = table_axis(u_tf_size);
    preint_axis = table_axis(u_table_size);
    brick_size = 1.0 / u_brick_scale;
    vec2 frag = gl_FragCoord.xy;
    float u = u_jitter ? pixel_noise(frag) : 0.0;
    vec4 sum = vec4(0.0);
    vec2 hit = vec2(NO_HIT, -NO_HIT);  // ray 0's non-empty extent (PAPER.md section 7)
#if defined(COHERENCE) && !defined(COMPOSITING_MIP) && !defined(COMPOSITING_ISO)
    bool coherent = u_coherence;
#else
    bool coherent = false;
#endif
#if defined(COMPOSITING_ISO)
    frag_depth = vec4(NO_HIT, 0.0, 0.0, 0.0);
#endif
    for (int k = 0; k < u_rays; ++k) {
        Ray r;
        if (!make_ray(frag, u_subpixel[k], r)) continue;
        float ta = r.t0, tb = r.t1;
        if (coherent && k > 0) {
            if (hit.x > hit.y) {
                // ray 0 met only empty space: rays on the same line will too; jittered
                // rays can still graze an edge that ray 0 missed
                if (!u_jitter) break;
            } else {
                ta = max(ta, hit.x - u_step);
                tb = min(tb, hit.y + u_step);
                if (tb <= ta) continue;
            }
        }
        vec2 h = vec2(NO_HIT, -NO_HIT);
#ifdef CHANNELS
        channel_peak = NO_PEAK;
#endif
#ifdef SHADING
        prepare_lights(u_lighting, r.d);
#endif
#if defined(SHADING) && !defined(COMPOSITING_ISO)
        marched_ray = r;
#endif
#if defined(CUTS)
        float depth;
        vec4 kept_colour = march_intervals(r, k, u, ta, tb, h, depth);
#if defined(CHANNELS) && !defined(COMPOSITING_MIP)
        // the mip channels' projections over what the ray keeps (their peaks: channel_peak)
        if (u_channel_projections) kept_colour = add_projections(kept_colour, channel_peak, false);
#endif
        sum += kept_colour;
#if defined(COMPOSITING_ISO)
        if (k == 0) frag_depth = vec4(depth, 0.0, 0.0, 0.0);
#endif
#elif defined(COMPOSITING_ISO)
        float depth;
        sum += iso_surface(r, ta, tb, vec4(0.0, 0.0, 0.0, -1.0), depth);
        if (k == 0) frag_depth = vec4(depth, 0.0, 0.0, 0.0);
#elif defined(COMPOSITING_MIP)
        sum += mip_colour(march_max(r, ta, tb, ray_phase(r, k, u, ta)));
#elif defined(SCENE)
        sum += march_scene(r, k, u, ta, tb, h);
#elif defined(CHANNELS)
        vec4 ray_colour = march(r, ta, tb, ray_phase(r, k, u, ta), vec4(0.0), h);
        // the mip channels' projections go over the ray's media (their peaks: channel_peak)
        sum += u_channel_projections ? add_projections(ray_colour, channel_peak, false) : ray_colour;
#else
        sum += march(r, ta, tb, ray_phase(r, k, u, ta), vec4(0.0), h);
#endif
        if (k == 0) {
            hit = h;
            ON_FIRST_RAY();
        }
    }
    frag_color = sum / float(u_rays);
#ifdef SPLIT_ERROR
    frag_error = vec4(pixel_error / float(u_rays), 0.0, 0.0, 0.0);
#endif
    ON_OUTPUT();
}
#endif
