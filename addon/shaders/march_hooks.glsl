// The points where a build may watch the march or cut it short, each a statement; here every
// one is empty. A build that instruments the ray caster (the benchmark's) has the loader find
// its own march_hooks.glsl, defining the same names, before this one.
#define ON_FETCH(p)          // scalar() is about to fetch the volume at p
#define ON_SEGMENT(sf, sb)   // classify() is about to classify a segment from s_f to s_b
#define ON_COMPOSITE(acc, c) // front to back: c is about to go under acc
#define ON_MARCH(n)          // march() starts a ray of n segments
#define ON_JUMP()            // the march jumps over empty bricks, fetching nothing
#define ON_TABLE_READ()      // a segment's classification (one channel's, of several) reads its table
#define ON_FIRST_RAY()       // main() has marched the pixel's ray 0
#define ON_OUTPUT()          // main() has written frag_color
