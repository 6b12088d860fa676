build_info_h = vcs_tag(
  input : configure_file(input : 'build_info.h.in', output : 'build_info.h.tmpl',
                         configuration : {'BUILD_TYPE' : get_option('buildtype'), 'VCS_TAG' : '@VCS_TAG@'}),
  output : 'build_info.h',
  command : ['git', '-C', meson.project_source_root(), 'describe', '--always', '--dirty'],
  fallback : 'unknown')

# The harness library: what the commands share (options, scenes, protocols,
# images, fits), linked by the vplane program, the viewer and the tests.
harness_lib = static_library('vplane_harness',
  'args.cpp',
  'image_io.cpp',
  'options.cpp',
  'scene_setup.cpp',
  'protocol.cpp',
  'protocol_runner.cpp',
  'fit.cpp',
  'target.cpp',
  'run_info.cpp',
  'interrupt.cpp',
  build_info_h,
  include_directories : top_inc,
  dependencies : [engine_dep, octree_dep, datasets_dep, oiio_dep, ceres_dep, json_dep, threads_dep])
harness_dep = declare_dependency(link_with : harness_lib, include_directories : top_inc,
  sources : build_info_h,
  dependencies : [engine_dep, octree_dep, datasets_dep, oiio_dep, ceres_dep, json_dep, threads_dep])

# The program: one cmd_*.cpp per subcommand; viewer/ brings `serve` (its
# sources, listed there, are compiled in here, as they need this library).
harness_sources = files(
  'main.cpp',
  'cmd_phantom.cpp',
  'cmd_info.cpp',
  'cmd_compress.cpp',
  'cmd_stability.cpp',
  'cmd_render.cpp',
  'cmd_protocol.cpp',
  'cmd_table1.cpp',
  'cmd_projection.cpp',
  'cmd_memory.cpp',
  'cmd_error_time.cpp',
  'cmd_scaling.cpp',
  'cmd_progressive.cpp',
  'progressive_study.cpp',
  'cmd_peer.cpp',
)
vplane_exe = executable('vplane', harness_sources, viewer_sources,
  include_directories : top_inc,
  cpp_args : ['-DVPLANE_PEER_SCRIPT="' + meson.current_source_dir() / 'peer_vtk.py' + '"'],
  dependencies : [harness_dep, viewer_deps])
