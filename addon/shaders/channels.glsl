// A multi-channel sample (raycast.glsl's CHANNELS variant, N = CHANNELS channels in the
// components of CHANNEL_LANES volume textures, four a texture: u_volume, then u_volume_upper):
// the channels' windowed values as a vec4, or a mat2x4 of two lanes (unused components 0;
// channel c is lane c / 4, component c % 4), each classified by its own layer of the table arrays, combined as core/channels.py
// says: media extinctions add and their colours mix by optical depth, additive channels emit
// without absorbing, mip channels keep their peaks (channel_peak) for the projections added
// at the ray's end. EMITTING_CHANNELS: the media and additive channels shown, bit c channel c.
// The includer declares u_volume, u_extent, u_step, u_tf_size, u_table_size.
// SCENE V: a frame of V placed volumes (scene.glsl), their channels the sample's, in volume order;
// each volume's texture read through its own affine and scattered into its channels' slots.

uniform sampler2DArray u_channel_tfs;    // layer c: channel c's TF table (tf_size x 1)
uniform sampler2DArray u_channel_tables; // layer c: channel c's pre-integration table (preint:
                                         // rgb emitted light E, a optical depth D of a full
                                         // step, core.channels.emitted_segments) or integral
                                         // functions (preint-approx, tf_size x 1)
uniform vec4 u_channel_lo[CHANNEL_LANES];    // s_c = (texel_c - lo_c) * scale_c, clamped to [0, 1]
uniform vec4 u_channel_scale[CHANNEL_LANES];
uniform vec4 u_media[CHANNEL_LANES];        // per channel: its weight where it blends so, else 0
uniform vec4 u_additive[CHANNEL_LANES];
uniform vec4 u_mip[CHANNEL_LANES];
uniform bool u_channel_projections;         // some channel is a mip channel
uniform float u_channel_unit[CHANNELS];     // each channel's opacity unit (mip colours)

// the windowed values of one lane's texels
vec4 lane_values(vec4 texel, int lane) {
    return clamp((texel - u_channel_lo[lane]) * u_channel_scale[lane], 0.0, 1.0);
}

#ifdef SHADING
// lit channels (channel_lit.glsl): each fetch shades its lanes' channels, each segment of a
// channel is lit by its ends' shading unless a cut face lights it (raycast.glsl's classify)
mat3x4 texel_gradient(sampler3D volume, vec3 q);
void shade_lane(vec4 texel, mat3x4 gradient, int lane, vec3 p);
vec4 lit_channel(int c, vec4 e);
bool channels_by_gradient = true;
#endif

#if CHANNEL_LANES > 1
uniform sampler3D u_volume_upper;           // channels 4 .. CHANNELS - 1
#define NO_PEAK SAMPLE(vec4(-1.0), vec4(-1.0))
float channel_value(SAMPLE s, int c) { return s[c / 4][c % 4]; }
SAMPLE sample_max(SAMPLE a, SAMPLE b) { return SAMPLE(max(a[0], b[0]), max(a[1], b[1])); }
#ifndef SCENE
SAMPLE fetch_sample(vec3 q) {
    vec4 lower = texture(u_volume, q), upper = texture(u_volume_upper, q);
#ifdef SHADING
    // d(texel)/dp = d(texel)/dq / extent (q = p / extent)
    mat3 per_box = mat3(1.0 / u_extent.x, 0.0, 0.0, 0.0, 1.0 / u_extent.y, 0.0, 0.0, 0.0, 1.0 / u_extent.z);
    shade_lane(lower, texel_gradient(u_volume, q) * per_box, 0, q * u_extent);
    shade_lane(upper, texel_gradient(u_volume_upper, q) * per_box, 1, q * u_extent);
#endif
    return SAMPLE(lane_values(lower, 0), lane_values(upper, 1));
}
#endif
#else
#define NO_PEAK vec4(-1.0)
float channel_value(SAMPLE s, int c) { return s[c]; }
SAMPLE sample_max(SAMPLE a, SAMPLE b) { return max(a, b); }
#ifndef SCENE
SAMPLE fetch_sample(vec3 q) {
    vec4 texel = texture(u_volume, q);
#ifdef SHADING
    mat3 per_box = mat3(1.0 / u_extent.x, 0.0, 0.0, 0.0, 1.0 / u_extent.y, 0.0, 0.0, 0.0, 1.0 / u_extent.z);
    shade_lane(texel, texel_gradient(u_volume, q) * per_box, 0, q * u_extent);
#endif
    return lane_values(texel, 0);
}
#endif
#endif

#ifdef SCENE
uniform mat4 u_scene_texture[SCENE];  // frame -> volume v's texture coordinates
uniform vec3 u_scene_extent[SCENE];   // volume v's box extent: its box units per texture unit
uniform mat4 u_scene_scatter[SCENE * CHANNEL_LANES];  // volume v's texel -> its channels in lane l
uniform vec4 u_scene_slots[SCENE * CHANNEL_LANES];    // 1 at volume v's channels in lane l
uniform float u_channel_step[CHANNELS];  // the step channel c's table is for: its volume's
uniform sampler3D u_scene_volume1;  // volume 0 is u_volume
#if SCENE > 2
uniform sampler3D u_scene_volume2;
#endif
#if SCENE > 3
uniform sampler3D u_scene_volume3;
#endif
// box units of each volume per frame unit along the ray where it is present, else 0: per
// volume and per channel (scene.glsl sets both for each piece of the ray)
vec4 scene_volume_length = vec4(0.0);
SAMPLE scene_channel_length = SAMPLE(0.0);

// volume v's texel at frame point p added to its channels' slots of raw: read even where v is
// absent (its channels then count for nothing), since a branch around the fetch costs more
// than the fetch (llvmpipe: a frame with the branches, and one in channel_mix, took 1.5x)
#ifdef SHADING
uniform float u_scene_voxel[SCENE];  // volume v's finest voxel in frame units: its fade's unit
// each lane's texels' gradient in frame units times their volume's voxel (columns: frame axes)
mat3x4 scene_gradients[CHANNEL_LANES];
#endif

void scatter_volume(inout SAMPLE raw, sampler3D volume, int v, vec3 p) {
    vec3 q = (u_scene_texture[v] * vec4(p, 1.0)).xyz;
    vec4 texel = texture(volume, q);
#ifdef SHADING
    // its own box's central differences, moved into frame space: d/dp = d/dq dq/dp
    mat3x4 gradient = texel_gradient(volume, q) * mat3(u_scene_texture[v]) * u_scene_voxel[v];
    for (int lane = 0; lane < CHANNEL_LANES; ++lane)
        scene_gradients[lane] += u_scene_scatter[v * CHANNEL_LANES + lane] * gradient;
#endif
#if CHANNEL_LANES > 1
    for (int lane = 0; lane < CHANNEL_LANES; ++lane) raw[lane] += u_scene_scatter[v * CHANNEL_LANES + lane] * texel;
#else
    raw += u_scene_scatter[v] * texel;
#endif
}

SAMPLE fetch_sample(vec3 p) {
    SAMPLE raw = SAMPLE(0.0);
#ifdef SHADING
    for (int lane = 0; lane < CHANNEL_LANES; ++lane) scene_gradients[lane] = mat3x4(0.0);
#endif
    scatter_volume(raw, u_volume, 0, p);
    scatter_volume(raw, u_scene_volume1, 1, p);
#if SCENE > 2
    scatter_volume(raw, u_scene_volume2, 2, p);
#endif
#if SCENE > 3
    scatter_volume(raw, u_scene_volume3, 3, p);
#endif
#if defined(SHADING) && CHANNEL_LANES > 1
    for (int lane = 0; lane < CHANNEL_LANES; ++lane) shade_lane(raw[lane], scene_gradients[lane], lane, p);
#elif defined(SHADING)
    shade_lane(raw, scene_gradients[0], 0, p);
#endif
#if CHANNEL_LANES > 1
    return SAMPLE(lane_values(raw[0], 0), lane_values(raw[1], 1));
#else
    return lane_values(raw, 0);
#endif
}
#endif

// a channel's entry of a per-lane uniform
#define CHANNEL_OF(lanes, c) lanes[(c) / 4][(c) % 4]

// the largest s of each channel along the ray marched so far (main resets it per ray to
// NO_PEAK: below every s, no projection)
SAMPLE channel_peak;

SAMPLE scalar(vec3 p) {
    ON_FETCH(p);
#ifdef SCENE
    SAMPLE s = fetch_sample(p);  // each volume through its own affine
#else
    SAMPLE s = fetch_sample(TEXTURE_POINT(p));
#endif
    channel_peak = sample_max(channel_peak, s);
    return s;
}

// channel c's L (rgb) and tau (a) at s
vec4 channel_transfer(int c, float s) {
    return texture(u_channel_tfs, vec3(table_coord(s, TF_AXIS), 0.5, float(c)));
}

// channel c's own segment from s_f to s_b as emitted light (rgb) and optical depth (a): both
// linear in the segment's length, so a partial step scales them
vec4 channel_segment(int c, float sf, float sb, float len, bool partial) {
    ON_TABLE_READ();
#if defined(CLASSIFICATION_PREINT)
    vec4 e = texture(u_channel_tables, vec3(table_coord(sf, PREINT_AXIS), table_coord(sb, PREINT_AXIS), float(c)));
#ifdef SCENE  // its table is for its volume's own step, a piece's may be finer
    return len < u_channel_step[c] * FULL_STEP ? e * (len / u_channel_step[c]) : e;
#else
    return partial && len < u_step * FULL_STEP ? e * (len / u_step) : e;
#endif
#elif defined(CLASSIFICATION_PREINT_APPROX)  // the integral functions' means, as segment() reads them
    float ds = sb - sf;
    vec4 mean;
    if (abs(ds) * (u_tf_size - 1.0) < 1.0) {
        vec4 e = channel_transfer(c, 0.5 * (sf + sb));
        mean = vec4(e.rgb * e.a, e.a);
    } else {
        mean = max((texture(u_channel_tables, vec3(table_coord(sb, TF_AXIS), 0.5, float(c)))
                  - texture(u_channel_tables, vec3(table_coord(sf, TF_AXIS), 0.5, float(c)))) / ds, vec4(0.0));
    }
    return mean * len;
#else  // post: the front sample's
    vec4 e = channel_transfer(c, sf);
    return vec4(e.rgb * e.a, e.a) * len;
#endif
}

// The segment of length len from the channels' s_f to s_b, combined (core.channels).
vec4 channel_mix(SAMPLE sf, SAMPLE sb, float len, bool partial) {
    float depth = 0.0;
    vec3 media = vec3(0.0), glow = vec3(0.0);
    for (int c = 0; c < CHANNELS; ++c) {
        // the emitting channels are compiled in (EMITTING_CHANNELS, a bit a channel), so a hidden
        // one costs no table read: a SIMD rasteriser (llvmpipe) reads it under a lane mask
        // where a uniform weight skips it at run time
        if ((EMITTING_CHANNELS & (1 << c)) == 0) continue;
        float m = CHANNEL_OF(u_media, c), a = CHANNEL_OF(u_additive, c);
#ifdef SCENE
        // its volume's box units in this piece (0: absent): E and D are linear in the length
        vec4 e = channel_segment(c, channel_value(sf, c), channel_value(sb, c), len, partial)
                 * channel_value(scene_channel_length, c);
#else
        vec4 e = channel_segment(c, channel_value(sf, c), channel_value(sb, c), len, partial);
#endif
#ifdef SHADING
        if (channels_by_gradient) e = lit_channel(c, e);
#endif
        depth += m * e.a;
        media += m * e.rgb;
        glow += a * e.rgb;
    }
    float alpha = 1.0 - exp(-depth);
    return vec4(media * (depth > CHANNEL_MIN_ALPHA ? alpha / depth : 1.0) + glow, alpha);
}

// the channels' premultiplied projections at their peaks m, each times its weight (every
// shown channel's where all_shown, a mip frame; else the mip channels'), added over acc:
// colours add, opacity 1 - (1 - a) prod (1 - a_c)
vec4 add_projections(vec4 acc, SAMPLE m, bool all_shown) {
    float transmittance = 1.0 - acc.a;
    vec3 rgb = acc.rgb;
    for (int c = 0; c < CHANNELS; ++c) {
        float weight = CHANNEL_OF(u_mip, c) + (all_shown ? CHANNEL_OF(u_media, c) + CHANNEL_OF(u_additive, c) : 0.0);
        if (weight <= 0.0 || channel_value(m, c) < 0.0) continue;
        vec4 e = channel_transfer(c, channel_value(m, c));
        float a = 1.0 - exp(-e.a * u_channel_unit[c]);  // the TF's own alpha
        rgb += weight * e.rgb * a;
        transmittance *= 1.0 - clamp(weight * a, 0.0, 1.0);
    }
    return vec4(rgb, 1.0 - transmittance);
}

#ifdef COMPOSITING_MIP
vec4 mip_colour(SAMPLE m) { return add_projections(vec4(0.0), m, true); }
#endif

#ifdef CUT_CAPS
// cuts.glsl: a cap's colour at s (a > 0: shown), as core.reference.Mixture.cap: "tf" the media
// and additive channels' colours weighted by their extinctions, "grey" the largest shown s
vec4 cap_colour(SAMPLE s, int cap) {
    float depth = 0.0, grey = 0.0;
    vec3 light = vec3(0.0);
    for (int c = 0; c < CHANNELS; ++c) {
        float emitting = CHANNEL_OF(u_media, c) + CHANNEL_OF(u_additive, c);
        if (emitting + CHANNEL_OF(u_mip, c) > 0.0) grey = max(grey, channel_value(s, c));
        if (emitting <= 0.0) continue;
        vec4 e = channel_transfer(c, channel_value(s, c));
        depth += emitting * e.a;
        light += emitting * e.a * e.rgb;
    }
    if (cap == CAP_GREY) return vec4(vec3(grey), 1.0);
    return depth > 0.0 ? vec4(light / depth, 1.0) : vec4(0.0);
}
#endif
