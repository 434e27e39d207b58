// Ray casting with post- or pre-integrated classification (PAPER.md sections 3-7).
// One source; variants by #define, prepended by core/shaders.py:
//   CLASSIFICATION_POST | CLASSIFICATION_PREINT | CLASSIFICATION_PREINT_APPROX
//   COMPOSITING_FTB | COMPOSITING_BTF | COMPOSITING_MIP | COMPOSITING_ISO (iso.glsl: the first
//   hit of u_iso, its depth in a second output),  OPACITY_TAYLOR (else 1 - exp)
//   SHADING: gradient lighting (lit.glsl; MIP stays unlit), with GRADIENT_TEXELS (trilinear: the
//   value and its gradient in one texel, reconstruct.glsl) or FILTER_CUBIC: tricubic B-spline
//   reconstruction (reconstruct.glsl), for the scalar and its gradient
//   COUNT_WORK (tests): the output is per-pixel work counters instead of a colour:
//   r = volume fetches, g = fetches of ray 0, b = segments classified, a = empty bricks jumped
//   ABLATE_FETCH, ABLATE_CLASSIFICATION, ABLATE_COMPOSITING, ABLATE_MARCH (core/bench/breakdown.py
//   only): each replaces one part of the FTB loop by a trivial stand-in, to time what it costs
// Everything is in box space: the volume fills [0, u_extent], distances are box units.

#ifdef VERTEX_SHADER
#include "fullscreen.glsl"
#endif

#ifdef FRAGMENT_SHADER
#include "ray.glsl"
#include "boundary.glsl"
#include "table_coord.glsl"
#include "partial_step.glsl"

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
uniform vec3 u_brick_scale;    // box space -> brick index: floor(p * u_brick_scale)
uniform vec3 u_brick_count;

#include "reconstruct.glsl"

// u_occupancy below this: the brick is empty
const float VISIBLE_LEVEL = 0.75;
// a free brick's jump needs segments no longer than a brick: steps up to this fraction of one
const float MAX_FREE_STEP = 0.99;

// a segment this close to a full step reads the table as it is
const float FULL_STEP = 0.99999;

layout(location = 0) out vec4 frag_color;
#ifdef COMPOSITING_ISO
layout(location = 1) out vec4 frag_depth;  // r: ray 0's hit distance, NO_HIT where it misses
#endif

#ifdef COUNT_WORK
vec4 work = vec4(0.0);
#endif

#ifdef SHADING
// the ray march() integrates, so that classify() can light its segments (set in main)
Ray marched_ray;
#endif
#ifdef GRADIENT_TEXELS
// lit.glsl: what a fetch keeps of its texel's gradient, with s unclamped
void keep_sample(float s, vec3 p);
#endif

float scalar(vec3 p) {
#ifdef COUNT_WORK
    work.r += 1.0;
#endif
#ifdef ABLATE_FETCH
    return fract(dot(p, vec3(0.37, 0.61, 0.11)));  // a value per sample, no texture
#endif
    float s = (stored_value(p) - u_window.x) * u_window.y;
#ifdef GRADIENT_TEXELS
    keep_sample(s, p);
#endif
    return clamp(s, 0.0, 1.0);
}

#ifdef SHADING
#include "lit.glsl"
#endif
#ifdef COMPOSITING_ISO
#include "iso.glsl"
#endif

vec4 transfer(float s) { return texture(u_tf, vec2(table_coord(s, u_tf_size), 0.5)); }

float opacity(float optical_depth) {
#ifdef OPACITY_TAYLOR
    return min(optical_depth, 1.0);
#else
    return 1.0 - exp(-optical_depth);
#endif
}

// Premultiplied colour and opacity of the segment of length len from s_f to s_b; partial: it
// may be shorter than a step (the march loops pass a constant: full steps then cost no pow).
vec4 segment(float sf, float sb, float len, bool partial) {
#if defined(CLASSIFICATION_POST)
    vec4 e = transfer(sf);
    float a = opacity(e.a * len);
    return vec4(e.rgb * a, a);
#elif defined(CLASSIFICATION_PREINT)
    vec4 c = texture(u_table, vec2(table_coord(sf, u_table_size), table_coord(sb, u_table_size)));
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
        mean = max((texture(u_table, vec2(table_coord(sb, u_tf_size), 0.5))
                  - texture(u_table, vec2(table_coord(sf, u_tf_size), 0.5))) / ds, vec4(0.0));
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
    slab(r.o, r.d, q / u_brick_scale, (q + 1.0) / u_brick_scale, t_in, t_out);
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
// along dir (+1: ahead, -1: back), so that the inner loop marches them in one go: lanes run in
// lockstep, and a lane that left its inner loop at every brick face would wait for its
// neighbours (23% of the frame on dense Bucky). Probing only lengthens a march (the segments of
// a brick it steps over by mistake are marched, never skipped), so it cannot change an image.
// long_run: the run is of bricks where long segments may start (else of bricks where they may not:
// the others are left to the outer loop).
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

// The loop body both compositing orders share: the segment [t, tn] from s_f to s_b, of steps
// full steps where steps > 1 (adaptive steps: the table entry is the same for each); hit
// collects the extent of the segments that were not empty.
vec4 classify(float sf, float sb, float t, float tn, inout vec2 hit, out bool was_empty, bool partial,
              int steps) {
#ifdef COUNT_WORK
    work.b += 1.0;
#endif
    vec4 c = segment(sf, sb, tn - t, partial);
    if (steps > 1) c = repeated_step(c, steps);
#ifdef SHADING
    c = lit_segment(c, marched_ray, t, tn);
#endif
    was_empty = c.a <= 0.0;
    if (!was_empty) hit = vec2(min(hit.x, t), max(hit.y, tn));
    return c;
}

// classify() or, in the breakdown's ABLATE_CLASSIFICATION build, a stand-in with no table
vec4 integrate(float sf, float sb, float t, float tn, inout vec2 hit, out bool was_empty, bool partial,
               int steps) {
#ifdef ABLATE_CLASSIFICATION
    was_empty = false;
    return vec4(1e-4 * (sf + sb));
#else
    return classify(sf, sb, t, tn, hit, was_empty, partial, steps);
#endif
}

// Front-to-back "over"; true once the ray may stop (early ray termination).
bool composite(inout vec4 acc, vec4 c) {
#ifdef ABLATE_COMPOSITING
    acc += c;
    return false;
#else
    acc += (1.0 - acc.a) * c;
    return acc.a >= u_termination;
#endif
}

void count_jump() {
#ifdef COUNT_WORK
    work.a += 1.0;
#endif
}

// Integrates [ta, tb] over the segments of boundary.glsl.
vec4 march(Ray r, float ta, float tb, float phase, inout vec2 hit) {
    int n = segment_count(ta, tb, phase);
#if defined(COMPOSITING_MIP)
    float m = scalar(r.o + r.d * tb);
    for (int j = 0; j < n; ++j) m = max(m, scalar(r.o + r.d * boundary(ta, tb, phase, j, n)));
    vec4 e = transfer(m);
    float a = 1.0 - exp(-e.a * u_unit);  // the TF's own opacity at the maximum
    return vec4(e.rgb * a, a);
#elif defined(COMPOSITING_FTB)
    vec4 acc = vec4(0.0);
#ifdef ABLATE_MARCH
    return vec4(1e-4 * n);
#endif
    // Segments run brick by brick: the skipping test is made once a brick, not at every
    // segment, and the first and last segment are peeled off, so that the inner loop's
    // boundaries need no selects and its segments are full steps.
    bool free_jump = u_skip_empty && free_jumps();
    int bricks = int(u_brick_count.x + u_brick_count.y + u_brick_count.z);  // along any ray, at most
    int longest = u_adaptive ? longest_multiplier() : 1;
    float t = ta;
    float sf = scalar(r.o + r.d * t);
    bool stale = false;  // sf is still to be fetched at t (after a jump over free bricks)
    bool was_empty;
    int j = 0;  // the next segment is [b_j, b_j+1]
    if (n > 1 && !starts_free(r, ta, free_jump)) {
        // the first segment (phase long) is peeled off too: the inner loop's are full steps
        float tn = inner_boundary(ta, phase, 1);
        float sb = scalar(r.o + r.d * tn);
        vec4 c = integrate(sf, sb, t, tn, hit, was_empty, true, 1);
        if (composite(acc, c)) { hit.y = NO_HIT; return acc; }
        sf = sb;
        t = tn;
        j = 1;
    }
    while (j < n - 1) {
        int k = n - 2;  // march segments j .. k
        // where m > 1, the segments from b_aligned on (aligned a multiple of m) are m steps long
        // while they end at b_long_stop at the latest; the others are base steps
        int m = 1, aligned = 0, long_stop = 0;
        if (u_skip_empty) {
            float t_in, t_out;
            vec2 texel = brick_texel(r, t, t_in, t_out);
            float level = texel.x;
            // free bricks: the segments that start in them add nothing; jump brick after
            // brick in this small loop, fetching nothing (a branch's body costs every lane)
            for (int b = 0; b < bricks && free_jump && level <= 0.0; ++b) {
                int past = int(floor((t_out - ta - phase) / u_step)) + 2;  // the first b_k > t_out
                if (past >= n) return acc;
                count_jump();
                j = max(past, j + 1);
                t = inner_boundary(ta, phase, j);
                stale = true;
                texel = brick_texel(r, t, t_in, t_out);
                level = texel.x;
            }
            if (j >= n - 1) break;
            bool empty = level < VISIBLE_LEVEL;
            if (empty && t_out >= tb) return acc;
            int last = int(floor((t_out - ta - phase) / u_step)) + 1;  // the last b_k <= t_out
            if (empty) {
                // segments with both ends in an empty brick add nothing: go on from the last
                // boundary inside it, with the one segment that leaves it
                last = min(last, n - 1);
                if (last > j) {
                    count_jump();
                    j = last;
                    t = inner_boundary(ta, phase, j);
                    stale = true;
                }
                k = min(j, n - 2);
            } else if (long_steps(texel, longest)) {
                // a brick (and the ones like it after it) on a flat part of the TF: base steps up
                // to b_j with j a multiple of m, then m-step segments while they start in these
                // bricks (each ends in its first brick's neighbourhood, where every step of it
                // reads the same table entry: core/occupancy.py); their boundaries are the base
                // grid's wherever the ray enters, so images do not shift at brick faces
                m = brick_multiplier(texel, longest);
                last = int(floor((visible_run(r, t_out, 1.0, ta, tb, longest, true) - ta - phase) / u_step)) + 1;
                aligned = (j + m - 1) / m * m;
                long_stop = min(last + m, n - 1);
                k = clamp(last, j, n - 2);
            } else {
                // the segments that start in this brick and the visible ones after it
                last = int(floor((visible_run(r, t_out, 1.0, ta, tb, longest, false) - ta - phase) / u_step)) + 1;
                k = clamp(last, j, n - 2);
            }
        }
        if (stale) { sf = scalar(r.o + r.d * t); stale = false; }
        if (m > 1) {
            // one loop for the base and the long segments: lanes stay in step
            while (j <= k) {
                int steps = j >= aligned && j + m <= long_stop ? m : 1;
                float tn = inner_boundary(ta, phase, j + steps);
                float sb = scalar(r.o + r.d * tn);
                vec4 c = integrate(sf, sb, t, tn, hit, was_empty, false, steps);
                if (composite(acc, c)) { hit.y = NO_HIT; return acc; }
                sf = sb;
                t = tn;
                j += steps;
            }
        } else {
            for (; j <= k; ++j) {
                float tn = inner_boundary(ta, phase, j + 1);
                float sb = scalar(r.o + r.d * tn);
                vec4 c = integrate(sf, sb, t, tn, hit, was_empty, false, 1);
                if (composite(acc, c)) { hit.y = NO_HIT; return acc; }  // early ray termination
                sf = sb;
                t = tn;
            }
        }
    }
    if (stale) sf = scalar(r.o + r.d * t);
    vec4 c = integrate(sf, scalar(r.o + r.d * tb), t, tb, hit, was_empty, true, 1);
    if (composite(acc, c)) hit.y = NO_HIT;
    return acc;
#else  // COMPOSITING_BTF
    // brick by brick, as front to back, with the last and first segment peeled off
    bool free_jump = u_skip_empty && free_jumps();
    int bricks = int(u_brick_count.x + u_brick_count.y + u_brick_count.z);  // along any ray, at most
    int longest = u_adaptive ? longest_multiplier() : 1;
    vec4 acc = vec4(0.0);
    float tn = tb;
    float sb = scalar(r.o + r.d * tn);
    bool stale = false;  // sb is still to be fetched at tn
    bool was_empty;
    int j = n - 1;  // the next segment is [b_j, b_j+1]
    if (n > 1 && !starts_free(r, tb, free_jump)) {
        // the last segment (to tb) is peeled off too: the inner loop's are full steps
        float t = inner_boundary(ta, phase, n - 1);
        float sf = scalar(r.o + r.d * t);
        vec4 c = integrate(sf, sb, t, tn, hit, was_empty, true, 1);
        acc = c + (1.0 - c.a) * acc;
        sb = sf;
        tn = t;
        j = n - 2;
    }
    while (j > 0) {
        int k = 1;  // march segments j down to k
        // where m > 1, the segments that end at b_aligned or before (aligned a multiple of m) are
        // m steps long while they start at b_long_stop at the earliest; the others base steps
        int m = 1, aligned = 0, long_stop = 0;
        if (u_skip_empty) {
            float t_in, t_out;
            vec2 texel = brick_texel(r, tn, t_in, t_out);
            float level = texel.x;
            // free bricks: the segments that end in them add nothing (as front to back)
            for (int b = 0; b < bricks && free_jump && level <= 0.0; ++b) {
                int before = int(ceil((t_in - ta - phase) / u_step));  // the last b_k < t_in
                if (before <= 0) return acc;
                count_jump();
                j = min(before - 1, j - 1);
                tn = inner_boundary(ta, phase, j + 1);
                stale = true;
                texel = brick_texel(r, tn, t_in, t_out);
                level = texel.x;
            }
            if (j <= 0) break;
            bool empty = level < VISIBLE_LEVEL;
            if (empty && t_in <= ta) return acc;
            int first = int(ceil((t_in - ta - phase) / u_step)) + 1;  // the first b_k >= t_in
            if (empty) {
                // back to front: go on from the first boundary inside the brick
                first = max(first, 1);
                if (first < j + 1) {
                    count_jump();
                    j = first - 1;
                    tn = inner_boundary(ta, phase, first);
                    stale = true;
                }
                k = max(j, 1);
            } else if (long_steps(texel, longest)) {
                // flat bricks, as front to back: base steps down to b_j+1 with j + 1 a multiple
                // of m, then m-step segments while they end in these bricks
                m = brick_multiplier(texel, longest);
                first = int(ceil((visible_run(r, t_in, -1.0, ta, tb, longest, true) - ta - phase) / u_step)) + 1;
                aligned = (j + 1) / m * m;
                long_stop = max(first - m, 1);
                k = clamp(first - 1, 1, j);
            } else {
                // the segments that end in this brick and the visible ones before it
                first = int(ceil((visible_run(r, t_in, -1.0, ta, tb, longest, false) - ta - phase) / u_step)) + 1;
                k = clamp(first - 1, 1, j);
            }
        }
        if (stale) { sb = scalar(r.o + r.d * tn); stale = false; }
        if (m > 1) {
            // one loop for the base and the long segments, as front to back
            while (j >= k) {
                int steps = j + 1 <= aligned && j + 1 - m >= long_stop ? m : 1;
                float t = inner_boundary(ta, phase, j + 1 - steps);
                float sf = scalar(r.o + r.d * t);
                vec4 c = integrate(sf, sb, t, tn, hit, was_empty, false, steps);
                acc = c + (1.0 - c.a) * acc;
                sb = sf;
                tn = t;
                j -= steps;
            }
        } else {
            for (; j >= k; --j) {
                float t = inner_boundary(ta, phase, j);
                float sf = scalar(r.o + r.d * t);
                vec4 c = integrate(sf, sb, t, tn, hit, was_empty, false, 1);
                acc = c + (1.0 - c.a) * acc;
                sb = sf;
                tn = t;
            }
        }
    }
    if (stale) sb = scalar(r.o + r.d * tn);
    vec4 c = integrate(scalar(r.o + r.d * ta), sb, ta, tn, hit, was_empty, true, 1);
    return c + (1.0 - c.a) * acc;
#endif
}

void main() {
    vec2 frag = gl_FragCoord.xy;
    float u = u_jitter ? pixel_noise(frag) : 0.0;
    vec4 sum = vec4(0.0);
    vec2 hit = vec2(NO_HIT, -NO_HIT);  // ray 0's non-empty extent (PAPER.md section 7)
#if defined(COMPOSITING_MIP) || defined(COMPOSITING_ISO)
    bool coherent = false;
#else
    bool coherent = u_coherence;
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
#ifdef SHADING
        prepare_lights(u_lighting, r.d);
#endif
#if defined(COMPOSITING_ISO)
        float depth;
        sum += iso_surface(r, ta, tb, depth);
        if (k == 0) frag_depth = vec4(depth, 0.0, 0.0, 0.0);
#else
#ifdef SHADING
        marched_ray = r;
#endif
        sum += march(r, ta, tb, ray_phase(r, k, u, ta), h);
#endif
        if (k == 0) {
            hit = h;
#ifdef COUNT_WORK
            work.g = work.r;
#endif
        }
    }
#ifdef COUNT_WORK
    frag_color = work;
#else
    frag_color = sum / float(u_rays);
#endif
}
#endif
