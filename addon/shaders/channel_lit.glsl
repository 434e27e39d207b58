// Lit channels (CHANNELS with SHADING, docs/LIGHTING.md): functions channels.glsl declares. The
// includer defines before this file: channels.glsl's uniforms, lit.glsl (Shade, shade(),
// u_lighting), marched_ray and walk.glsl's FRONT_FETCHED_LAST.
// Each media or additive channel is lit by the gradient of its own windowed field, central
// differences of one voxel per axis: six more fetches of a texture
// give every channel of its lane its gradient at once; zero where the window clamps s (as
// core/reference.py). Each fetch is shaded once per channel, for both segments it ends:
// walk.glsl's FRONT_FETCHED_LAST says which of the last two fetches is a segment's front.
Shade latest_shades[CHANNELS], previous_shades[CHANNELS];

// d(texel)/dq of texture volume at its coordinates q: one column of components per axis. The
// centre is held a half voxel inside the edge: the voxels' central differences (edge voxels
// repeated) interpolated there, as core/gradient.py's lit texels and core/reference.py hold them.
mat3x4 texel_gradient(sampler3D volume, vec3 q) {
    vec3 h = 1.0 / vec3(textureSize(volume, 0));
    q = clamp(q, 0.5 * h, 1.0 - 0.5 * h);
    return mat3x4((texture(volume, q + vec3(h.x, 0.0, 0.0)) - texture(volume, q - vec3(h.x, 0.0, 0.0))) / (2.0 * h.x),
                  (texture(volume, q + vec3(0.0, h.y, 0.0)) - texture(volume, q - vec3(0.0, h.y, 0.0))) / (2.0 * h.y),
                  (texture(volume, q + vec3(0.0, 0.0, h.z)) - texture(volume, q - vec3(0.0, 0.0, h.z))) / (2.0 * h.z));
}

// Shades the lane's channels at p: texel and its gradient d(texel)/dp (columns per axis of the
// lighting's space) give each channel's s unclamped and grad s; first: the lane's first channel.
void shade_lane(vec4 texel, mat3x4 gradient, int lane, vec3 p) {
    vec4 raw = (texel - u_channel_lo[lane]) * u_channel_scale[lane];
    for (int i = 0; i < 4; ++i) {
        int c = 4 * lane + i;
        if (c >= CHANNELS) break;
        previous_shades[c] = latest_shades[c];
        if (u_media[lane][i] + u_additive[lane][i] <= 0.0) continue;
        bool inside = raw[i] > 0.0 && raw[i] < 1.0;
        vec3 g = inside ? vec3(gradient[0][i], gradient[1][i], gradient[2][i]) * u_channel_scale[lane][i] : vec3(0.0);
        latest_shades[c] = shade(u_lighting, g, marched_ray.d, p);
    }
}

// channel c's emitted light (rgb) and optical depth (a) of a segment lit: its shading at the
// segment's front (post) or the mean of its two ends' (pre-integration), affine in L
// (core/lighting.py): E -> factor (E scale + D offset), D -> factor D
vec4 lit_channel(int c, vec4 e) {
#ifdef CLASSIFICATION_POST
    Shade s = FRONT_FETCHED_LAST ? latest_shades[c] : previous_shades[c];
#else
    Shade s = Shade(0.5 * (latest_shades[c].scale + previous_shades[c].scale),
                    0.5 * (latest_shades[c].offset + previous_shades[c].offset),
                    0.5 * (latest_shades[c].factor + previous_shades[c].factor));
#endif
    return s.factor * vec4(e.rgb * s.scale + e.a * s.offset, e.a);
}
