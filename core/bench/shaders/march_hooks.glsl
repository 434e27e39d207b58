// The benchmark's march hooks, in place of addon/shaders/march_hooks.glsl (which lists them)
// where core/bench/instrumentation.py compiles the ray caster:
//   COUNT_WORK: the output is per-pixel work counters instead of a colour: r = volume fetches,
//   g = fetches of ray 0, b = segments classified, a = empty bricks jumped (totals over the rays);
//   with COUNT_TABLE_READS as well, g = classification table reads (a channel's segment each)
//   ABLATE_FETCH, ABLATE_CLASSIFICATION, ABLATE_COMPOSITING, ABLATE_MARCH (core/bench/breakdown.py):
//   each replaces one part of the front-to-back march by a trivial stand-in, to time what it costs
#ifdef COUNT_WORK
vec4 work = vec4(0.0);
#define ON_FETCH(p) work.r += 1.0
#define ON_SEGMENT(sf, sb) work.b += 1.0
#define ON_JUMP() work.a += 1.0
#ifdef COUNT_TABLE_READS
#define ON_TABLE_READ() work.g += 1.0
#define ON_FIRST_RAY()
#else
#define ON_TABLE_READ()
#define ON_FIRST_RAY() work.g = work.r
#endif
#define ON_OUTPUT() frag_color = work
#define ON_COMPOSITE(acc, c)
#define ON_MARCH(n)
#else
#define ON_JUMP()
#define ON_TABLE_READ()
#define ON_FIRST_RAY()
#define ON_OUTPUT()
#ifdef ABLATE_FETCH
#define ON_FETCH(p) return fract(dot(p, vec3(0.37, 0.61, 0.11)))  // a value per sample, no texture
#else
#define ON_FETCH(p)
#endif
#ifdef ABLATE_CLASSIFICATION
#define ON_SEGMENT(sf, sb) return vec4(1e-4 * (sf + sb))  // no table, no lighting
#else
#define ON_SEGMENT(sf, sb)
#endif
#ifdef ABLATE_COMPOSITING
#define ON_COMPOSITE(acc, c) acc += c; return false
#else
#define ON_COMPOSITE(acc, c)
#endif
#ifdef ABLATE_MARCH
#define ON_MARCH(n) return vec4(1e-4 * float(n))  // no segment at all
#else
#define ON_MARCH(n)
#endif
#endif
