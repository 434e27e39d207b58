// The segments of one ray over [ta, tb]: boundaries b_0 = ta, b_j = ta + phase + (j - 1) d,
// b_n = tb, with phase in (0, d] (PAPER.md section 7).

int segment_count(float ta, float tb, float phase) {
    return min(1 + max(int(ceil((tb - ta - phase) / u_step)), 0), u_max_segments);
}

float boundary(float ta, float tb, float phase, int j, int n) {
    return j == 0 ? ta : j == n ? tb : ta + phase + float(j - 1) * u_step;
}
