// A multi-channel sample (raycast.glsl's CHANNELS variant, N = CHANNELS channels in the
// volume texture's components): the channels' windowed values as a vec4 (unused components
// 0), each classified by its own layer of the table arrays, combined as core/channels.py
// says: media extinctions add and their colours mix by optical depth, additive channels emit
// without absorbing, mip channels keep their peaks (channel_peak) for the projections added
// at the ray's end. The includer declares u_volume, u_extent, u_step, u_tf_size, u_table_size.

uniform sampler2DArray u_channel_tfs;    // layer c: channel c's TF table (tf_size x 1)
uniform sampler2DArray u_channel_tables; // layer c: channel c's pre-integration table (preint:
                                         // rgb emitted light E, a optical depth D of a full
                                         // step, core.channels.emitted_segments) or integral
                                         // functions (preint-approx, tf_size x 1)
uniform vec4 u_channel_lo;               // s_c = (texel_c - lo_c) * scale_c, clamped to [0, 1]
uniform vec4 u_channel_scale;
uniform vec4 u_media;                    // per channel: its weight where it blends so, else 0
uniform vec4 u_additive;
uniform vec4 u_mip;
uniform bool u_channel_projections;      // some channel is a mip channel
uniform float u_channel_unit[CHANNELS];  // each channel's opacity unit (mip colours)

// the largest s of each channel along the ray marched so far (main resets it per ray)
vec4 channel_peak;

vec4 scalar(vec3 p) {
    ON_FETCH(p);
    vec4 s = clamp((texture(u_volume, p / u_extent) - u_channel_lo) * u_channel_scale, 0.0, 1.0);
    channel_peak = max(channel_peak, s);
    return s;
}

// channel c's L (rgb) and tau (a) at s
vec4 channel_transfer(int c, float s) {
    return texture(u_channel_tfs, vec3(table_coord(s, u_tf_size), 0.5, float(c)));
}

// channel c's own segment from s_f to s_b as emitted light (rgb) and optical depth (a): both
// linear in the segment's length, so a partial step scales them
vec4 channel_segment(int c, float sf, float sb, float len, bool partial) {
#if defined(CLASSIFICATION_PREINT)
    vec4 e = texture(u_channel_tables, vec3(table_coord(sf, u_table_size), table_coord(sb, u_table_size), float(c)));
    return partial && len < u_step * FULL_STEP ? e * (len / u_step) : e;
#elif defined(CLASSIFICATION_PREINT_APPROX)  // the integral functions' means, as segment() reads them
    float ds = sb - sf;
    vec4 mean;
    if (abs(ds) * (u_tf_size - 1.0) < 1.0) {
        vec4 e = channel_transfer(c, 0.5 * (sf + sb));
        mean = vec4(e.rgb * e.a, e.a);
    } else {
        mean = max((texture(u_channel_tables, vec3(table_coord(sb, u_tf_size), 0.5, float(c)))
                  - texture(u_channel_tables, vec3(table_coord(sf, u_tf_size), 0.5, float(c)))) / ds, vec4(0.0));
    }
    return mean * len;
#else  // post: the front sample's
    vec4 e = channel_transfer(c, sf);
    return vec4(e.rgb * e.a, e.a) * len;
#endif
}

// The segment of length len from the channels' s_f to s_b, combined (core.channels).
vec4 channel_mix(vec4 sf, vec4 sb, float len, bool partial) {
    float depth = 0.0;
    vec3 media = vec3(0.0), glow = vec3(0.0);
    for (int c = 0; c < CHANNELS; ++c) {
        if (u_media[c] + u_additive[c] <= 0.0) continue;
        vec4 e = channel_segment(c, sf[c], sb[c], len, partial);
        depth += u_media[c] * e.a;
        media += u_media[c] * e.rgb;
        glow += u_additive[c] * e.rgb;
    }
    float alpha = 1.0 - exp(-depth);
    return vec4(media * (depth > CHANNEL_MIN_ALPHA ? alpha / depth : 1.0) + glow, alpha);
}

// the channels' premultiplied projections at their peaks m, each times weights[c]
// (0: none), added over acc: colours add, opacity 1 - (1 - a) prod (1 - a_c)
vec4 add_projections(vec4 acc, vec4 m, vec4 weights) {
    float transmittance = 1.0 - acc.a;
    vec3 rgb = acc.rgb;
    for (int c = 0; c < CHANNELS; ++c) {
        if (weights[c] <= 0.0) continue;
        vec4 e = channel_transfer(c, m[c]);
        float a = 1.0 - exp(-e.a * u_channel_unit[c]);  // the TF's own alpha
        rgb += weights[c] * e.rgb * a;
        transmittance *= 1.0 - clamp(weights[c] * a, 0.0, 1.0);
    }
    return vec4(rgb, 1.0 - transmittance);
}

#ifdef COMPOSITING_MIP
// a mip frame of channels: every shown channel's projection (u_media + u_additive + u_mip)
vec4 mip_colour(vec4 m) { return add_projections(vec4(0.0), m, u_media + u_additive + u_mip); }
#endif
