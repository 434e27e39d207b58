// A pre-integration table holds full steps d: a partial segment of r d (0 < r < 1) scales the
// optical depth by r. Variant: OPACITY_TAYLOR.

// the table entry of a colour this faint has no hue to keep: scale it linearly
const float MIN_TABLE_ALPHA = 1e-7;

vec4 partial_step(vec4 c, float r) {
#ifdef OPACITY_TAYLOR
    return c * r;
#else
    float a = 1.0 - pow(max(1.0 - c.a, 0.0), r);
    return vec4(c.a > MIN_TABLE_ALPHA ? c.rgb * (a / c.a) : c.rgb * r, a);
#endif
}
