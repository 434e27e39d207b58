// The compositing order, the one thing front to back (COMPOSITING_FTB, the default) and back to
// front (COMPOSITING_BTF) do differently: raycast.glsl's march() walks the boundaries of
// boundary.glsl from one end of the ray to the other, at walk position w (0: where it starts,
// n: where it ends), and these functions say what that means in each order. Back to front,
// position w is boundary n - w, so both orders march the same segments on the same grid.
// The includer declares classify() and u_termination.

// The segments of one ray: boundary.glsl's b_0 = ta .. b_n = tb.
struct Span { float ta; float tb; float phase; int n; };

// Where a march stands: at walk position w, distance t, value s (stale: still to be fetched
// there, after a jump), with acc composited so far. (SAMPLE: the includer's sample type.)
struct Walk { int w; float t; SAMPLE s; bool stale; vec4 acc; };

// the walk's own step along the ray: each walk position's (b_k - ta - phase) / u_step
float boundary_steps(Span span, float t) { return (t - span.ta - span.phase) / u_step; }

#ifdef COMPOSITING_BTF
const float WALK = -1.0;  // the walk's direction along the ray
// whether a segment's front is the walk's latest fetch (else the fetch before it)
const bool FRONT_FETCHED_LAST = true;

// the walk's first and last point
vec2 walk_ends(Span span) { return vec2(span.tb, span.ta); }

// the boundary at walk position w, 0 < w < n
float walk_boundary(Span span, int w) { return inner_boundary(span.ta, span.phase, span.n - w); }

// the last walk position whose boundary lies at t or before it on the walk: the first b_k >= t
int last_within(Span span, float t) { return span.n - int(ceil(boundary_steps(span, t))) - 1; }

// the face a walk leaves a brick [t_in, t_out] by
float exit_face(float t_in, float t_out) { return t_in; }

// whether a brick face at t lies at or past the walk's last point
bool reaches_end(Span span, float t) { return t <= span.ta; }

// the first walk position from w on whose boundary is a multiple of m
int aligned_position(Span span, int w, int m) { return span.n - (span.n - w) / m * m; }

// the segment from walk value / distance x (where the walk stands, s_x) to y (s_y), in the
// ray's order
vec4 walked_segment(SAMPLE s_x, SAMPLE s_y, vec2 t, inout vec2 hit, bool partial, int steps) {
    return classify(s_y, s_x, t.y, t.x, hit, partial, steps);
}

// back to front: c goes over what the walk has composited (it lies in front); no early end
bool composite_segment(inout vec4 acc, vec4 c) {
    acc = c + (1.0 - c.a) * acc;
    return false;
}

// a march behind front (what lies before its span on the ray) starts from nothing and ends
// by going under front
vec4 walk_start(vec4 front) { return vec4(0.0); }
vec4 walk_result(vec4 front, vec4 acc) { return front + (1.0 - front.a) * acc; }

#else
const float WALK = 1.0;
const bool FRONT_FETCHED_LAST = false;

vec2 walk_ends(Span span) { return vec2(span.ta, span.tb); }

float walk_boundary(Span span, int w) { return inner_boundary(span.ta, span.phase, w); }

// the last b_k <= t
int last_within(Span span, float t) { return int(floor(boundary_steps(span, t))) + 1; }

float exit_face(float t_in, float t_out) { return t_out; }

bool reaches_end(Span span, float t) { return t >= span.tb; }

int aligned_position(Span span, int w, int m) { return (w + m - 1) / m * m; }

vec4 walked_segment(SAMPLE s_x, SAMPLE s_y, vec2 t, inout vec2 hit, bool partial, int steps) {
    return classify(s_x, s_y, t.x, t.y, hit, partial, steps);
}

// front to back: c goes under what the walk has composited; true once the ray may stop (early
// ray termination)
bool composite_segment(inout vec4 acc, vec4 c) {
    ON_COMPOSITE(acc, c);
    acc += (1.0 - acc.a) * c;
    return acc.a >= u_termination;
}

// a march behind front goes on from it (its early termination counts what lies in front)
vec4 walk_start(vec4 front) { return front; }
vec4 walk_result(vec4 front, vec4 acc) { return acc; }
#endif
