// The segments of one ray over [ta, tb]: boundaries b_0 = ta, b_j = ta + phase + (j - 1) d,
// b_n = tb, with phase in (0, d] (PAPER.md section 7).

int segment_count(float ta, float tb, float phase) {
    return min(1 + max(int(ceil((tb - ta - phase) / u_step)), 0), u_max_segments);
}

// b_j for 0 < j < n: the loops that peel the first and last segment need no selects
float inner_boundary(float ta, float phase, int j) { return ta + phase + float(j - 1) * u_step; }

float boundary(float ta, float tb, float phase, int j, int n) {
    return j == 0 ? ta : j == n ? tb : inner_boundary(ta, phase, j);
}
