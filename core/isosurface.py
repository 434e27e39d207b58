"""The iso-surface search both ray casters make, core/reference.py in float64 and
addon/shaders/iso.glsl on the GPU: steps along the ray until s reaches the iso value, then
bisection of the step that crossed it."""

ISO_STEP_VOXELS = 0.5  # the search step, in voxels of the finest axis
ISO_BISECTIONS = 30
