// Adaptive pre-integration (ADAPTIVE_PREINT: preint, one channel, front to back or back to
// front). Pre-integration takes s linear along a segment; trilinear data is cubic along a ray,
// and where the transfer function is steep that curvature is most of the error. A segment whose
// value range, with a margin, meets a sharp cell of the TF (u_sharp: core/preintegration.py's
// sharp_prefix) is split at its midpoint into two half steps, read from the table for half the
// step. The march keeps one fetch a loop iteration: a split segment takes two, the second
// fetching its midpoint (split_fetch), so that lanes that split and lanes that do not fetch
// together. core/reference.py's render_segments(adaptive=True) is the float64 model.
// SPLIT_ERROR: a second output, r = the pixel's error indicator: on each split segment the
// largest component of |split - unsplit| (the unsplit from the full-step table), weighted front
// to back by the transmittance in front of it, back to front unweighted (an upper bound: the
// walk meets what lies in front last), the mean over the pixel's rays.
// The includer defines Ray, stored_value(), u_window, table_coord(), partial_step(), FULL_STEP,
// u_table and, with SPLIT_ERROR, the compositing order (COMPOSITING_BTF or front to back).

uniform sampler2D u_half_table;  // the pre-integration table for half the step
uniform sampler2D u_sharp;       // (cells + 1) x 1: entry k counts the sharp cells below cell k
uniform vec2 u_sharp_margin;     // the tested range's margin: x * |s_b - s_f| + y on each side

const float NO_MID = -1.0;
// the value at the midpoint of the segment being classified where it splits, else NO_MID
float segment_mid = NO_MID;
// whether the last fetch found the walk's next segment sharp (its midpoint is fetched next),
// and that segment's far value
bool split_pending = false;
float split_back = 0.0;
#define SEGMENT_PENDING split_pending
#ifdef SPLIT_ERROR
layout(location = 1) out vec4 frag_error;
float segment_error = 0.0;  // the segment being classified's |split - unsplit| (0: not split)
float pixel_error = 0.0;    // summed over the pixel's rays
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

// The walk's one fetch toward t_next from the point at t of value s: true, with the far value
// s_next, once the segment [t, t_next] can be classified (segment_mid set where it splits);
// false where this fetch found it sharp, so that the next call fetches its midpoint. Long
// segments (steps > 1: a flat stretch of the TF) never split.
bool split_fetch(Ray r, float t, float t_next, float s, int steps, out float s_next) {
    bool at_mid = split_pending;
    float fetched = walk_fetch(r.o + r.d * (at_mid ? 0.5 * (t + t_next) : t_next), at_mid);
    split_pending = !at_mid && steps == 1 && meets_sharp(s, fetched);
    s_next = at_mid ? split_back : fetched;
    if (split_pending) split_back = fetched;
    segment_mid = at_mid ? fetched : NO_MID;
#ifdef SPLIT_ERROR
    segment_error = 0.0;
#endif
    return !split_pending;
}

// half of a segment of length len (partial: shorter than a step, as segment())
vec4 half_segment(float sf, float sb, float len, bool partial) {
    vec4 c = texture(u_half_table, vec2(table_coord(sf, u_table_size), table_coord(sb, u_table_size)));
    return partial && len < u_step * FULL_STEP ? partial_step(c, len / u_step) : c;
}

// the segment from s_f through s_m to s_b as its two halves, the front over the back
vec4 split_segment(float sf, float sm, float sb, float len, bool partial) {
    vec4 front = half_segment(sf, sm, len, partial);
    vec4 split = front + (1.0 - front.a) * half_segment(sm, sb, len, partial);
#ifdef SPLIT_ERROR
    vec4 whole = texture(u_table, vec2(table_coord(sf, u_table_size), table_coord(sb, u_table_size)));
    vec4 change = abs(split - (partial && len < u_step * FULL_STEP ? partial_step(whole, len / u_step) : whole));
    segment_error = max(max(change.r, change.g), max(change.b, change.a));
#endif
    return split;
}

#ifdef SPLIT_ERROR
// adds the segment just classified to the pixel's indicator; acc: what the walk has
// composited before it
void add_split_error(vec4 acc) {
#ifdef COMPOSITING_BTF
    pixel_error += segment_error;
#else
    pixel_error += (1.0 - acc.a) * segment_error;
#endif
}
#endif
