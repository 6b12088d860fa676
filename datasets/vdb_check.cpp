// The structure of a .vdb file, checked record by record in the order
// OpenVDB 10's io::Stream reads it (io/Archive.cc readHeader, MetaMap::readMeta,
// io/GridDescriptor.cc, Archive::readGrid, math/Transform.cc and Maps.h,
// Tree/RootNode/InternalNode::readTopology, LeafNode::readBuffers and
// io/Compression.h readCompressedValues). Nothing is allocated from a field
// of the file before the field is checked against the bytes left.
#include "datasets/vdb_check.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <openvdb/openvdb.h>

#include "datasets/error.h"

namespace vplane::datasets {

namespace {

constexpr std::int64_t vdb_magic = 0x56444220;  // OPENVDB_MAGIC, stored as int64
// OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION: per-grid compression flags and
// the node layout read here. Older files are refused.
constexpr std::uint32_t oldest_version = 222;
constexpr std::uint32_t newest_version = 224;  // OPENVDB_FILE_VERSION of OpenVDB 10
constexpr std::uint32_t compress_zip = 0x1, compress_active_mask = 0x2, compress_blosc = 0x4;
constexpr const char* half_suffix = "_HalfFloat";  // GridDescriptor: "save float as half"

std::string num(std::uint64_t n) { return std::to_string(n); }

}  // namespace

std::string vdb_shown_name(const std::string& s) {
  static const char* hex = "0123456789abcdef";
  std::string r;
  std::size_t i = 0;
  for (; i < s.size() && r.size() < 60; ++i) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (c >= 0x20 && c < 0x7f) {
      r += static_cast<char>(c);
    } else {
      r += "\\x";
      r += hex[c >> 4];
      r += hex[c & 15];
    }
  }
  if (i < s.size()) r += "...";
  return r;
}

namespace {

std::string shown(const std::string& s) { return vdb_shown_name(s); }

// Bounded reads through a fixed buffer. A region (a grid's topology before
// its block position, a metadata value) ends reads earlier than the file.
class Reader {
 public:
  explicit Reader(const std::string& path) : path_(path), in_(path, std::ios::binary) {
    std::error_code ec;
    size_ = std::filesystem::file_size(path, ec);
    if (ec || !in_) throw InputError(path, "cannot read: " + (ec ? ec.message() : "open failed"));
    end_ = size_;
  }

  std::uint64_t pos() const { return pos_; }
  std::uint64_t size() const { return size_; }
  std::uint64_t left() const { return end_ - pos_; }

  [[noreturn]] void fail(const std::string& where, const std::string& problem) const {
    throw InputError(path_, where + ": " + problem);
  }
  // "<what> exceeds the N bytes left in the file (truncated or damaged)".
  [[noreturn]] void fail_left(const std::string& where, const std::string& what) const {
    fail(where, what + " exceeds the " + num(left()) + " bytes left " + region_text());
  }
  void need(std::uint64_t bytes, const std::string& where, const std::string& what) const {
    if (bytes > left()) fail_left(where, what);
  }

  void read(void* dst, std::size_t n, const std::string& where, const std::string& field) {
    if (n > left()) {
      if (end_ == size_)
        fail(where, field + ": the file ends at byte " + num(size_) + " (truncated)");
      fail(where, field + ": runs past " + region_);
    }
    auto* out = static_cast<char*>(dst);
    while (n > 0) {
      if (pos_ < buf_pos_ || pos_ >= buf_pos_ + buf_.size()) fill();
      const std::size_t off = pos_ - buf_pos_, k = std::min<std::size_t>(n, buf_.size() - off);
      std::memcpy(out, buf_.data() + off, k);
      out += k;
      n -= k;
      pos_ += k;
    }
  }
  template <class T>
  T get(const std::string& where, const std::string& field) {
    T v;
    read(&v, sizeof v, where, field);
    return v;
  }
  void skip(std::uint64_t n, const std::string& where, const std::string& what) {
    need(n, where, what);
    pos_ += n;
  }
  // readString: a uint32 length and the bytes.
  std::string string(const std::string& where, const std::string& field) {
    const auto n = get<std::uint32_t>(where, field + " length");
    need(n, where, field + " length " + num(n));
    std::string s(n, '\0');
    if (n) read(s.data(), n, where, field);
    return s;
  }

  // Reads end at `end` (at most the current end) until the Region is gone.
  class Region {
   public:
    Region(Reader& r, std::uint64_t end, const std::string& name)
        : r_(r), end_(r.end_), name_(r.region_) {
      r.end_ = std::min(end, r.end_);
      r.region_ = name;
    }
    ~Region() {
      r_.end_ = end_;
      r_.region_ = name_;
    }
    Region(const Region&) = delete;
    Region& operator=(const Region&) = delete;

   private:
    Reader& r_;
    std::uint64_t end_;
    std::string name_;
  };

 private:
  std::string region_text() const {
    return end_ == size_ ? "in the file (truncated or damaged)" : "before " + region_;
  }
  void fill() {
    constexpr std::size_t chunk = 1 << 16;
    buf_.resize(chunk);
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(pos_));
    in_.read(buf_.data(), static_cast<std::streamsize>(chunk));
    buf_.resize(static_cast<std::size_t>(std::max<std::streamsize>(in_.gcount(), 0)));
    buf_pos_ = pos_;
    if (buf_.empty()) throw InputError(path_, "read failed at byte " + num(pos_));
  }

  std::string path_;
  std::ifstream in_;
  std::uint64_t size_ = 0, end_ = 0, pos_ = 0, buf_pos_ = 0;
  std::string region_;
  std::vector<char> buf_;
};

struct Header {
  std::uint32_t version = 0;
  bool offsets = false;  // hasGridOffsets: gridPos, blockPos, endPos are real
};

struct Descriptor {
  std::string where;  // "grid 1 ('density')"
  std::string type;   // without the half suffix
  bool instance = false;
  std::int64_t grid_pos = 0, block_pos = 0, end_pos = 0;
};

// What a tree's nodes store: a value's size in memory and on disk (16-bit
// halves for real types saved as half).
struct Grid {
  std::uint32_t compression = 0;
  std::uint64_t value_size = 0, stored_size = 0, half_size = 0;
  bool half = false;  // real values read through io::HalfReader
};

// ---- Header --------------------------------------------------------------------

bool is_uuid(const char* s) {
  for (int i = 0; i < 36; ++i) {
    const bool dash = i == 8 || i == 13 || i == 18 || i == 23;
    const auto c = static_cast<unsigned char>(s[i]);
    if (dash ? c != '-' : !std::isxdigit(c)) return false;
  }
  return true;
}

// Archive::readHeader.
Header check_header(Reader& r) {
  const std::string where = "header";
  if (r.get<std::int64_t>(where, "magic number") != vdb_magic)
    r.fail(where, "not an OpenVDB file (wrong magic number)");
  Header h;
  h.version = r.get<std::uint32_t>(where, "file format version");
  if (h.version < oldest_version || h.version > newest_version)
    r.fail(where, "file format version " + num(h.version) + " is not supported (vplane reads versions " +
                      num(oldest_version) + " to " + num(newest_version) + "; OpenVDB 10 writes " +
                      num(newest_version) + ")");
  r.get<std::uint32_t>(where, "library major version");
  r.get<std::uint32_t>(where, "library minor version");
  h.offsets = r.get<std::uint8_t>(where, "grid offsets flag") != 0;
  // Versions 220 and 221 have a compression byte here; 222 on store it per grid.
  char uuid[36];
  r.read(uuid, sizeof uuid, where, "UUID");
  if (!is_uuid(uuid)) r.fail(where, "the UUID is not 36 characters of the form 8-4-4-4-12 hex digits");
  return h;
}

// ---- Metadata ------------------------------------------------------------------

// Value sizes of OpenVDB 10's fixed-size metadata types (openvdb::initialize).
std::uint64_t fixed_metadata_size(const std::string& type) {
  static const std::map<std::string, std::uint64_t> sizes = {
      {"bool", 1},   {"double", 8}, {"float", 4},  {"int32", 4},  {"int64", 8},  {"vec2i", 8},
      {"vec2s", 8},  {"vec2d", 16}, {"vec3i", 12}, {"vec3s", 12}, {"vec3d", 24}, {"vec4i", 16},
      {"vec4s", 16}, {"vec4d", 32}, {"mat4s", 64}, {"mat4d", 128}};
  const auto it = sizes.find(type);
  return it == sizes.end() ? 0 : it->second;
}

// A blosc chunk's 16-byte header: version, versionlz, flags, typesize,
// nbytes (uncompressed), blocksize, cbytes (compressed, header included).
struct BloscHeader {
  std::uint32_t nbytes = 0, cbytes = 0;
};

BloscHeader check_blosc_header(Reader& r, std::uint64_t chunk, const std::string& where,
                               const std::string& what) {
  if (chunk < 16) r.fail(where, what + ": a blosc chunk of " + num(chunk) + " bytes is shorter than its 16-byte header");
  unsigned char head[16];
  r.read(head, sizeof head, where, what + " blosc header");
  BloscHeader b;
  std::memcpy(&b.nbytes, head + 4, 4);
  std::memcpy(&b.cbytes, head + 12, 4);
  if (b.cbytes != chunk)
    r.fail(where, what + ": blosc header says " + num(b.cbytes) + " compressed bytes, the chunk has " + num(chunk));
  r.skip(chunk - 16, where, what + " blosc data of " + num(chunk) + " bytes");
  return b;
}

// io::DelayedLoadMetadata::readValue: a leaf count, a mask chunk and a chunk
// of compressed sizes (each raw or blosc), inside the value's `size` bytes.
void check_delayed_load(Reader& r, const std::string& where, std::uint64_t size) {
  if (size == 0) return;
  const auto count = r.get<std::uint32_t>(where, "leaf count");
  // One entry per leaf node, and every leaf takes at least 64 bytes of the file.
  if (count > r.size() / 64)
    r.fail(where, "leaf count " + num(count) + " is more than a file of " + num(r.size()) + " bytes can hold");
  const std::uint64_t mask_bytes = count, sizes_bytes = std::uint64_t(count) * 8;
  auto part = [&](std::uint32_t bytes, std::uint64_t raw, const std::string& what) {
    if (bytes == 0) {
      r.skip(raw, where, what + " of " + num(raw) + " bytes");
      return;
    }
    r.need(bytes, where, what + " size " + num(bytes));
    const BloscHeader b = check_blosc_header(r, bytes, where, what);
    // The writer pads short buffers; more than that is damage.
    if (b.nbytes > raw + 256)
      r.fail(where, what + ": blosc header says " + num(b.nbytes) + " bytes for " + num(count) + " leaves");
  };
  part(r.get<std::uint32_t>(where, "mask size"), mask_bytes, "mask");
  const auto sizes = r.get<std::uint32_t>(where, "compressed sizes size");
  if (sizes != std::numeric_limits<std::uint32_t>::max()) part(sizes, sizes_bytes, "compressed sizes");
  r.skip(r.left(), where, "the rest");  // unknown trailing bytes are read and dropped
}

// Metadata::read: a uint32 size and the value. Returns a bool's value (else false).
bool check_metadata_value(Reader& r, const std::string& where, const std::string& type) {
  const auto size = r.get<std::uint32_t>(where, "value size");
  r.need(size, where, "value size " + num(size));
  const std::uint64_t end = r.pos() + size;
  Reader::Region region(r, end, "the end of its " + num(size) + "-byte value");
  bool value = false;
  if (const std::uint64_t fixed = fixed_metadata_size(type)) {
    // TypedMetadata<T>::readValue reads sizeof(T) whatever the size says.
    if (size != fixed)
      r.fail(where, "value size " + num(size) + " for a " + type + " (expected " + num(fixed) + ")");
    if (type == "bool") {
      const auto b = r.get<std::uint8_t>(where, "value");
      if (b > 1) r.fail(where, "a bool that is neither 0 nor 1");
      value = b == 1;
    }
  } else if (type == "__delayedload") {
    check_delayed_load(r, where, size);
  } else if (type != "string" && openvdb::Metadata::isRegisteredType(type)) {
    r.fail(where, "metadata type '" + shown(type) + "' is not one vplane can check");
  }
  // Strings and unregistered types (read as raw bytes) take the size as is.
  r.skip(end - r.pos(), where, "value");
  return value;
}

// MetaMap::readMeta: a count, then name, type name and value per entry.
// Returns whether values are saved as half floats: GridBase::saveFloatAsHalf()
// is the metadata "is_saved_as_half_float" (the descriptor's suffix only
// sets it until the grid's metadata replaces it), and it decides the reads.
bool check_metadata(Reader& r, const std::string& where) {
  bool half = false;
  const auto count = r.get<std::uint32_t>(where, "metadata count");
  r.need(std::uint64_t(count) * 12, where, "metadata count " + num(count) + " (12 bytes each at least)");
  for (std::uint32_t i = 0; i < count; ++i) {
    const std::string entry = where + ": metadata entry " + num(i + 1);
    const std::string name = r.string(entry, "name");
    const std::string type = r.string(entry, "type name");
    const std::string meta = where + ": metadata '" + shown(name) + "' (" + shown(type) + ")";
    const bool value = check_metadata_value(r, meta, type);
    if (name == "is_saved_as_half_float") {
      if (type != "bool") r.fail(meta, "is not a bool");
      half = value;
    }
  }
  return half;
}

// ---- Transform -----------------------------------------------------------------

// Bytes of each map's read(): matrices and Vec3d members (math/Maps.h).
void check_map(Reader& r, const std::string& where, const std::string& type, bool nested) {
  static const std::map<std::string, std::uint64_t> sizes = {
      {"AffineMap", 128},          {"UnitaryMap", 128},
      {"ScaleMap", 5 * 24},        {"UniformScaleMap", 5 * 24},
      {"TranslationMap", 24},      {"ScaleTranslateMap", 6 * 24},
      {"UniformScaleTranslateMap", 6 * 24}};
  if (const auto it = sizes.find(type); it != sizes.end()) {
    r.skip(it->second, where, type + " data of " + num(it->second) + " bytes");
    return;
  }
  if (type == "NonlinearFrustumMap" && !nested) {
    // A BBoxd, taper and depth, then the second map (always an AffineMap).
    r.skip(48 + 16, where, "frustum data of 64 bytes");
    const std::string second = r.string(where, "frustum's second map type");
    if (second != "AffineMap")
      r.fail(where, "frustum's second map is '" + shown(second) + "', not an AffineMap");
    check_map(r, where, second, true);
    return;
  }
  r.fail(where, "unknown map type '" + shown(type) + "'");
}

// Transform::read (file versions 219 on): the map's type name and its data.
void check_transform(Reader& r, const std::string& where) {
  const std::string type = r.string(where, "transform map type");
  check_map(r, where + ": transform", type, false);
}

// ---- Tree ----------------------------------------------------------------------

std::uint64_t count_on(const std::vector<unsigned char>& mask) {
  std::uint64_t n = 0;
  for (unsigned char b : mask) n += static_cast<std::uint64_t>(std::popcount(b));
  return n;
}

std::vector<unsigned char> read_mask(Reader& r, std::size_t bytes, const std::string& where,
                                     const std::string& field) {
  std::vector<unsigned char> m(bytes);
  r.read(m.data(), bytes, where, field);
  return m;
}

// io::readData through bloscFromStream / unzipFromStream / a plain read: an
// int64 size (negative: that many raw bytes, which must be all of them),
// then the chunk. Blosc decompresses from its header's sizes, so they must
// agree with the chunk and the destination.
void check_chunk(Reader& r, const std::string& where, std::uint64_t bytes, std::uint32_t compression) {
  if (!(compression & (compress_blosc | compress_zip))) {
    r.skip(bytes, where, "value data of " + num(bytes) + " bytes");
    return;
  }
  const auto n = r.get<std::int64_t>(where, "chunk size");
  if (n <= 0) {
    if (n == std::numeric_limits<std::int64_t>::min() || static_cast<std::uint64_t>(-n) != bytes)
      r.fail(where, "uncompressed chunk of " + std::to_string(n == std::numeric_limits<std::int64_t>::min() ? n : -n) +
                        " bytes for " + num(bytes) + " bytes of values");
    r.skip(bytes, where, "value data of " + num(bytes) + " bytes");
    return;
  }
  r.need(static_cast<std::uint64_t>(n), where, "chunk size " + num(static_cast<std::uint64_t>(n)));
  if (compression & compress_blosc) {
    const BloscHeader b = check_blosc_header(r, static_cast<std::uint64_t>(n), where, "chunk");
    if (b.nbytes != bytes)
      r.fail(where, "blosc chunk of " + num(b.nbytes) + " bytes for " + num(bytes) + " bytes of values");
  } else {
    r.skip(static_cast<std::uint64_t>(n), where, "zip chunk");
  }
}

// io::readCompressedValues for a node of `count` values with `active` of
// them on in its value mask of `mask_bytes` bytes.
void check_values(Reader& r, const Grid& g, const std::string& where, std::uint64_t count,
                  std::uint64_t active, std::size_t mask_bytes) {
  const auto flag = r.get<std::int8_t>(where, "compression flag");
  if (flag < 0 || flag > 6) r.fail(where, "compression flag " + std::to_string(flag) + " is not 0 to 6");
  // 2, 4, 5: one inactive value (5: two); 3, 4, 5: a selection mask.
  if (flag == 2 || flag == 4 || flag == 5) r.skip(g.value_size, where, "inactive value");
  if (flag == 5) r.skip(g.value_size, where, "second inactive value");
  if (flag >= 3 && flag <= 5) r.skip(mask_bytes, where, "selection mask");
  const std::uint64_t stored = (g.compression & compress_active_mask) && flag != 6 ? active : count;
  if (g.half && stored == 0) return;  // HalfReader reads nothing for no values
  check_chunk(r, where, stored * g.stored_size, g.compression);
}

// LeafNode<T, 3>::readTopology: the value mask. Returns 1 (one leaf).
std::uint64_t check_leaf_topology(Reader& r, const std::string& where) {
  r.skip(64, where, "leaf value mask");
  return 1;
}

// InternalNode<ChildT, log2dim>::readTopology: child and value masks, the
// node's values, then every child. Returns the leaves below.
std::uint64_t check_internal_topology(Reader& r, const Grid& g, const std::string& where,
                                      int log2dim) {
  const std::size_t values = std::size_t(1) << (3 * log2dim), mask_bytes = values / 8;
  const auto child_mask = read_mask(r, mask_bytes, where, "child mask");
  const auto value_mask = read_mask(r, mask_bytes, where, "value mask");
  check_values(r, g, where + " values", values, count_on(value_mask), mask_bytes);
  std::uint64_t leaves = 0;
  const std::uint64_t children = count_on(child_mask);
  for (std::uint64_t c = 0; c < children; ++c) {
    const std::string child = where + " child " + num(c + 1);
    leaves += log2dim == 5 ? check_internal_topology(r, g, child, 4) : check_leaf_topology(r, child);
  }
  return leaves;
}

// Tree::readTopology and RootNode::readTopology (current format): buffer
// count, background, tiles and children. Returns the number of leaves.
std::uint64_t check_topology(Reader& r, const Grid& g, const std::string& where) {
  const auto buffers = r.get<std::int32_t>(where, "buffer count");
  if (buffers != 1) r.fail(where, "buffer count " + std::to_string(buffers) + " (expected 1)");
  r.skip(g.value_size, where, "background value");
  const auto tiles = r.get<std::uint32_t>(where, "root tile count");
  const auto children = r.get<std::uint32_t>(where, "root child count");
  const std::uint64_t tile_bytes = 12 + g.value_size + 1;
  // A child: its origin, two 4096-byte masks and a compression flag at least.
  const std::uint64_t child_bytes = 12 + 2 * 4096 + 1;
  r.need(std::uint64_t(tiles) * tile_bytes, where,
         "root tile count " + num(tiles) + " (" + num(tile_bytes) + " bytes each)");
  r.need(std::uint64_t(tiles) * tile_bytes + std::uint64_t(children) * child_bytes, where,
         "root child count " + num(children) + " (" + num(child_bytes) + " bytes each at least)");
  // Keys are origins of 4096^3 blocks, each at most once (OpenVDB would
  // replace, and leak, an earlier entry with the same key).
  std::set<std::array<std::int32_t, 3>> keys;
  auto key = [&](const std::string& entry) {
    std::array<std::int32_t, 3> k;
    r.read(k.data(), sizeof k, where, entry + " origin");
    for (std::int32_t c : k)
      if (c % 4096 != 0)
        r.fail(where, entry + " origin (" + std::to_string(k[0]) + ", " + std::to_string(k[1]) + ", " +
                          std::to_string(k[2]) + ") is not a multiple of 4096");
    if (!keys.insert(k).second) r.fail(where, entry + " has the same origin as an earlier entry");
  };
  for (std::uint32_t t = 0; t < tiles; ++t) {
    const std::string entry = "root tile " + num(t + 1);
    key(entry);
    r.skip(g.value_size, where, entry + " value");
    if (r.get<std::uint8_t>(where, entry + " active flag") > 1)
      r.fail(where, entry + " active flag is neither 0 nor 1");
  }
  std::uint64_t leaves = 0;
  for (std::uint32_t c = 0; c < children; ++c) {
    const std::string entry = "root child " + num(c + 1);
    key(entry);
    leaves += check_internal_topology(r, g, where + ": " + entry, 5);
  }
  return leaves;
}

// LeafNode::readBuffers (io::Stream is not seekable, so each leaf's value
// mask is read again here), once per leaf.
void check_leaf_buffers(Reader& r, const Grid& g, const std::string& where, std::uint64_t leaves) {
  for (std::uint64_t i = 0; i < leaves; ++i) {
    const std::string leaf = where + ": leaf buffer " + num(i + 1);
    const auto mask = read_mask(r, 64, leaf, "value mask");
    check_values(r, g, leaf, 512, count_on(mask), 64);
  }
}

// ---- Grids ---------------------------------------------------------------------

// "Tree_float_5_4_3" -> its value type; the grid types whose leaves store
// plain values (bool, mask and point grids have other layouts).
Grid grid_values(Reader& r, const Descriptor& d) {
  static const std::map<std::string, std::pair<std::uint64_t, std::uint64_t>> sizes = {
      {"float", {4, 2}},  {"double", {8, 2}},  {"int32", {4, 4}}, {"int64", {8, 8}},
      {"vec3s", {12, 6}}, {"vec3d", {24, 6}}, {"vec3i", {12, 12}}};
  const std::string prefix = "Tree_", suffix = "_5_4_3";
  std::string value;
  if (d.type.size() > prefix.size() + suffix.size() && d.type.starts_with(prefix) &&
      d.type.ends_with(suffix))
    value = d.type.substr(prefix.size(), d.type.size() - prefix.size() - suffix.size());
  const auto it = sizes.find(value);
  if (it == sizes.end()) {
    if (!openvdb::GridBase::isRegistered(d.type))
      r.fail(d.where, "unknown grid type '" + shown(d.type) + "'");
    r.fail(d.where, "holds " + shown(value.empty() ? d.type : value) +
                        " values; vplane reads float grids only");
  }
  Grid g;
  g.value_size = it->second.first;
  g.stored_size = it->second.first;
  g.half_size = it->second.second;
  return g;
}

// GridDescriptor::read: unique name, type (maybe with the half suffix),
// instance parent, and the three offsets.
Descriptor check_descriptor(Reader& r, const Header& h, std::uint32_t index) {
  const std::string where = "grid descriptor " + num(index);
  const std::string name = r.string(where, "name");
  Descriptor d;
  d.type = r.string(where, "type name");
  if (d.type.ends_with(half_suffix)) d.type.resize(d.type.size() - std::strlen(half_suffix));
  d.instance = !r.string(where, "instance parent name").empty();
  d.grid_pos = r.get<std::int64_t>(where, "grid position");
  d.block_pos = r.get<std::int64_t>(where, "block position");
  d.end_pos = r.get<std::int64_t>(where, "end position");
  // The name up to the record separator OpenVDB adds to repeated names.
  d.where = "grid " + num(index) + " ('" + shown(name.substr(0, name.find('\x1e'))) + "')";
  if (h.offsets) {
    const auto here = static_cast<std::int64_t>(r.pos()), size = static_cast<std::int64_t>(r.size());
    if (d.grid_pos != here)
      r.fail(where, "grid position " + std::to_string(d.grid_pos) + " is not where the grid starts (byte " +
                        std::to_string(here) + ")");
    if (d.end_pos < here || d.end_pos > size)
      r.fail(where, "end position " + std::to_string(d.end_pos) + " is outside the file's " + num(r.size()) +
                        " bytes after the descriptor (truncated or damaged)");
    // Instances have no topology and no block position.
    if (!d.instance && (d.block_pos < here || d.block_pos > d.end_pos))
      r.fail(where, "block position " + std::to_string(d.block_pos) + " is not between the grid position " +
                        std::to_string(here) + " and the end position " + std::to_string(d.end_pos));
  }
  return d;
}

// Archive::readGrid: compression flags, metadata, transform, topology and
// leaf buffers (instances: no topology, no buffers). With grid offsets the
// topology must end at the block position and the buffers at the end position.
void check_grid(Reader& r, const Header& h, const Descriptor& d) {
  Grid g = grid_values(r, d);
  const std::uint64_t end = h.offsets ? static_cast<std::uint64_t>(d.end_pos) : r.size();
  Reader::Region grid(r, end, "the grid's end position " + num(end));
  g.compression = r.get<std::uint32_t>(d.where, "compression flags");
  if (check_metadata(r, d.where)) {
    g.stored_size = g.half_size;
    g.half = g.stored_size != g.value_size;  // integer values are read whole
  }
  check_transform(r, d.where);
  if (d.instance) {
    if (h.offsets && r.pos() != end)
      r.fail(d.where, "the instance ends at byte " + num(r.pos()) + ", not at its end position " + num(end));
    return;
  }
  std::uint64_t leaves = 0;
  {
    const std::uint64_t block = h.offsets ? static_cast<std::uint64_t>(d.block_pos) : end;
    Reader::Region topology(r, block, "the grid's block position " + num(block));
    leaves = check_topology(r, g, d.where);
    if (h.offsets && r.pos() != block)
      r.fail(d.where, "the topology ends at byte " + num(r.pos()) + ", not at the block position " + num(block));
  }
  check_leaf_buffers(r, g, d.where, leaves);
  if (h.offsets && r.pos() != end)
    r.fail(d.where, "the leaf buffers end at byte " + num(r.pos()) + ", not at the end position " + num(end));
}

}  // namespace

void check_vdb_file(const std::string& path) {
  openvdb::initialize();  // for the registries of grid and metadata types; idempotent
  Reader r(path);
  const Header h = check_header(r);
  check_metadata(r, "file metadata");
  const auto count = r.get<std::int32_t>("header", "grid count");
  // A descriptor (three lengths, three offsets) and a grid (compression,
  // metadata count, map type length) take at least 48 bytes.
  if (count < 0) r.fail("header", "grid count " + std::to_string(count) + " is negative");
  r.need(std::uint64_t(count) * 48, "header", "grid count " + std::to_string(count) + " (48 bytes each at least)");
  for (std::int32_t i = 0; i < count; ++i) {
    const Descriptor d = check_descriptor(r, h, static_cast<std::uint32_t>(i + 1));
    check_grid(r, h, d);
  }
}

}  // namespace vplane::datasets
