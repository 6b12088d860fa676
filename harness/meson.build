harness_sources = files(
  'main.cpp',
  'args.cpp',
  'cmd_phantom.cpp',
  'cmd_info.cpp',
  'cmd_compress.cpp',
  'cmd_stability.cpp',
  'cmd_render.cpp',
  'image_io.cpp',
  'options.cpp',
  'scene_setup.cpp',
  'protocol.cpp',
  'cmd_protocol.cpp',
)
vplane_exe = executable('vplane', harness_sources,
  include_directories : top_inc,
  dependencies : [engine_dep, octree_dep, datasets_dep, oiio_dep, ceres_dep, json_dep, threads_dep])
