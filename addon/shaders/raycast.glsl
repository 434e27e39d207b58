// Ray casting with post- or pre-integrated classification (PAPER.md sections 3-7).
// One source; variants by #define, prepended by core/shaders.py:
//   CLASSIFICATION_POST | CLASSIFICATION_PREINT | CLASSIFICATION_PREINT_APPROX
//   COMPOSITING_FTB | COMPOSITING_BTF | COMPOSITING_MIP,  OPACITY_TAYLOR (else 1 - exp)
//   FETCH_ONLY: the benchmark's ceiling (core/bench/ceiling.py): the same rays and fetches,
//   no classification or compositing; r = sum of the fetched texels, g = number of fetches
// Everything is in box space: the volume fills [0, u_extent], distances are box units.

#ifdef VERTEX_SHADER
void main() {
    // one triangle that covers the viewport
    gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0);
}
#endif

#ifdef FRAGMENT_SHADER
uniform sampler3D u_volume;
uniform sampler2D u_tf;        // tf_size x 1: rgb = emission L, a = extinction tau per box unit
uniform sampler2D u_table;     // preint: (s_f, s_b) -> premultiplied rgb, alpha for one step
                               // preint-approx: tf_size x 1, rgb = K(s), a = T(s)
uniform sampler2D u_depth;     // window depth of opaque geometry, read when u_use_depth
uniform bool u_use_depth;
// Rays as linear functions of NDC (x, y), from float64 maths (Camera.ray_coefficients):
// near-plane point N = u_near_x x + u_near_y y + u_near_0, clip z axis -> u_delta
uniform vec4 u_near_x, u_near_y, u_near_0, u_delta;
uniform vec3 u_dir_x, u_dir_y, u_dir_0;
uniform vec3 u_extent;
uniform vec2 u_window;         // s = (texel value - x) * y, clamped to [0, 1]
uniform vec2 u_viewport;
uniform float u_step;          // d, the step of one ray
uniform int u_rays;
uniform int u_max_segments;
uniform float u_termination;
uniform float u_tf_size;
uniform float u_table_size;
uniform float u_unit;
uniform bool u_jitter;
uniform bool u_coherence;
uniform sampler3D u_occupancy; // per brick: > 0 where the TF may see something (core/occupancy.py)
uniform bool u_skip_empty;
uniform vec3 u_brick_scale;    // box space -> brick index: floor(p * u_brick_scale)
uniform vec3 u_brick_count;
uniform vec2 u_subpixel[16];   // pixel offset of each ray; ray 0 goes through the centre

out vec4 frag_color;

float scalar(vec3 p) {
    return clamp((texture(u_volume, p / u_extent).r - u_window.x) * u_window.y, 0.0, 1.0);
}

// texel centres of an n-entry table sit on s = i / (n - 1)
float table_coord(float s, float n) { return (s * (n - 1.0) + 0.5) / n; }

vec4 transfer(float s) { return texture(u_tf, vec2(table_coord(s, u_tf_size), 0.5)); }

float opacity(float optical_depth) {
#ifdef OPACITY_TAYLOR
    return min(optical_depth, 1.0);
#else
    return 1.0 - exp(-optical_depth);
#endif
}

// Premultiplied colour and opacity of the segment of length len from s_f to s_b.
vec4 segment(float sf, float sb, float len) {
#if defined(CLASSIFICATION_POST)
    vec4 e = transfer(sf);
    float a = opacity(e.a * len);
    return vec4(e.rgb * a, a);
#elif defined(CLASSIFICATION_PREINT)
    vec4 c = texture(u_table, vec2(table_coord(sf, u_table_size), table_coord(sb, u_table_size)));
    if (len < u_step * 0.99999) {
        // the table holds full steps: a partial segment scales the optical depth by len / d
        float r = len / u_step;
#ifdef OPACITY_TAYLOR
        c *= r;
#else
        float a = 1.0 - pow(max(1.0 - c.a, 0.0), r);
        c = vec4(c.a > 1e-7 ? c.rgb * (a / c.a) : c.rgb * r, a);
#endif
    }
    return c;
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

struct Ray { vec3 o; vec3 d; float t0; float t1; };

// slab tests divide by the direction: keep axis-parallel components away from zero
vec3 nonzero(vec3 d) {
    return vec3(abs(d.x) < 1e-20 ? 1e-20 : d.x, abs(d.y) < 1e-20 ? 1e-20 : d.y, abs(d.z) < 1e-20 ? 1e-20 : d.z);
}

bool make_ray(vec2 frag, vec2 offset, out Ray r) {
    vec2 ndc = (frag + offset) / u_viewport * 2.0 - 1.0;
    vec4 n = u_near_x * ndc.x + u_near_y * ndc.y + u_near_0;
    r.o = n.xyz / n.w;
    r.d = normalize(u_dir_x * ndc.x + u_dir_y * ndc.y + u_dir_0);
    vec3 safe = nonzero(r.d);
    vec3 ta = -r.o / safe, tb = (u_extent - r.o) / safe;
    vec3 tmin = min(ta, tb), tmax = max(ta, tb);
    r.t0 = max(max(max(tmin.x, tmin.y), tmin.z), 0.0);  // a camera inside starts at its near plane
    r.t1 = min(min(tmax.x, tmax.y), tmax.z);
    if (u_use_depth) {
        float z = texelFetch(u_depth, ivec2(frag), 0).r * 2.0 - 1.0;
        vec4 p = n + (z + 1.0) * u_delta;
        r.t1 = min(r.t1, dot(p.xyz / p.w - r.o, r.d));
    }
    return r.t1 > r.t0;
}

// Empty-space skipping: whether the point at t lies in a brick the TF leaves invisible, and
// where the ray enters and leaves that brick.
bool empty_brick(Ray r, float t, out float t_in, out float t_out) {
    vec3 q = clamp(floor((r.o + r.d * t) * u_brick_scale), vec3(0.0), u_brick_count - 1.0);
    if (texelFetch(u_occupancy, ivec3(q), 0).r > 0.0) return false;
    vec3 safe = nonzero(r.d);
    vec3 ta = (q / u_brick_scale - r.o) / safe, tb = ((q + 1.0) / u_brick_scale - r.o) / safe;
    vec3 tmin = min(ta, tb), tmax = max(ta, tb);
    t_in = max(max(tmin.x, tmin.y), tmin.z);
    t_out = min(min(tmax.x, tmax.y), tmax.z);
    return true;
}

// Integrates [ta, tb] over segments with boundaries b_0 = ta, b_j = ta + phase + (j - 1) d,
// b_n = tb; phase in (0, d]. hit collects the extent of the segments that were not empty.
vec4 march(Ray r, float ta, float tb, float phase, inout vec2 hit) {
    float d = u_step;
    int n = min(1 + max(int(ceil((tb - ta - phase) / d)), 0), u_max_segments);
#if defined(FETCH_ONLY)
    float sum = texture(u_volume, (r.o + r.d * ta) / u_extent).r;
    for (int j = 0; j < n; ++j)
        sum += texture(u_volume, (r.o + r.d * (j == n - 1 ? tb : ta + phase + float(j) * d)) / u_extent).r;
    return vec4(sum, float(n + 1), 0.0, 0.0);
#elif defined(COMPOSITING_MIP)
    float m = scalar(r.o + r.d * tb);
    for (int j = 0; j < n; ++j) m = max(m, scalar(r.o + r.d * (ta + (j == 0 ? 0.0 : phase + float(j - 1) * d))));
    vec4 e = transfer(m);
    float a = 1.0 - exp(-e.a * u_unit);  // the TF's own opacity at the maximum
    return vec4(e.rgb * a, a);
#elif defined(COMPOSITING_FTB)
    vec4 acc = vec4(0.0);
    float t = ta;
    float sf = scalar(r.o + r.d * t);
    bool was_empty = true;
    for (int j = 0; j < n; ++j) {
        float t_in, t_out;
        if (u_skip_empty && was_empty && empty_brick(r, t, t_in, t_out)) {
            // segments with both ends in an empty brick add nothing: go on from the last
            // boundary b_k <= t_out inside it
            if (t_out >= tb) break;
            int k = min(int(floor((t_out - ta - phase) / d)) + 1, n - 1);
            if (k > j) {
                j = k;
                t = ta + phase + float(j - 1) * d;
                sf = scalar(r.o + r.d * t);
            }
        }
        float tn = j == n - 1 ? tb : ta + phase + float(j) * d;
        float sb = scalar(r.o + r.d * tn);
        vec4 c = segment(sf, sb, tn - t);
        was_empty = c.a <= 0.0;
        if (!was_empty) hit = vec2(min(hit.x, t), max(hit.y, tn));
        acc += (1.0 - acc.a) * c;
        if (acc.a >= u_termination) { hit.y = 1e30; break; }  // early ray termination
        sf = sb;
        t = tn;
    }
    return acc;
#else  // COMPOSITING_BTF
    vec4 acc = vec4(0.0);
    float tn = tb;
    float sb = scalar(r.o + r.d * tn);
    bool was_empty = true;
    for (int j = n - 1; j >= 0; --j) {
        float t_in, t_out;
        if (u_skip_empty && was_empty && empty_brick(r, tn, t_in, t_out)) {
            // back to front: go on from the first boundary b_k >= t_in inside the brick
            if (t_in <= ta) break;
            int k = max(int(ceil((t_in - ta - phase) / d)) + 1, 1);
            if (k < j + 1) {
                j = k - 1;
                tn = ta + phase + float(k - 1) * d;
                sb = scalar(r.o + r.d * tn);
            }
        }
        float t = j == 0 ? ta : ta + phase + float(j - 1) * d;
        float sf = scalar(r.o + r.d * t);
        vec4 c = segment(sf, sb, tn - t);
        was_empty = c.a <= 0.0;
        if (!was_empty) hit = vec2(min(hit.x, t), max(hit.y, tn));
        acc = c + (1.0 - c.a) * acc;
        sb = sf;
        tn = t;
    }
    return acc;
#endif
}

// Interleaved gradient noise (Jimenez 2014): a fixed per-pixel start offset against wood grain.
float pixel_noise(vec2 p) { return fract(52.9829189 * fract(dot(p, vec2(0.06711056, 0.00583715)))); }

void main() {
    vec2 frag = gl_FragCoord.xy;
    float u = u_jitter ? pixel_noise(frag) : 0.0;
    vec4 sum = vec4(0.0);
    vec2 hit = vec2(1e30, -1e30);  // ray 0's non-empty extent (PAPER.md section 7)
#if defined(COMPOSITING_MIP) || defined(FETCH_ONLY)
    bool coherent = false;
#else
    bool coherent = u_coherence;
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
        // ray k's boundaries sit at r.t0 + (k + u) d / R + j d, whatever range it integrates
        float phase = mod(r.t0 + fract((float(k) + u) / float(u_rays)) * u_step - ta, u_step);
        if (phase < 1e-6 * u_step) phase = u_step;
        vec2 h = vec2(1e30, -1e30);
        sum += march(r, ta, tb, phase, h);
        if (k == 0) hit = h;
    }
#if defined(FETCH_ONLY)
    frag_color = sum;  // totals: the fetch count is read back
#else
    frag_color = sum / float(u_rays);
#endif
}
#endif
