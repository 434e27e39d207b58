// texel centres of an n-entry table sit on s = i / (n - 1)
float table_coord(float s, float n) { return (s * (n - 1.0) + 0.5) / n; }
