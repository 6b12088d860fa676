# One GoogleTest executable per module, listed in this table and registered
# in a loop; the command-line checks run the built `vplane` itself.
test_modules = {
  'volume' : {'sources' : files('test_volume.cpp'), 'deps' : [datasets_dep]},
  'phantom' : {'sources' : files('test_phantom.cpp'), 'deps' : [datasets_dep]},
  'volume_io' : {'sources' : files('test_volume_io.cpp'), 'deps' : [datasets_dep]},
  'transfer_function' : {'sources' : files('test_transfer_function.cpp'), 'deps' : [datasets_dep]},
  'compositor' : {'sources' : files('test_compositor.cpp'), 'deps' : [engine_dep]},
  'virtual_plane' : {'sources' : files('test_virtual_plane.cpp'), 'deps' : [engine_dep]},
  'scene' : {'sources' : files('test_scene.cpp'), 'deps' : [engine_dep]},
  'renderers' : {'sources' : files('test_renderers.cpp'), 'deps' : [engine_dep]},
}
foreach name, t : test_modules
  exe = executable('test_' + name, t['sources'],
    include_directories : top_inc,
    dependencies : t['deps'] + [gtest_dep])
  test(name, exe, suite : name, timeout : 600,
    workdir : meson.current_build_dir())
endforeach

# End-to-end checks of the command-line tool (bad input, outputs, vdb_print).
test('cli', find_program('test_cli.sh'), args : [vplane_exe.full_path()],
  suite : 'cli', timeout : 600, depends : vplane_exe,
  workdir : meson.current_build_dir())

# Microbenchmarks (-Dbench=enabled; run with `meson test -C build --benchmark`).
if bench_dep.found()
  bench_vp = executable('bench_virtual_plane', files('bench/bench_virtual_plane.cpp'),
    include_directories : top_inc, dependencies : [engine_dep, bench_dep])
  benchmark('virtual_plane', bench_vp, timeout : 1800)
endif
