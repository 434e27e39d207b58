// A frame of several placed volumes (SCENE V, core/scene.py): their channels are the channels'
// sample (channels.glsl), each volume's texture read through its own frame -> texture affine.
// Each volume is present on a ray over one interval (its box and cuts: half-spaces, as
// core.scene.SceneRequest.spans finds them); the ray is split at every entry and exit into
// pieces of one set of present volumes, each marched at the finest step of its volumes
// (u_scene_step) on the ray's grid of that step, composited in ray order. In a piece, volume v's segments count scene_volume_length[v] box units of it per
// frame unit (0 where it is absent: its channels add nothing). The includer defines march(), ray_phase() and
// u_termination; SCENE_FACES comes as a #define (core.scene.MAX_SCENE_FACES).

uniform vec4 u_scene_faces[SCENE * SCENE_FACES];  // per volume: n . p >= w (xyz n, w w), frame space
uniform int u_scene_face_count[SCENE];

// The interval of [ta, tb] where volume v is present on ray r (empty where x >= y).
vec2 scene_span(Ray r, int v, float ta, float tb) {
    vec2 span = vec2(ta, tb);
    for (int i = 0; i < SCENE_FACES; ++i) {
        if (i >= u_scene_face_count[v]) break;
        vec4 face = u_scene_faces[v * SCENE_FACES + i];
        float height = dot(face.xyz, r.o) - face.w;
        float rate = dot(face.xyz, r.d);
        if (rate > 0.0) span.x = max(span.x, -height / rate);
        else if (rate < 0.0) span.y = min(span.y, -height / rate);
        else if (height < 0.0) span.y = -NO_HIT;
    }
    return span;
}

vec4 march_scene(Ray r, int k, float u, float ta, float tb, inout vec2 hit) {
    vec2 spans[SCENE];
    vec4 lengths = vec4(0.0);
    for (int v = 0; v < SCENE; ++v) {
        spans[v] = scene_span(r, v, ta, tb);
        if (spans[v].x >= spans[v].y) spans[v] = vec2(tb);  // absent: no entry or exit to split at
        lengths[v] = length(u_scene_extent[v] * (mat3(u_scene_texture[v]) * r.d));
    }
    vec4 acc = vec4(0.0);
    float cursor = ta;
    for (int i = 0; i < 2 * SCENE; ++i) {
        float next = tb;  // the next entry or exit past the cursor
        for (int v = 0; v < SCENE; ++v) {
            if (spans[v].x > cursor) next = min(next, spans[v].x);
            if (spans[v].y > cursor) next = min(next, spans[v].y);
        }
        if (next <= cursor) break;
        bool any_present = false;
        scene_channel_length = SAMPLE(0.0);
        float piece_step = NO_HIT;
        for (int v = 0; v < SCENE; ++v) {
            bool present = spans[v].x <= cursor && next <= spans[v].y;
            scene_volume_length[v] = present ? lengths[v] : 0.0;
            any_present = any_present || present;
            if (present) piece_step = min(piece_step, u_scene_step[v]);
#if CHANNEL_LANES > 1
            for (int lane = 0; lane < CHANNEL_LANES; ++lane)
                scene_channel_length[lane] += u_scene_slots[v * CHANNEL_LANES + lane] * scene_volume_length[v];
#else
            scene_channel_length += u_scene_slots[v] * scene_volume_length[v];
#endif
        }
        if (any_present) {
            u_step = piece_step;  // also the coherent rays' margin in main: the last marched piece's
            acc = march(r, cursor, next, ray_phase(r, k, u, cursor), acc, hit);
        }
        cursor = next;
#ifdef COMPOSITING_FTB
        if (acc.a >= u_termination) break;
#endif
    }
    return acc;
}
