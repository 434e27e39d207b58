// Builds the full pre-integration table (PAPER.md section 4) for one step length d:
// texel (i, j) holds the premultiplied colour and opacity of a segment whose scalar goes
// linearly from s_f = i / (n - 1) to s_b = j / (n - 1). Variant: OPACITY_TAYLOR.

#ifdef VERTEX_SHADER
#include "fullscreen.glsl"
#endif

#ifdef FRAGMENT_SHADER
#include "table_coord.glsl"

uniform sampler2D u_tf;  // tf_size x 1: rgb = emission L, a = extinction tau per box unit
uniform float u_tf_size;
uniform float u_table_size;
uniform float u_step;

out vec4 entry;

void main() {
    vec2 ij = floor(gl_FragCoord.xy);
    float sf = ij.x / (u_table_size - 1.0), sb = ij.y / (u_table_size - 1.0);
    float ds = sb - sf;
    // Four sub-steps per TF cell crossed: within one, L and tau are close to constant, and each
    // is composited with its exact exp, so attenuation inside the segment is integrated too.
    int m = int(clamp(ceil(abs(ds) * (u_tf_size - 1.0) * 4.0), 1.0, 4.0 * u_tf_size));
    float h = u_step / float(m);
    vec3 colour = vec3(0.0);
    float transmittance = 1.0, depth = 0.0;
    for (int i = 0; i < m; ++i) {
        float s = sf + ds * (float(i) + 0.5) / float(m);
        vec4 e = texture(u_tf, vec2(table_coord(s, u_tf_size), 0.5));
#ifdef OPACITY_TAYLOR
        colour += e.rgb * e.a * h;  // first order in d: no attenuation inside the segment
        depth += e.a * h;
#else
        float a = 1.0 - exp(-e.a * h);
        colour += transmittance * e.rgb * a;
        transmittance *= 1.0 - a;
#endif
    }
#ifdef OPACITY_TAYLOR
    float k = depth > 1.0 ? 1.0 / depth : 1.0;
    entry = vec4(colour * k, depth * k);
#else
    entry = vec4(colour, 1.0 - transmittance);
#endif
}
#endif
