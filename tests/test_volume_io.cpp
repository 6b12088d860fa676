// Volume files: bit-exact round trips (.vdb, raw), hand-made raw, NIfTI and
// NRRD files of every voxel type and byte order (and NIfTI/NRRD files
// written by nifticlib and teem themselves), every bad-input case
// (InputError naming the file), the non-finite policies and crash-safe
// writing.
// VPLANE_SHOW_ERRORS=1 prints every expected error message.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/io/Stream.h>

#include <nifti2_io.h>
#include <teem/nrrd.h>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/vdb_check.h"
#include "datasets/volume_io.h"

namespace fs = std::filesystem;
using namespace vplane::datasets;

namespace {

constexpr float nan_f = std::numeric_limits<float>::quiet_NaN();
constexpr float inf_f = std::numeric_limits<float>::infinity();

// A fresh directory per test, removed afterwards.
class VolumeIo : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("vplane_volume_io_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string path(const std::string& name) const { return (dir_ / name).string(); }

  std::vector<std::string> files() const {
    std::vector<std::string> r;
    for (const auto& e : fs::directory_iterator(dir_)) r.push_back(e.path().filename().string());
    std::sort(r.begin(), r.end());
    return r;
  }

  void write_bytes(const std::string& name, const std::vector<unsigned char>& bytes) const {
    std::ofstream out(path(name), std::ios::binary);
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  }
  void write_text(const std::string& name, const std::string& text) const {
    std::ofstream out(path(name), std::ios::binary);
    out << text;
  }

  fs::path dir_;
};

// Runs fn, expects an InputError whose message contains every fragment.
void expect_input_error(const std::function<void()>& fn, const std::vector<std::string>& fragments) {
  try {
    fn();
    ADD_FAILURE() << "no InputError; expected one mentioning '" << fragments.front() << "'";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    if (std::getenv("VPLANE_SHOW_ERRORS")) std::fprintf(stderr, "  %s\n", msg.c_str());
    for (const auto& f : fragments)
      EXPECT_NE(msg.find(f), std::string::npos) << "message '" << msg << "' lacks '" << f << "'";
  }
}

// Bit patterns, so that -0.0 vs 0.0 and NaN payloads count as differences.
void expect_bit_equal(const Volume& a, const Volume& b) {
  ASSERT_EQ(a.dims(), b.dims());
  EXPECT_EQ(a.spacing(), b.spacing());
  ASSERT_EQ(a.size(), b.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::bit_cast<std::uint32_t>(a.data()[i]) != std::bit_cast<std::uint32_t>(b.data()[i]))
      ++differ;
  EXPECT_EQ(differ, 0u);
}

// Random values, awkward floats, and all-air outer slabs on every side.
Volume awkward_volume(Dims d, glm::dvec3 spacing) {
  Volume v(d, air_value, spacing);
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> value(-1200.0f, 3000.0f);
  for (std::int64_t z = 1; z + 1 < d.z; ++z)
    for (std::int64_t y = 1; y + 1 < d.y; ++y)
      for (std::int64_t x = 1; x + 1 < d.x; ++x) v.at(x, y, z) = (rng() % 5 == 0) ? air_value : value(rng);
  v.at(1, 1, 1) = -0.0f;
  v.at(2, 1, 1) = 0.0f;
  v.at(3, 1, 1) = std::numeric_limits<float>::denorm_min();
  v.at(4, 1, 1) = std::numeric_limits<float>::max();
  v.at(5, 1, 1) = std::numeric_limits<float>::lowest();
  v.at(6, 1, 1) = std::nextafter(air_value, 0.0f);  // nearly, but not, background
  return v;
}

openvdb::FloatGrid::Ptr read_float_grid(const std::string& file, const std::string& name) {
  openvdb::initialize();
  openvdb::io::File f(file);
  f.open(false);
  auto g = openvdb::gridPtrCast<openvdb::FloatGrid>(f.readGrid(name));
  f.close();
  return g;
}

void write_grid(const std::string& file, openvdb::GridBase::Ptr grid) {
  openvdb::initialize();
  openvdb::io::File f(file);
  f.write(openvdb::GridPtrVec{std::move(grid)});
  f.close();
}

std::string sidecar(const std::string& dims, const std::string& type, const std::string& endian,
                    const std::string& extra = "") {
  return "{\"dims\": " + dims + ", \"type\": \"" + type + "\", \"endian\": \"" + endian +
         "\", \"spacing\": [1, 1, 1]" + extra + "}";
}

}  // namespace

// ---- OpenVDB -----------------------------------------------------------------

TEST_F(VolumeIo, VdbRoundTripIsBitExact) {
  const Volume v = awkward_volume(Dims{37, 23, 19}, glm::dvec3(0.5, 1.25, 2.0));
  write_vdb(path("v.vdb"), v);
  expect_bit_equal(v, read_vdb(path("v.vdb")));
  EXPECT_EQ(files(), std::vector<std::string>{"v.vdb"});  // no temporary left
}

TEST_F(VolumeIo, VdbKeepsDimsWithInactiveAirBoundary) {
  // One bone voxel in a 40x30x20 box of air: the active bounding box is a
  // single voxel, yet dims and spacing come back.
  Volume v(Dims{40, 30, 20}, air_value, glm::dvec3(0.7));
  v.at(21, 13, 5) = 1000.0f;
  write_vdb(path("v.vdb"), v, "density");
  auto grid = read_float_grid(path("v.vdb"), "density");
  ASSERT_TRUE(grid);
  EXPECT_EQ(grid->activeVoxelCount(), 1u);  // sparse: air is inactive
  EXPECT_FLOAT_EQ(grid->background(), air_value);
  const Volume r = read_vdb(path("v.vdb"));
  EXPECT_EQ(r.dims(), (Dims{40, 30, 20}));
  expect_bit_equal(v, r);
}

TEST_F(VolumeIo, VdbAllAirAndCustomBackground) {
  Volume air(Dims{9, 8, 7}, air_value, glm::dvec3(1.0, 2.0, 3.0));
  write_vdb(path("air.vdb"), air);
  expect_bit_equal(air, read_vdb(path("air.vdb")));

  // A background of 0: -0.0 must stay active to come back bit-exactly.
  Volume z(Dims{4, 4, 4}, 0.0f);
  z.at(1, 2, 3) = -0.0f;
  z.at(0, 0, 0) = 5.0f;
  WriteOptions o;
  o.background = 0.0f;
  write_vdb(path("z.vdb"), z, "other", o);
  expect_bit_equal(z, read_vdb(path("z.vdb"), "other"));
  EXPECT_EQ(read_float_grid(path("z.vdb"), "other")->activeVoxelCount(), 2u);
}

TEST_F(VolumeIo, VdbFromAnotherToolUsesActiveBoundingBox) {
  auto grid = openvdb::FloatGrid::create(0.0f);
  grid->setName("density");
  grid->setTransform(openvdb::math::Transform::createLinearTransform(0.25));
  auto acc = grid->getAccessor();
  acc.setValueOn(openvdb::Coord(-3, 2, 10), 1.5f);
  acc.setValueOn(openvdb::Coord(1, 4, 10), 2.5f);
  write_grid(path("foreign.vdb"), grid);
  const Volume v = read_vdb(path("foreign.vdb"));
  EXPECT_EQ(v.dims(), (Dims{5, 3, 1}));
  EXPECT_EQ(v.spacing(), glm::dvec3(0.25));
  EXPECT_EQ(v.at(0, 0, 0), 1.5f);
  EXPECT_EQ(v.at(4, 2, 0), 2.5f);
  EXPECT_EQ(v.at(2, 1, 0), 0.0f);  // inside the box, not active: background
}

TEST_F(VolumeIo, VdbBadInput) {
  expect_input_error([&] { read_vdb(path("missing.vdb")); }, {path("missing.vdb"), "no such file"});
  expect_input_error([&] { read_vdb(dir_.string()); }, {dir_.string(), "directory"});

  write_text("text.vdb", "this is not a vdb file\n");
  expect_input_error([&] { read_vdb(path("text.vdb")); }, {path("text.vdb"), "OpenVDB"});
  write_text("empty_file.vdb", "");
  expect_input_error([&] { read_vdb(path("empty_file.vdb")); }, {path("empty_file.vdb")});

  // A valid file cut short anywhere (an interrupted copy): in the header,
  // the grid descriptor, the topology or the compressed leaf data.
  Volume v = awkward_volume(Dims{20, 20, 20}, glm::dvec3(1.0));
  write_vdb(path("full.vdb"), v);
  const std::uintmax_t size = fs::file_size(path("full.vdb"));
  std::vector<std::uintmax_t> cuts = {4, 40, size - 1};
  for (std::uintmax_t i = 1; i < 40; ++i) cuts.push_back(size * i / 40);
  for (std::uintmax_t cut : cuts) {
    fs::copy_file(path("full.vdb"), path("cut.vdb"), fs::copy_options::overwrite_existing);
    fs::resize_file(path("cut.vdb"), cut);
    expect_input_error([&] { read_vdb(path("cut.vdb")); }, {path("cut.vdb"), "truncated"});
  }

  expect_input_error([&] { read_vdb(path("full.vdb"), "temperature"); },
                     {path("full.vdb"), "no grid named 'temperature'", "'density'"});

  auto ints = openvdb::Int32Grid::create(0);
  ints->setName("density");
  ints->tree().setValue(openvdb::Coord(1, 1, 1), 7);
  write_grid(path("int.vdb"), ints);
  expect_input_error([&] { read_vdb(path("int.vdb")); }, {path("int.vdb"), "int32", "float"});

  auto empty = openvdb::FloatGrid::create(0.0f);
  empty->setName("density");
  write_grid(path("empty.vdb"), empty);
  expect_input_error([&] { read_vdb(path("empty.vdb")); }, {path("empty.vdb"), "empty"});

  // Dense boxes over 2^34 voxels, from metadata and from scattered voxels,
  // are refused before anything is allocated.
  auto huge = openvdb::FloatGrid::create(0.0f);
  huge->setName("density");
  huge->insertMeta("vplane_dims", openvdb::Vec3IMetadata(openvdb::Vec3i(4096, 4096, 4096)));
  write_grid(path("huge_meta.vdb"), huge);
  expect_input_error([&] { read_vdb(path("huge_meta.vdb")); }, {path("huge_meta.vdb"), "2^34"});
  auto spread = openvdb::FloatGrid::create(0.0f);
  spread->setName("density");
  spread->tree().setValue(openvdb::Coord(0, 0, 0), 1.0f);
  spread->tree().setValue(openvdb::Coord(1 << 20, 1 << 20, 1 << 20), 1.0f);
  write_grid(path("spread.vdb"), spread);
  expect_input_error([&] { read_vdb(path("spread.vdb")); }, {path("spread.vdb"), "2^34"});

  auto bad_meta = openvdb::FloatGrid::create(0.0f);
  bad_meta->setName("density");
  bad_meta->insertMeta("vplane_dims", openvdb::Vec3IMetadata(openvdb::Vec3i(4, 0, 4)));
  write_grid(path("bad_meta.vdb"), bad_meta);
  expect_input_error([&] { read_vdb(path("bad_meta.vdb")); }, {path("bad_meta.vdb"), "positive"});
}

TEST_F(VolumeIo, VdbGridNames) {
  write_vdb(path("a.vdb"), Volume(Dims{2, 2, 2}, 1.0f), "alpha");
  EXPECT_EQ(vdb_grid_names(path("a.vdb")), std::vector<std::string>{"alpha"});
  expect_input_error([&] { vdb_grid_names(path("nope.vdb")); }, {path("nope.vdb")});
}

// ---- .vdb structure check (datasets/vdb_check.h) -------------------------------

namespace {

std::string source_root() {
  if (const char* root = std::getenv("VPLANE_SOURCE_ROOT")) return root;
  return (fs::path(__FILE__).parent_path().parent_path()).string();
}

std::vector<unsigned char> file_bytes(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  return std::vector<unsigned char>(std::istreambuf_iterator<char>(in), {});
}

template <class T>
void put(std::vector<unsigned char>& bytes, std::size_t at, T value) {
  ASSERT_LE(at + sizeof(T), bytes.size());
  std::memcpy(bytes.data() + at, &value, sizeof(T));
}

template <class T>
T read_at(const std::vector<unsigned char>& bytes, std::size_t at) {
  T value{};
  if (at + sizeof(T) <= bytes.size()) std::memcpy(&value, bytes.data() + at, sizeof(T));
  return value;
}

std::size_t find_text(const std::vector<unsigned char>& bytes, const std::string& text) {
  const auto it = std::search(bytes.begin(), bytes.end(), text.begin(), text.end());
  return it == bytes.end() ? std::string::npos : static_cast<std::size_t>(it - bytes.begin());
}

void write_grids(const std::string& file, const openvdb::GridPtrVec& grids,
                 std::uint32_t compression = openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK) {
  openvdb::initialize();
  openvdb::io::File f(file);
  f.setCompression(compression);
  f.write(grids);
  f.close();
}

template <class GridT>
typename GridT::Ptr small_grid(const std::string& name, typename GridT::ValueType value) {
  auto g = GridT::create();
  g->setName(name);
  for (int i = 0; i < 40; ++i) g->tree().setValue(openvdb::Coord(i % 9, i / 9, i % 3), value);
  g->tree().setValue(openvdb::Coord(4100, 0, 0), value);  // a second root child
  return g;
}

}  // namespace

// Every file vplane and OpenVDB write passes, and reads back: write_vdb's
// files, each compression, half floats, other value types, instances, a
// frustum transform, a stream without grid offsets and the committed files.
TEST_F(VolumeIo, VdbCheckPassesWrittenFiles) {
  const Volume v = awkward_volume(Dims{20, 20, 20}, glm::dvec3(1.0));
  write_vdb(path("v.vdb"), v, "density", WriteOptions{air_value, "a description"});
  EXPECT_NO_THROW(check_vdb_file(path("v.vdb")));
  write_vdb(path("scaled.vdb"), Volume(Dims{3, 5, 7}, 2.0f, glm::dvec3(0.5, 1, 2)));
  EXPECT_NO_THROW(check_vdb_file(path("scaled.vdb")));
  write_vdb(path("air.vdb"), Volume(Dims{4, 4, 4}, air_value));
  EXPECT_NO_THROW(check_vdb_file(path("air.vdb")));

  using openvdb::io::COMPRESS_ACTIVE_MASK;
  using openvdb::io::COMPRESS_BLOSC;
  using openvdb::io::COMPRESS_ZIP;
  for (std::uint32_t c : {0u, std::uint32_t(COMPRESS_ZIP), std::uint32_t(COMPRESS_ACTIVE_MASK),
                          std::uint32_t(COMPRESS_ZIP | COMPRESS_ACTIVE_MASK),
                          std::uint32_t(COMPRESS_BLOSC), std::uint32_t(COMPRESS_BLOSC | COMPRESS_ACTIVE_MASK)}) {
    for (bool as_half : {false, true}) {
      SCOPED_TRACE("compression " + std::to_string(c) + (as_half ? ", half" : ""));
      auto g = small_grid<openvdb::FloatGrid>("density", 1.5f);
      g->setSaveFloatAsHalf(as_half);
      g->tree().setValueOff(openvdb::Coord(2, 2, 2), 7.0f);  // an inactive non-background value
      write_grids(path("c.vdb"), {g}, c);
      EXPECT_NO_THROW(check_vdb_file(path("c.vdb")));
      EXPECT_NO_THROW(read_vdb(path("c.vdb")));
    }
  }

  write_grids(path("types.vdb"),
              {small_grid<openvdb::DoubleGrid>("d", 2.0), small_grid<openvdb::Int32Grid>("i", 3),
               small_grid<openvdb::Int64Grid>("l", 4), small_grid<openvdb::Vec3SGrid>("s", openvdb::Vec3s(1, 2, 3)),
               small_grid<openvdb::Vec3DGrid>("vd", openvdb::Vec3d(1, 2, 3)),
               small_grid<openvdb::Vec3IGrid>("vi", openvdb::Vec3i(1, 2, 3)),
               small_grid<openvdb::FloatGrid>("density", 1.0f)});
  EXPECT_NO_THROW(check_vdb_file(path("types.vdb")));
  EXPECT_EQ(read_vdb(path("types.vdb")).dims(), (Dims{4101, 5, 3}));

  // An instance: a second grid sharing the first one's tree.
  auto base = small_grid<openvdb::FloatGrid>("density", 1.0f);
  auto copy = base->copyGrid();
  copy->setName("copy");
  copy->setTransform(openvdb::math::Transform::createFrustumTransform(
      openvdb::BBoxd(openvdb::Vec3d(0), openvdb::Vec3d(10)), 0.5, 2.0, 1.0));
  write_grids(path("instance.vdb"), {base, copy});
  EXPECT_NO_THROW(check_vdb_file(path("instance.vdb")));
  EXPECT_EQ(vdb_grid_names(path("instance.vdb")), (std::vector<std::string>{"density", "copy"}));

  // io::Stream writes no grid offsets.
  {
    std::ofstream out(path("stream.vdb"), std::ios::binary);
    openvdb::io::Stream(out).write(openvdb::GridCPtrVec{small_grid<openvdb::FloatGrid>("density", 1.0f)});
  }
  EXPECT_NO_THROW(check_vdb_file(path("stream.vdb")));
  EXPECT_EQ(read_vdb(path("stream.vdb")).dims(), (Dims{4101, 5, 3}));

  EXPECT_NO_THROW(check_vdb_file(source_root() + "/tests/data/int32_grid.vdb"));
  const std::string damaged = source_root() + "/tests/data/damaged_length.vdb";
  expect_input_error([&] { read_vdb(damaged); },
                     {damaged, "grid descriptor 1: instance parent name length 1885405184 exceeds"});

  auto bools = openvdb::BoolGrid::create(false);
  bools->setName("mask");
  bools->tree().setValue(openvdb::Coord(1, 2, 3), true);
  write_grids(path("bool.vdb"), {bools});
  expect_input_error([&] { check_vdb_file(path("bool.vdb")); },
                     {path("bool.vdb"), "grid 1 ('mask'): holds bool values; vplane reads float grids only"});
}

// A small valid file cut at every length: always an InputError that says so,
// never a crash and never another exception.
TEST_F(VolumeIo, VdbCheckRefusesEveryTruncation) {
  Volume v(Dims{3, 3, 3}, 1.0f);
  v.at(1, 1, 1) = air_value;
  write_vdb(path("full.vdb"), v);
  const auto bytes = file_bytes(path("full.vdb"));
  ASSERT_LT(bytes.size(), 16384u);  // mostly the two 4096-byte masks of the top node
  for (std::size_t cut = 0; cut < bytes.size(); ++cut) {
    SCOPED_TRACE("cut at " + std::to_string(cut));
    write_bytes("cut.vdb", std::vector<unsigned char>(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(cut)));
    expect_input_error([&] { read_vdb(path("cut.vdb")); }, {path("cut.vdb"), "truncated"});
  }
  EXPECT_NO_THROW(read_vdb(path("full.vdb")));
}

// Damaged fields are refused by name before OpenVDB sees them.
TEST_F(VolumeIo, VdbCheckNamesTheDamagedField) {
  write_vdb(path("ok.vdb"), Volume(Dims{4, 4, 4}, 1.0f));
  const auto ok = file_bytes(path("ok.vdb"));
  // Header: magic 8, version 4, library 4 + 4, offsets flag 1, UUID 36; then
  // the file metadata count, the grid count and the first descriptor.
  constexpr std::size_t grid_count = 61, name_length = 65;
  ASSERT_EQ(read_at<std::int32_t>(ok, grid_count), 1);
  ASSERT_EQ(read_at<std::uint32_t>(ok, name_length), 7u);  // "density"
  const std::size_t type_at = name_length + 4 + 7;
  const auto type_length = read_at<std::uint32_t>(ok, type_at);
  const std::size_t offsets = type_at + 4 + type_length + 4;  // after an empty instance parent
  const std::size_t dims_meta = find_text(ok, "vplane_dims");
  const std::size_t map = find_text(ok, "UniformScaleMap");
  ASSERT_NE(dims_meta, std::string::npos);
  ASSERT_NE(map, std::string::npos);
  const std::size_t topology = map + 15 + 120;  // the map's name and its five Vec3d
  ASSERT_EQ(read_at<std::int32_t>(ok, topology), 1);  // buffer count
  const auto block = static_cast<std::size_t>(read_at<std::int64_t>(ok, offsets + 8));
  ASSERT_EQ(read_at<std::uint8_t>(ok, block + 64), 0u);  // leaf: mask, flag, then the chunk size

  auto expect_damage = [&](const std::string& name, auto patch, const std::vector<std::string>& fragments) {
    SCOPED_TRACE(name);
    auto bytes = ok;
    patch(bytes);
    write_bytes(name, bytes);
    std::vector<std::string> all = {path(name)};
    all.insert(all.end(), fragments.begin(), fragments.end());
    expect_input_error([&] { check_vdb_file(path(name)); }, all);
    expect_input_error([&] { read_vdb(path(name)); }, all);
  };
  expect_damage("name.vdb", [&](auto& b) { put<std::uint32_t>(b, name_length, 1500000000u); },
                {"grid descriptor 1: name length 1500000000 exceeds the", "bytes left in the file"});
  expect_damage("count.vdb", [&](auto& b) { put<std::int32_t>(b, grid_count, 0x7fffffff); },
                {"grid count 2147483647"});
  expect_damage("negative.vdb", [&](auto& b) { put<std::int32_t>(b, grid_count, -1); },
                {"grid count -1 is negative"});
  expect_damage("end.vdb", [&](auto& b) { put<std::int64_t>(b, offsets + 16, std::int64_t(ok.size()) + 1000); },
                {"grid descriptor 1: end position", "outside the file"});
  expect_damage("block.vdb", [&](auto& b) { put<std::int64_t>(b, offsets + 8, std::int64_t(ok.size()) + 1000); },
                {"grid descriptor 1: block position"});
  expect_damage("gridpos.vdb", [&](auto& b) { put<std::int64_t>(b, offsets, 1 << 30); },
                {"grid descriptor 1: grid position 1073741824"});
  expect_damage("metasize.vdb", [&](auto& b) { put<std::uint32_t>(b, dims_meta + 11 + 4 + 5, 0x7fffffffu); },
                {"metadata 'vplane_dims' (vec3i): value size 2147483647 exceeds"});
  expect_damage("metafixed.vdb", [&](auto& b) { put<std::uint32_t>(b, dims_meta + 11 + 4 + 5, 8u); },
                {"metadata 'vplane_dims' (vec3i): value size 8 for a vec3i (expected 12)"});
  expect_damage("map.vdb", [&](auto& b) { b[map] = 'X'; }, {"unknown map type 'XniformScaleMap'"});
  expect_damage("children.vdb", [&](auto& b) { put<std::uint32_t>(b, topology + 12, 0xffffffffu); },
                {"root child count 4294967295", "block position"});
  expect_damage("tiles.vdb", [&](auto& b) { put<std::uint32_t>(b, topology + 8, 0x10000000u); },
                {"root tile count 268435456"});
  expect_damage("chunk.vdb", [&](auto& b) { put<std::int64_t>(b, block + 65, std::int64_t(1) << 40); },
                {"leaf buffer 1: chunk size 1099511627776 exceeds"});
  expect_damage("raw.vdb", [&](auto& b) { put<std::int64_t>(b, block + 65, -4); },
                {"leaf buffer 1: uncompressed chunk of 4 bytes for 256 bytes of values"});
  expect_damage("magic.vdb", [&](auto& b) { b[0] = 'X'; }, {"not an OpenVDB file"});
  expect_damage("version.vdb", [&](auto& b) { put<std::uint32_t>(b, 8, 300u); },
                {"file format version 300 is not supported"});
}

// OpenVDB reads half floats by the grid's metadata "is_saved_as_half_float",
// not by the descriptor's type suffix, and so does the check: without that
// entry a half-float file is damaged, and the check (not OpenVDB) says so.
TEST_F(VolumeIo, VdbCheckTakesHalfFloatsFromTheMetadata) {
  auto g = small_grid<openvdb::FloatGrid>("density", 1.5f);
  g->setSaveFloatAsHalf(true);
  write_grids(path("half.vdb"), {g}, openvdb::io::COMPRESS_ACTIVE_MASK);
  EXPECT_NO_THROW(read_vdb(path("half.vdb")));
  auto bytes = file_bytes(path("half.vdb"));
  const std::size_t at = find_text(bytes, "is_saved_as_half_float");
  ASSERT_NE(at, std::string::npos);
  bytes[at] = 'X';  // another name: full floats for OpenVDB
  write_bytes("renamed.vdb", bytes);
  try {
    read_vdb(path("renamed.vdb"));
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("grid 1 ('density')"), std::string::npos) << e.what();
  }
}

// ---- Raw + sidecar -----------------------------------------------------------

TEST_F(VolumeIo, RawF32RoundTripIsBitExactInBothByteOrders) {
  const Volume v = awkward_volume(Dims{17, 9, 6}, glm::dvec3(0.1, 0.2, 0.3));
  write_raw(path("le.raw"), v);
  write_raw(path("be.raw"), v, RawType::f32, Endian::big);
  expect_bit_equal(v, read_raw(path("le.raw")));
  expect_bit_equal(v, read_raw(path("be.raw.json")));  // either name of the pair
  EXPECT_EQ(fs::file_size(path("le.raw")), 17u * 9 * 6 * 4);
  EXPECT_EQ(files(), (std::vector<std::string>{"be.raw", "be.raw.json", "le.raw", "le.raw.json"}));
  // The big-endian file really is big-endian.
  std::ifstream in(path("be.raw"), std::ios::binary);
  unsigned char b[4];
  in.read(reinterpret_cast<char*>(b), 4);
  const std::uint32_t bits = std::bit_cast<std::uint32_t>(air_value);
  EXPECT_EQ(b[0], bits >> 24);
  EXPECT_EQ(b[3], bits & 0xff);
}

TEST_F(VolumeIo, RawIntegerTypesRoundTrip) {
  Volume v(Dims{3, 2, 2}, 0.0f, glm::dvec3(2.0));
  v.data() = {0, 1, 2, 100, 255, 7, 8, 9, 10, 11, 12, 13};
  for (RawType t : {RawType::u8, RawType::u16, RawType::i16})
    for (Endian e : {Endian::little, Endian::big}) {
      const std::string name = path(std::string(raw_type_name(t)) + (e == Endian::big ? "be" : "le") + ".raw");
      write_raw(name, v, t, e);
      EXPECT_EQ(read_raw_header(sidecar_path(name)).type, t);
      expect_bit_equal(v, read_raw(name));
    }
  v.at(0, 0, 0) = -1.0f;
  write_raw(path("i16.raw"), v, RawType::i16);
  expect_bit_equal(v, read_raw(path("i16.raw")));
}

TEST_F(VolumeIo, HandMadeRawFilesOfEveryType) {
  // 2x1x1 volumes, bytes written by hand.
  write_bytes("u8.raw", {0x00, 0xff});
  write_text("u8.raw.json", sidecar("[2, 1, 1]", "u8", "little"));
  write_bytes("u16le.raw", {0x34, 0x12, 0xff, 0xff});
  write_text("u16le.raw.json", sidecar("[2, 1, 1]", "u16", "little"));
  write_bytes("u16be.raw", {0x12, 0x34, 0x00, 0x01});
  write_text("u16be.raw.json", sidecar("[2, 1, 1]", "u16", "big"));
  write_bytes("i16le.raw", {0x18, 0xfc, 0xff, 0x7f});  // -1000, 32767
  write_text("i16le.raw.json", sidecar("[2, 1, 1]", "i16", "little"));
  write_bytes("i16be.raw", {0x80, 0x00, 0xff, 0xff});  // -32768, -1
  write_text("i16be.raw.json", sidecar("[2, 1, 1]", "i16", "big"));
  write_bytes("f32le.raw", {0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x7a, 0xc4});  // 1, -1000
  write_text("f32le.raw.json", sidecar("[2, 1, 1]", "f32", "little"));
  write_bytes("f32be.raw", {0x3f, 0x80, 0x00, 0x00, 0xc4, 0x7a, 0x00, 0x00});
  write_text("f32be.raw.json", sidecar("[2, 1, 1]", "f32", "big"));
  // Three header bytes before the payload.
  write_bytes("offset.raw", {0xde, 0xad, 0xbe, 0x05, 0x06});
  write_text("offset.raw.json", sidecar("[1, 2, 1]", "u8", "big", ", \"offset\": 3"));

  auto values = [&](const std::string& name) { return read_raw(path(name)).data(); };
  EXPECT_EQ(values("u8.raw"), (std::vector<float>{0, 255}));
  EXPECT_EQ(values("u16le.raw"), (std::vector<float>{0x1234, 65535}));
  EXPECT_EQ(values("u16be.raw"), (std::vector<float>{0x1234, 1}));
  EXPECT_EQ(values("i16le.raw"), (std::vector<float>{-1000, 32767}));
  EXPECT_EQ(values("i16be.raw"), (std::vector<float>{-32768, -1}));
  EXPECT_EQ(values("f32le.raw"), (std::vector<float>{1, -1000}));
  EXPECT_EQ(values("f32be.raw"), (std::vector<float>{1, -1000}));
  const Volume o = read_raw(path("offset.raw"));
  EXPECT_EQ(o.dims(), (Dims{1, 2, 1}));
  EXPECT_EQ(o.data(), (std::vector<float>{5, 6}));

  write_text("sp.raw.json",
             "{\"dims\": [2, 1, 1], \"type\": \"u8\", \"endian\": \"little\", \"spacing\": [0.5, 1, 3.25],"
             " \"description\": \"hand made\"}");
  write_bytes("sp.raw", {1, 2});
  EXPECT_EQ(read_raw(path("sp.raw")).spacing(), glm::dvec3(0.5, 1.0, 3.25));
  EXPECT_EQ(read_raw_header(path("sp.raw.json")).description, "hand made");
}

TEST_F(VolumeIo, RawBadInput) {
  const std::string raw = path("v.raw"), side = path("v.raw.json");
  auto with = [&](const std::string& json_text, std::size_t bytes) {
    write_text("v.raw.json", json_text);
    write_bytes("v.raw", std::vector<unsigned char>(bytes, 0));
  };
  auto expect_bad = [&](const std::vector<std::string>& fragments) {
    expect_input_error([&] { read_raw(raw); }, fragments);
  };

  expect_bad({raw, "no such file"});  // neither file
  write_bytes("v.raw", {0, 0});
  expect_bad({side, "no such file"});  // raw without sidecar
  fs::remove(raw);
  write_text("v.raw.json", sidecar("[2, 1, 1]", "u8", "little"));
  expect_bad({raw, "no such file"});  // sidecar without raw
  expect_input_error([&] { read_raw(side); }, {raw, "no such file"});

  with("{\"dims\": [2, 1, 1], \"type\": \"u8\",,}", 2);
  expect_bad({side, "malformed JSON", "line 1, column"});
  with("[1, 2]", 2);
  expect_bad({side, "object"});
  for (const char* field : {"dims", "type", "endian", "spacing"}) {
    nlohmann::json j = nlohmann::json::parse(sidecar("[2, 1, 1]", "u8", "little"));
    j.erase(field);
    with(j.dump(), 2);
    expect_bad({side, std::string("missing field '") + field + "'"});
  }
  with(sidecar("[2, 1]", "u8", "little"), 2);
  expect_bad({side, "'dims'"});
  with(sidecar("[2, 1, 1.5]", "u8", "little"), 2);
  expect_bad({side, "'dims'"});
  with(sidecar("\"2x1x1\"", "u8", "little"), 2);
  expect_bad({side, "'dims'"});
  with(sidecar("[2, 0, 1]", "u8", "little"), 2);
  expect_bad({side, "not all positive"});
  with(sidecar("[2, -1, 1]", "u8", "little"), 2);
  expect_bad({side, "not all positive"});
  with(sidecar("[1048576, 1048576, 1048576]", "u8", "little"), 2);
  expect_bad({side, "2^34"});
  with(sidecar("[18446744073709551615, 18446744073709551615, 2]", "u8", "little"), 2);
  expect_bad({side, "2^34"});
  with(sidecar("[131072, 131072, 1]", "u8", "little"), 2);  // exactly 2^34: allowed, but size wrong
  expect_bad({raw, "17179869184 bytes"});
  with(sidecar("[2, 1, 1]", "f64", "little"), 2);
  expect_bad({side, "unknown voxel type 'f64'"});
  with(sidecar("[2, 1, 1]", "u8", "middle"), 2);
  expect_bad({side, "unknown endianness 'middle'"});
  with("{\"dims\": [2, 1, 1], \"type\": 8, \"endian\": \"little\", \"spacing\": [1, 1, 1]}", 2);
  expect_bad({side, "'type'"});
  with("{\"dims\": [2, 1, 1], \"type\": \"u8\", \"endian\": \"little\", \"spacing\": [1, 0, 1]}", 2);
  expect_bad({side, "'spacing'"});
  with(sidecar("[2, 1, 1]", "u8", "little", ", \"offset\": -4"), 2);
  expect_bad({side, "'offset'"});
  with(sidecar("[2, 1, 1]", "u8", "little", ", \"spaceing\": 1"), 2);
  expect_bad({side, "unknown field 'spaceing'"});

  // Payload size: truncated, too long, header offset not accounted for.
  with(sidecar("[4, 3, 2]", "u16", "little"), 47);
  expect_bad({raw, "size is 47 bytes", "48 bytes"});
  with(sidecar("[4, 3, 2]", "u16", "little"), 49);
  expect_bad({raw, "size is 49 bytes", "48 bytes"});
  with(sidecar("[4, 3, 2]", "u16", "little", ", \"offset\": 16"), 48);
  expect_bad({raw, "size is 48 bytes", "16 header bytes", "64 bytes"});
  with(sidecar("[4, 3, 2]", "u16", "little", ", \"offset\": 18446744073709551615"), 48);
  expect_bad({raw, "size is 48 bytes"});
}

TEST_F(VolumeIo, LabelsRoundTrip) {
  LabelVolume l(Dims{3, 2, 1}, 0, glm::dvec3(1.5));
  l.data() = {0, 1, 2, 3, 6, 255};
  write_raw(path("l.raw"), l, "labels");
  const LabelVolume r = read_label_raw(path("l.raw"));
  EXPECT_EQ(r.dims(), l.dims());
  EXPECT_EQ(r.spacing(), l.spacing());
  EXPECT_EQ(r.data(), l.data());
  write_raw(path("f.raw"), Volume(Dims{1, 1, 1}, 1.0f));
  expect_input_error([&] { read_label_raw(path("f.raw")); }, {path("f.raw.json"), "u8"});
}

// ---- By extension --------------------------------------------------------------

TEST_F(VolumeIo, DispatchByExtension) {
  const Volume v = awkward_volume(Dims{10, 11, 12}, glm::dvec3(1.0));
  write_volume(path("a.vdb"), v);
  write_volume(path("a.raw"), v);
  expect_bit_equal(v, read_volume(path("a.vdb")));
  expect_bit_equal(v, read_volume(path("a.raw")));
  expect_bit_equal(v, read_volume(path("a.raw.json")));
  expect_input_error([&] { read_volume(path("a.nii")); }, {path("a.nii"), "no such file"});
  expect_input_error([&] { read_volume(path("a.png")); }, {path("a.png"), "unknown volume format"});
  expect_input_error([&] { write_volume(path("a.png"), v); }, {path("a.png"), "unknown output format"});
  expect_input_error([&] { write_volume(path("b.raw.json"), v); }, {path("b.raw.json")});
}

// ---- NIfTI (.nii, .nii.gz) -------------------------------------------------------

namespace {

// Voxel values every type holds exactly, and their bytes.
const std::vector<double> small_values = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};

template <class T>
std::vector<unsigned char> bytes_of(const std::vector<double>& values, bool big_endian) {
  std::vector<unsigned char> out;
  for (double d : values) {
    const T v = static_cast<T>(d);
    unsigned char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    if (big_endian) std::reverse(b, b + sizeof(T));
    out.insert(out.end(), b, b + sizeof(T));
  }
  return out;
}

std::vector<unsigned char> typed_bytes(const std::string& type, const std::vector<double>& values,
                                       bool big_endian) {
  if (type == "u8") return bytes_of<std::uint8_t>(values, big_endian);
  if (type == "i8") return bytes_of<std::int8_t>(values, big_endian);
  if (type == "u16") return bytes_of<std::uint16_t>(values, big_endian);
  if (type == "i16") return bytes_of<std::int16_t>(values, big_endian);
  if (type == "u32") return bytes_of<std::uint32_t>(values, big_endian);
  if (type == "i32") return bytes_of<std::int32_t>(values, big_endian);
  if (type == "f32") return bytes_of<float>(values, big_endian);
  return bytes_of<double>(values, big_endian);
}

int nifti_datatype(const std::string& type) {
  if (type == "u8") return DT_UINT8;
  if (type == "i8") return DT_INT8;
  if (type == "u16") return DT_UINT16;
  if (type == "i16") return DT_INT16;
  if (type == "u32") return DT_UINT32;
  if (type == "i32") return DT_INT32;
  if (type == "f32") return DT_FLOAT32;
  return DT_FLOAT64;
}

const std::vector<std::string> all_types = {"u8", "i8", "u16", "i16", "u32", "i32", "f32", "f64"};

// A NIfTI-1 header (nifticlib's struct) for a 3-D volume; tests change its
// fields before nifti_file writes it.
nifti_1_header nifti1_header(std::array<short, 3> dims, const std::string& type) {
  nifti_1_header h;
  std::memset(&h, 0, sizeof h);
  h.sizeof_hdr = 348;
  h.dim[0] = 3;
  for (int a = 0; a < 3; ++a) h.dim[a + 1] = dims[static_cast<std::size_t>(a)];
  for (int i = 4; i < 8; ++i) h.dim[i] = 1;
  h.datatype = static_cast<short>(nifti_datatype(type));
  h.bitpix = static_cast<short>(8 * typed_bytes(type, {0}, false).size());
  h.pixdim[0] = 1;
  h.pixdim[1] = 0.5f;
  h.pixdim[2] = 1.5f;
  h.pixdim[3] = 2.0f;
  h.vox_offset = 352;
  std::memcpy(h.magic, "n+1", 4);
  return h;
}

// header + 4 bytes of "no extensions" + payload, byte-swapped as a
// big-endian machine would write it when asked; gzip-compressed through
// znzlib for a .gz name.
void nifti_file(const std::string& file, nifti_1_header h, const std::vector<unsigned char>& payload,
                bool big_endian = false) {
  if (big_endian) nifti_swap_as_nifti1(&h);
  std::vector<unsigned char> bytes(sizeof h);
  std::memcpy(bytes.data(), &h, sizeof h);
  bytes.resize(bytes.size() + 4, 0);
  bytes.insert(bytes.end(), payload.begin(), payload.end());
  const bool gz = file.size() > 3 && file.substr(file.size() - 3) == ".gz";
  znzFile f = znzopen(file.c_str(), "wb", gz ? 1 : 0);
  ASSERT_FALSE(znz_isnull(f));
  ASSERT_EQ(znzwrite(bytes.data(), 1, bytes.size(), f), bytes.size());
  znzclose(f);
}

std::vector<unsigned char> read_all(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

TEST_F(VolumeIo, NiftiEveryTypeInBothByteOrders) {
  for (const auto& type : all_types)
    for (bool big : {false, true})
      for (const std::string ext : {".nii", ".nii.gz"}) {
        SCOPED_TRACE(type + (big ? " big endian " : " little endian ") + ext);
        const std::string file = path(type + (big ? "_be" : "_le") + ext);
        nifti_file(file, nifti1_header({3, 2, 2}, type), typed_bytes(type, small_values, big), big);
        const NiftiHeader h = read_nifti_header(file);
        EXPECT_EQ(h.version, 1);
        EXPECT_EQ(h.type, type);
        EXPECT_EQ(h.dims, (Dims{3, 2, 2}));
        EXPECT_EQ(h.volumes, 1);
        const Volume v = read_volume(file);
        ASSERT_EQ(v.dims(), (Dims{3, 2, 2}));
        EXPECT_EQ(v.spacing(), glm::dvec3(0.5, 1.5, 2.0));
        for (std::size_t i = 0; i < small_values.size(); ++i)
          EXPECT_EQ(v.data()[i], static_cast<float>(small_values[i])) << "voxel " << i;
        EXPECT_EQ(v.at(2, 1, 0), 5.0f);  // x fastest, then y, then z
        EXPECT_EQ(v.at(0, 0, 1), 6.0f);
      }
}

TEST_F(VolumeIo, NiftiExtremeValuesAndScaling) {
  auto h = nifti1_header({2, 2, 1}, "i16");
  nifti_file(path("min_max.nii"), h, typed_bytes("i16", {-32768, 32767, -1, 0}, false));
  EXPECT_EQ(read_nifti(path("min_max.nii")).data(), (std::vector<float>{-32768, 32767, -1, 0}));

  h.scl_slope = 2.0f;
  h.scl_inter = -1.0f;
  nifti_file(path("scaled.nii"), h, typed_bytes("i16", {-10, 0, 1, 100}, false));
  EXPECT_EQ(read_nifti_header(path("scaled.nii")).scl_slope, 2.0);
  EXPECT_EQ(read_nifti_header(path("scaled.nii")).scl_inter, -1.0);
  EXPECT_EQ(read_nifti(path("scaled.nii")).data(), (std::vector<float>{-21, -1, 1, 199}));

  h.scl_slope = 0;  // 0: no scaling, whatever scl_inter says
  h.scl_inter = 1000;
  nifti_file(path("unscaled.nii"), h, typed_bytes("i16", {-10, 0, 1, 100}, false));
  EXPECT_EQ(read_nifti(path("unscaled.nii")).data(), (std::vector<float>{-10, 0, 1, 100}));

  // u32 / i32 beyond 2^24 round to the nearest float; f64 beyond float's
  // range is Inf, which the non-finite policy sees.
  auto u = nifti1_header({2, 1, 1}, "u32");
  nifti_file(path("u32.nii"), u, typed_bytes("u32", {4294967295.0, 16777217.0}, false));
  EXPECT_EQ(read_nifti(path("u32.nii")).data(), (std::vector<float>{4294967296.0f, 16777216.0f}));
  auto d = nifti1_header({2, 1, 1}, "f64");
  nifti_file(path("f64.nii"), d, typed_bytes("f64", {1e300, 0.25}, false));
  expect_input_error([&] { read_nifti(path("f64.nii")); },
                     {path("f64.nii"), "1 non-finite voxel", "first at 0,0,0"});
  ReadOptions clamp;
  clamp.nonfinite = ReadOptions::NonFinite::clamp;
  EXPECT_EQ(read_volume(path("f64.nii"), clamp).data(), (std::vector<float>{0.25f, 0.25f}));
}

// A NIfTI-2 file (nifticlib's nifti_2_header): 64-bit dims, double pixdim.
std::vector<unsigned char> nifti2_bytes(std::array<std::int64_t, 3> dims, int datatype, int bitpix,
                                        const std::vector<unsigned char>& payload) {
  nifti_2_header h;
  std::memset(&h, 0, sizeof h);
  h.sizeof_hdr = 540;
  std::memcpy(h.magic, "n+2\0\r\n\032\n", 8);
  h.datatype = static_cast<short>(datatype);
  h.bitpix = static_cast<short>(bitpix);
  h.dim[0] = 3;
  for (int a = 0; a < 3; ++a) h.dim[a + 1] = dims[static_cast<std::size_t>(a)];
  for (int i = 4; i < 8; ++i) h.dim[i] = 1;
  h.pixdim[0] = 1;
  h.pixdim[1] = 0.8;
  h.pixdim[2] = 0.9;
  h.pixdim[3] = 3.0;
  h.vox_offset = 544;
  std::vector<unsigned char> bytes(sizeof h);
  std::memcpy(bytes.data(), &h, sizeof h);
  bytes.resize(bytes.size() + 4, 0);
  bytes.insert(bytes.end(), payload.begin(), payload.end());
  return bytes;
}

TEST_F(VolumeIo, NiftiWrittenByNifticlibAndNifti2) {
  std::vector<double> values(24);
  for (int i = 0; i < 24; ++i) values[static_cast<std::size_t>(i)] = 0.25 * i - 3.0;
  {
    // NIfTI-1 .nii.gz, written by nifticlib itself.
    const std::string file = path("lib.nii.gz");
    const std::int64_t dims[8] = {3, 4, 3, 2, 1, 1, 1, 1};
    nifti_image* nim = nifti_make_new_nim(dims, DT_FLOAT32, 1);
    ASSERT_NE(nim, nullptr);
    auto* data = static_cast<float*>(nim->data);
    for (int i = 0; i < 24; ++i) data[i] = static_cast<float>(values[static_cast<std::size_t>(i)]);
    nim->pixdim[1] = nim->dx = 0.8;
    nim->pixdim[2] = nim->dy = 0.9;
    nim->pixdim[3] = nim->dz = 3.0;
    ASSERT_EQ(nifti_set_filenames(nim, file.c_str(), 0, 1), 0);
    nifti_image_write(nim);
    nifti_image_free(nim);
  }
  write_bytes("v2.nii", nifti2_bytes({4, 3, 2}, DT_FLOAT64, 64, typed_bytes("f64", values, false)));
  for (const std::string name : {"lib.nii.gz", "v2.nii"}) {
    SCOPED_TRACE(name);
    const NiftiHeader h = read_nifti_header(path(name));
    EXPECT_EQ(h.version, name == "v2.nii" ? 2 : 1);
    EXPECT_EQ(h.type, name == "v2.nii" ? "f64" : "f32");
    const Volume v = read_volume(path(name));
    ASSERT_EQ(v.dims(), (Dims{4, 3, 2}));
    EXPECT_NEAR(v.spacing().x, 0.8, 1e-6);
    EXPECT_NEAR(v.spacing().y, 0.9, 1e-6);
    EXPECT_EQ(v.spacing().z, 3.0);
    for (std::size_t i = 0; i < 24; ++i) EXPECT_EQ(v.data()[i], static_cast<float>(values[i]));
  }
}

TEST_F(VolumeIo, NiftiFourDimensionsGiveTheFirstVolume) {
  auto h = nifti1_header({2, 2, 1}, "u8");
  h.dim[0] = 4;
  h.dim[4] = 3;
  nifti_file(path("t3.nii"), h, typed_bytes("u8", {1, 2, 3, 4, 11, 12, 13, 14, 21, 22, 23, 24}, false));
  EXPECT_EQ(read_nifti_header(path("t3.nii")).volumes, 3);
  EXPECT_EQ(read_volume(path("t3.nii")).data(), (std::vector<float>{1, 2, 3, 4}));

  // A 2-D image is one slice; pixdim past dim[0] is ignored.
  auto flat = nifti1_header({3, 2, 7}, "u8");
  flat.dim[0] = 2;
  flat.pixdim[3] = 0;
  nifti_file(path("flat.nii"), flat, typed_bytes("u8", {1, 2, 3, 4, 5, 6}, false));
  const Volume v = read_volume(path("flat.nii"));
  EXPECT_EQ(v.dims(), (Dims{3, 2, 1}));
  EXPECT_EQ(v.spacing(), glm::dvec3(0.5, 1.5, 1.0));

  // A negative pixdim (a flip in old files) gives its magnitude.
  auto neg = nifti1_header({2, 1, 1}, "u8");
  neg.pixdim[1] = -0.75f;
  nifti_file(path("neg.nii"), neg, typed_bytes("u8", {1, 2}, false));
  EXPECT_EQ(read_volume(path("neg.nii")).spacing().x, 0.75);
}

TEST_F(VolumeIo, NiftiBadInput) {
  const auto good = nifti1_header({3, 2, 2}, "i16");
  const auto payload = typed_bytes("i16", small_values, false);
  nifti_file(path("good.nii"), good, payload);
  const auto bytes = read_all(path("good.nii"));
  auto expect_bad = [&](const std::string& name, const std::vector<std::string>& fragments) {
    SCOPED_TRACE(name);
    std::vector<std::string> all{path(name)};
    all.insert(all.end(), fragments.begin(), fragments.end());
    expect_input_error([&] { read_volume(path(name)); }, all);
    expect_input_error([&] { precheck_volume(path(name)); }, all);
  };
  auto with = [&](const std::string& name, const std::function<void(nifti_1_header&)>& change) {
    auto h = good;
    change(h);
    nifti_file(path(name), h, payload);
  };

  expect_bad("missing.nii", {"no such file"});
  write_bytes("empty.nii", {});
  expect_bad("empty.nii", {"empty file"});
  write_bytes("tiny.nii", {0x5c, 0x01});
  expect_bad("tiny.nii", {"truncated", "2 bytes"});
  write_text("text.nii", "this is not a NIfTI file at all, but long enough to be read as one......");
  expect_bad("text.nii", {"not a NIfTI file", "expected 348"});
  write_bytes("short_header.nii", std::vector<unsigned char>(bytes.begin(), bytes.begin() + 200));
  expect_bad("short_header.nii", {"truncated header", "200 of 348"});
  write_bytes("short_data.nii", std::vector<unsigned char>(bytes.begin(), bytes.end() - 3));
  expect_bad("short_data.nii", {"truncated", "the file is 373 bytes", "i16 3x2x2 voxels after 352 header bytes = 376 bytes"});
  with("magic.nii", [](auto& h) { std::memcpy(h.magic, "xyz", 4); });
  expect_bad("magic.nii", {"no NIfTI-1 magic", "ANALYZE"});
  with("pair.nii", [](auto& h) { std::memcpy(h.magic, "ni1", 4); });
  expect_bad("pair.nii", {".hdr/.img pair"});
  with("complex.nii", [](auto& h) { h.datatype = DT_COMPLEX64; });
  expect_bad("complex.nii", {"datatype", "COMPLEX64", "not supported"});
  with("rgb.nii", [](auto& h) { h.datatype = DT_RGB24; });
  expect_bad("rgb.nii", {"datatype", "RGB24", "not supported"});
  with("int64.nii", [](auto& h) { h.datatype = DT_INT64; });
  expect_bad("int64.nii", {"INT64", "not supported"});
  with("unknown_type.nii", [](auto& h) { h.datatype = 3; });
  expect_bad("unknown_type.nii", {"(3) is not supported"});
  with("dim0.nii", [](auto& h) { h.dim[0] = 0; });
  expect_bad("dim0.nii", {"dim[0] is 0"});
  with("dim8.nii", [](auto& h) { h.dim[0] = 8; });
  expect_bad("dim8.nii", {"dim[0] is 8"});
  with("zero_dim.nii", [](auto& h) { h.dim[2] = 0; });
  expect_bad("zero_dim.nii", {"dim[2] is 0", "positive"});
  with("negative_dim.nii", [](auto& h) { h.dim[1] = -3; });
  expect_bad("negative_dim.nii", {"dim[1] is -3"});
  with("zero_t.nii", [](auto& h) { h.dim[0] = 4; h.dim[4] = 0; });
  expect_bad("zero_t.nii", {"dim[4] is 0"});
  with("huge.nii", [](auto& h) { h.dim[1] = h.dim[2] = h.dim[3] = 32767; });
  expect_bad("huge.nii", {"32767x32767x32767", "2^34"});
  with("nan_pixdim.nii", [](auto& h) { h.pixdim[2] = std::numeric_limits<float>::quiet_NaN(); });
  expect_bad("nan_pixdim.nii", {"pixdim[2] is nan"});
  with("inf_pixdim.nii", [](auto& h) { h.pixdim[1] = inf_f; });
  expect_bad("inf_pixdim.nii", {"pixdim[1] is inf"});
  with("zero_pixdim.nii", [](auto& h) { h.pixdim[3] = 0; });
  expect_bad("zero_pixdim.nii", {"pixdim[3] is 0"});
  with("nan_slope.nii", [](auto& h) { h.scl_slope = std::numeric_limits<float>::quiet_NaN(); });
  expect_bad("nan_slope.nii", {"scl_slope is nan"});
  with("inf_inter.nii", [](auto& h) { h.scl_slope = 1; h.scl_inter = -inf_f; });
  expect_bad("inf_inter.nii", {"scl_inter is -inf"});
  with("neg_offset.nii", [](auto& h) { h.vox_offset = -4; });
  expect_bad("neg_offset.nii", {"vox_offset is -4"});
  with("far_offset.nii", [](auto& h) { h.vox_offset = 1e9f; });
  expect_bad("far_offset.nii", {"truncated", "after 1000000000 header bytes"});

  // Compressed: the size is known only once the data are read.
  nifti_file(path("good.nii.gz"), good, payload);
  const auto gz = read_all(path("good.nii.gz"));
  write_bytes("short.nii.gz", std::vector<unsigned char>(gz.begin(), gz.begin() + static_cast<long>(gz.size()) - 20));
  expect_input_error([&] { read_volume(path("short.nii.gz")); },
                     {path("short.nii.gz"), "truncated or corrupt compressed data", "of 24 bytes"});
  auto big_gz = good;
  big_gz.dim[3] = 20;
  nifti_file(path("short_data.nii.gz"), big_gz, payload);
  expect_input_error([&] { read_volume(path("short_data.nii.gz")); },
                     {path("short_data.nii.gz"), "the voxels end after 24 of 240 bytes"});
  write_bytes("headless.nii.gz", std::vector<unsigned char>(gz.begin(), gz.begin() + 12));
  expect_bad("headless.nii.gz", {"NIfTI header"});

  // NIfTI-2: 64-bit dims that overflow any product.
  write_bytes("v2_huge.nii", nifti2_bytes({std::int64_t{1} << 40, std::int64_t{1} << 40, std::int64_t{1} << 40},
                                          DT_UINT8, 8, {1, 2, 3}));
  expect_bad("v2_huge.nii", {"exceed the limit of 2^34 voxels"});

  // The memory limit applies before anything is allocated.
  // (compressed: no file size to check first).
  with("big.nii", [](auto& h) { h.dim[1] = h.dim[2] = 2000; h.dim[3] = 1000; });
  expect_bad("big.nii", {"truncated", "= 8000000352 bytes"});
  auto big = good;
  big.dim[1] = big.dim[2] = 2000;
  big.dim[3] = 1000;
  nifti_file(path("big.nii.gz"), big, payload);
  set_memory_limit(std::size_t{1} << 30);
  expect_bad("big.nii.gz", {"needs", "memory limit"});
  set_memory_limit(0);
}

// ---- NRRD (.nrrd, .nhdr) ---------------------------------------------------------

namespace {

std::string nrrd_type_name(const std::string& type) {
  if (type == "u8") return "uchar";
  if (type == "i8") return "signed char";
  if (type == "u16") return "ushort";
  if (type == "i16") return "short";
  if (type == "u32") return "uint";
  if (type == "i32") return "int";
  if (type == "f32") return "float";
  return "double";
}

}  // namespace

TEST_F(VolumeIo, NrrdEveryTypeAndEncoding) {
  for (const auto& type : all_types)
    for (bool big : {false, true}) {
      SCOPED_TRACE(type + (big ? " big" : " little"));
      const std::string file = path(type + (big ? "_be" : "_le") + ".nrrd");
      const std::string header = "NRRD0004\ntype: " + nrrd_type_name(type) +
                                 "\ndimension: 3\nsizes: 3 2 2\nspacings: 0.5 1.5 2\nencoding: raw\n"
                                 "endian: " + (big ? "big" : "little") + "\n\n";
      auto bytes = std::vector<unsigned char>(header.begin(), header.end());
      const auto data = typed_bytes(type, small_values, big);
      bytes.insert(bytes.end(), data.begin(), data.end());
      write_bytes(type + (big ? "_be" : "_le") + ".nrrd", bytes);
      const NrrdHeader h = read_nrrd_header(file);
      EXPECT_EQ(h.type, type);
      EXPECT_EQ(h.encoding, "raw");
      EXPECT_EQ(h.endian, type == "u8" || type == "i8" ? "" : big ? "big" : "little");
      const Volume v = read_volume(file);
      ASSERT_EQ(v.dims(), (Dims{3, 2, 2}));
      EXPECT_EQ(v.spacing(), glm::dvec3(0.5, 1.5, 2.0));
      for (std::size_t i = 0; i < small_values.size(); ++i)
        EXPECT_EQ(v.data()[i], static_cast<float>(small_values[i])) << "voxel " << i;
    }

  // ASCII encoding, space directions (spacing is their length), an unknown
  // spacing ("nan": one unit).
  write_text("ascii.nrrd",
             "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 1\nencoding: ascii\nspace: RAS\n"
             "space directions: (0,-0.6,0) (0.8,0,0) (0,0,3)\nspace origin: (10,20,30)\n\n"
             "1.5 -2 1e30 0\n");
  Volume a = read_volume(path("ascii.nrrd"));
  EXPECT_EQ(a.data(), (std::vector<float>{1.5f, -2.0f, 1e30f, 0.0f}));
  EXPECT_NEAR(a.spacing().x, 0.6, 1e-12);
  EXPECT_NEAR(a.spacing().y, 0.8, 1e-12);
  EXPECT_EQ(a.spacing().z, 3.0);
  write_text("nan_spacing.nrrd",
             "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 1 1\nspacings: nan -2 1\nencoding: ascii\n\n1 2\n");
  EXPECT_EQ(read_volume(path("nan_spacing.nrrd")).spacing(), glm::dvec3(1.0, 2.0, 1.0));
  // Two axes: one slice; a fourth axis of size 1 is dropped.
  write_text("two.nrrd", "NRRD0004\ntype: uchar\ndimension: 2\nsizes: 2 3\nencoding: ascii\n\n1 2 3 4 5 6\n");
  EXPECT_EQ(read_volume(path("two.nrrd")).dims(), (Dims{2, 3, 1}));
  write_text("four.nrrd", "NRRD0004\ntype: uchar\ndimension: 4\nsizes: 2 1 1 1\nencoding: ascii\n\n1 2\n");
  EXPECT_EQ(read_volume(path("four.nrrd")).dims(), (Dims{2, 1, 1}));

  // Detached data (.nhdr) and gzip, both written by teem.
  std::vector<std::int16_t> values(24);
  for (int i = 0; i < 24; ++i) values[static_cast<std::size_t>(i)] = static_cast<std::int16_t>(i * 100 - 1000);
  Nrrd* n = nrrdNew();
  ASSERT_EQ(nrrdWrap_va(n, values.data(), nrrdTypeShort, 3, std::size_t{4}, std::size_t{3}, std::size_t{2}), 0);
  nrrdAxisInfoSet_va(n, nrrdAxisInfoSpacing, 0.25, 0.5, 4.0);
  for (const std::string name : {"teem.nhdr", "teem_gz.nrrd"}) {
    NrrdIoState* nio = nrrdIoStateNew();
    if (name == "teem_gz.nrrd") nio->encoding = nrrdEncodingGzip;
    ASSERT_EQ(nrrdSave(path(name).c_str(), n, nio), 0) << name;
    nrrdIoStateNix(nio);
    const Volume v = read_volume(path(name));
    ASSERT_EQ(v.dims(), (Dims{4, 3, 2})) << name;
    EXPECT_EQ(v.spacing(), glm::dvec3(0.25, 0.5, 4.0));
    for (int i = 0; i < 24; ++i) EXPECT_EQ(v.data()[static_cast<std::size_t>(i)], static_cast<float>(i * 100 - 1000));
  }
  nrrdNix(n);
  const NrrdHeader d = read_nrrd_header(path("teem.nhdr"));
  ASSERT_EQ(d.data_files.size(), 1u);
  EXPECT_EQ(fs::path(d.data_files[0]).filename(), "teem.raw");
  EXPECT_EQ(read_nrrd_header(path("teem_gz.nrrd")).encoding, "gzip");
}

TEST_F(VolumeIo, NrrdBadInput) {
  auto expect_bad = [&](const std::string& name, const std::vector<std::string>& fragments) {
    SCOPED_TRACE(name);
    std::vector<std::string> all{path(name)};
    all.insert(all.end(), fragments.begin(), fragments.end());
    expect_input_error([&] { read_volume(path(name)); }, all);
    expect_input_error([&] { precheck_volume(path(name)); }, all);
  };
  auto header = [](std::string fields) {
    while (!fields.empty() && fields.back() == '\n') fields.pop_back();
    return "NRRD0004\n" + fields + "\nencoding: raw\nendian: little\n\n";
  };
  auto bad_header = [&](const std::string& name, const std::string& fields,
                        const std::vector<std::string>& fragments) {
    write_text(name, header(fields) + std::string(48, '\0'));
    expect_bad(name, fragments);
  };
  const std::string dims = "dimension: 3\nsizes: 4 3 2\n";

  expect_bad("missing.nrrd", {"no such file"});
  write_text("empty.nrrd", "");
  expect_bad("empty.nrrd", {"not a NRRD file (it does not start with NRRD000"});
  write_text("magic.nrrd", "NRRX0004\ntype: short\n");
  expect_bad("magic.nrrd", {"not a NRRD file (it does not start with NRRD000"});
  write_text("pgm.nrrd", "P5\n2 2\n255\n\x01\x02\x03\x04");
  expect_bad("pgm.nrrd", {"not a NRRD file (it does not start with NRRD000"});
  bad_header("field.nrrd", "type: short\n" + dims + "spaceings: 1 1 1", {"\"spaceings\""});
  bad_header("complex.nrrd", "type: complex\n" + dims, {"couldn't parse type \"complex\""});
  bad_header("llong.nrrd", "type: long long\n" + dims, {"type 'long long int' is not supported"});
  bad_header("block.nrrd", "type: block\nblock size: 2\n" + dims, {"type 'block' is not supported"});
  bad_header("zero.nrrd", "type: short\ndimension: 3\nsizes: 4 0 2", {"axis 1 size is zero", "sizes info |4 0 2|"});
  bad_header("negative.nrrd", "type: short\ndimension: 3\nsizes: 4 -3 2", {"sizes info |4 -3 2|"});
  bad_header("huge.nrrd", "type: short\ndimension: 3\nsizes: 400000 400000 400000",
             {"sizes 400000 400000 400000 exceed the limit of 2^34 voxels"});
  bad_header("overflow.nrrd", "type: short\ndimension: 3\nsizes: 4000000000 4000000000 4000000000",
             {"too large"});
  bad_header("four.nrrd", "type: short\ndimension: 4\nsizes: 2 2 3 2", {"4-D NRRD (sizes 2 2 3 2)"});
  bad_header("inf_spacing.nrrd", "type: short\n" + dims + "spacings: inf 1 1", {"axis 0 spacing (inf) invalid"});
  bad_header("zero_spacing.nrrd", "type: short\n" + dims + "spacings: 1 0 1", {"axis 1 spacing (0) invalid"});
  bad_header("inf_direction.nrrd",
             "type: short\n" + dims + "space: RAS\nspace directions: (inf,0,0) (0,1,0) (0,0,1)",
             {"space directions info"});
  bad_header("zero_direction.nrrd",
             "type: short\n" + dims + "space: RAS\nspace directions: (0,0,0) (0,1,0) (0,0,1)",
             {"axis 0 space direction has length 0"});
  write_text("short.nrrd", header("type: short\n" + dims) + std::string(10, '\0'));
  expect_input_error([&] { read_volume(path("short.nrrd")); }, {path("short.nrrd"), "fread got only 5"});
  {
    std::string t = "NRRD0004\ntype: short\n" + dims + "encoding: gzip\nendian: little\n\ngarbage";
    write_text("bad_gz.nrrd", t);
    expect_input_error([&] { read_volume(path("bad_gz.nrrd")); }, {path("bad_gz.nrrd"), "NRRD:"});
  }
  write_text("detached.nhdr", "NRRD0004\ntype: short\n" + dims + "encoding: raw\nendian: little\ndata file: nothere.raw\n");
  expect_bad("detached.nhdr", {"nothere.raw"});
  write_text("device.nhdr", "NRRD0004\ntype: short\n" + dims + "encoding: raw\nendian: little\ndata file: /dev/zero\n");
  expect_bad("device.nhdr", {"data file '/dev/zero' is not a regular file"});
  write_text("ascii_short.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 1\nencoding: ascii\n\n1 2 nope\n");
  expect_input_error([&] { read_volume(path("ascii_short.nrrd")); }, {path("ascii_short.nrrd"), "NRRD:"});
  write_text("nan_values.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 1 1\nencoding: ascii\n\nnan 1\n");
  expect_input_error([&] { read_volume(path("nan_values.nrrd")); },
                     {path("nan_values.nrrd"), "1 non-finite voxel"});

  // Raw data shorter than the sizes say: refused before teem allocates.
  bad_header("big.nrrd", "type: short\ndimension: 3\nsizes: 2000 2000 1000",
             {"the file is", "i16 2000x2000x1000 voxels = 8000000000 bytes of raw data"});
  write_text("big.nhdr", "NRRD0004\ntype: short\ndimension: 3\nsizes: 2000 2000 1000\nencoding: raw\n"
                         "endian: little\ndata file: big.nrrd\n");
  expect_bad("big.nhdr", {"the data file is", "8000000000 bytes of raw data"});
  write_text("big_gz.nrrd", "NRRD0004\ntype: short\ndimension: 3\nsizes: 2000 2000 1000\nencoding: gzip\n"
                            "endian: little\n\n");
  set_memory_limit(std::size_t{1} << 30);
  expect_bad("big_gz.nrrd", {"needs", "memory limit"});
  set_memory_limit(0);
}

TEST_F(VolumeIo, NiftiAndNrrdAreReadOnly) {
  const Volume v(Dims{2, 2, 2}, 1.0f);
  for (const std::string name : {"a.nii", "a.nii.gz", "a.nrrd", "a.nhdr"}) {
    expect_input_error([&] { write_volume(path(name), v); }, {path(name), "does not write them"});
    expect_input_error([&] { output_volume_format(path(name)); }, {path(name), "does not write them"});
  }
  EXPECT_EQ(volume_format("x.NII.GZ"), VolumeFormat::nifti);
  EXPECT_EQ(volume_format("x.nhdr"), VolumeFormat::nrrd);
  EXPECT_TRUE(files().empty());
}

// ---- Non-finite voxels -------------------------------------------------------

TEST_F(VolumeIo, NonFinitePolicies) {
  Volume v(Dims{4, 3, 2}, 10.0f);
  v.at(1, 2, 0) = nan_f;
  v.at(2, 0, 1) = inf_f;
  v.at(3, 0, 1) = -inf_f;
  v.at(0, 0, 0) = -50.0f;
  v.at(3, 2, 1) = 70.0f;
  write_raw(path("n.raw"), v);
  write_vdb(path("n.vdb"), v);

  for (const std::string& file : {path("n.raw"), path("n.vdb")}) {
    expect_input_error([&] { read_volume(file); },
                       {file, "3 non-finite voxels", "first at 1,2,0", "--nonfinite=zero|clamp"});

    std::size_t mapped = 99;
    ReadOptions zero;
    zero.nonfinite = ReadOptions::NonFinite::zero;
    zero.mapped = &mapped;
    const Volume z = read_volume(file, zero);
    EXPECT_EQ(mapped, 3u);
    EXPECT_EQ(z.at(1, 2, 0), air_value);
    EXPECT_EQ(z.at(2, 0, 1), air_value);
    EXPECT_EQ(z.at(3, 0, 1), air_value);
    EXPECT_EQ(z.at(0, 1, 0), 10.0f);

    ReadOptions clamp;
    clamp.nonfinite = ReadOptions::NonFinite::clamp;
    clamp.background = -7.0f;
    const Volume c = read_volume(file, clamp);
    EXPECT_EQ(c.at(1, 2, 0), -7.0f);  // NaN -> background
    EXPECT_EQ(c.at(2, 0, 1), 70.0f);  // +Inf -> largest finite value
    EXPECT_EQ(c.at(3, 0, 1), -50.0f); // -Inf -> smallest finite value
  }

  // Nothing finite to clamp to: everything becomes background.
  write_raw(path("allnan.raw"), Volume(Dims{2, 1, 1}, inf_f));
  ReadOptions clamp;
  clamp.nonfinite = ReadOptions::NonFinite::clamp;
  EXPECT_EQ(read_raw(path("allnan.raw"), clamp).data(), (std::vector<float>{air_value, air_value}));
  expect_input_error([&] { read_raw(path("allnan.raw")); }, {"2 non-finite voxels", "first at 0,0,0"});

  EXPECT_EQ(nonfinite_from_name("zero"), ReadOptions::NonFinite::zero);
  EXPECT_EQ(nonfinite_from_name("clamp"), ReadOptions::NonFinite::clamp);
  EXPECT_EQ(nonfinite_from_name("reject"), ReadOptions::NonFinite::reject);
  EXPECT_FALSE(nonfinite_from_name("ignore"));
}

// ---- Crash-safe writing --------------------------------------------------------

TEST_F(VolumeIo, FailedWritesLeaveNothingBehind) {
  const Volume v = awkward_volume(Dims{8, 8, 8}, glm::dvec3(1.0));
  const std::string nodir = path("no/such/dir/v.vdb");
  expect_input_error([&] { write_vdb(nodir, v); }, {nodir, "does not exist"});
  expect_input_error([&] { write_raw(path("no/such/dir/v.raw"), v); }, {path("no/such/dir/v.raw")});
  expect_input_error([&] { write_raw(dir_.string(), v); }, {dir_.string()});
  EXPECT_TRUE(files().empty());

  // A value that does not fit u8 near the end: the writer throws after most
  // of the payload went to the temporary file.
  Volume bad(Dims{300, 300, 2}, 1.0f);
  bad.data().back() = 256.0f;
  expect_input_error([&] { write_raw(path("bad.raw"), bad, RawType::u8); },
                     {path("bad.raw"), "299,299,1", "does not fit u8"});
  EXPECT_TRUE(files().empty());

  // A writer that throws midway does not replace an existing file.
  write_file_atomically(path("keep.txt"), [](std::ostream& out) { out << "old"; });
  EXPECT_THROW(write_file_atomically(path("keep.txt"),
                                     [](std::ostream& out) {
                                       out << "new, half written";
                                       throw std::runtime_error("disk on fire");
                                     }),
               std::runtime_error);
  EXPECT_EQ(files(), std::vector<std::string>{"keep.txt"});
  std::ifstream in(path("keep.txt"));
  std::string text;
  std::getline(in, text);
  EXPECT_EQ(text, "old");

  // Same for writers that need a file name (the .vdb path).
  EXPECT_THROW(write_path_atomically(path("x.vdb"),
                                     [](const std::string& temp) {
                                       std::ofstream(temp) << "partial";
                                       throw std::runtime_error("interrupted");
                                     }),
               std::runtime_error);
  EXPECT_EQ(files(), std::vector<std::string>{"keep.txt"});

  // An existing .vdb survives a failed overwrite.
  write_vdb(path("v.vdb"), v);
  Volume broken(Dims{2, 2, 2}, 1.0f, glm::dvec3(0.0));  // zero spacing: refused
  expect_input_error([&] { write_vdb(path("v.vdb"), broken); }, {path("v.vdb"), "spacing"});
  expect_bit_equal(v, read_vdb(path("v.vdb")));
  EXPECT_EQ(files(), (std::vector<std::string>{"keep.txt", "v.vdb"}));
}
