// Bricked volumes (core/bricks.py, core/gpu/bricks.py): u_volume is the brick pool, an atlas of
// slots of BRICK_VOXELS + 2 texels a side (a brick and its one-voxel apron); the page table
// holds per level-0 cell of BRICK_VOXELS^3 voxels the slot (xyz) and level (w) of the finest
// resident brick covering it. Level L voxel k spans level-0 voxel edges
// u_level_offset[L] + u_level_factor[L] * [k, k + 1]; the cell's brick is the one holding the
// cell's centre (core.bricks.Level.cell_bricks computes the same).
uniform usampler3D u_page_table;
uniform vec3 u_brick_dims;                    // level-0 voxels (x, y, z)
uniform vec3 u_atlas_size;                    // the pool's texels
uniform vec3 u_level_factor[BRICK_LEVELS];
uniform vec3 u_level_offset[BRICK_LEVELS];
uniform vec3 u_level_dims[BRICK_LEVELS];

float bricked_value(vec3 p) {
    vec3 edge = p / u_extent * u_brick_dims;  // level-0 voxel edges
    ivec3 cells = textureSize(u_page_table, 0);
    ivec3 cell = clamp(ivec3(floor(edge / BRICK_VOXELS)), ivec3(0), cells - 1);
    uvec4 entry = texelFetch(u_page_table, cell, 0);
    int level = int(entry.w);
    vec3 factor = u_level_factor[level], offset = u_level_offset[level];
    vec3 brick = floor(((vec3(cell) + 0.5) * BRICK_VOXELS - offset) / (factor * BRICK_VOXELS));
    brick = clamp(brick, vec3(0.0), ceil(u_level_dims[level] / BRICK_VOXELS) - 1.0);
    // the level's voxel edges, clamped to its grid (as a single texture clamps to its edge)
    vec3 k = clamp((edge - offset) / factor, vec3(0.0), u_level_dims[level]);
    // slot texel j holds voxel brick * BRICK_VOXELS - 1 + j: edge k lies at k - brick * B + 1
    vec3 slot = vec3(entry.xyz) * (BRICK_VOXELS + 2.0);
    vec3 texel = slot + clamp(k - brick * BRICK_VOXELS + 1.0, vec3(0.5), vec3(BRICK_VOXELS + 1.5));
    return texture(u_volume, texel / u_atlas_size).r;
}
