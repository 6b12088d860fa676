// Volume files: OpenVDB grids and raw voxels with a JSON sidecar. Readers
// treat every file as untrusted input (sizes, types, values are checked and
// reported as InputError naming the file); writers go through AtomicFile.
#include "datasets/volume_io.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <sstream>

#include <nlohmann/json.hpp>
#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/io/Stream.h>
#include <openvdb/tools/Dense.h>


#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/vdb_check.h"

namespace vplane::datasets {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// openvdb::initialize() registers the grid and metadata types; it must run
// before any file is touched. Tests and commands may call from several
// threads, hence call_once.
void init_openvdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

bool ends_with(std::string_view s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.substr(s.size() - suffix.size()) == suffix;
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string plural(std::uint64_t n, const std::string& word) {
  return std::to_string(n) + " " + word + (n == 1 ? "" : "s");
}

void check_readable(const std::string& path) {
  std::error_code ec;
  const auto st = fs::status(path, ec);
  if (!fs::exists(st)) throw InputError(path, "no such file");
  if (fs::is_directory(st)) throw InputError(path, "is a directory, not a file");
}

// Positive on every axis and at most max_voxels in total, checked by
// division so that the product itself can never overflow. `shown` is how the
// dims appear in the file, when that differs from d (saturated values).
void check_dims(const std::string& where, const Dims& d, const std::string& what,
                const std::string& shown = {}) {
  const std::string text = shown.empty() ? to_string(d) : shown;
  if (d.x <= 0 || d.y <= 0 || d.z <= 0)
    throw InputError(where, what + " " + text + " are not all positive");
  if (d.x > max_voxels || d.y > max_voxels / d.x || d.z > max_voxels / (d.x * d.y))
    throw InputError(where, what + " " + text + " exceed the limit of 2^34 voxels");
}

std::string coords_of(const Dims& d, std::size_t i) {
  const auto n = static_cast<std::int64_t>(i);
  return std::to_string(n % d.x) + "," + std::to_string((n / d.x) % d.y) + "," +
         std::to_string(n / (d.x * d.y));
}

// The --nonfinite policy, applied after a volume is decoded (both formats).
void apply_nonfinite(const std::string& path, Volume& v, const ReadOptions& o) {
  if (o.mapped) *o.mapped = 0;
  std::size_t count = 0, first = 0;
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  const auto& data = v.data();
  for (std::size_t i = 0; i < data.size(); ++i) {
    const float f = data[i];
    if (!std::isfinite(f)) {
      if (count++ == 0) first = i;
    } else {
      lo = std::min(lo, f);
      hi = std::max(hi, f);
    }
  }
  if (count == 0) return;
  if (o.nonfinite == ReadOptions::NonFinite::reject)
    throw InputError(path, plural(count, "non-finite voxel") + " (first at " +
                               coords_of(v.dims(), first) +
                               "); use --nonfinite=zero|clamp to map them");
  const bool clamp = o.nonfinite == ReadOptions::NonFinite::clamp;
  // A volume without any finite voxel has no range to clamp to.
  const float pos = clamp && std::isfinite(hi) ? hi : o.background;
  const float neg = clamp && std::isfinite(lo) ? lo : o.background;
  for (float& f : v.data()) {
    if (std::isnan(f))
      f = o.background;
    else if (std::isinf(f))
      f = f > 0 ? pos : neg;
  }
  if (o.mapped) *o.mapped = count;
}

// nlohmann's what() starts with "[json.exception.parse_error.101] "; the
// rest ("parse error at line 3, column 5: ...") is what a user needs.
std::string json_error_text(const std::exception& e) {
  std::string s = e.what();
  if (!s.empty() && s[0] == '[') {
    if (auto p = s.find("] "); p != std::string::npos) s = s.substr(p + 2);
  }
  return s;
}

std::string short_dump(const json& j) {
  std::string s = j.dump();
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

std::string read_text_file(const std::string& path) {
  check_readable(path);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, std::string("cannot read: ") + std::strerror(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError(path, "read failed");
  return ss.str();
}

// A JSON integer as int64. nlohmann keeps integers beyond int64 as uint64;
// those saturate (callers refuse them as too large, never wrap them).
std::optional<std::int64_t> json_int(const json& j) {
  if (!j.is_number_integer()) return std::nullopt;
  if (j.is_number_unsigned()) {
    const auto u = j.get<std::uint64_t>();
    if (u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
      return std::numeric_limits<std::int64_t>::max();
    return static_cast<std::int64_t>(u);
  }
  return j.get<std::int64_t>();
}

// Encoding and decoding of one voxel in a given byte order.
template <class U>
U byte_swap(U v) {
  static_assert(std::is_unsigned_v<U>);
  U r = 0;
  for (std::size_t i = 0; i < sizeof(U); ++i) {
    r = static_cast<U>((r << 8) | (v & 0xff));
    v = static_cast<U>(v >> 8);
  }
  return r;
}

bool needs_swap(Endian e) {
  return (e == Endian::big) != (std::endian::native == std::endian::big);
}

template <class T>
T decode(const unsigned char* p, bool swap) {
  using U = std::conditional_t<sizeof(T) == 1, std::uint8_t,
                               std::conditional_t<sizeof(T) == 2, std::uint16_t, std::uint32_t>>;
  U u;
  std::memcpy(&u, p, sizeof(U));
  if (swap) u = byte_swap(u);
  return std::bit_cast<T>(u);
}

template <class T>
void encode(T value, unsigned char* p, bool swap) {
  using U = std::conditional_t<sizeof(T) == 1, std::uint8_t,
                               std::conditional_t<sizeof(T) == 2, std::uint16_t, std::uint32_t>>;
  U u = std::bit_cast<U>(value);
  if (swap) u = byte_swap(u);
  std::memcpy(p, &u, sizeof(U));
}

// Opens a raw file at its payload after checking its size against the
// sidecar; the error names both files and both sizes.
std::ifstream open_payload(const std::string& raw, const std::string& side, const RawHeader& h) {
  check_readable(raw);
  std::error_code ec;
  const std::uint64_t size = fs::file_size(raw, ec);
  if (ec) throw InputError(raw, "cannot read: " + ec.message());
  // count <= 2^34 and sizeof <= 4, so this product cannot overflow.
  const std::uint64_t payload =
      static_cast<std::uint64_t>(h.dims.count()) * raw_type_size(h.type);
  const bool offset_too_big = h.offset > std::numeric_limits<std::uint64_t>::max() - payload;
  const std::uint64_t expected = offset_too_big ? 0 : payload + h.offset;
  if (offset_too_big || size != expected) {
    std::string what = std::string(raw_type_name(h.type)) + " " + to_string(h.dims) + " voxels";
    if (h.offset) what += " after " + std::to_string(h.offset) + " header bytes";
    throw InputError(raw, "size is " + std::to_string(size) + " bytes, but " + side +
                              " describes " + what + " = " +
                              (offset_too_big ? std::string("more than 2^64") : std::to_string(expected)) +
                              " bytes");
  }
  std::ifstream in(raw, std::ios::binary);
  if (!in) throw InputError(raw, std::string("cannot read: ") + std::strerror(errno));
  in.seekg(static_cast<std::streamoff>(h.offset));
  if (!in) throw InputError(raw, "cannot seek past the " + std::to_string(h.offset) + " header bytes");
  return in;
}

// Decodes n voxels of type T into out[0, n), through a fixed-size buffer so
// that reading never holds a second copy of the volume.
template <class T, class Out>
void read_voxels(std::istream& in, const std::string& raw, std::size_t n, bool swap, Out* out) {
  constexpr std::size_t chunk = 1 << 16;
  std::vector<unsigned char> buf(chunk * sizeof(T));
  for (std::size_t start = 0; start < n; start += chunk) {
    const std::size_t m = std::min(chunk, n - start);
    in.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(m * sizeof(T)));
    if (static_cast<std::size_t>(in.gcount()) != m * sizeof(T))
      throw InputError(raw, "read failed after " + std::to_string(start * sizeof(T)) + " of " +
                                std::to_string(n * sizeof(T)) + " payload bytes");
    for (std::size_t i = 0; i < m; ++i)
      out[start + i] = static_cast<Out>(decode<T>(buf.data() + i * sizeof(T), swap));
  }
}

// Converts a float voxel to an integer type: round to nearest, refuse what
// does not fit (a silent clamp would corrupt the data without a trace).
template <class T>
T to_integer(float f, const std::string& path, const Volume& v, std::size_t i, RawType type) {
  const double r = std::round(static_cast<double>(f));
  if (!std::isfinite(r) || r < std::numeric_limits<T>::min() || r > std::numeric_limits<T>::max()) {
    std::ostringstream s;
    s << "voxel at " << coords_of(v.dims(), i) << " is " << f << ", which does not fit "
      << raw_type_name(type) << " [" << +std::numeric_limits<T>::min() << ", "
      << +std::numeric_limits<T>::max() << "]";
    throw InputError(path, s.str());
  }
  return static_cast<T>(r);
}

std::string sidecar_text(const Dims& d, RawType type, Endian endian, const glm::dvec3& spacing,
                         const std::string& description) {
  // Written by hand rather than with dump(2) so that arrays stay on one line.
  std::ostringstream s;
  s << "{\n"
    << "  \"dims\": [" << d.x << ", " << d.y << ", " << d.z << "],\n"
    << "  \"type\": \"" << raw_type_name(type) << "\",\n"
    << "  \"endian\": \"" << (endian == Endian::little ? "little" : "big") << "\",\n"
    // nlohmann prints doubles in the shortest form that reads back exactly.
    << "  \"spacing\": [" << json(spacing.x).dump() << ", " << json(spacing.y).dump() << ", "
    << json(spacing.z).dump() << "]";
  if (!description.empty()) s << ",\n  \"description\": " << json(description).dump();
  s << "\n}\n";
  return s.str();
}

void check_writable_volume(const std::string& path, const Dims& d, std::size_t size,
                           const glm::dvec3& spacing) {
  if (static_cast<std::int64_t>(size) != d.count())
    throw std::invalid_argument(path + ": volume holds " + std::to_string(size) +
                                " values for dims " + to_string(d));
  if (size == 0) throw InputError(path, "cannot write an empty volume");
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(spacing[a]) || spacing[a] <= 0)
      throw InputError(path, "spacing must be positive and finite");
}

// Streams voxels through a fixed-size buffer, so that writing never needs a
// second copy of the volume in memory.
template <class T, class Get>
void write_voxels(std::ostream& out, std::size_t n, bool swap, Get get) {
  constexpr std::size_t chunk = 1 << 16;
  std::vector<unsigned char> buf(chunk * sizeof(T));
  for (std::size_t start = 0; start < n; start += chunk) {
    const std::size_t m = std::min(chunk, n - start);
    for (std::size_t i = 0; i < m; ++i) encode<T>(get(start + i), buf.data() + i * sizeof(T), swap);
    out.write(reinterpret_cast<const char*>(buf.data()), static_cast<std::streamsize>(m * sizeof(T)));
  }
}

void write_raw_pair(const std::string& path, const std::string& sidecar,
                    const std::function<void(std::ostream&)>& payload) {
  if (ends_with(lower(path), ".json"))
    throw InputError(path, "give the name of the .raw file; its sidecar is FILE.raw.json");
  // Both halves are complete on disk before either is renamed into place.
  AtomicFile raw(path), side(path + ".json");
  write_stream_to(raw, payload);
  write_stream_to(side, [&](std::ostream& out) { out << sidecar; });
  raw.commit();
  side.commit();
}

}  // namespace

// ---- Names -------------------------------------------------------------------

std::optional<ReadOptions::NonFinite> nonfinite_from_name(std::string_view name) {
  if (name == "reject") return ReadOptions::NonFinite::reject;
  if (name == "zero") return ReadOptions::NonFinite::zero;
  if (name == "clamp") return ReadOptions::NonFinite::clamp;
  return std::nullopt;
}

std::string_view raw_type_name(RawType t) {
  switch (t) {
    case RawType::u8: return "u8";
    case RawType::u16: return "u16";
    case RawType::i16: return "i16";
    case RawType::f32: return "f32";
  }
  return "?";
}

std::optional<RawType> raw_type_from_name(std::string_view name) {
  for (RawType t : {RawType::u8, RawType::u16, RawType::i16, RawType::f32})
    if (raw_type_name(t) == name) return t;
  return std::nullopt;
}

std::size_t raw_type_size(RawType t) {
  switch (t) {
    case RawType::u8: return 1;
    case RawType::u16:
    case RawType::i16: return 2;
    case RawType::f32: return 4;
  }
  return 0;
}

// ---- OpenVDB -----------------------------------------------------------------

namespace {

// Reads every grid of a .vdb file. OpenVDB's reader allocates from the
// file's length and count fields and decompresses into fixed buffers without
// checking them, so check_vdb_file (vdb_check.h) first walks every record
// io::Stream will read, with bounded reads, and names the first damaged
// field. Then io::Stream over an ifstream that throws on any short read
// (rather than io::File, which does not check its reads).
openvdb::GridPtrVecPtr read_vdb_grids(const std::string& path) {
  init_openvdb();
  check_readable(path);
  check_vdb_file(path);
  try {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError(path, std::string("cannot read: ") + std::strerror(errno));
    in.exceptions(std::ios::failbit | std::ios::badbit | std::ios::eofbit);
    openvdb::io::Stream stream(in, /*delayLoad=*/false);
    auto grids = stream.getGrids();
    if (!grids) throw InputError(path, "not a readable OpenVDB file (no grids)");
    return grids;
  } catch (const InputError&) {
    throw;
  } catch (const std::ios_base::failure&) {
    throw InputError(path, "not a readable OpenVDB file (truncated: unexpected end of file)");
  } catch (const std::exception& e) {
    throw InputError(path, std::string("not a readable OpenVDB file (") + e.what() + ")");
  }
}

}  // namespace

std::vector<std::string> vdb_grid_names(const std::string& path) {
  const auto grids = read_vdb_grids(path);  // kept alive for the loop
  std::vector<std::string> names;
  for (const auto& g : *grids) names.push_back(g->getName());
  return names;
}

Volume read_vdb(const std::string& path, const std::string& grid_name, const ReadOptions& options) {
  const auto grids = read_vdb_grids(path);
  openvdb::GridBase::Ptr base;
  std::string list;
  for (const auto& g : *grids) {
    if (!base && g->getName() == grid_name) base = g;
    if (!list.empty()) list += ", ";
    list += "'" + vdb_shown_name(g->getName()) + "'";
  }
  if (!base)
    throw InputError(path, "no grid named '" + grid_name + "' (grids in the file: " +
                               (list.empty() ? std::string("none") : list) + ")");
  auto grid = openvdb::gridPtrCast<openvdb::FloatGrid>(base);
  if (!grid)
    throw InputError(path, "grid '" + grid_name + "' holds " + base->valueType() +
                               " values; vplane reads float grids only");

  openvdb::CoordBBox box;
  if (auto meta = (*grid)["vplane_dims"]) {
    auto dims_meta = openvdb::DynamicPtrCast<openvdb::Vec3IMetadata>(meta);
    if (!dims_meta) throw InputError(path, "metadata vplane_dims is not a vec3i");
    const openvdb::Vec3i d = dims_meta->value();
    check_dims(path, Dims{d.x(), d.y(), d.z()}, "recorded dims (vplane_dims)");
    box = openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(d.x() - 1, d.y() - 1, d.z() - 1));
  } else {
    // A file from another tool: the dense box is where its data is.
    if (grid->activeVoxelCount() == 0)
      throw InputError(path, "grid '" + grid_name + "' is empty (no active voxels)");
    box = grid->evalActiveVoxelBoundingBox();
  }
  // In 64 bits: a box from -2^31 to 2^31 - 1 is 2^32 wide, more than a Coord holds.
  const openvdb::Coord lo = box.min(), hi = box.max();
  const Dims dims{std::int64_t{hi.x()} - lo.x() + 1, std::int64_t{hi.y()} - lo.y() + 1,
                  std::int64_t{hi.z()} - lo.z() + 1};
  check_dims(path, dims, "dense box");

  const openvdb::Vec3d vs = grid->voxelSize();
  const glm::dvec3 spacing(vs.x(), vs.y(), vs.z());
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(spacing[a]) || spacing[a] <= 0)
      throw InputError(path, "grid '" + grid_name + "' has a voxel size that is not positive");

  check_allocation(double(dims.count()) * sizeof(float), path, "the dense volume " + to_string(dims));
  Volume v(dims, 0.0f, spacing);
  // Dense<LayoutXYZ> has x fastest, the same layout as Grid<T>, so the grid
  // is copied straight into the volume's storage (active and inactive values).
  openvdb::tools::Dense<float, openvdb::tools::LayoutXYZ> dense(box, v.data().data());
  openvdb::tools::copyToDense(*grid, dense);
  apply_nonfinite(path, v, options);
  return v;
}

void write_vdb(const std::string& path, const Volume& volume, const std::string& grid_name,
               const WriteOptions& options) {
  init_openvdb();
  const Dims d = volume.dims();
  check_writable_volume(path, d, volume.size(), volume.spacing());
  if (grid_name.empty()) throw InputError(path, "grid name is empty");
  constexpr std::int64_t coord_max = std::numeric_limits<openvdb::Int32>::max();
  if (d.x > coord_max || d.y > coord_max || d.z > coord_max)
    throw InputError(path, "dims " + to_string(d) + " exceed OpenVDB's 32-bit coordinates");

  auto grid = openvdb::FloatGrid::create(options.background);
  grid->setName(grid_name);
  const glm::dvec3 s = volume.spacing();
  // A scale map stores the spacing itself, so voxelSize() reads it back exactly.
  if (s.x == s.y && s.y == s.z)
    grid->setTransform(openvdb::math::Transform::createLinearTransform(s.x));
  else
    grid->setTransform(std::make_shared<openvdb::math::Transform>(
        std::make_shared<openvdb::math::ScaleMap>(openvdb::Vec3d(s.x, s.y, s.z))));
  grid->insertMeta("vplane_dims", openvdb::Vec3IMetadata(openvdb::Vec3i(
                                      static_cast<int>(d.x), static_cast<int>(d.y),
                                      static_cast<int>(d.z))));
  if (!options.description.empty())
    grid->insertMeta("vplane_description", openvdb::StringMetadata(options.description));

  // Compare bit patterns, not values: -0.0 next to a 0.0 background and NaN
  // voxels must stay active to read back bit-exactly.
  const auto bg_bits = std::bit_cast<std::uint32_t>(options.background);
  auto acc = grid->getAccessor();
  const auto& data = volume.data();
  std::size_t i = 0;
  for (std::int64_t z = 0; z < d.z; ++z)
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x, ++i)
        if (std::bit_cast<std::uint32_t>(data[i]) != bg_bits)
          acc.setValueOn(openvdb::Coord(static_cast<int>(x), static_cast<int>(y), static_cast<int>(z)),
                         data[i]);

  openvdb::GridCPtrVec grids{grid};
  write_path_atomically(path, [&](const std::string& temp) {
    try {
      openvdb::io::File file(temp);
      file.write(grids);
      file.close();
    } catch (const openvdb::Exception& e) {
      throw InputError(path, std::string("cannot write: ") + e.what());
    }
  });
}

// ---- Raw + sidecar -----------------------------------------------------------

std::string sidecar_path(const std::string& p) {
  return ends_with(lower(p), ".json") ? p : p + ".json";
}

std::string raw_path(const std::string& p) {
  return ends_with(lower(p), ".json") ? p.substr(0, p.size() - 5) : p;
}

RawHeader read_raw_header(const std::string& sidecar) {
  const std::string text = read_text_file(sidecar);
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw InputError(sidecar, "malformed JSON: " + json_error_text(e));
  }
  if (!j.is_object()) throw InputError(sidecar, "expected a JSON object, got " + short_dump(j));
  static const std::array<std::string_view, 6> known = {"dims", "type", "endian", "spacing",
                                                         "offset", "description"};
  for (const auto& [key, value] : j.items())
    if (std::find(known.begin(), known.end(), key) == known.end())
      throw InputError(sidecar, "unknown field '" + key +
                                    "' (fields: dims, type, endian, spacing, offset, description)");
  auto field = [&](const char* name) -> const json& {
    if (!j.contains(name)) throw InputError(sidecar, std::string("missing field '") + name + "'");
    return j.at(name);
  };

  RawHeader h;
  const json& dims = field("dims");
  if (!dims.is_array() || dims.size() != 3)
    throw InputError(sidecar, "'dims' must be an array of 3 integers, got " + short_dump(dims));
  std::int64_t d[3];
  for (int a = 0; a < 3; ++a) {
    auto v = json_int(dims[static_cast<std::size_t>(a)]);
    if (!v) throw InputError(sidecar, "'dims' must be an array of 3 integers, got " + short_dump(dims));
    d[a] = *v;
  }
  h.dims = Dims{d[0], d[1], d[2]};
  check_dims(sidecar, h.dims, "dims", short_dump(dims));

  const json& type = field("type");
  if (!type.is_string()) throw InputError(sidecar, "'type' must be a string, got " + short_dump(type));
  auto t = raw_type_from_name(type.get<std::string>());
  if (!t)
    throw InputError(sidecar, "unknown voxel type '" + type.get<std::string>() +
                                  "' (types: u8, u16, i16, f32)");
  h.type = *t;

  const json& endian = field("endian");
  if (!endian.is_string())
    throw InputError(sidecar, "'endian' must be a string, got " + short_dump(endian));
  if (endian == "little")
    h.endian = Endian::little;
  else if (endian == "big")
    h.endian = Endian::big;
  else
    throw InputError(sidecar, "unknown endianness '" + endian.get<std::string>() +
                                  "' (expected little or big)");

  const json& spacing = field("spacing");
  bool spacing_ok = spacing.is_array() && spacing.size() == 3;
  for (std::size_t a = 0; spacing_ok && a < 3; ++a) {
    spacing_ok = spacing[a].is_number() && std::isfinite(spacing[a].get<double>()) &&
                 spacing[a].get<double>() > 0;
    if (spacing_ok) h.spacing[static_cast<int>(a)] = spacing[a].get<double>();
  }
  if (!spacing_ok)
    throw InputError(sidecar, "'spacing' must be an array of 3 positive numbers, got " +
                                  short_dump(spacing));

  if (j.contains("offset")) {
    const json& offset = j["offset"];
    if (!offset.is_number_unsigned())  // non-negative integers parse as unsigned
      throw InputError(sidecar, "'offset' must be a non-negative integer, got " + short_dump(offset));
    h.offset = offset.get<std::uint64_t>();
  }
  if (j.contains("description")) {
    if (!j["description"].is_string())
      throw InputError(sidecar, "'description' must be a string");
    h.description = j["description"].get<std::string>();
  }
  return h;
}

Volume read_raw(const std::string& path, const ReadOptions& options) {
  const std::string side = sidecar_path(path), raw = raw_path(path);
  if (raw == path) check_readable(raw);  // name the file the user gave first
  std::error_code ec;
  if (!fs::exists(side, ec))
    throw InputError(side, "no such file (the JSON sidecar describing " + raw + ")");
  const RawHeader h = read_raw_header(side);
  std::ifstream in = open_payload(raw, side, h);
  check_allocation(double(h.dims.count()) * sizeof(float), raw, "the volume " + to_string(h.dims));
  Volume v(h.dims, 0.0f, h.spacing);
  const bool swap = needs_swap(h.endian);
  float* out = v.data().data();
  const std::size_t n = v.size();
  switch (h.type) {
    case RawType::u8: read_voxels<std::uint8_t>(in, raw, n, swap, out); break;
    case RawType::u16: read_voxels<std::uint16_t>(in, raw, n, swap, out); break;
    case RawType::i16: read_voxels<std::int16_t>(in, raw, n, swap, out); break;
    case RawType::f32: read_voxels<float>(in, raw, n, swap, out); break;
  }
  apply_nonfinite(raw, v, options);
  return v;
}

LabelVolume read_label_raw(const std::string& path) {
  const std::string side = sidecar_path(path), raw = raw_path(path);
  if (raw == path) check_readable(raw);
  std::error_code ec;
  if (!fs::exists(side, ec))
    throw InputError(side, "no such file (the JSON sidecar describing " + raw + ")");
  const RawHeader h = read_raw_header(side);
  if (h.type != RawType::u8)
    throw InputError(side, "labels must be u8, got " + std::string(raw_type_name(h.type)));
  std::ifstream in = open_payload(raw, side, h);
  check_allocation(double(h.dims.count()), raw, "the labels " + to_string(h.dims));
  LabelVolume labels(h.dims, 0, h.spacing);
  read_voxels<std::uint8_t>(in, raw, labels.size(), false, labels.data().data());
  return labels;
}

void write_raw(const std::string& path, const Volume& volume, RawType type, Endian endian,
               const std::string& description) {
  check_writable_volume(path, volume.dims(), volume.size(), volume.spacing());
  const bool swap = needs_swap(endian);
  const auto& data = volume.data();
  const std::size_t n = data.size();
  write_raw_pair(path, sidecar_text(volume.dims(), type, endian, volume.spacing(), description),
                 [&](std::ostream& out) {
                   switch (type) {
                     case RawType::f32:
                       if (!swap)
                         out.write(reinterpret_cast<const char*>(data.data()),
                                   static_cast<std::streamsize>(n * sizeof(float)));
                       else
                         write_voxels<float>(out, n, swap, [&](std::size_t i) { return data[i]; });
                       break;
                     case RawType::u8:
                       write_voxels<std::uint8_t>(out, n, swap, [&](std::size_t i) {
                         return to_integer<std::uint8_t>(data[i], path, volume, i, type);
                       });
                       break;
                     case RawType::u16:
                       write_voxels<std::uint16_t>(out, n, swap, [&](std::size_t i) {
                         return to_integer<std::uint16_t>(data[i], path, volume, i, type);
                       });
                       break;
                     case RawType::i16:
                       write_voxels<std::int16_t>(out, n, swap, [&](std::size_t i) {
                         return to_integer<std::int16_t>(data[i], path, volume, i, type);
                       });
                       break;
                   }
                 });
}

void write_raw(const std::string& path, const LabelVolume& labels, const std::string& description) {
  check_writable_volume(path, labels.dims(), labels.size(), labels.spacing());
  write_raw_pair(path,
                 sidecar_text(labels.dims(), RawType::u8, Endian::little, labels.spacing(),
                              description),
                 [&](std::ostream& out) {
                   out.write(reinterpret_cast<const char*>(labels.data().data()),
                             static_cast<std::streamsize>(labels.size()));
                 });
}

// ---- By extension ------------------------------------------------------------

VolumeFormat volume_format(const std::string& path) {
  const std::string l = lower(path);
  if (ends_with(l, ".vdb")) return VolumeFormat::vdb;
  if (ends_with(l, ".raw") || ends_with(l, ".json")) return VolumeFormat::raw;
  throw InputError(path, "unknown volume format (expected .vdb, .raw or .raw.json)");
}

void precheck_volume(const std::string& path) {
  if (volume_format(path) != VolumeFormat::raw) return;
  const std::string side = sidecar_path(path), raw = raw_path(path);
  if (raw == path) check_readable(raw);
  if (!fs::exists(side)) throw InputError(side, "no such file (the JSON sidecar describing " + raw + ")");
  const RawHeader h = read_raw_header(side);
  (void)open_payload(raw, side, h);
  check_allocation(double(h.dims.count()) * sizeof(float), raw, "the volume " + to_string(h.dims));
}

Volume read_volume(const std::string& path, const ReadOptions& options,
                   const std::string& grid_name) {
  switch (volume_format(path)) {
    case VolumeFormat::vdb: return read_vdb(path, grid_name, options);
    case VolumeFormat::raw: return read_raw(path, options);
  }
  throw InputError(path, "unknown volume format");
}

void write_volume(const std::string& path, const Volume& volume, const WriteOptions& options) {
  switch (volume_format(path)) {
    case VolumeFormat::vdb: write_vdb(path, volume, "density", options); return;
    case VolumeFormat::raw:
      write_raw(path, volume, RawType::f32, Endian::little, options.description);
      return;
  }
}

}  // namespace vplane::datasets
