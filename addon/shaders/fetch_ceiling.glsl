// The ceiling of the ray caster (docs/BENCHMARKS.md, section 5): the same rays, the same
// segment boundaries and so the same 3D texture fetches as raycast.glsl's front-to-back march
// without early termination, coherence or empty-space skipping, but no classification and no
// compositing. Its samples per second bound what any classification can reach.
// Output: r = sum of the fetched values (kept so the fetches cannot be optimised away),
// g = number of fetches of the pixel. Used by core/bench/ceiling.py only.

#ifdef VERTEX_SHADER
void main() {
    gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0);
}
#endif

#ifdef FRAGMENT_SHADER
uniform sampler3D u_volume;
uniform vec4 u_near_x, u_near_y, u_near_0;
uniform vec3 u_dir_x, u_dir_y, u_dir_0;
uniform vec3 u_extent;
uniform vec2 u_viewport;
uniform float u_step;
uniform int u_rays;
uniform int u_max_segments;
uniform bool u_jitter;
uniform vec2 u_subpixel[16];

out vec4 frag_color;

// as raycast.glsl's make_ray (no depth buffer)
bool make_ray(vec2 frag, vec2 offset, out vec3 o, out vec3 d, out float t0, out float t1) {
    vec2 ndc = (frag + offset) / u_viewport * 2.0 - 1.0;
    vec4 n = u_near_x * ndc.x + u_near_y * ndc.y + u_near_0;
    o = n.xyz / n.w;
    d = normalize(u_dir_x * ndc.x + u_dir_y * ndc.y + u_dir_0);
    vec3 safe = vec3(abs(d.x) < 1e-20 ? 1e-20 : d.x, abs(d.y) < 1e-20 ? 1e-20 : d.y,
                     abs(d.z) < 1e-20 ? 1e-20 : d.z);
    vec3 ta = -o / safe, tb = (u_extent - o) / safe;
    vec3 tmin = min(ta, tb), tmax = max(ta, tb);
    t0 = max(max(max(tmin.x, tmin.y), tmin.z), 0.0);
    t1 = min(min(tmax.x, tmax.y), tmax.z);
    return t1 > t0;
}

float pixel_noise(vec2 p) { return fract(52.9829189 * fract(dot(p, vec2(0.06711056, 0.00583715)))); }

void main() {
    vec2 frag = gl_FragCoord.xy;
    float u = u_jitter ? pixel_noise(frag) : 0.0;
    float sum = 0.0, count = 0.0;
    for (int k = 0; k < u_rays; ++k) {
        vec3 o, dir;
        float ta, tb;
        if (!make_ray(frag, u_subpixel[k], o, dir, ta, tb)) continue;
        float phase = mod(fract((float(k) + u) / float(u_rays)) * u_step, u_step);
        if (phase < 1e-6 * u_step) phase = u_step;
        int n = min(1 + max(int(ceil((tb - ta - phase) / u_step)), 0), u_max_segments);
        sum += texture(u_volume, (o + dir * ta) / u_extent).r;
        for (int j = 0; j < n; ++j) {
            float t = j == n - 1 ? tb : ta + phase + float(j) * u_step;
            sum += texture(u_volume, (o + dir * t) / u_extent).r;
        }
        count += float(n + 1);
    }
    frag_color = vec4(sum, count, 0.0, 1.0);
}
#endif
