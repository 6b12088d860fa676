// The compact layout on the Bayer path: cells implied by cumulative counts.
//
// On the Bayer path a sample takes a run of consecutive vacant positions,
// and the path itself spreads any run over the net (engine/search_path.h).
// So the plane keeps no cells: sample j of a pixel owns the path positions
// [cum_{j-1}, cum_j), cum_j in its record (SampleRecord::slot), and the cell
// at position p belongs to the first sample whose cum exceeds p. A tool
// rewrites counts, not cells:
//
//  * carry policy: after an edit at sample a the counts behind it are
//    round(N (1 - T_j)) differences again. The pass starts at the first
//    selected sample (no work in front of it: the prefix transmittances
//    T_j, products of (1 - O), are kept after every 8th record, so the
//    one in front of any record is at most 7 multiplications away) and
//    stops where
//    nothing behind can change: the net full before and after the edit, or
//    an unchanged prefix past the last edited sample. With
//    PlaneConfig::stop_at_full it also stops where
//    the edited net fills up, dropping the samples behind (they own no
//    cell); the renderer continues the ray from there if cells reopen.
//  * paper policy: its counts depend only on counts (floor of a share of
//    the cells in play), so the same records carry them; its own early
//    exits are the pool running dry and the last owning sample.
//
// Each pixel is one contiguous block (header, records, prefix products) taken
// from the plane's arena by bumping a pointer, so neither an edit nor a
// refinement calls the heap (a chunk is taken every 64 KiB to 4 MiB).
// "Cells written" counts the path positions whose owner changed.
#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <limits>
#include <mutex>
#include <new>
#include <stdexcept>
#include <type_traits>

#include <sys/mman.h>
#include <unistd.h>

#include "engine/plane_impl.h"
#include "engine/tool_math.h"

namespace vplane::engine {

namespace {

using plane_detail::max_sample_id;
using plane_detail::record;
// The slot of a record that has no run yet (spliced in by a refinement).
constexpr std::uint16_t fresh = plane_detail::no_slot;

// The memory of planes: chunks of 64 KiB to 4 MiB. Chunks of 2 MiB and
// more are mapped on a 2 MiB boundary with MADV_HUGEPAGE, so that a fresh
// chunk's first touch costs one fault per 2 MiB instead of one per 4 KiB
// page. The chunks of a plane that goes are kept for the next plane, as a
// re-render or the next render of a session would take them: measured, the
// first touch of fresh memory was a third of the fill of a first render
// (see results/README.md for both numbers). The cache keeps up to the most
// the process's planes have held at once (at least 512 MiB, at most a
// quarter of the machine's memory): a fixed 512 MiB made the scale-4
// sloth's progressive runs, whose plane ends at 1.1 GB, fault half their
// chunks afresh in every run, where the sample buffer's freed memory stays
// with the process (results/progressive/README.md).
struct Chunk {
  std::byte* mem;
  std::size_t size;
  bool mapped;  // mmap'd rather than new[]
};

class ChunkCache {
 public:
  static constexpr std::size_t keep_least = std::size_t(512) << 20;
  static ChunkCache& instance() {
    static ChunkCache* c = new ChunkCache;  // never destroyed: planes may outlive statics
    return *c;
  }
  Chunk take(std::size_t size) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      for (std::size_t i = free_.size(); i-- > 0;)
        if (free_[i].size == size) {
          const Chunk c = free_[i];
          free_[i] = free_.back();
          free_.pop_back();
          held_ -= size;
          in_use(size);
          return c;
        }
    }
    const Chunk c = obtain(size);  // may throw: counted once it is there
    std::lock_guard<std::mutex> lock(mutex_);
    in_use(size);
    return c;
  }
  void give(const Chunk& c) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      used_ -= c.size;
      if (held_ + c.size <= std::clamp(peak_, keep_least, std::max(keep_least, most_))) {
        free_.push_back(c);
        held_ += c.size;
        return;
      }
    }
    release(c);
  }

 private:
  // Under the lock: a chunk handed out.
  void in_use(std::size_t size) {
    used_ += size;
    peak_ = std::max(peak_, used_);
  }
  static std::size_t machine_quarter() {
    const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGESIZE);
    return pages > 0 && page > 0 ? std::size_t(pages) / 4 * std::size_t(page) : keep_least;
  }
  std::size_t used_ = 0, peak_ = 0;  // bytes in planes now, and the most at once
  const std::size_t most_ = machine_quarter();
  static constexpr std::size_t huge = std::size_t(2) << 20;
  static Chunk obtain(std::size_t size) {
    if (size >= huge && size % huge == 0) {
      void* p = mmap(nullptr, size + huge, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
      if (p != MAP_FAILED) {
        auto* raw = static_cast<std::byte*>(p);
        const std::size_t lead = (huge - reinterpret_cast<std::uintptr_t>(raw) % huge) % huge;
        if (lead) munmap(raw, lead);
        if (huge - lead) munmap(raw + lead + size, huge - lead);
        madvise(raw + lead, size, MADV_HUGEPAGE);
        return {raw + lead, size, true};
      }
    }
    return {new std::byte[size], size, false};
  }
  static void release(const Chunk& c) {
    if (c.mapped)
      munmap(c.mem, c.size);
    else
      delete[] c.mem;
  }
  std::mutex mutex_;
  std::vector<Chunk> free_;
  std::size_t held_ = 0;
};

// Blocks taken by bumping a pointer through chunks, each thread through a
// chunk of its own (no shared counter on the way); a chunk is never given
// back before the plane goes, a block that moves is left dead.
class Arena {
 public:
  Arena() : id_(next_id()) {}
  Arena(const Arena&) = delete;
  Arena& operator=(const Arena&) = delete;
  ~Arena() {
    for (const Chunk& c : chunks_) ChunkCache::instance().give(c);
  }

  void* allocate(std::size_t n) {
    n = (n + 15) & ~std::size_t(15);
    Local& l = local();
    if (l.arena != id_ || std::size_t(l.end - l.at) < n) {
      // A thread's chunks in this arena grow 4 x from 64 KiB to 4 MiB, so
      // a thread that allocates once (a continued ray) takes little, and a
      // whole render reaches the huge-page chunks.
      const std::size_t last = l.arena == id_ ? l.size : 0;
      const std::size_t size = std::max(n, std::clamp<std::size_t>(4 * last, std::size_t(64) << 10, std::size_t(4) << 20));
      const Chunk c = ChunkCache::instance().take(size);
      std::lock_guard<std::mutex> lock(mutex_);
      chunks_.push_back(c);
      l = {id_, c.mem, c.mem + c.size, c.size};
    }
    void* p = l.at;
    l.at += n;
    return p;
  }
  // Bytes of every chunk.
  std::size_t held() const {
    std::size_t s = 0;
    for (const Chunk& c : chunks_) s += c.size;
    return s;
  }

 private:
  struct Local {
    std::uint64_t arena = 0;  // which arena the chunk below belongs to
    std::byte* at = nullptr;
    std::byte* end = nullptr;
    std::size_t size = 0;  // of that chunk
  };
  static Local& local() {
    thread_local Local l;
    return l;
  }
  static std::uint64_t next_id() {
    static std::atomic<std::uint64_t> n{0};
    return ++n;
  }
  std::uint64_t id_;
  std::mutex mutex_;
  std::vector<Chunk> chunks_;
};

// A plane's per-pixel arrays (block pointers, class masks), zeroed, from
// the chunk cache: as vectors they were mapped and faulted in afresh by
// every plane (glibc maps blocks this large and gives them back when they
// are freed), which was 0.7 ms of serial page faults in a Table I render
// that takes 31 ms; the cache's chunks come back mapped.
template <class T>
class PixelArray {
  static_assert(std::is_trivially_copyable_v<T>);

 public:
  explicit PixelArray(std::size_t n) : n_(n) {
    if (n_ == 0) return;
    chunk_ = ChunkCache::instance().take((n_ * sizeof(T) + 4095) & ~std::size_t(4095));
    std::memset(chunk_.mem, 0, n_ * sizeof(T));
  }
  PixelArray(const PixelArray& o) : PixelArray(o.n_) { *this = o; }
  PixelArray& operator=(const PixelArray& o) {
    if (this == &o) return *this;
    if (n_ != o.n_) throw std::logic_error("virtual plane: pixel arrays of different sizes");
    if (n_) std::memcpy(chunk_.mem, o.chunk_.mem, n_ * sizeof(T));
    return *this;
  }
  ~PixelArray() {
    if (chunk_.mem) ChunkCache::instance().give(chunk_);
  }
  T* data() { return reinterpret_cast<T*>(chunk_.mem); }
  const T* data() const { return reinterpret_cast<const T*>(chunk_.mem); }
  std::size_t size() const { return n_; }
  std::size_t bytes() const { return chunk_.size; }
  T& operator[](std::size_t i) { return data()[i]; }
  const T& operator[](std::size_t i) const { return data()[i]; }
  const T* begin() const { return data(); }
  const T* end() const { return data() + n_; }

 private:
  std::size_t n_;
  Chunk chunk_{nullptr, 0, false};
};

// A pass's change to a block's colour sums, kept in registers: the
// records the pass writes may alias the header as far as the compiler
// knows, so adding to Block::sum per record went through memory (+40 % on
// Table I's reduction in bench_edits).
struct ColourDelta {
  std::uint32_t d[3] = {0, 0, 0};
  void add(const SampleRecord& q, int dc) {
    const auto k = static_cast<std::uint32_t>(dc);
    d[0] += k * q.rgb[0];
    d[1] += k * q.rgb[1];
    d[2] += k * q.rgb[2];
  }
  // Adds the change to sums (wrapping as unsigned: they end where the counts say).
  void apply(std::uint32_t* sum) const {
    sum[0] += d[0];
    sum[1] += d[1];
    sum[2] += d[2];
  }
};

// One pixel: this header, then `cap` records, then a prefix transmittance
// after every `stride`-th record (17 bytes a sample).
//
// Prefix products every `stride` records, not after every record: a pass
// over the whole pixel (a reduction everywhere) reads and writes every
// byte of its records, and the 8-byte product of each was a third of them.
// The product in front of any record is the last checkpoint multiplied by
// at most stride - 1 opacities, in the order a walk multiplies them, so it
// is the same double as before (and the same as the ray's).
struct Block {
  static constexpr std::uint32_t stride = 8;
  std::uint32_t size = 0, cap = 0;
  std::uint64_t classes = 0;  // bit (class & 63) of every record held: O(1) rejection
  std::uint16_t filled = 0;
  // sum of count x rgb over the records, per channel: the pixel's colour
  // times 255 N, kept by every tool as counts change (so that the image is
  // ready when a tool returns, as the other methods' images are).
  std::uint32_t sum[3] = {0, 0, 0};

  void recompute_colour() {
    ColourDelta c;
    for (std::uint32_t j = 0; j < size; ++j) c.add(recs()[j], recs()[j].count);
    sum[0] = sum[1] = sum[2] = 0;
    c.apply(sum);
  }
  // Everything but the records and the capacity, into a new block.
  void copy_header_to(Block& to) const {
    to.size = size;
    to.classes = classes;
    to.filled = filled;
    std::memcpy(to.sum, sum, sizeof sum);
  }

  SampleRecord* recs() { return reinterpret_cast<SampleRecord*>(this + 1); }
  const SampleRecord* recs() const { return reinterpret_cast<const SampleRecord*>(this + 1); }
  // marks()[m] = prod of (1 - O_i) over i < stride (m + 1), multiplied in
  // order (engine::absorb); cap / stride of them. A pass rewrites them from
  // the first edited sample (mark()).
  double* marks() { return reinterpret_cast<double*>(recs() + cap); }
  const double* marks() const { return reinterpret_cast<const double*>(recs() + cap); }
  static std::size_t marks_for(std::size_t n) { return n / stride; }
  // After record j, whose product is t: its checkpoint, if it has one.
  void mark(std::size_t j, double t) {
    if (j % stride == stride - 1) marks()[j / stride] = t;
  }
  // The product of (1 - O_i) over the records in front of j.
  double t_before(std::size_t j) const {
    const std::size_t m = j / stride;
    double t = m ? marks()[m - 1] : 1.0;
    for (std::size_t i = m * stride; i < j; ++i) t = absorb(t, recs()[i].opacity);
    return t;
  }
  double t() const { return t_before(size); }
  int cum_before(std::size_t j) const { return j ? recs()[j - 1].slot : 0; }
  static std::size_t bytes_for(std::uint32_t cap) {
    return sizeof(Block) + std::size_t(cap) * sizeof(SampleRecord) + marks_for(cap) * sizeof(double);
  }
  // Bytes a spare record slot takes, checkpoint share included.
  static constexpr double per_record = sizeof(SampleRecord) + double(sizeof(double)) / stride;
};
static_assert(sizeof(Block) % alignof(double) == 0 && sizeof(SampleRecord) % alignof(double) == 0);

inline std::uint64_t class_bit(std::uint8_t c) { return std::uint64_t(1) << (c & 63); }

// Positions [p0, max(old end, new end)) whose owner differs between an old
// and a new list of runs (depth key, end), ends non-decreasing from p0.
struct Run {
  std::uint32_t id;
  int end;
};
std::size_t changed_positions(std::span<const Run> o, std::span<const Run> n, int p0) {
  const int end = std::max(o.empty() ? p0 : o.back().end, n.empty() ? p0 : n.back().end);
  std::size_t i = 0, j = 0, changed = 0;
  for (int p = p0; p < end;) {
    while (i < o.size() && o[i].end <= p) ++i;
    while (j < n.size() && n[j].end <= p) ++j;
    const std::int64_t a = i < o.size() ? std::int64_t(o[i].id) : -1, b = j < n.size() ? std::int64_t(n[j].id) : -1;
    const int q = std::min({i < o.size() ? o[i].end : end, j < n.size() ? n[j].end : end, end});
    if (a != b) changed += static_cast<std::size_t>(q - p);
    p = q;
  }
  return changed;
}

// One insertion or replacement of a splice: `samples` go in at record
// index `at`, replacing the record there if `remove`.
struct Splice {
  std::size_t at;
  bool remove;
  std::span<const Sample> samples;
};

class RunPlane final : public VirtualPlane::Impl {
 public:
  explicit RunPlane(const PlaneConfig& c)
      : Impl(c),
        n_(path.cells()),
        carry_(n_),
        scale_(n_),
        truncate_(c.stop_at_full && c.policy == Policy::carry),
        pixels_(static_cast<std::size_t>(c.width) * static_cast<std::size_t>(c.height)),
        masks_(pixels_.size()) {}

  std::size_t fill(int x, int y, std::span<const Sample> in) override {
    if (in.empty()) return 0;
    Block*& bp = slot(x, y);
    // Check the whole batch before touching the pixel: a bad batch changes nothing.
    plane_detail::check_fill(in, bp && bp->size ? std::int64_t(bp->recs()[bp->size - 1].id) : -1);
    reserve(bp, (bp ? bp->size : 0) + in.size());
    Block& b = *bp;
    // The header's fields and the colour sums stay in locals during the
    // loop: the records it writes may alias the header as far as the
    // compiler knows, so a size, class mask and sums were stored and
    // reloaded per sample (6 % of the fill's instructions; the quantizer's
    // lanes below took another 19 %, results/README.md).
    SampleRecord* const r = b.recs();
    double* const marks = b.marks();
    std::uint32_t size = b.size;
    std::uint64_t classes = b.classes;
    double t = b.t();
    const int before = b.filled;
    const int n = n_;
    const auto run = [&](auto carry_policy) {
      int filled = before;
#if defined(__SSE2__)
      // The colour sums in three int32 lanes: a channel (<= 255) times the
      // count (<= 4096) by one pmaddwd, the upper halves being zero.
      __m128i sums = _mm_setzero_si128();
#else
      std::uint32_t sums[3] = {0, 0, 0};
#endif
      for (const Sample& s : in) {
        SampleRecord q;
        q.opacity = static_cast<float>(sanitize_opacity(s.opacity));
        q.id = s.id;
#if defined(__SSE2__)
        const __m128i lanes = quantize_lanes(s.colour);
        // rgb and class_id are four adjacent bytes of the record, stored as
        // one little-endian word.
        const std::uint32_t word = pack_lanes(lanes) | std::uint32_t(s.class_id) << 24;
        static_assert(offsetof(SampleRecord, class_id) == offsetof(SampleRecord, rgb) + 3);
        static_assert(std::endian::native == std::endian::little);
        std::memcpy(reinterpret_cast<unsigned char*>(&q) + offsetof(SampleRecord, rgb), &word, sizeof word);
#else
        quantize_rgb(s.colour, q.rgb);
        q.class_id = s.class_id;
#endif
        t = absorb(t, q.opacity);
        int c;
        if constexpr (decltype(carry_policy)::value)
          c = std::max(filled, carry_filled(t, n));  // non-decreasing along a ray (the max only guards that)
        else
          c = filled < n ? filled + paper_share(n - filled, q.opacity) : filled;
        const auto k = static_cast<std::uint32_t>(c - filled);
        q.count = static_cast<std::uint16_t>(k);
        q.slot = static_cast<std::uint16_t>(c);
#if defined(__SSE2__)
        sums = _mm_add_epi32(sums, _mm_madd_epi16(lanes, _mm_set1_epi32(static_cast<int>(k))));
#else
        for (int ch = 0; ch < 3; ++ch) sums[ch] += k * q.rgb[ch];
#endif
        filled = c;
        classes |= class_bit(s.class_id);
        if (size % Block::stride == Block::stride - 1) marks[size / Block::stride] = t;
        r[size++] = q;
      }
#if defined(__SSE2__)
      alignas(16) std::uint32_t add[4];
      _mm_store_si128(reinterpret_cast<__m128i*>(add), sums);
#else
      const std::uint32_t* add = sums;
#endif
      for (int ch = 0; ch < 3; ++ch) b.sum[ch] += add[ch];
      return filled;
    };
    const int filled = carry() ? run(std::true_type{}) : run(std::false_type{});
    b.size = size;
    b.classes = classes;
    b.filled = static_cast<std::uint16_t>(filled);
    masks_[index(x, y)] = classes;
    return static_cast<std::size_t>(filled - before);
  }

  EditStats set_opacities(int x, int y, std::span<const std::pair<std::uint32_t, double>> in) override {
    EditStats st;
    Block* b = find(x, y);
    if (!b || in.empty()) return st;
    std::size_t prev = 0;
    for (std::size_t k = 0; k < in.size(); ++k) {
      const std::int64_t j = index_of(*b, in[k].first);
      if (j < 0) throw std::invalid_argument("virtual plane: no sample with that id in the pixel");
      if (k > 0 && static_cast<std::size_t>(j) <= prev) throw std::invalid_argument("virtual plane: edits must be front to back");
      prev = static_cast<std::size_t>(j);
    }
    // Ids are increasing, so the k-th edit's record is found walking forward.
    std::size_t k = 0;
    const std::size_t a = static_cast<std::size_t>(index_of(*b, in.front().first));
    edit(slot(x, y), a, static_cast<std::size_t>(index_of(*b, in.back().first)), st,
         [&](std::size_t, SampleRecord& r) {
           if (k >= in.size() || r.id != in[k].first) return false;
           const auto o = static_cast<float>(sanitize_opacity(in[k++].second));
           if (o == r.opacity) return false;
           r.opacity = o;
           return true;
         });
    return st;
  }

  EditStats set_opacities_at(int x, int y, std::span<const std::pair<std::size_t, double>> in) override {
    EditStats st;
    Block* b = find(x, y);
    if (!b || in.empty()) return st;
    for (std::size_t k = 0; k < in.size(); ++k) {
      if (in[k].first >= b->size) throw std::invalid_argument("virtual plane: no sample with that index in the pixel");
      if (k > 0 && in[k].first <= in[k - 1].first) throw std::invalid_argument("virtual plane: edits must be front to back");
    }
    std::size_t k = 0;
    edit(slot(x, y), in.front().first, in.back().first, st, [&](std::size_t j, SampleRecord& r) {
      if (k >= in.size() || j != in[k].first) return false;
      const auto o = static_cast<float>(sanitize_opacity(in[k++].second));
      if (o == r.opacity) return false;
      r.opacity = o;
      return true;
    });
    return st;
  }

  void scale_at(int x, int y, const Selection& sel, std::uint64_t folded, double factor, EditStats& st) override {
    Block*& bp = slot(x, y);
    // O(1) and without touching the pixel's block: no record of a selected class.
    if (bp && (masks_[index(x, y)] & folded)) scale(bp, sel, folded, ClassWords(sel.classes), factor, st);
  }

  void scale_rect(int x0, int y0, int x1, int y1, const Selection& sel, std::uint64_t folded, double factor,
                  EditStats& st, std::vector<PixelChange>& changed) override {
    check_xy(x0, y0);
    check_xy(x1 - 1, y1 - 1);
    const std::uint8_t* in = sel.mask ? sel.mask->data() : nullptr;
    const ClassWords words(sel.classes);
    // A pixel the selection may touch has its block's first lines fetched
    // `ahead` pixels before its turn, across the end of a row: an edit out
    // of cache waits on a block per pixel, and a region a few pixels wide
    // (Table I's heart) left each row's first pixels without one.
    constexpr int ahead = 8;
    int ax = x0, ay = y0;  // the pixel `ahead` places in front
    const auto fetch_next = [&] {
      if (ay >= y1) return;
      const std::size_t p = index(ax, ay);
      if ((masks_[p] & folded) && (!in || in[p])) {
        const char* b = reinterpret_cast<const char*>(pixels_[p]);
        __builtin_prefetch(b);
        __builtin_prefetch(b + 64);
        __builtin_prefetch(b + 128);
      }
      if (++ax == x1) {
        ax = x0;
        ++ay;
      }
    };
    for (int k = 0; k < ahead; ++k) fetch_next();
    for (int y = y0; y < y1; ++y) {
      const std::size_t row = index(0, y);
      const std::uint64_t* m = masks_.data() + row;
      for (int x = x0; x < x1; ++x) {
        fetch_next();
        // O(1) and without touching the pixel's block: no record of a selected class.
        if (!(m[x] & folded) || (in && !in[row + static_cast<std::size_t>(x)])) continue;
        edit_noting(x, y, st, changed,
                    [&] { scale(pixels_[row + static_cast<std::size_t>(x)], sel, folded, words, factor, st); });
      }
    }
  }

  EditStats refine(int x, int y, std::span<const Replacement> reps) override {
    EditStats st;
    Block*& bp = slot(x, y);
    if (!bp || reps.empty()) return st;
    const Block& b = *bp;
    const SampleRecord* r = b.recs();
    // Check every replacement first so that a bad one changes nothing.
    thread_local std::vector<Splice> ops;
    ops.clear();
    std::int64_t last = -1;  // the merged sequence must stay strictly increasing
    std::size_t next = 0;    // records before it are checked
    for (const Replacement& rep : reps) {
      const std::int64_t j = index_of(b, rep.id);
      if (j < 0) throw std::invalid_argument("virtual plane: refine: no sample with that id");
      const auto ju = static_cast<std::size_t>(j);
      if (!ops.empty() && ju <= ops.back().at)
        throw std::invalid_argument("virtual plane: refine: replacements must be front to back");
      for (; next < ju; ++next) last = r[next].id;
      const std::uint32_t hi = ju + 1 < b.size ? r[ju + 1].id : UINT32_MAX;
      for (const Sample& s : rep.fine) {
        if (std::int64_t(s.id) <= last || s.id >= hi || s.id > max_sample_id)
          throw std::invalid_argument("virtual plane: refine: fine ids must lie between the neighbours");
        last = s.id;
      }
      next = ju + 1;
      ops.push_back({ju, true, rep.fine});
    }
    ++st.pixels;
    st.samples += reps.size();
    if (carry()) {
      splice_carry(bp, ops, st);
    } else {
      save_runs(*bp, ops.front().at);
      for (std::size_t k = ops.size(); k-- > 0;) paper_refine(bp, ops[k]);
      finish_paper(bp, ops.front().at, st);
    }
    masks_[index(x, y)] = bp->classes;
    return st;
  }

  EditStats insert(int x, int y, std::span<const Sample> in) override {
    EditStats st;
    if (in.empty()) return st;
    const Block* q = find(x, y);
    plane_detail::check_insert(in, [&](std::uint32_t id) { return q && index_of(*q, id) >= 0; });
    Block*& bp = slot(x, y);
    reserve(bp, bp ? bp->size : 0);
    ++st.pixels;
    st.samples += in.size();
    // Samples that go in at the same record index form one splice.
    thread_local std::vector<Splice> ops;
    ops.clear();
    for (std::size_t i = 0; i < in.size();) {
      const std::size_t at = lower_bound(*bp, in[i].id);
      std::size_t e = i + 1;
      const std::uint32_t hi = at < bp->size ? bp->recs()[at].id : UINT32_MAX;
      while (e < in.size() && in[e].id < hi) ++e;
      ops.push_back({at, false, in.subspan(i, e - i)});
      i = e;
    }
    if (carry()) {
      splice_carry(bp, ops, st);
    } else {
      save_runs(*bp, ops.front().at);
      // Each a zero-opacity sample intensified to its opacity, front to back.
      std::size_t shift = 0;
      for (const Splice& op : ops)
        for (std::size_t i = 0; i < op.samples.size(); ++i) {
          const std::size_t at = op.at + shift;
          const Splice one{at, false, op.samples.subspan(i, 1)};
          splice(bp, std::span(&one, 1));
          SampleRecord& rec = bp->recs()[at];
          const float o = rec.opacity;
          rec.opacity = 0.0f;
          rec.count = 0;
          if (o > 0.0f) paper_intensify(*bp, at, o);
          bp->recs()[at].opacity = o;
          ++shift;
        }
      finish_paper(bp, ops.front().at, st);
    }
    masks_[index(x, y)] = bp->classes;
    return st;
  }

  EditStats drop_behind_full(int x, int y) override {
    EditStats st;
    Block* b = find(x, y);
    if (!truncate_ || !b || b->filled < n_) return st;
    const SampleRecord* r = b->recs();
    const std::size_t f = static_cast<std::size_t>(
        std::lower_bound(r, r + b->size, n_, [](const SampleRecord& q, int v) { return int(q.slot) < v; }) - r);
    if (f + 1 < b->size) {
      st.dropped_from = r[f + 1].id;
      b->size = static_cast<std::uint32_t>(f + 1);
    }
    return st;
  }

  std::unique_ptr<VirtualPlane::Impl> clone() const override {
    auto c = std::make_unique<RunPlane>(config);
    for (std::size_t i = 0; i < pixels_.size(); ++i) {
      const Block* b = pixels_[i];
      if (!b) continue;
      Block* nb = c->make(b->size);
      b->copy_header_to(*nb);
      std::memcpy(nb->recs(), b->recs(), b->size * sizeof(SampleRecord));
      std::memcpy(nb->marks(), b->marks(), Block::marks_for(b->size) * sizeof(double));
      c->pixels_[i] = nb;
    }
    c->masks_ = masks_;
    return c;
  }

  glm::vec4 pixel(int x, int y) const override {
    const Block* b = find(x, y);
    if (!b) return glm::vec4(0.0f);
    return scale_(b->sum, b->filled);
  }
  bool allocated(int x, int y) const override { return find(x, y) != nullptr; }
  int filled(int x, int y) const override {
    const Block* b = find(x, y);
    return b ? b->filled : 0;
  }
  double transmittance(int x, int y) const override {
    const Block* b = find(x, y);
    return b ? b->t() : 1.0;
  }
  std::span<const SampleRecord> samples(int x, int y) const override {
    const Block* b = find(x, y);
    if (!b) return {};
    return {b->recs(), b->size};
  }
  std::int64_t cell_owner(int x, int y, int c) const override {
    const Block* b = find(x, y);
    if (!b || c < 0 || c >= n_) return -1;
    const int p = path.position(c);
    if (p >= b->filled) return -1;
    const SampleRecord* r = b->recs();
    const SampleRecord* it =
        std::upper_bound(r, r + b->size, p, [](int v, const SampleRecord& s) { return v < int(s.slot); });
    return it == r + b->size ? -1 : static_cast<std::int64_t>(it->id);
  }
  PlaneBytes bytes() const override {
    PlaneBytes pb;
    std::size_t live = 0;
    pb.index = pixels_.bytes() + masks_.bytes();
    for (const Block* b : pixels_) {
      if (!b) continue;
      pb.samples += b->size * sizeof(SampleRecord);
      pb.index += sizeof(Block) + Block::marks_for(b->size) * sizeof(double);
      live += Block::bytes_for(b->cap);
      pb.spare += static_cast<std::size_t>((b->cap - b->size) * Block::per_record);
    }
    // What the chunks hold beyond the live blocks (rounding included).
    const std::size_t held = arena_.held();
    if (held > live) pb.spare += held - live;
    return pb;
  }
  std::size_t allocated_pixels() const override {
    return static_cast<std::size_t>(std::count_if(pixels_.begin(), pixels_.end(), [](const Block* b) { return b; }));
  }
  bool corrupt(int x, int y, plane_detail::Corruption what) override {
    Block* b = find(x, y);
    if (!b) return false;
    SampleRecord* r = b->recs();
    std::size_t j = 0;
    while (j < b->size && r[j].count == 0) ++j;
    if (j == b->size) return false;
    using C = plane_detail::Corruption;
    switch (what) {
      case C::count:
        ++r[j].count;
        return true;
      case C::owner: {
        // The last position of j's run goes to the next owner: runs stay
        // consistent, the carry counts do not.
        std::size_t k = j + 1;
        while (k < b->size && r[k].count == 0) ++k;
        if (k == b->size) return false;
        --r[j].slot;
        --r[j].count;
        for (std::size_t i = j + 1; i < k; ++i) r[i].slot = r[j].slot;
        ++r[k].count;
        return true;
      }
      case C::link:
        return false;  // no links: cells are implied by the runs
      case C::opacity:
        r[j].opacity = 0.0f;
        return true;
      case C::transmittance:
        if (Block::marks_for(b->size) == 0) return false;
        b->marks()[Block::marks_for(b->size) - 1] *= 0.5;
        return true;
    }
    return false;
  }

  std::string validate() const override {
    for (int y = 0; y < config.height; ++y)
      for (int x = 0; x < config.width; ++x) {
        const Block* b = pixels_[static_cast<std::size_t>(y) * config.width + x];
        if (!b) continue;
        std::string e = validate_pixel(*b);
        if (!e.empty()) return "pixel (" + std::to_string(x) + ", " + std::to_string(y) + "): " + e;
      }
    return {};
  }

 private:
  bool carry() const { return config.policy == Policy::carry; }

  void check_xy(int x, int y) const {
    if (x < 0 || y < 0 || x >= config.width || y >= config.height)
      throw std::out_of_range("virtual plane: pixel outside the plane");
  }
  std::size_t index(int x, int y) const { return static_cast<std::size_t>(y) * config.width + x; }
  Block* find(int x, int y) const {
    check_xy(x, y);
    return pixels_[static_cast<std::size_t>(y) * config.width + x];
  }
  Block*& slot(int x, int y) {
    check_xy(x, y);
    return pixels_[static_cast<std::size_t>(y) * config.width + x];
  }
  static std::size_t lower_bound(const Block& b, std::uint32_t id) {
    const SampleRecord* r = b.recs();
    return static_cast<std::size_t>(
        std::lower_bound(r, r + b.size, id, [](const SampleRecord& s, std::uint32_t v) { return s.id < v; }) - r);
  }
  static std::int64_t index_of(const Block& b, std::uint32_t id) {
    const std::size_t j = lower_bound(b, id);
    return j < b.size && b.recs()[j].id == id ? static_cast<std::int64_t>(j) : -1;
  }

  Block* make(std::size_t cap) {
    if (cap > UINT32_MAX / 2) throw std::length_error("virtual plane: too many samples in one pixel");
    auto* b = new (arena_.allocate(Block::bytes_for(static_cast<std::uint32_t>(cap)))) Block;
    b->cap = static_cast<std::uint32_t>(cap);
    return b;
  }
  // Room for `need` records; a pixel gets its block on its first sample.
  void reserve(Block*& bp, std::size_t need) {
    if (bp && need <= bp->cap) return;
    Block* nb = make(std::max<std::size_t>(need, 1));
    if (bp) {
      bp->copy_header_to(*nb);
      std::memcpy(nb->recs(), bp->recs(), bp->size * sizeof(SampleRecord));
      std::memcpy(nb->marks(), bp->marks(), Block::marks_for(bp->size) * sizeof(double));
    }
    bp = nb;
  }

  // Splices records into a pixel (front to back, indices of the records
  // before the splice); spliced records are fresh (no run, count 0). Prefix
  // products at and after the first splice are left for the caller's pass.
  void splice(Block*& bp, std::span<const Splice> ops) {
    std::size_t size = bp->size;
    std::ptrdiff_t grow = 0, low = 0, high = 0;  // growth so far, its least and largest prefix
    for (const Splice& op : ops) {
      grow += static_cast<std::ptrdiff_t>(op.samples.size()) - (op.remove ? 1 : 0);
      low = std::min(low, grow);
      high = std::max(high, grow);
    }
    const std::size_t new_size = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(size) + grow);
    const auto put = [&](SampleRecord* dst, const Splice& op) {
      // The class mask in a local: the records written may alias the
      // block's header as far as the compiler knows (a store and a load of
      // it per record otherwise).
      std::uint64_t classes = 0;
      for (std::size_t i = 0; i < op.samples.size(); ++i) {
        SampleRecord q = record(op.samples[i]);
        q.slot = fresh;
        classes |= class_bit(q.class_id);
        dst[i] = q;
      }
      bp->classes |= classes;
    };
    Block* src = bp;
    // Records move; prefix products behind the first splice are recomputed.
    const auto move = [](Block* to, std::size_t d, Block* from, std::size_t s, std::size_t len) {
      std::memmove(to->recs() + d, from->recs() + s, len * sizeof(SampleRecord));
    };
    if (new_size <= src->cap && low == 0) {
      // Every prefix grows or stays, so each record moves back: in place,
      // back to front.
      std::size_t s = size, d = new_size;
      for (std::size_t k = ops.size(); k-- > 0;) {
        const Splice& op = ops[k];
        const std::size_t tail = op.at + (op.remove ? 1 : 0);
        const std::size_t len = s - tail;
        d -= len;
        move(src, d, src, tail, len);
        d -= op.samples.size();
        put(src->recs() + d, op);
        s = op.at;
      }
      src->size = static_cast<std::uint32_t>(new_size);
      return;
    }
    // Front to back from `src` into `to` at record `first` on: in place when
    // every prefix shrinks or stays (each record moves forward), or into a
    // new block.
    const auto forward = [&](Block* to, std::size_t first) {
      std::size_t d = first, s = first;
      for (const Splice& op : ops) {
        move(to, d, src, s, op.at - s);
        d += op.at - s;
        s = op.at + (op.remove ? 1 : 0);
        put(to->recs() + d, op);
        d += op.samples.size();
      }
      move(to, d, src, s, size - s);
      to->size = static_cast<std::uint32_t>(new_size);
    };
    if (new_size <= src->cap && high == 0) {
      forward(src, ops.front().at);
      return;
    }
    // A new block (or a mixed splice).
    Block* nb = make(std::max(new_size, std::size_t(src->cap)));
    src->copy_header_to(*nb);
    const std::size_t first = ops.front().at;
    move(nb, 0, src, 0, first);
    std::memcpy(nb->marks(), src->marks(), Block::marks_for(first) * sizeof(double));
    bp = nb;
    forward(nb, first);
  }

  // ---- carry policy ---------------------------------------------------------

  // The carry pass from record a: `change(j, record)` may set the opacity
  // of records a..last (returning whether it did); counts, runs and prefix
  // sums behind follow. Stops where nothing behind can change.
  // `t_front`: the product of (1 - O) over the records in front of a, if
  // the caller has it (else negative: read from the checkpoints).
  template <class Change>
  void edit(Block*& bp, std::size_t a, std::size_t last, EditStats& st, Change&& change, double t_front = -1.0) {
    if (carry()) {
      carry_pass<false>(bp, a, last, st, change, t_front);
      return;
    }
    save_runs(*bp, a);
    bool any = false;
    for (std::size_t j = a; j <= last && j < bp->size; ++j) {
      SampleRecord& r = bp->recs()[j];
      const float was = r.opacity;
      if (!change(j, r)) continue;
      any = true;
      ++st.samples;
      const float now = r.opacity;
      r.opacity = was;
      paper_set_opacity(*bp, j, now);
    }
    if (!any) return;
    ++st.pixels;
    finish_paper(bp, a, st);
  }

  // `Spliced`: records from a on were spliced in or moved (no unchanged
  // prefix to stop at; fresh records have no old run).
  template <bool Spliced, class Change>
  void carry_pass(Block*& bp, std::size_t a, std::size_t last, EditStats& st, Change&& change, double t_front = -1.0) {
    constexpr bool spliced = Spliced;
    Block& b = *bp;
    SampleRecord* r = b.recs();
    const int p0 = b.cum_before(a);
    const int old_filled = b.filled;
    double t = t_front >= 0.0 ? t_front : b.t_before(a);
    int prev = p0;
    std::size_t same = 0, edited = 0;
    int tail_same = 0;  // positions behind an unchanged exit
    // With stop_at_full (vp) an edit also drops the samples it leaves at
    // zero opacity: they own no cell and never will (0 times any factor is
    // 0; a refinement samples their segments afresh). Records behind are
    // written back from read index j to write index w.
    constexpr bool can_drop = !Spliced;
    const bool drop_zero = can_drop && truncate_;
    std::size_t w = a;
    std::size_t j = a;
    bool tail_moves = false;  // an exit that leaves records behind j in place
    ColourDelta colour;
    for (; j < b.size; ++j) {
      SampleRecord& q = r[j];
      if constexpr (!Spliced) {
        if (j <= last && change(j, q)) ++edited;
      }
      if (q.opacity == 0.0f && j <= last) {
        // A transparent sample (a reduction to 0): the prefix and so the
        // count in front are unchanged, its run is empty. (Behind the last
        // edit it falls to the unchanged-prefix exit below instead.)
        colour.add(q, -int(q.count));
        if (drop_zero) continue;
        q.count = 0;
        q.slot = static_cast<std::uint16_t>(prev);
        if (w != j) r[w] = q;
        b.mark(w++, t);
        continue;
      }
      t = absorb(t, q.opacity);
      const int old_end = q.slot, old_begin = q.slot - q.count;  // fresh: no old run
      // The old product through j is known at a checkpoint (read before
      // this step writes one: w <= j, so no earlier step wrote this one).
      const bool unchanged = !spliced && j > last && j % Block::stride == Block::stride - 1 &&
                             t == b.marks()[j / Block::stride];
      // Guess: the sample keeps its count behind the new boundary in front.
      // carry_filled directly (a multiply-add and a truncation, no branch):
      // after a large edit the old counts are poor guesses for count_near's
      // compares, whose mispredictions cost more than the arithmetic.
      const int c = carry_filled(t, n_);
      if (q.slot != fresh) same += static_cast<std::size_t>(std::max(0, std::min(old_end, c) - std::max(old_begin, prev)));
      colour.add(q, (c - prev) - int(q.count));  // a fresh record's count is 0
      q.count = static_cast<std::uint16_t>(c - prev);
      q.slot = static_cast<std::uint16_t>(c);
      prev = c;
      if (w != j) r[w] = q;
      b.mark(w++, t);
      if (unchanged && c == old_end) {  // the same prefix: nothing behind changes
        tail_same = old_filled - c;
        prev = old_filled;
        ++j;
        tail_moves = true;
        break;
      }
      if (c == n_) {
        if (truncate_) {  // what lies behind is dropped, with the cells it held
          if (j + 1 < b.size) st.dropped_from = r[j + 1].id;
          for (std::size_t k = j + 1; k < b.size; ++k) {
            colour.add(r[k], -int(r[k].count));
            if (r[k].slot == n_) break;  // the old net was full here: nothing behind held a cell
          }
          break;
        }
        if (old_end == n_ && j >= last && !spliced) {
          // Full before and after: behind, only prefix products (and no edits) are left.
          for (++j; j < b.size; ++j) {
            t = absorb(t, r[j].opacity);
            if (w != j) r[w] = r[j];
            b.mark(w++, t);
          }
          break;
        }
      }
    }
    if (tail_moves) {
      // Records behind an unchanged exit keep their products; they move
      // down over the dropped ones, and the checkpoints of their new
      // indices are multiplied again (t is the product through j - 1).
      const std::size_t n = b.size - j;
      if (w != j) {
        std::memmove(r + w, r + j, n * sizeof(SampleRecord));
        for (std::size_t k = w; k < w + n; ++k) {
          t = absorb(t, r[k].opacity);
          b.mark(k, t);
        }
      }
      w += n;
    }
    b.size = static_cast<std::uint32_t>(w);
    colour.apply(b.sum);
    if (!spliced && edited == 0) return;
    if (!spliced) {
      ++st.pixels;
      st.samples += edited;
    }
    const int new_filled = prev;
    st.cells_written += static_cast<std::size_t>(std::max(old_filled, new_filled) - p0) - same - tail_same;
    b.filled = static_cast<std::uint16_t>(new_filled);
    if (new_filled < old_filled) ++st.reopened;
  }

  void splice_carry(Block*& bp, std::span<const Splice> ops, EditStats& st) {
    const int old_filled = bp->filled;
    ColourDelta removed;
    for (const Splice& op : ops)
      if (op.remove) removed.add(bp->recs()[op.at], -int(bp->recs()[op.at].count));
    removed.apply(bp->sum);
    splice(bp, ops);
    bp->filled = static_cast<std::uint16_t>(old_filled);
    carry_pass<true>(bp, ops.front().at, 0, st, [](std::size_t, SampleRecord&) { return false; });
  }

  void scale(Block*& bp, const Selection& sel, std::uint64_t mask, const ClassWords& words, double factor,
             EditStats& st) {
    Block& b = *bp;
    // O(1) rejection: no record of a selected class, or none in the depth range.
    if (!(b.classes & mask) || b.size == 0) return;
    const SampleRecord* r = b.recs();
    // The last record is far from the header (a cache miss of its own):
    // looked at only when the depth range is bounded.
    const bool open_lo = sel.id_lo == 0, open_hi = sel.id_hi >= max_sample_id;
    if ((!open_lo && r[b.size - 1].id < sel.id_lo) || r[0].id > sel.id_hi) return;
    std::size_t a = sel.id_lo > r[0].id ? lower_bound(b, sel.id_lo) : 0;
    const std::size_t end = open_hi || r[b.size - 1].id <= sel.id_hi ? b.size : lower_bound(b, sel.id_hi + 1);
    // Records [a, end) are those in the depth range: only the class is left
    // to test, exactly, by the selection's words. `scaled` gives a record's
    // new opacity, its captures by value (the pass writes records through a
    // pointer the compiler cannot tell from captured references); a
    // reduction to 0, Table I's and the commonest, needs no multiply.
    const auto run = [&](auto scaled) {
      // The records in front of the first one the edit changes: a class
      // test each (a byte and a bit), the new opacity only for those taken.
      // From the first record on, the scan also multiplies their products
      // (in order, as the checkpoints were): the pass then needs no
      // checkpoint, whose line lies apart from the records.
      const bool from_front = a == 0;
      double t = 1.0;
      for (; a < end; ++a) {
        if (words.takes(r[a].class_id) && scaled(r[a]) != r[a].opacity) break;
        if (from_front) t = absorb(t, r[a].opacity);
      }
      if (a == end) return;
      edit(
          bp, a, end - 1, st,
          [scaled](std::size_t, SampleRecord& q) {
            const float o = scaled(q);
            const bool changed = o != q.opacity;
            q.opacity = o;
            return changed;
          },
          from_front ? t : -1.0);
    };
    if (factor == 0.0)
      run([w = words](const SampleRecord& q) { return w.takes(q.class_id) ? 0.0f : q.opacity; });
    else
      run([factor, w = words](const SampleRecord& q) {
        const auto o = static_cast<float>(std::min(1.0, factor * double(q.opacity)));
        return w.takes(q.class_id) ? o : q.opacity;
      });
  }

  // ---- paper policy (counts only) ---------------------------------------

  // Runs before an edit, from record a on, to count the positions that change owner.
  struct PaperScratch {
    std::vector<Run> before, after;
    int p0 = 0;
  };
  static PaperScratch& paper_scratch() {
    thread_local PaperScratch s;
    return s;
  }
  void save_runs(const Block& b, std::size_t a) {
    PaperScratch& s = paper_scratch();
    s.before.clear();
    s.p0 = b.cum_before(a);
    for (std::size_t j = a; j < b.size; ++j) s.before.push_back({b.recs()[j].id, b.recs()[j].slot});
  }
  // After the paper's counts changed from record a on (save_runs(a) taken
  // before): runs, prefix sums, filled, and the positions that changed owner.
  void finish_paper(Block*& bp, std::size_t a, EditStats& st) {
    Block& b = *bp;
    PaperScratch& s = paper_scratch();
    s.after.clear();
    SampleRecord* r = b.recs();
    double t = b.t_before(a);
    int c = b.cum_before(a);
    for (std::size_t j = a; j < b.size; ++j) {
      t = absorb(t, r[j].opacity);
      b.mark(j, t);
      c += r[j].count;
      r[j].slot = static_cast<std::uint16_t>(c);
      s.after.push_back({r[j].id, c});
    }
    const int old_filled = b.filled;
    b.filled = static_cast<std::uint16_t>(c);
    // The paper's tools move counts all over the pixel: its colour is summed again.
    b.recompute_colour();
    st.cells_written += changed_positions(s.before, s.after, s.p0);
    if (c < old_filled) ++st.reopened;
  }

  void paper_set_opacity(Block& b, std::size_t a, float o_new) {
    const float o_a = b.recs()[a].opacity;
    if (o_new < o_a)
      paper_reduce(b, a, o_new);
    else if (o_new > o_a)
      paper_intensify(b, a, o_new);
  }
  // A keeps floor(n_A O'/O_A) of its cells; the freed ones flow through the
  // samples behind, each taking floor(flowing * O_B); the rest fall vacant.
  void paper_reduce(Block& b, std::size_t a, float o_new) {
    SampleRecord* r = b.recs();
    const double o_a = r[a].opacity;
    r[a].opacity = o_new;
    const int have = r[a].count;
    if (have == 0) return;
    const int keep = o_a > 0.0 ? paper_share(have, double(o_new) / o_a) : 0;
    int pool = have - keep;
    r[a].count = static_cast<std::uint16_t>(keep);
    int filled = b.filled - pool;
    for (std::size_t j = a + 1; j < b.size && pool > 0; ++j) {
      const int t = paper_share(pool, r[j].opacity);
      r[j].count = static_cast<std::uint16_t>(r[j].count + t);
      pool -= t;
      filled += t;
    }
    b.filled = static_cast<std::uint16_t>(filled);
  }
  // A takes q of each later sample's cells and q of the vacant ones, each
  // share rounded on its own; past the last owning sample only the vacant
  // share is left.
  void paper_intensify(Block& b, std::size_t a, float o_new) {
    SampleRecord* r = b.recs();
    const double q = intensify_fraction(r[a].opacity, o_new);
    r[a].opacity = o_new;
    const int vac = paper_share(n_ - b.filled, q);
    int got = vac;
    for (std::size_t j = a + 1; j < b.size; ++j) {
      if (r[j].count == 0) continue;
      const int t = paper_share(r[j].count, q);
      r[j].count = static_cast<std::uint16_t>(r[j].count - t);
      got += t;
    }
    r[a].count = static_cast<std::uint16_t>(r[a].count + got);
    b.filled = static_cast<std::uint16_t>(b.filled + vac);
  }
  // Bring A to the B's composite opacity, then B_i takes f_i of A's cells
  // not yet given away (the newstp recurrence in stable form).
  void paper_refine(Block*& bp, const Splice& op) {
    thread_local std::vector<double> ob;
    ob.clear();
    for (const Sample& s : op.samples) ob.push_back(static_cast<float>(sanitize_opacity(s.opacity)));
    paper_set_opacity(*bp, op.at, static_cast<float>(composite_opacity(ob)));
    int m = bp->recs()[op.at].count;
    splice(bp, std::span(&op, 1));
    const std::vector<double> f = refine_fractions(ob);
    SampleRecord* r = bp->recs();
    for (std::size_t i = 0; i < op.samples.size(); ++i) {
      const int take = i + 1 == op.samples.size() ? m : paper_share(m, f[i]);
      r[op.at + i].count = static_cast<std::uint16_t>(take);
      m -= take;
    }
    bp->filled = static_cast<std::uint16_t>(bp->filled - m);  // no B's: A's cells fall vacant
  }

  std::string validate_pixel(const Block& b) const {
    if (b.size > b.cap) return "more records than the block holds";
    if (b.filled > n_) return "more than N cells filled";
    const SampleRecord* r = b.recs();
    // The stored products first: a changed opacity shows there (the
    // counts behind it would name it less precisely).
    double t = 1.0;
    for (std::uint32_t j = 0; j < b.size; ++j) {
      if (!(r[j].opacity >= 0.0f && r[j].opacity <= 1.0f)) return "opacity outside [0, 1]";
      t = absorb(t, r[j].opacity);
      if (j % Block::stride == Block::stride - 1 && b.marks()[j / Block::stride] != t)
        return "prefix transmittance differs from the records' product";
    }
    t = 1.0;
    int prev = 0;
    for (std::uint32_t j = 0; j < b.size; ++j) {
      if (j > 0 && r[j].id <= r[j - 1].id) return "ids not increasing";
      if (!(b.classes & class_bit(r[j].class_id))) return "class mask misses a record's class";
      if (r[j].slot == fresh || r[j].slot < prev || r[j].slot > n_) return "runs not in path order";
      if (r[j].slot - prev != r[j].count) return "sample count differs from its run";
      t = absorb(t, r[j].opacity);
      if (carry() && r[j].slot != carry_filled(t, n_)) return "count differs from the carry policy's";
      prev = r[j].slot;
    }
    if (prev != b.filled) return "filled count differs from the owned cells";
    std::uint64_t sum[3] = {0, 0, 0};
    for (std::uint32_t j = 0; j < b.size; ++j)
      for (int ch = 0; ch < 3; ++ch) sum[ch] += std::uint64_t(r[j].count) * r[j].rgb[ch];
    for (int ch = 0; ch < 3; ++ch)
      if (sum[ch] != b.sum[ch]) return "colour sum differs from the records' counts";
    return {};
  }

  int n_;
  CarryTable carry_;
  plane_detail::PixelScale scale_;
  bool truncate_;
  Arena arena_;
  PixelArray<Block*> pixels_;  // zeroed: a null pointer is a pixel without a block
  PixelArray<std::uint64_t> masks_;  // each pixel's Block::classes, beside the pointer
};

}  // namespace

// The OR of the bitset's four words: class c lands on bit c & 63, as
// class_bit puts it.
std::uint64_t fold_classes(const std::bitset<256>& classes) {
  if (classes.none()) return ~std::uint64_t(0);
  static const std::bitset<256> word(~std::uint64_t(0));
  std::uint64_t m = 0;
  for (int k = 0; k < 4; ++k) m |= ((classes >> (64 * k)) & word).to_ullong();
  return m;
}

std::unique_ptr<VirtualPlane::Impl> make_run_plane(const PlaneConfig& config) {
  return std::make_unique<RunPlane>(config);
}

}  // namespace vplane::engine
