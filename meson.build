project('vplane', 'cpp',
  version : '0.1.0',
  meson_version : '>= 1.0.1',
  default_options : [
    'cpp_std=c++20',
    'warning_level=2',
    'buildtype=release',
    'b_ndebug=if-release',
  ])

cxx = meson.get_compiler('cpp')
add_project_arguments(cxx.get_supported_arguments([
  '-Wshadow', '-Wnon-virtual-dtor', '-Wno-deprecated-declarations',
]), language : 'cpp')

# ---------------------------------------------------------------------------
# Every dependency look-up, in one place (see README "Dependencies").
# OpenVDB 10 on Debian ships neither pkg-config nor a usable CMake config, and
# Ceres' CMake config drops link entries under this Meson: both are found as
# plain libraries plus their own dependencies.
glm_dep   = dependency('glm')
tbb_dep   = dependency('tbb')
oiio_dep  = dependency('OpenImageIO')
json_dep  = dependency('nlohmann_json')
imath_dep = dependency('Imath')
blosc_dep = dependency('blosc')
boost_dep = dependency('boost')
openvdb_lib = cxx.find_library('openvdb')
openvdb_dep = declare_dependency(
  dependencies : [openvdb_lib, tbb_dep, imath_dep, blosc_dep, boost_dep])
eigen_dep = dependency('eigen3')
glog_dep  = dependency('libglog')
ceres_lib = cxx.find_library('ceres')
ceres_dep = declare_dependency(dependencies : [ceres_lib, eigen_dep, glog_dep])
threads_dep = dependency('threads')
# cpp-httplib (libcpp-httplib-dev): the viewer's HTTP server.
httplib_dep = dependency('cpp-httplib')
# nifticlib (libnifti2-dev) ships a CMake config only, and its headers in
# /usr/include/nifti include each other by bare name (<znzlib.h>); teem
# (libteem-dev) has neither pkg-config nor a config Meson can use.
nifti_lib = cxx.find_library('nifti2')
znz_lib   = cxx.find_library('znz')
nifti_inc = '/usr/include/nifti'
if not cxx.has_header('nifti2_io.h', args : ['-I' + nifti_inc])
  error('nifti2_io.h not found in ' + nifti_inc + ' (Debian package libnifti2-dev)')
endif
nifti_dep = declare_dependency(dependencies : [nifti_lib, znz_lib],
  compile_args : ['-isystem', nifti_inc])
teem_lib  = cxx.find_library('teem')
if not cxx.has_header('teem/nrrd.h')
  error('teem/nrrd.h not found (Debian package libteem-dev)')
endif
teem_dep  = declare_dependency(dependencies : [teem_lib])

gtest_dep = dependency('gtest', main : true, required : get_option('tests'))
bench_dep = dependency('benchmark', required : get_option('bench'))
# ---------------------------------------------------------------------------

# Fuzzing: every library is built with libFuzzer's coverage hooks, each
# target in tests/fuzz links its main (tests/fuzz/run sets this up).
if get_option('fuzz').enabled()
  if cxx.get_id() != 'clang'
    error('-Dfuzz=enabled needs clang (CXX=clang++ meson setup ...); see tests/fuzz/run')
  endif
  add_project_arguments('-fsanitize=fuzzer-no-link', language : 'cpp')
endif

top_inc = include_directories('.')

subdir('datasets')
subdir('octree')
subdir('engine')
subdir('viewer')
subdir('harness')
if get_option('tests').allowed() and gtest_dep.found()
  subdir('tests')
endif
if get_option('fuzz').enabled()
  subdir('tests/fuzz')
endif

summary({
  'tests' : gtest_dep.found(),
  'benchmarks' : bench_dep.found(),
  'OpenVDB' : openvdb_lib.found(),
  'OpenImageIO' : oiio_dep.version(),
  'Ceres' : ceres_lib.found(),
  'fuzz targets' : get_option('fuzz').enabled(),
  'TBB' : tbb_dep.version(),
  'nifticlib' : nifti_lib.found(),
  'teem' : teem_lib.found(),
}, section : 'vplane')
