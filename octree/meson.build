# The octree (per-node ranges, class presence, empty-space skipping, region
# queries) and the level-of-detail pyramid.
octree_lib = static_library('vplane_octree', files('octree.cpp', 'pyramid.cpp'),
  include_directories : top_inc,
  dependencies : [glm_dep, tbb_dep, datasets_dep])
octree_dep = declare_dependency(link_with : octree_lib,
  include_directories : top_inc,
  dependencies : [glm_dep, tbb_dep, datasets_dep])
