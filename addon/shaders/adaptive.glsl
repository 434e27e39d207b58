// Adaptive pre-integration (ADAPTIVE_PREINT: preint, one channel, front to back or back to
// front). Pre-integration takes s linear along a segment; trilinear data is cubic along a ray,
// and where the transfer function is steep that curvature is most of the error. A segment whose
// value range, with a margin, meets a sharp cell of the TF (u_sharp: core/preintegration.py's
// sharp_prefix) is split at its midpoint into two half steps, read from the table for half the
// step. Every iteration of the march makes one volume fetch and one table read, and composites
// one piece (adaptive_walk_to): a whole segment, or, where the segment is found sharp, nothing;
// then its half on the walk's side, through the midpoint fetched; then the other half. Lanes
// that split and lanes that do not run the same instructions (a branch's body would cost every
// lane on a SIMD software renderer). core/reference.py's render_segments(adaptive=True) is the
// float64 model.
// SPLIT_ERROR: a second output, r = the pixel's error indicator: on each split segment the
// largest component of |split - unsplit| (the unsplit: the whole segment's read), weighted front
// to back by the transmittance in front of it, back to front unweighted (an upper bound: the
// walk meets what lies in front last), the mean over the pixel's rays.
// The includer defines Ray, stored_value(), u_window, table_coord(), PREINT_AXIS (the tables'
// axis), partial_step(), FULL_STEP, the walk (walk.glsl) and classify().

uniform sampler2DArray u_split_tables;  // layer FULL_LAYER: the step's table, HALF_LAYER: half the step's
uniform sampler2D u_sharp;       // (cells + 1) x 1: entry k counts the sharp cells below cell k
uniform vec2 u_sharp_margin;     // the tested range's margin: x * |s_b - s_f| + y on each side

const float FULL_LAYER = 0.0, HALF_LAYER = 1.0;
float segment_layer = FULL_LAYER;  // the table the piece being classified reads
// where the walk stands in a segment: WHOLE (its far end is fetched next), FIRST_HALF (it was
// found sharp: its midpoint is fetched next), SECOND_HALF (its far half is composited next)
const int WHOLE = 0, FIRST_HALF = 1, SECOND_HALF = 2;
int split_phase = WHOLE;
float split_back = 0.0, split_mid = 0.0;  // a split segment's far value and midpoint value
#define SEGMENT_PENDING (split_phase != WHOLE)
#ifdef SPLIT_ERROR
layout(location = 1) out vec4 frag_error;
// a split segment's whole read, its first half and what the walk had composited before it
vec4 split_whole = vec4(0.0), split_first = vec4(0.0), split_front = vec4(0.0);
float pixel_error = 0.0;  // summed over the pixel's rays
#endif

// whether a segment from s_f to s_b meets a sharp cell (core.preintegration.meets_sharp)
bool meets_sharp(float sf, float sb) {
    int cells = textureSize(u_sharp, 0).x - 1;
    float lo = min(sf, sb), hi = max(sf, sb);
    float margin = u_sharp_margin.x * (hi - lo) + u_sharp_margin.y;
    int first = clamp(int(floor((lo - margin) * float(cells))), 0, cells - 1);
    int last = clamp(int(floor((hi + margin) * float(cells))), 0, cells - 1);
    return texelFetch(u_sharp, ivec2(last + 1, 0), 0).r > texelFetch(u_sharp, ivec2(first, 0), 0).r;
}

// scalar(p), where a midpoint keeps no gradient: a split segment is lit by its two ends
float walk_fetch(vec3 p, bool mid) {
    ON_FETCH(p);
    float s = (stored_value(p) - u_window.x) * u_window.y;
#ifdef GRADIENT_TEXELS
    if (!mid) keep_sample(s, p);
#endif
    return clamp(s, 0.0, 1.0);
}

// segment() of a piece: the table of segment_layer, a partial piece scaled to its full length
vec4 piece_segment(float sf, float sb, float len, bool partial) {
    vec4 c = texture(u_split_tables, vec3(table_coord(sf, PREINT_AXIS), table_coord(sb, PREINT_AXIS), segment_layer));
    float full = segment_layer == HALF_LAYER ? 0.5 * u_step : u_step;
    return partial && len < full * FULL_STEP ? partial_step(c, len / full) : c;
}

#ifdef SPLIT_ERROR
// adds a split segment's change to the pixel's indicator; second: its second half
void add_split_error(vec4 second) {
    vec4 split = split_first;
    composite_segment(split, second);  // the halves in the walk's order
    vec4 change = abs(split - split_whole);
    float error = max(max(change.r, change.g), max(change.b, change.a));
#ifdef COMPOSITING_BTF
    pixel_error += error;
#else
    pixel_error += (1.0 - split_front.a) * error;
#endif
}
#endif

// walk_to() with adaptive pre-integration: one fetch, one table read, one piece composited
// (see above); true once the ray may stop. Long segments (steps > 1: a flat stretch of the TF)
// never split.
bool adaptive_walk_to(Ray r, float t_next, bool partial, int steps, inout Walk walk, inout vec2 hit) {
    int phase = split_phase;
    float t_mid = 0.5 * (walk.t + t_next);
    float fetched = walk_fetch(r.o + r.d * (phase == WHOLE ? t_next : t_mid), phase != WHOLE);
    bool split = phase == WHOLE && steps == 1 && meets_sharp(walk.s, fetched);
    segment_layer = phase == WHOLE ? FULL_LAYER : HALF_LAYER;
    vec4 c = walked_segment(phase == SECOND_HALF ? split_mid : walk.s,
                            phase == WHOLE || phase == FIRST_HALF ? fetched : split_back,
                            vec2(phase == SECOND_HALF ? t_mid : walk.t, phase == FIRST_HALF ? t_mid : t_next),
                            hit, partial, steps);
#ifdef SPLIT_ERROR
    if (split) { split_whole = c; split_front = walk.acc; }
    if (phase == FIRST_HALF) split_first = c;
    if (phase == SECOND_HALF) add_split_error(c);
#endif
    if (split) split_back = fetched;
    if (phase == FIRST_HALF) split_mid = fetched;
    split_phase = split ? FIRST_HALF : phase == FIRST_HALF ? SECOND_HALF : WHOLE;
    if (split_phase == WHOLE) {
        walk.s = phase == WHOLE ? fetched : split_back;
        walk.t = t_next;
    }
    bool stop = composite_segment(walk.acc, split ? vec4(0.0) : c);
    if (stop) split_phase = WHOLE;  // the next march starts afresh
    return stop;
}
