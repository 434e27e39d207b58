// The rays of a pixel (PAPER.md section 7), shared by the ray caster and the bench's ceiling.
// Everything is in box space: the volume fills [0, u_extent], distances are box units.
#include "slab.glsl"

uniform sampler2D u_depth;     // window depth of opaque geometry, read when u_use_depth
uniform bool u_use_depth;
// Rays as linear functions of NDC (x, y), from float64 maths (Camera.ray_coefficients):
// near-plane point N = u_near_x x + u_near_y y + u_near_0, clip z axis -> u_delta
uniform vec4 u_near_x, u_near_y, u_near_0, u_delta;
uniform vec3 u_dir_x, u_dir_y, u_dir_0;
uniform vec3 u_extent;
uniform vec2 u_viewport;
#ifdef SCENE
uniform float u_scene_step[SCENE];  // each volume's own step
float u_step;                  // d, the step of the piece being marched (scene.glsl sets it)
#else
uniform float u_step;          // d, the step of one ray
#endif
uniform int u_rays;
uniform int u_max_segments;
uniform bool u_jitter;
uniform vec2 u_subpixel[MAX_RAYS];  // pixel offset of each ray; ray 0 goes through the centre

// NO_HIT (a #define from core.shaders.NO_HIT): a distance beyond every ray; the empty extent
// is (NO_HIT, -NO_HIT)
// a phase below this fraction of a step is a whole step (no zero-length first segment)
const float MIN_PHASE = 1e-6;

struct Ray { vec3 o; vec3 d; float t0; float t1; vec3 inverse_d; };  // inverse_d: 1 / nonzero(d)

// box space -> texture coordinates: 1 / u_extent, set by make_ray(), so that a sample
// multiplies (a division by a uniform stays a true division per sample on llvmpipe)
vec3 box_to_texture = vec3(1.0);
#ifdef PER_SAMPLE_DIVISIONS  // the bench's ablation: the division back in every sample
#define TEXTURE_POINT(p) ((p) / u_extent)
#else
#define TEXTURE_POINT(p) ((p) * box_to_texture)
#endif

bool make_ray(vec2 frag, vec2 offset, out Ray r) {
    vec2 ndc = (frag + offset) / u_viewport * 2.0 - 1.0;
    vec4 n = u_near_x * ndc.x + u_near_y * ndc.y + u_near_0;
    r.o = n.xyz / n.w;
    box_to_texture = 1.0 / u_extent;
    r.d = normalize(u_dir_x * ndc.x + u_dir_y * ndc.y + u_dir_0);
    r.inverse_d = 1.0 / nonzero(r.d);
    float t_in;
    slab(r.o, r.d, vec3(0.0), u_extent, t_in, r.t1);
    r.t0 = max(t_in, 0.0);  // a camera inside starts at its near plane
    if (u_use_depth) {
        float z = texelFetch(u_depth, ivec2(frag), 0).r * 2.0 - 1.0;
        vec4 p = n + (z + 1.0) * u_delta;
        r.t1 = min(r.t1, dot(p.xyz / p.w - r.o, r.d));
    }
    return r.t1 > r.t0;
}

// Interleaved gradient noise (Jimenez 2014): a fixed per-pixel start offset against wood grain.
float pixel_noise(vec2 p) { return fract(52.9829189 * fract(dot(p, vec2(0.06711056, 0.00583715)))); }

// The phase in (0, d] of ray k integrating [ta, ...]: ray k's boundaries sit at
// r.t0 + (k + u) d / R + j d, whatever range it integrates.
float ray_phase(Ray r, int k, float u, float ta) {
    float phase = mod(r.t0 + fract((float(k) + u) / float(u_rays)) * u_step - ta, u_step);
    return phase < MIN_PHASE * u_step ? u_step : phase;
}
