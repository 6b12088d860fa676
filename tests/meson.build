# One GoogleTest executable per module, listed in this table and registered
# in a loop; the command-line checks run the built `vplane` itself.
test_modules = {
  'volume' : {'sources' : files('test_volume.cpp'), 'deps' : [datasets_dep]},
  'phantom' : {'sources' : files('test_phantom.cpp'), 'deps' : [datasets_dep]},
  'volume_io' : {'sources' : files('test_volume_io.cpp'), 'deps' : [datasets_dep, nifti_dep, teem_dep]},
  'transfer_function' : {'sources' : files('test_transfer_function.cpp'), 'deps' : [datasets_dep]},
  'compositor' : {'sources' : files('test_compositor.cpp'), 'deps' : [engine_dep]},
  'virtual_plane' : {'sources' : files('test_virtual_plane.cpp'), 'deps' : [engine_dep]},
  'scene' : {'sources' : files('test_scene.cpp'), 'deps' : [engine_dep]},
  'renderers' : {'sources' : files('test_renderers.cpp'), 'deps' : [engine_dep]},
  'progressive' : {'sources' : files('test_progressive.cpp'), 'deps' : [engine_dep]},
  'splat' : {'sources' : files('test_splat.cpp'), 'deps' : [engine_dep]},
  # Pinning is for the whole process: its own executable.
  'threads' : {'sources' : files('test_threads.cpp'), 'deps' : [engine_dep]},
  'octree' : {'sources' : files('test_octree.cpp'), 'deps' : [octree_dep]},
  # Harness pieces behind every published number.
  'harness' : {'sources' : files('test_harness.cpp'), 'deps' : [harness_dep]},
  # The viewer's server over loopback HTTP (its sources, as the program has them).
  'viewer' : {'sources' : [files('test_viewer.cpp'), viewer_sources], 'deps' : [harness_dep] + viewer_deps},
}
# Every test knows the source tree (shipped data files), and sanitizer
# builds (-Db_sanitize=address,undefined) fail on any report but the
# library leaks listed in lsan.supp.
test_env = environment()
test_env.set('VPLANE_SOURCE_ROOT', meson.project_source_root())
test_env.set('LSAN_OPTIONS', 'suppressions=' + meson.current_source_dir() / 'lsan.supp')
test_env.set('UBSAN_OPTIONS', 'print_stacktrace=1:halt_on_error=1:suppressions=' + meson.current_source_dir() / 'ubsan.supp')
test_env.set('ASAN_OPTIONS', 'detect_leaks=1:abort_on_error=0')

foreach name, t : test_modules
  exe = executable('test_' + name, t['sources'],
    include_directories : top_inc,
    dependencies : t['deps'] + [gtest_dep])
  test(name, exe, suite : name, timeout : 600, env : test_env,
    workdir : meson.current_build_dir())
endforeach

# End-to-end checks of the command-line tool (bad input, outputs, vdb_print),
# in three parts that run in parallel (tests/test_cli.sh).
foreach cli_part : ['files', 'render', 'harness']
  test('cli-' + cli_part, find_program('test_cli.sh'), args : [vplane_exe.full_path(), cli_part],
    suite : 'cli', timeout : 600, depends : vplane_exe, env : test_env,
    workdir : meson.current_build_dir())
endforeach

# The viewer's page in headless Chromium (Debian chromium, chromium-driver and
# python3-selenium, which tests/run installs), driven as a user would.
test('viewer-browser', find_program('/usr/bin/python3'), args : [files('test_viewer_browser.py'), vplane_exe.full_path()],
  suite : 'viewer', timeout : 300, depends : vplane_exe, env : test_env, workdir : meson.current_build_dir())

# Microbenchmarks (-Dbench=enabled; run with `meson test -C build --benchmark`).
if bench_dep.found()
  bench_vp = executable('bench_virtual_plane', files('bench/bench_virtual_plane.cpp'),
    include_directories : top_inc, dependencies : [engine_dep, bench_dep])
  benchmark('virtual_plane', bench_vp, timeout : 1800)
  bench_edits = executable('bench_edits', files('bench/bench_edits.cpp'),
    include_directories : top_inc, dependencies : [engine_dep, bench_dep])
  benchmark('edits', bench_edits, timeout : 1800)
  bench_layouts = executable('bench_record_layouts', files('bench/bench_record_layouts.cpp'),
    include_directories : top_inc, dependencies : [engine_dep, bench_dep])
  benchmark('record_layouts', bench_layouts, timeout : 1800, env : test_env)
  bench_sampler = executable('bench_sampler', files('bench/bench_sampler.cpp'),
    include_directories : top_inc, dependencies : [engine_dep, bench_dep])
  benchmark('sampler', bench_sampler, timeout : 1800)
endif
