// Tricubic B-spline reconstruction from 8 trilinear fetches (Sigg & Hadwiger, GPU Gems 2
// ch. 20): functions only, to be included. core/tricubic.py is the float64 twin and says why
// the texture must hold the prefiltered coefficients (core.tricubic.bspline_coefficients),
// filtered GL_LINEAR with clamp to edge. coord: normalised texture coordinates, as texture().

vec4 bspline_weights(float f) {
    float g = 1.0 - f;
    return vec4(g * g * g, (3.0 * f - 6.0) * f * f + 4.0, ((-3.0 * f + 3.0) * f + 3.0) * f + 1.0,
                f * f * f) / 6.0;
}

vec4 bspline_derivative_weights(float f) {
    float g = 1.0 - f;
    return vec4(-g * g, (3.0 * f - 4.0) * f, (-3.0 * f + 2.0) * f + 1.0, f * f) / 2.0;
}

// Four weights on samples i - 1 .. i + 2 as two linear fetches: weights g, texel positions h.
// Both pairs of weights share a sign for values and derivatives, so g never vanishes.
void fold_weights(vec4 w, float i, out vec2 g, out vec2 h) {
    g = vec2(w.x + w.y, w.z + w.w);
    h = vec2(i - 1.0 + w.y / g.x, i + 1.0 + w.w / g.y);
}

float eight_fetches(sampler3D tex, vec3 size, vec2 gx, vec2 hx, vec2 gy, vec2 hy, vec2 gz, vec2 hz) {
    float sum = 0.0;
    for (int c = 0; c < 2; ++c)
        for (int b = 0; b < 2; ++b)
            for (int a = 0; a < 2; ++a)
                sum += gx[a] * gy[b] * gz[c] * texture(tex, (vec3(hx[a], hy[b], hz[c]) + 0.5) / size).r;
    return sum;
}

// The spline at coord.
float tricubic_value(sampler3D tex, vec3 coord) {
    vec3 size = vec3(textureSize(tex, 0));
    vec3 x = coord * size - 0.5;
    vec3 i = floor(x), f = x - i;
    vec2 gx, hx, gy, hy, gz, hz;
    fold_weights(bspline_weights(f.x), i.x, gx, hx);
    fold_weights(bspline_weights(f.y), i.y, gy, hy);
    fold_weights(bspline_weights(f.z), i.z, gz, hz);
    return eight_fetches(tex, size, gx, hx, gy, hy, gz, hz);
}

// Its gradient per texel (d/d index): times size / extent for box units. 24 fetches.
vec3 tricubic_gradient(sampler3D tex, vec3 coord) {
    vec3 size = vec3(textureSize(tex, 0));
    vec3 x = coord * size - 0.5;
    vec3 i = floor(x), f = x - i;
    vec2 gx, hx, gy, hy, gz, hz, dgx, dhx, dgy, dhy, dgz, dhz;
    fold_weights(bspline_weights(f.x), i.x, gx, hx);
    fold_weights(bspline_weights(f.y), i.y, gy, hy);
    fold_weights(bspline_weights(f.z), i.z, gz, hz);
    fold_weights(bspline_derivative_weights(f.x), i.x, dgx, dhx);
    fold_weights(bspline_derivative_weights(f.y), i.y, dgy, dhy);
    fold_weights(bspline_derivative_weights(f.z), i.z, dgz, dhz);
    return vec3(eight_fetches(tex, size, dgx, dhx, gy, hy, gz, hz),
                eight_fetches(tex, size, gx, hx, dgy, dhy, gz, hz),
                eight_fetches(tex, size, gx, hx, gy, hy, dgz, dhz));
}
