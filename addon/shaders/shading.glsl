// Gradient lighting: functions only, to be included. core/lighting.py holds the same maths in
// float64 with the formulas; its Shading.uniforms() gives the values of a Lighting uniform.
// Everything is in box space; gradients are of s per box unit.

// MAX_LIGHTS comes in as a #define from core.lighting.MAX_LIGHTS (core/shaders.py); the rest of
// the lighting is compiled in too (core.lighting.Shading.defines): the model (SHADE_PHONG or
// SHADE_GOOCH; neither: unlit, gradient opacity only), LIGHT_COUNT, the bit mask POINT_LIGHTS
// and GRADIENT_OPACITY. With them the light loop unrolls and its branches fold away (read from
// uniforms, they cost more than the rest of a lit frame on llvmpipe when this was measured:
// the commit that compiled them in says by how much).

struct Lighting {
    float ambient;
    float diffuse;
    float specular;
    float shininess;
    vec3 cool;
    vec3 warm;
    float cool_mix;
    float warm_mix;
    float fade;                 // |grad s| above which shading applies in full (> 0)
    float gradient_opacity;     // how much low gradients lower tau (0: off)
    vec4 light[MAX_LIGHTS];     // xyz: direction travelled (w = 0) or position (w = 1); w = -1: headlight
    vec3 radiance[MAX_LIGHTS];  // colour * strength
};

// shaded emission = L * scale + offset, shaded tau = tau * factor
struct Shade { vec3 scale; vec3 offset; float factor; };

vec3 safe_unit(vec3 v) { return v / max(length(v), 1e-30); }

// Shading fade: it goes into the plain emission where the gradient (and so the normal) vanishes.
float shading_fade(Lighting l, float magnitude) { return smoothstep(0.0, l.fade, magnitude); }

bool is_point_light(int i) { return ((POINT_LIGHTS >> i) & 1) != 0; }

// A directional light or the headlight shines along the same line at every point of a ray:
// the unit vector towards it and the half vector are the ray's (prepare_lights), not the sample's.
vec3 ray_towards[MAX_LIGHTS];
vec3 ray_half[MAX_LIGHTS];

void prepare_lights(Lighting l, vec3 ray_dir) {
    vec3 v = -ray_dir;
    for (int i = 0; i < LIGHT_COUNT; ++i) {
        vec4 light = l.light[i];
        ray_towards[i] = light.w < 0.0 ? v : -safe_unit(light.xyz);
        ray_half[i] = safe_unit(ray_towards[i] + v);
    }
}

Shade shade(Lighting l, vec3 gradient, vec3 ray_dir, vec3 p) {
    float m = length(gradient);
    float w = shading_fade(l, m);
#ifdef GRADIENT_OPACITY
    Shade s = Shade(vec3(1.0), vec3(0.0), 1.0 - l.gradient_opacity * (1.0 - w));
#else
    Shade s = Shade(vec3(1.0), vec3(0.0), 1.0);
#endif
#if defined(SHADE_PHONG) || defined(SHADE_GOOCH)
    vec3 v = -ray_dir;
    vec3 n = -gradient / max(m, 1e-30);
    if (dot(n, v) < 0.0) n = -n;  // two-sided: the normal faces the viewer
    vec3 scale = vec3(l.ambient), offset = vec3(0.0);
    for (int i = 0; i < LIGHT_COUNT; ++i) {
        vec3 towards = ray_towards[i], half_vector = ray_half[i];
        if (is_point_light(i)) {
            towards = safe_unit(l.light[i].xyz - p);
            half_vector = safe_unit(towards + v);
        }
        vec3 c = l.radiance[i];
        float nl = dot(n, towards);
#ifdef SHADE_PHONG
        scale += l.diffuse * max(nl, 0.0) * c;
#else
        float t = 0.5 * (1.0 + nl);
        scale += l.diffuse * c * mix(l.cool_mix, l.warm_mix, t);
        offset += l.diffuse * c * mix(l.cool, l.warm, t);
#endif
        float glint = nl > 0.0 ? pow(max(dot(n, half_vector), 0.0), l.shininess) : 0.0;
        offset += l.specular * glint * c;
    }
    s.scale = mix(vec3(1.0), scale, w);
    s.offset = w * offset;
#endif
    return s;
}

// a segment this faint has no hue to keep: its colour scales with the optical depth
const float MIN_SHADED_ALPHA = 1e-7;

// A premultiplied segment (colour, opacity) shaded: optical depth times factor, then affine.
// Post-classification passes the Shade of the front sample, pre-integration that of the
// segment's midpoint (core/reference.py says why).
vec4 shade_segment(vec4 c, Shade s) {
#ifdef GRADIENT_OPACITY
    float a = 1.0 - pow(max(1.0 - c.a, 0.0), s.factor);
    c = vec4(c.a > MIN_SHADED_ALPHA ? c.rgb * (a / c.a) : c.rgb * s.factor, a);
#endif
    return vec4(c.rgb * s.scale + c.a * s.offset, c.a);
}
