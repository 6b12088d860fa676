# The viewer (`vplane serve`): a session over the engine, an HTTP server and
# one page. Its sources are compiled into the vplane program and the viewer
# test (harness/meson.build, tests/meson.build), as they need the harness
# library, which is defined after this folder.
viewer_page = custom_target('viewer_page',
  input : 'page.html',
  output : 'page.cpp',
  command : [find_program('python3'), files('embed.py'), '@INPUT@', '@OUTPUT@'])
viewer_sources = [files('session.cpp', 'server.cpp', 'cmd_serve.cpp'), viewer_page]
viewer_deps = [httplib_dep, json_dep, tbb_dep]
