// Volume files: OpenVDB grids and raw voxels with a JSON sidecar (read and
// written), NIfTI through nifticlib and NRRD through teem (read). Readers
// treat every file as untrusted input (sizes, types, values are checked and
// reported as InputError naming the file); writers go through AtomicFile.
#include "datasets/volume_io.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <utility>

#include <nlohmann/json.hpp>
#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/io/Stream.h>
#include <openvdb/tools/Dense.h>

// nifticlib (Debian libnifti2-dev): its NIfTI-2 API reads NIfTI-1 and
// NIfTI-2 headers; znzlib is its zlib wrapper for .nii.gz. teem
// (libteem-dev): nrrd.h, errors through biff.
#include <nifti2_io.h>
#include <teem/biff.h>
#include <teem/nrrd.h>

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

// ---- Scalar voxels of NIfTI and NRRD files -------------------------------------

namespace {

// The voxel types the NIfTI and NRRD readers convert to float.
enum class ScalarType { u8, i8, u16, i16, u32, i32, f32, f64 };

constexpr const char* scalar_type_list = "u8, i8, u16, i16, u32, i32, f32, f64";

std::string scalar_type_name(ScalarType t) {
  switch (t) {
    case ScalarType::u8: return "u8";
    case ScalarType::i8: return "i8";
    case ScalarType::u16: return "u16";
    case ScalarType::i16: return "i16";
    case ScalarType::u32: return "u32";
    case ScalarType::i32: return "i32";
    case ScalarType::f32: return "f32";
    case ScalarType::f64: return "f64";
  }
  return "?";
}

std::size_t scalar_type_size(ScalarType t) {
  switch (t) {
    case ScalarType::u8:
    case ScalarType::i8: return 1;
    case ScalarType::u16:
    case ScalarType::i16: return 2;
    case ScalarType::u32:
    case ScalarType::i32:
    case ScalarType::f32: return 4;
    case ScalarType::f64: return 8;
  }
  return 0;
}

// Doubles beyond float's range become +-Inf (a plain conversion would be
// undefined), so that the --nonfinite policy sees them.
float to_float(double d) {
  constexpr double top = std::numeric_limits<float>::max();
  if (d > top) return std::numeric_limits<float>::infinity();
  if (d < -top) return -std::numeric_limits<float>::infinity();
  return static_cast<float>(d);
}

template <class T>
void convert_as(const unsigned char* in, std::size_t n, float* out, bool scale, double slope,
                double inter) {
  for (std::size_t i = 0; i < n; ++i) {
    T v;
    std::memcpy(&v, in + i * sizeof(T), sizeof(T));
    const double d = static_cast<double>(v);
    out[i] = to_float(scale ? d * slope + inter : d);
  }
}

// n voxels of type t in native byte order -> float (value * slope + inter
// when `scale`).
void convert_voxels(ScalarType t, const unsigned char* in, std::size_t n, float* out,
                    bool scale = false, double slope = 1, double inter = 0) {
  switch (t) {
    case ScalarType::u8: convert_as<std::uint8_t>(in, n, out, scale, slope, inter); return;
    case ScalarType::i8: convert_as<std::int8_t>(in, n, out, scale, slope, inter); return;
    case ScalarType::u16: convert_as<std::uint16_t>(in, n, out, scale, slope, inter); return;
    case ScalarType::i16: convert_as<std::int16_t>(in, n, out, scale, slope, inter); return;
    case ScalarType::u32: convert_as<std::uint32_t>(in, n, out, scale, slope, inter); return;
    case ScalarType::i32: convert_as<std::int32_t>(in, n, out, scale, slope, inter); return;
    case ScalarType::f32: convert_as<float>(in, n, out, scale, slope, inter); return;
    case ScalarType::f64: convert_as<double>(in, n, out, scale, slope, inter); return;
  }
}

std::optional<ScalarType> scalar_type_from_name(const std::string& name) {
  for (ScalarType t : {ScalarType::u8, ScalarType::i8, ScalarType::u16, ScalarType::i16,
                       ScalarType::u32, ScalarType::i32, ScalarType::f32, ScalarType::f64})
    if (scalar_type_name(t) == name) return t;
  return std::nullopt;
}

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// Text that came out of a file or a library, made fit for one error line.
std::string one_line(std::string s, std::size_t max = 200) {
  for (char& c : s)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
  if (s.size() > max) s = s.substr(0, max - 3) + "...";
  return s;
}

}  // namespace

// ---- NIfTI ---------------------------------------------------------------------

namespace {

// nifticlib prints its complaints to stderr unless told not to; a few it
// prints at any debug level (a short data read, bad dims in the header
// conversion), so every such case is checked here before nifticlib sees it,
// and the data are read through znzlib rather than nifti_image_load.
void init_nifti() {
  static std::once_flag once;
  std::call_once(once, [] { nifti_set_debug_level(0); });
}

bool is_gz(const std::string& path) { return ends_with(lower(path), ".gz"); }

struct ZnzClose {
  void operator()(znzptr* f) const {
    if (f) Xznzclose(&f);
  }
};
using Znz = std::unique_ptr<znzptr, ZnzClose>;

Znz open_znz(const std::string& path, bool gz) {
  znzFile f = znzopen(path.c_str(), "rb", gz ? 1 : 0);
  if (znz_isnull(f)) throw InputError(path, std::string("cannot read: ") + std::strerror(errno));
  return Znz(f);
}

// znzread returns a gzread error (-1) divided by the size as a size_t;
// this gives 0 for it instead.
std::size_t znz_read(void* buf, std::size_t bytes, znzptr* f) {
  const std::size_t got = znzread(buf, 1, bytes, f);
  return got > bytes ? 0 : got;
}

std::optional<ScalarType> nifti_scalar_type(int datatype) {
  switch (datatype) {
    case DT_UINT8: return ScalarType::u8;
    case DT_INT8: return ScalarType::i8;
    case DT_UINT16: return ScalarType::u16;
    case DT_INT16: return ScalarType::i16;
    case DT_UINT32: return ScalarType::u32;
    case DT_INT32: return ScalarType::i32;
    case DT_FLOAT32: return ScalarType::f32;
    case DT_FLOAT64: return ScalarType::f64;
    default: return std::nullopt;
  }
}

struct NimFree {
  void operator()(nifti_image* nim) const { nifti_image_free(nim); }
};
using NimPtr = std::unique_ptr<nifti_image, NimFree>;

// The header fields vplane checks, the same for NIfTI-1 and NIfTI-2.
struct NiftiFields {
  int version = 1;
  std::array<std::int64_t, 8> dim{};
  std::array<double, 8> pixdim{};
  int datatype = 0;
  double vox_offset = 0;
  double slope = 0, inter = 0;
  std::string magic;  // the first three bytes
};

std::string orientation_of(const nifti_image& nim) {
  const bool s = nim.sform_code > 0, q = nim.qform_code > 0;
  if (!s && !q) return "none (no qform or sform)";
  const nifti_dmat44& m = s ? nim.sto_xyz : nim.qto_xyz;
  for (const auto& row : m.m)
    for (double x : row)
      if (!std::isfinite(x)) return std::string(s ? "sform" : "qform") + " not finite";
  int i = 0, j = 0, k = 0;
  nifti_dmat44_to_orientation(m, &i, &j, &k);
  return std::string(s ? "sform" : "qform") + " i " + nifti_orientation_string(i) + ", j " +
         nifti_orientation_string(j) + ", k " + nifti_orientation_string(k);
}

// Reads and checks the header; also returns nifticlib's nifti_image (without
// data) for the byte order.
std::pair<NiftiHeader, NimPtr> nifti_header_checked(const std::string& path) {
  init_nifti();
  check_readable(path);
  const bool gz = is_gz(path);

  // The size field first: it tells a NIfTI-1 (348) from a NIfTI-2 (540)
  // header in either byte order, and a short file from a foreign one.
  {
    std::array<unsigned char, 540> buf{};
    Znz f = open_znz(path, gz);
    const std::size_t got = znz_read(buf.data(), buf.size(), f.get());
    if (got == 0)
      throw InputError(path, gz ? "empty, or not a gzip-compressed NIfTI file" : "empty file");
    if (got < 4)
      throw InputError(path, "truncated: " + plural(got, "byte") + ", too short for a NIfTI header");
    const std::uint32_t le = buf[0] | (buf[1] << 8) | (buf[2] << 16) | (std::uint32_t{buf[3]} << 24);
    const std::uint32_t be = buf[3] | (buf[2] << 8) | (buf[1] << 16) | (std::uint32_t{buf[0]} << 24);
    const std::size_t need = (le == 348 || be == 348) ? 348 : (le == 540 || be == 540) ? 540 : 0;
    if (need == 0)
      throw InputError(path, "not a NIfTI file (header size field " + std::to_string(le) +
                                 ", expected 348 for NIfTI-1 or 540 for NIfTI-2)");
    if (got < need)
      throw InputError(path, "truncated header: " + std::to_string(got) + " of " +
                                 std::to_string(need) + " bytes");
  }

  NiftiFields h;
  {
    int nver = 0;
    void* raw = nifti_read_header(path.c_str(), &nver, /*check=*/0);
    if (!raw) throw InputError(path, "nifticlib cannot read the NIfTI header");
    std::unique_ptr<void, decltype(&std::free)> owner(raw, &std::free);
    // nifti_read_header leaves the fields in the file's byte order when not
    // asked to check them (the checks here say more than its refusal).
    if (nver == 2) {
      auto* n = static_cast<nifti_2_header*>(raw);
      if (n->sizeof_hdr != 540) nifti_swap_as_nifti2(n);
      h.version = 2;
      for (int i = 0; i < 8; ++i) h.dim[i] = n->dim[i], h.pixdim[i] = n->pixdim[i];
      h.datatype = n->datatype;
      h.vox_offset = static_cast<double>(n->vox_offset);
      h.slope = n->scl_slope;
      h.inter = n->scl_inter;
      h.magic.assign(n->magic, 3);
    } else if (nver == 1 || nver == 0) {  // 0: no NIfTI magic (ANALYZE 7.5)
      auto* n = static_cast<nifti_1_header*>(raw);
      if (n->sizeof_hdr != 348) nifti_swap_as_nifti1(n);
      h.version = 1;
      for (int i = 0; i < 8; ++i) h.dim[i] = n->dim[i], h.pixdim[i] = n->pixdim[i];
      h.datatype = n->datatype;
      h.vox_offset = n->vox_offset;
      h.slope = n->scl_slope;
      h.inter = n->scl_inter;
      h.magic.assign(n->magic, 3);
    } else {
      throw InputError(path, "nifticlib cannot read the NIfTI header");
    }
  }

  const std::string single = h.version == 1 ? "n+1" : "n+2", pair = h.version == 1 ? "ni1" : "ni2";
  if (h.magic == pair)
    throw InputError(path, "header of a .hdr/.img pair (magic " + pair +
                               "); vplane reads single-file NIfTI (.nii, .nii.gz)");
  if (h.magic != single)
    throw InputError(path, "no NIfTI-" + std::to_string(h.version) + " magic (expected '" + single +
                               "', got '" + one_line(h.magic) + "'); ANALYZE 7.5 files are not read");
  const std::int64_t ndim = h.dim[0];
  if (ndim < 1 || ndim > 7)
    throw InputError(path, "dim[0] is " + std::to_string(ndim) + "; NIfTI allows 1 to 7 dimensions");
  for (int i = 1; i <= ndim; ++i)
    if (h.dim[i] < 1)
      throw InputError(path, "dim[" + std::to_string(i) + "] is " + std::to_string(h.dim[i]) +
                                 "; sizes must be positive");
  NiftiHeader out;
  out.version = h.version;
  out.dims = Dims{h.dim[1], ndim >= 2 ? h.dim[2] : 1, ndim >= 3 ? h.dim[3] : 1};
  check_dims(path, out.dims, "dims");
  for (int i = 4; i <= ndim; ++i)
    if (__builtin_mul_overflow(out.volumes, h.dim[i], &out.volumes))
      out.volumes = std::numeric_limits<std::int64_t>::max();

  const auto type = nifti_scalar_type(h.datatype);
  if (!type)
    throw InputError(path, std::string("datatype ") + nifti_datatype_string(h.datatype) + " (" +
                               std::to_string(h.datatype) + ") is not supported; vplane reads " +
                               scalar_type_list);
  out.type = scalar_type_name(*type);

  for (int a = 0; a < 3; ++a) {
    const double p = h.pixdim[a + 1];
    if (a + 1 <= ndim) {
      if (!std::isfinite(p) || p == 0)
        throw InputError(path, "pixdim[" + std::to_string(a + 1) + "] is " + number(p) +
                                   "; voxel sizes must be finite and non-zero");
      out.spacing[a] = std::fabs(p);
    } else {
      out.spacing[a] = std::isfinite(p) && p > 0 ? p : 1.0;  // an axis the file does not have
    }
  }
  if (!std::isfinite(h.slope))
    throw InputError(path, "scl_slope is " + number(h.slope) + "; it must be finite (0: no scaling)");
  if (h.slope != 0 && !std::isfinite(h.inter))
    throw InputError(path, "scl_inter is " + number(h.inter) + "; it must be finite");
  out.scl_slope = h.slope;
  out.scl_inter = h.slope != 0 ? h.inter : 0;
  if (!std::isfinite(h.vox_offset) || h.vox_offset < 0)
    throw InputError(path, "vox_offset is " + number(h.vox_offset) +
                               "; it must be a non-negative byte offset");

  NimPtr nim(nifti_image_read(path.c_str(), /*read_data=*/0));
  if (!nim) throw InputError(path, "nifticlib cannot read the NIfTI header");
  if (nim->nx != out.dims.x || nim->ny != out.dims.y || nim->nz != out.dims.z ||
      nim->datatype != h.datatype || nim->iname_offset < 0)
    throw InputError(path, "nifticlib reads the header differently (dims " +
                               std::to_string(nim->nx) + "x" + std::to_string(nim->ny) + "x" +
                               std::to_string(nim->nz) + ")");
  out.data_offset = static_cast<std::uint64_t>(nim->iname_offset);
  out.orientation = orientation_of(*nim);

  if (!gz) {
    std::error_code ec;
    const std::uint64_t size = fs::file_size(path, ec);
    if (ec) throw InputError(path, "cannot read: " + ec.message());
    const std::uint64_t bytes = static_cast<std::uint64_t>(out.dims.count()) * scalar_type_size(*type);
    const bool huge = out.data_offset > std::numeric_limits<std::uint64_t>::max() - bytes;
    if (huge || size < out.data_offset + bytes)
      throw InputError(path, "truncated: the file is " + std::to_string(size) +
                                 " bytes, but the header describes " + out.type + " " +
                                 to_string(out.dims) + " voxels after " +
                                 std::to_string(out.data_offset) + " header bytes = " +
                                 (huge ? std::string("more than 2^64")
                                       : std::to_string(out.data_offset + bytes)) +
                                 " bytes");
  }
  return {out, std::move(nim)};
}

}  // namespace

NiftiHeader read_nifti_header(const std::string& path) { return nifti_header_checked(path).first; }

Volume read_nifti(const std::string& path, const ReadOptions& options) {
  auto [h, nim] = nifti_header_checked(path);
  const ScalarType type = *scalar_type_from_name(h.type);
  const std::size_t size = scalar_type_size(type);
  check_allocation(double(h.dims.count()) * sizeof(float), path, "the volume " + to_string(h.dims));
  Volume v(h.dims, 0.0f, h.spacing);

  const bool gz = is_gz(path);
  Znz f = open_znz(path, gz);
  if (znzseek(f.get(), static_cast<znz_off_t>(h.data_offset), SEEK_SET) < 0)
    throw InputError(path, "truncated: cannot seek to the voxels at byte " +
                               std::to_string(h.data_offset));
  const bool swap = size > 1 && nim->byteorder != nifti_short_order();
  const bool scale = h.scl_slope != 0;
  // The first volume only (later ones follow it), through a fixed buffer.
  constexpr std::size_t chunk = 1 << 16;
  std::vector<unsigned char> buf(chunk * size);
  const std::size_t n = v.size();
  float* out = v.data().data();
  for (std::size_t start = 0; start < n; start += chunk) {
    const std::size_t m = std::min(chunk, n - start);
    const std::size_t got = znz_read(buf.data(), m * size, f.get());
    if (got != m * size)
      throw InputError(path, std::string(gz ? "truncated or corrupt compressed data" : "truncated") +
                                 ": the voxels end after " + std::to_string(start * size + got) +
                                 " of " + std::to_string(n * size) + " bytes");
    if (swap) nifti_swap_Nbytes(static_cast<std::int64_t>(m), static_cast<int>(size), buf.data());
    convert_voxels(type, buf.data(), m, out + start, scale, h.scl_slope, h.scl_inter);
  }
  apply_nonfinite(path, v, options);
  return v;
}

// ---- NRRD ----------------------------------------------------------------------

namespace {

// teem keeps its errors in biff, a global store, and its I/O flags are
// globals too: one read at a time.
std::mutex& teem_mutex() {
  static std::mutex m;
  return m;
}

// biff's text for the failed call: one line per level, outermost first
// ("[nrrd] nrrdLoad: trouble reading ..."). The innermost says what is
// wrong; the "trouble parsing FIELD info |...|" line, if any, says where.
std::string teem_error() {
  char* err = biffGetDone(NRRD);
  const std::string text = err ? err : "";
  std::free(err);
  std::string inner, where;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("[", 0) == 0)
      if (auto p = line.find("] "); p != std::string::npos) line = line.substr(p + 2);
    if (auto p = line.find(": "); p != std::string::npos && line.find(' ') > p)
      line = line.substr(p + 2);
    else if (!line.empty() && line.back() == ':' && line.find(' ') == std::string::npos)
      line.clear();  // a level with nothing to add
    if (line.empty()) continue;
    if (line.find("trouble parsing") != std::string::npos && where.empty()) where = line;
    inner = line;
  }
  if (inner.empty()) return "not a readable NRRD file";
  std::string s = "NRRD: " + inner;
  if (!where.empty() && where != inner) s += " (" + where + ")";
  return one_line(s, 300);
}

struct TeemNrrd {
  Nrrd* nrrd = nrrdNew();
  NrrdIoState* nio = nrrdIoStateNew();
  TeemNrrd() = default;
  TeemNrrd(const TeemNrrd&) = delete;
  TeemNrrd& operator=(const TeemNrrd&) = delete;
  ~TeemNrrd() {
    nrrdIoStateNix(nio);
    nrrdNuke(nrrd);
  }
};

// A NRRD file (and a detached .nhdr header) starts with "NRRD000" and the
// format's version digit. Anything else is refused before teem sees it:
// teem would try its other formats (PNM, VTK, plain text tables), and its
// text-table reader leaks its buffers on some bad inputs.
void check_nrrd_magic(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[8] = {};
  in.read(magic, sizeof magic);
  const bool ok = in.gcount() == 8 && std::string_view(magic, 7) == "NRRD000" &&
                  magic[7] >= '1' && magic[7] <= '9';
  if (!ok) throw InputError(path, "not a NRRD file (it does not start with NRRD000 and a version digit)");
}

void teem_load(const std::string& path, bool skip_data, TeemNrrd& t) {
  check_nrrd_magic(path);
  std::lock_guard lock(teem_mutex());
  nrrdStateVerboseIO = 0;  // else teem prints warnings (e.g. data left after the voxels)
  if (!t.nrrd || !t.nio) throw std::bad_alloc();
  t.nio->skipData = skip_data ? AIR_TRUE : AIR_FALSE;
  if (nrrdLoad(t.nrrd, path.c_str(), t.nio)) throw InputError(path, teem_error());
  if (t.nio->format != nrrdFormatNRRD)
    throw InputError(path, std::string("not a NRRD file (teem reads it as ") +
                               (t.nio->format ? t.nio->format->name : "another format") + ")");
}

std::optional<ScalarType> nrrd_scalar_type(int type) {
  switch (type) {
    case nrrdTypeChar: return ScalarType::i8;
    case nrrdTypeUChar: return ScalarType::u8;
    case nrrdTypeShort: return ScalarType::i16;
    case nrrdTypeUShort: return ScalarType::u16;
    case nrrdTypeInt: return ScalarType::i32;
    case nrrdTypeUInt: return ScalarType::u32;
    case nrrdTypeFloat: return ScalarType::f32;
    case nrrdTypeDouble: return ScalarType::f64;
    default: return std::nullopt;
  }
}

std::string nrrd_sizes(const Nrrd& n) {
  std::string s;
  for (unsigned a = 0; a < n.dim; ++a) s += (a ? " " : "") + std::to_string(n.axis[a].size);
  return s;
}

// The header of `path` through teem (no data read), checked.
NrrdHeader nrrd_header_checked(const std::string& path, TeemNrrd& t) {
  check_readable(path);
  teem_load(path, /*skip_data=*/true, t);
  const Nrrd& n = *t.nrrd;
  NrrdHeader h;
  if (n.dim < 1 || n.dim > NRRD_DIM_MAX)
    throw InputError(path, "NRRD dimension " + std::to_string(n.dim) + " is not supported");
  for (unsigned a = 3; a < n.dim; ++a)
    if (n.axis[a].size != 1)
      throw InputError(path, std::to_string(n.dim) + "-D NRRD (sizes " + nrrd_sizes(n) +
                                 "); vplane reads scalar 3-D volumes (axes past the third must "
                                 "have size 1)");
  std::int64_t d[3];
  for (unsigned a = 0; a < 3; ++a) {
    const std::size_t s = a < n.dim ? n.axis[a].size : 1;
    d[a] = s > static_cast<std::size_t>(std::numeric_limits<std::int64_t>::max())
               ? std::numeric_limits<std::int64_t>::max()
               : static_cast<std::int64_t>(s);
  }
  h.dims = Dims{d[0], d[1], d[2]};
  check_dims(path, h.dims, "sizes", nrrd_sizes(n));

  const auto type = nrrd_scalar_type(n.type);
  if (!type)
    throw InputError(path, std::string("type '") + airEnumStr(nrrdType, n.type) +
                               "' is not supported; vplane reads " + scalar_type_list);
  h.type = scalar_type_name(*type);
  if (nrrdElementSize(&n) != scalar_type_size(*type))
    throw InputError(path, "element size " + std::to_string(nrrdElementSize(&n)) + " for type " + h.type);

  for (unsigned a = 0; a < 3 && a < n.dim; ++a) {
    double sp = 0;
    double dir[NRRD_SPACE_DIM_MAX];
    const int status = nrrdSpacingCalculate(&n, a, &sp, dir);
    const std::string axis = "axis " + std::to_string(a);
    switch (status) {
      case nrrdSpacingStatusNone: h.spacing[a] = 1.0; break;  // unknown: one unit
      case nrrdSpacingStatusScalarNoSpace:
        if (!std::isfinite(sp) || sp == 0)
          throw InputError(path, axis + " spacing is " + number(sp) + "; it must be finite and non-zero");
        h.spacing[a] = std::fabs(sp);
        break;
      case nrrdSpacingStatusDirection:
        if (!std::isfinite(sp) || sp <= 0)
          throw InputError(path, axis + " space direction has length " + number(sp) +
                                     "; it must be finite and non-zero");
        h.spacing[a] = sp;
        break;
      case nrrdSpacingStatusScalarWithSpace:
        throw InputError(path, axis + " has both a spacing and a space direction");
      default: throw InputError(path, axis + ": teem cannot tell its spacing");
    }
  }

  for (unsigned i = 0; t.nio->dataFNArr && i < t.nio->dataFNArr->len; ++i) {
    const std::string name = t.nio->dataFN[i] ? t.nio->dataFN[i] : "";
    fs::path full(name);
    if (full.is_relative() && t.nio->path) full = fs::path(t.nio->path) / full;
    std::error_code ec;
    if (!fs::is_regular_file(full, ec))
      throw InputError(path, "data file '" + one_line(name) + "' " +
                                 (fs::exists(full, ec) ? "is not a regular file" : "does not exist"));
    h.data_files.push_back(full.string());
  }
  // Raw data shorter than the sizes say: refused here, before teem
  // allocates the voxels (its read would find out only afterwards).
  if (t.nio->encoding == nrrdEncodingRaw) {
    const std::uint64_t bytes = static_cast<std::uint64_t>(h.dims.count()) * scalar_type_size(*type);
    std::uint64_t have = 0;
    std::error_code ec;
    const bool attached = h.data_files.empty() && !t.nio->dataFNFormat;
    if (attached) have = fs::file_size(path, ec);
    for (const auto& f : h.data_files) have += fs::file_size(f, ec);
    if ((attached || !h.data_files.empty()) && !ec && have < bytes)
      throw InputError(path, std::string("truncated: the ") + (attached ? "file is " : "data file is ") +
                                 std::to_string(have) + " bytes, but the header describes " + h.type +
                                 " " + to_string(h.dims) + " voxels = " + std::to_string(bytes) +
                                 " bytes of raw data");
  }
  h.encoding = t.nio->encoding ? t.nio->encoding->name : "?";
  if (scalar_type_size(*type) > 1 && t.nio->encoding && t.nio->encoding->endianMatters)
    h.endian = airEnumStr(airEndian, t.nio->endian);
  return h;
}

}  // namespace

NrrdHeader read_nrrd_header(const std::string& path) {
  TeemNrrd t;
  return nrrd_header_checked(path, t);
}

Volume read_nrrd(const std::string& path, const ReadOptions& options) {
  NrrdHeader h;
  {
    TeemNrrd header;
    h = nrrd_header_checked(path, header);
  }
  const ScalarType type = *scalar_type_from_name(h.type);
  // teem holds the file's voxels while they are converted.
  check_allocation(double(h.dims.count()) * double(sizeof(float) + scalar_type_size(type)), path,
                   "the volume " + to_string(h.dims) + " (" + h.type + " as read and as float)");
  TeemNrrd t;
  teem_load(path, /*skip_data=*/false, t);
  const Nrrd& n = *t.nrrd;
  if (nrrd_scalar_type(n.type) != type || nrrdElementNumber(&n) != static_cast<std::size_t>(h.dims.count()) ||
      !n.data)
    throw InputError(path, "changed while being read");
  Volume v(h.dims, 0.0f, h.spacing);
  convert_voxels(type, static_cast<const unsigned char*>(n.data), v.size(), v.data().data());
  apply_nonfinite(path, v, options);
  return v;
}

// ---- By extension ------------------------------------------------------------

VolumeFormat volume_format(const std::string& path) {
  const std::string l = lower(path);
  if (ends_with(l, ".vdb")) return VolumeFormat::vdb;
  if (ends_with(l, ".raw") || ends_with(l, ".json")) return VolumeFormat::raw;
  if (ends_with(l, ".nii") || ends_with(l, ".nii.gz")) return VolumeFormat::nifti;
  if (ends_with(l, ".nrrd") || ends_with(l, ".nhdr")) return VolumeFormat::nrrd;
  throw InputError(path, "unknown volume format (expected .vdb, .raw, .raw.json, .nii, .nii.gz, "
                         ".nrrd or .nhdr)");
}

VolumeFormat output_volume_format(const std::string& path) {
  const std::string l = lower(path);
  if (ends_with(l, ".vdb")) return VolumeFormat::vdb;
  if (ends_with(l, ".raw") || ends_with(l, ".json")) return VolumeFormat::raw;
  if (ends_with(l, ".nii") || ends_with(l, ".nii.gz") || ends_with(l, ".nrrd") || ends_with(l, ".nhdr"))
    throw InputError(path, "vplane reads NIfTI and NRRD files but does not write them; write "
                           "FILE.vdb or FILE.raw");
  throw InputError(path, "unknown output format (expected .vdb or .raw)");
}

std::string_view volume_format_name(VolumeFormat f) {
  switch (f) {
    case VolumeFormat::vdb: return "vdb";
    case VolumeFormat::raw: return "raw";
    case VolumeFormat::nifti: return "nifti";
    case VolumeFormat::nrrd: return "nrrd";
  }
  return "?";
}

void precheck_volume(const std::string& path) {
  switch (volume_format(path)) {
    case VolumeFormat::vdb: return;
    case VolumeFormat::raw: {
      const std::string side = sidecar_path(path), raw = raw_path(path);
      if (raw == path) check_readable(raw);
      if (!fs::exists(side))
        throw InputError(side, "no such file (the JSON sidecar describing " + raw + ")");
      const RawHeader h = read_raw_header(side);
      (void)open_payload(raw, side, h);
      check_allocation(double(h.dims.count()) * sizeof(float), raw, "the volume " + to_string(h.dims));
      return;
    }
    case VolumeFormat::nifti: {
      const NiftiHeader h = read_nifti_header(path);
      check_allocation(double(h.dims.count()) * sizeof(float), path, "the volume " + to_string(h.dims));
      return;
    }
    case VolumeFormat::nrrd: {
      const NrrdHeader h = read_nrrd_header(path);
      const double size = double(scalar_type_size(*scalar_type_from_name(h.type)));
      check_allocation(double(h.dims.count()) * (sizeof(float) + size), path,
                       "the volume " + to_string(h.dims) + " (" + h.type + " as read and as float)");
      return;
    }
  }
}

Volume read_volume(const std::string& path, const ReadOptions& options,
                   const std::string& grid_name) {
  switch (volume_format(path)) {
    case VolumeFormat::vdb: return read_vdb(path, grid_name, options);
    case VolumeFormat::raw: return read_raw(path, options);
    case VolumeFormat::nifti: return read_nifti(path, options);
    case VolumeFormat::nrrd: return read_nrrd(path, options);
  }
  throw InputError(path, "unknown volume format");
}

void write_volume(const std::string& path, const Volume& volume, const WriteOptions& options) {
  switch (output_volume_format(path)) {
    case VolumeFormat::vdb: write_vdb(path, volume, "density", options); return;
    case VolumeFormat::raw:
      write_raw(path, volume, RawType::f32, Endian::little, options.description);
      return;
    default: throw InputError(path, "unknown output format (expected .vdb or .raw)");
  }
}

}  // namespace vplane::datasets
