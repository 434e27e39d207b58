// The slab test of a ray against an axis-aligned box.

// slab tests divide by the direction: keep axis-parallel components away from zero
const float MIN_DIRECTION = 1e-20;

vec3 nonzero(vec3 d) {
    return vec3(abs(d.x) < MIN_DIRECTION ? MIN_DIRECTION : d.x, abs(d.y) < MIN_DIRECTION ? MIN_DIRECTION : d.y,
                abs(d.z) < MIN_DIRECTION ? MIN_DIRECTION : d.z);
}

// Where the ray o + t d enters (t_in) and leaves (t_out) the box [lo, hi]; it misses the box
// where t_out <= t_in.
// ta, tb: the distances to the planes of lo and hi.
void slab_range(vec3 ta, vec3 tb, out float t_in, out float t_out) {
    vec3 tmin = min(ta, tb), tmax = max(ta, tb);
    t_in = max(max(tmin.x, tmin.y), tmin.z);
    t_out = min(min(tmax.x, tmax.y), tmax.z);
}

void slab(vec3 o, vec3 d, vec3 lo, vec3 hi, out float t_in, out float t_out) {
    vec3 safe = nonzero(d);
    slab_range((lo - o) / safe, (hi - o) / safe, t_in, t_out);
}

// slab() with 1 / nonzero(d) given (a ray's, computed once): no division, for the tests a
// march repeats (brick faces)
void slab_inverse(vec3 o, vec3 inverse_d, vec3 lo, vec3 hi, out float t_in, out float t_out) {
    slab_range((lo - o) * inverse_d, (hi - o) * inverse_d, t_in, t_out);
}
