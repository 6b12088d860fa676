engine_sources = files(
  'compositor.cpp',
  'search_path.cpp',
  'tool_math.cpp',
  'virtual_plane.cpp',
  'run_plane.cpp',
  'camera.cpp',
  'gradient_bricks.cpp',
  'scene.cpp',
  'renderer.cpp',
  'exact_renderer.cpp',
  'vp_renderer.cpp',
  'sample_buffer.cpp',
  'sb_renderer.cpp',
  'progressive.cpp',
  'splat.cpp',
  'splat_renderer.cpp',
)
engine_lib = static_library('vplane_engine', engine_sources,
  include_directories : top_inc,
  dependencies : [glm_dep, tbb_dep, datasets_dep, octree_dep])
engine_dep = declare_dependency(link_with : engine_lib,
  include_directories : top_inc,
  dependencies : [glm_dep, tbb_dep, datasets_dep, octree_dep])
