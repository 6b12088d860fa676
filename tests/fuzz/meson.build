# Fuzz targets (libFuzzer; -Dfuzz=enabled with clang, see tests/fuzz/run).
# Every library is compiled with -fsanitize=fuzzer-no-link (root meson.build);
# each target links libFuzzer's main.
fuzz_link = ['-fsanitize=fuzzer']
fuzz_targets = {
  'fuzz_vdb' : {'sources' : files('fuzz_vdb.cpp'), 'deps' : [datasets_dep]},
  'fuzz_raw' : {'sources' : files('fuzz_raw.cpp'), 'deps' : [datasets_dep]},
  'fuzz_nifti' : {'sources' : files('fuzz_nifti.cpp'), 'deps' : [datasets_dep, nifti_dep]},
  'fuzz_nrrd' : {'sources' : files('fuzz_nrrd.cpp'), 'deps' : [datasets_dep, teem_dep]},
  'fuzz_tf' : {'sources' : files('fuzz_tf.cpp'), 'deps' : [datasets_dep]},
  'fuzz_protocol' : {'sources' : files('fuzz_protocol.cpp', '../../harness/protocol.cpp',
                                       '../../harness/options.cpp', '../../harness/args.cpp',
                                       '../../harness/scene_setup.cpp'),
                     'deps' : [engine_dep, datasets_dep, json_dep]},
  'fuzz_plane' : {'sources' : files('fuzz_plane.cpp'), 'deps' : [engine_dep]},
}
foreach name, t : fuzz_targets
  executable(name, t['sources'], include_directories : top_inc, dependencies : t['deps'],
    link_args : fuzz_link)
endforeach
