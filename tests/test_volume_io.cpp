// Volume files: bit-exact round trips (.vdb, raw), hand-made raw files of
// every voxel type and byte order, every bad-input case (InputError naming
// the file), the non-finite policies and crash-safe writing.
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

#include "datasets/atomic_file.h"
#include "datasets/error.h"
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
  expect_input_error([&] { read_volume(path("a.nii")); }, {path("a.nii"), "unknown volume format"});
  expect_input_error([&] { write_volume(path("a.png"), v); }, {path("a.png"), "unknown volume format"});
  expect_input_error([&] { write_volume(path("b.raw.json"), v); }, {path("b.raw.json")});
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
