datasets_sources = files(
  'volume.cpp',
  'phantom.cpp',
  'volume_io.cpp',
  'transfer_function.cpp',
  'memory_limit.cpp',
  'vdb_check.cpp',
)
datasets_lib = static_library('vplane_datasets', datasets_sources,
  include_directories : top_inc,
  dependencies : [glm_dep, openvdb_dep, json_dep, tbb_dep, nifti_dep, teem_dep])
# nifticlib and teem stay private to volume_io.cpp: users link them only.
datasets_dep = declare_dependency(link_with : datasets_lib,
  include_directories : top_inc,
  dependencies : [glm_dep, openvdb_dep, json_dep, tbb_dep, nifti_lib, znz_lib, teem_lib])
