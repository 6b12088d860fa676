build_info_h = vcs_tag(
  input : configure_file(input : 'build_info.h.in', output : 'build_info.h.tmpl',
                         configuration : {'BUILD_TYPE' : get_option('buildtype'), 'VCS_TAG' : '@VCS_TAG@'}),
  output : 'build_info.h',
  command : ['git', '-C', meson.project_source_root(), 'describe', '--always', '--dirty'],
  fallback : 'unknown')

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
  'protocol_runner.cpp',
  'cmd_protocol.cpp',
  'cmd_table1.cpp',
  'cmd_memory.cpp',
  'cmd_error_time.cpp',
  'cmd_scaling.cpp',
  'cmd_progressive.cpp',
  'fit.cpp',
  'target.cpp',
  'run_info.cpp',
  'interrupt.cpp',
)
vplane_exe = executable('vplane', harness_sources, build_info_h,
  include_directories : top_inc,
  dependencies : [engine_dep, octree_dep, datasets_dep, oiio_dep, ceres_dep, json_dep, threads_dep])
