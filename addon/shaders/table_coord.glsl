// texel centres of an n-entry table sit on s = i / (n - 1)
float table_coord(float s, float n) { return (s * (n - 1.0) + 0.5) / n; }
// the same coordinate as the affine s * axis.x + axis.y of axis = table_axis(n): a caller that
// reads a table per sample computes its axis once, and no sample divides
vec2 table_axis(float n) { return vec2((n - 1.0) / n, 0.5 / n); }
float table_coord(float s, vec2 axis) { return s * axis.x + axis.y; }
