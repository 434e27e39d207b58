// Bricked volumes (core/bricks.py, core/gpu/bricks.py): u_volume is the brick pool, an atlas of
// slots of BRICK_VOXELS + 2 texels a side (a brick and its one-voxel apron); the page table
// holds per level-0 cell of BRICK_VOXELS^3 voxels the slot (xyz) and level (w) of the finest
// resident brick covering it. Level L voxel k spans level-0 voxel edges
// u_level_offset[L] + u_level_factor[L] * [k, k + 1]; the cell's brick is the one holding the
// cell's centre (core.bricks.Level.cell_bricks computes the same).
uniform usampler3D u_page_table;
uniform vec3 u_brick_edges;                   // box units -> level-0 voxel edges: dims / extent
uniform vec3 u_brick_cells;                   // the page table's cells, minus one
uniform vec3 u_atlas_size;                    // the pool's texels
uniform vec3 u_level_factor[BRICK_LEVELS];
uniform vec3 u_level_offset[BRICK_LEVELS];
uniform vec3 u_level_dims[BRICK_LEVELS];

// the latest cell's mapping from level-0 edges to atlas coordinates, and its bounds: a ray's
// samples stay in one cell for many steps, so the page table is read once a cell
vec3 brick_enter = vec3(1.0), brick_leave = vec3(0.0);  // the latest cell's edges (none yet)
const float BEYOND_EDGES = 1e30;  // the first and last cells' outer edges: they hold points a hair outside the box
vec3 brick_scale, brick_bias, brick_lo, brick_hi;
vec3 brick_voxel;  // the latest cell's level's voxel, box units

void enter_cell(vec3 edge) {
    vec3 cell = clamp(floor(edge * (1.0 / BRICK_VOXELS)), vec3(0.0), u_brick_cells);
    brick_enter = mix(cell * BRICK_VOXELS, vec3(-BEYOND_EDGES), equal(cell, vec3(0.0)));
    brick_leave = mix((cell + 1.0) * BRICK_VOXELS, vec3(BEYOND_EDGES), equal(cell, u_brick_cells));
    uvec4 entry = texelFetch(u_page_table, ivec3(cell), 0);
    int level = int(entry.w);
    vec3 factor = u_level_factor[level], offset = u_level_offset[level], dims = u_level_dims[level];
    vec3 brick = floor(((cell + 0.5) * BRICK_VOXELS - offset) / (factor * BRICK_VOXELS));
    brick = clamp(brick, vec3(0.0), ceil(dims / BRICK_VOXELS) - 1.0);
    // slot texel j holds voxel brick * B - 1 + j: the level's edge k lies at slot + k - brick * B + 1
    vec3 origin = vec3(entry.xyz) * (BRICK_VOXELS + 2.0) - brick * BRICK_VOXELS + 1.0;
    brick_scale = 1.0 / (factor * u_atlas_size);
    brick_voxel = factor / u_brick_edges;
    brick_bias = (origin - offset / factor) / u_atlas_size;
    // within the level's grid (a single texture clamps to its edge) and the slot
    vec3 slot = vec3(entry.xyz) * (BRICK_VOXELS + 2.0);
    brick_lo = max(origin, slot + 0.5) / u_atlas_size;
    brick_hi = min(origin + dims, slot + BRICK_VOXELS + 1.5) / u_atlas_size;
}

float bricked_value(vec3 p) {
    vec3 edge = p * u_brick_edges;  // level-0 voxel edges
    if (any(lessThan(edge, brick_enter)) || any(greaterThanEqual(edge, brick_leave))) enter_cell(edge);
    return texture(u_volume, clamp(edge * brick_scale + brick_bias, brick_lo, brick_hi)).r;
}

#ifdef GRADIENT_TEXELS
// Lit frames: the value at p and, as the lit texels of a single texture hold (core/gradient.py),
// the central differences of one voxel (of the level sampled at p) of the trilinear field, in
// stored units per box unit: six more fetches through the page table.
float bricked_value_and_gradient(vec3 p, out vec3 gradient) {
    float value = bricked_value(p);
    vec3 h = brick_voxel;
    gradient = vec3(bricked_value(p + vec3(h.x, 0.0, 0.0)) - bricked_value(p - vec3(h.x, 0.0, 0.0)),
                    bricked_value(p + vec3(0.0, h.y, 0.0)) - bricked_value(p - vec3(0.0, h.y, 0.0)),
                    bricked_value(p + vec3(0.0, 0.0, h.z)) - bricked_value(p - vec3(0.0, 0.0, h.z))) / (2.0 * h);
    return value;
}
#endif
