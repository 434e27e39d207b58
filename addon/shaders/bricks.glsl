// Bricked volumes (core/bricks.py, core/gpu/bricks.py): u_volume is the brick pool, an atlas of
// slots of BRICK_VOXELS + 2 texels a side (a brick and its one-voxel apron); the page table
// holds per level-0 cell of BRICK_VOXELS^3 voxels the finest resident brick covering it (the one
// holding the cell's centre: core.bricks.Level.cell_bricks) as the map from level-0 voxel edges
// to atlas coordinates through that brick: xyz its bias, w its level, whose scale is
// u_level_scale[w]. Within the box a brick's points map inside its slot (the apron holds the
// edge-clamped neighbours and the level's edge voxels repeat past it), so no clamping is needed.
uniform sampler3D u_page_table;
uniform vec3 u_brick_edges;                   // box units -> level-0 voxel edges: dims / extent
uniform vec3 u_brick_cells;                   // the page table's cells, minus one
uniform vec3 u_level_scale[BRICK_LEVELS];     // atlas coordinates per level-0 voxel edge, per level

// the latest cell's mapping and its bounds: a ray's samples stay in one cell for many steps, so
// the page table is read once a cell; lanes that leave their cells at different steps all wait
// for each entry, so the entry does as little as it can (one fetch, one uniform)
vec3 brick_enter = vec3(1.0), brick_leave = vec3(0.0);  // the latest cell's edges (none yet)
const float BEYOND_EDGES = 1e30;  // the first and last cells' outer edges: they hold points a hair outside the box
vec3 brick_scale, brick_bias;

void enter_cell(vec3 edge) {
    vec3 cell = clamp(floor(edge * (1.0 / BRICK_VOXELS)), vec3(0.0), u_brick_cells);
    brick_enter = mix(cell * BRICK_VOXELS, vec3(-BEYOND_EDGES), equal(cell, vec3(0.0)));
    brick_leave = mix((cell + 1.0) * BRICK_VOXELS, vec3(BEYOND_EDGES), equal(cell, u_brick_cells));
    vec4 entry = texelFetch(u_page_table, ivec3(cell), 0);
    brick_scale = u_level_scale[int(entry.w)];
    brick_bias = entry.xyz;
}

float bricked_value(vec3 p) {
    vec3 edge = p * u_brick_edges;  // level-0 voxel edges
    if (any(lessThan(edge, brick_enter)) || any(greaterThanEqual(edge, brick_leave))) enter_cell(edge);
    return texture(u_volume, edge * brick_scale + brick_bias).r;
}

#ifdef GRADIENT_TEXELS
uniform vec3 u_atlas_size;                    // the pool's texels

// Lit frames: the value at p and, as the lit texels of a single texture hold (core/gradient.py),
// the central differences of one voxel (of the level sampled at p) of the trilinear field, in
// stored units per box unit: six more fetches through the page table.
float bricked_value_and_gradient(vec3 p, out vec3 gradient) {
    float value = bricked_value(p);
    vec3 h = 1.0 / (brick_scale * u_atlas_size * u_brick_edges);  // the level's voxel, box units
    // the neighbours clamped to the box, as the single texture clamps to its edge (a voxel out
    // would read past the apron)
    gradient = vec3(bricked_value(clamp(p + vec3(h.x, 0.0, 0.0), vec3(0.0), u_extent))
                    - bricked_value(clamp(p - vec3(h.x, 0.0, 0.0), vec3(0.0), u_extent)),
                    bricked_value(clamp(p + vec3(0.0, h.y, 0.0), vec3(0.0), u_extent))
                    - bricked_value(clamp(p - vec3(0.0, h.y, 0.0), vec3(0.0), u_extent)),
                    bricked_value(clamp(p + vec3(0.0, 0.0, h.z), vec3(0.0), u_extent))
                    - bricked_value(clamp(p - vec3(0.0, 0.0, h.z), vec3(0.0), u_extent))) / (2.0 * h);
    return value;
}
#endif
