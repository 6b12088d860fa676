// Layouts, rounding policies and the three tools of the virtual plane.
//
// Every operation is a template over the cell layout, so the per-cell work
// has no virtual call; VirtualPlane dispatches once per call.
#include "engine/virtual_plane.h"

#include <algorithm>
#include <type_traits>
#include <cmath>
#include <cstring>
#include <numeric>
#include <stdexcept>

#include "engine/plane_impl.h"
#include "engine/tool_math.h"

namespace vplane::engine {

std::string_view layout_name(Layout l) { return l == Layout::faithful ? "faithful" : "compact"; }
std::string_view policy_name(Policy p) { return p == Policy::carry ? "carry" : "paper"; }

void plane_detail::check_factor(double factor) {
  if (!(factor >= 0.0) || !std::isfinite(factor))
    throw std::invalid_argument("virtual plane: opacity factor must be finite and >= 0");
}

EditStats& EditStats::operator+=(const EditStats& o) {
  pixels += o.pixels;
  samples += o.samples;
  cells_written += o.cells_written;
  reopened += o.reopened;
  continuations.insert(continuations.end(), o.continuations.begin(), o.continuations.end());
  return *this;
}

double carry_bound(std::span<const SampleRecord> samples, int cells) {
  double worst = 0.0;
  for (int ch = 0; ch < 3; ++ch) {
    double tv = 0.0;
    for (std::size_t j = 0; j < samples.size(); ++j) {
      const double c = samples[j].rgb[ch] / 255.0;
      const double next = j + 1 < samples.size() ? samples[j + 1].rgb[ch] / 255.0 : 0.0;
      tv += std::abs(c - next);
    }
    worst = std::max(worst, tv);
  }
  return worst / (2.0 * cells);
}

double carry_bound(std::span<const Sample> samples, int cells) {
  double worst = 0.0;
  for (int ch = 0; ch < 3; ++ch) {
    double tv = 0.0;
    for (std::size_t j = 0; j < samples.size(); ++j) {
      const double c = quantize_channel(samples[j].colour[ch]) / 255.0;
      const double next = j + 1 < samples.size() ? quantize_channel(samples[j + 1].colour[ch]) / 255.0 : 0.0;
      tv += std::abs(c - next);
    }
    worst = std::max(worst, tv);
  }
  return worst / (2.0 * cells);
}

namespace {

using plane_detail::max_sample_id;
using plane_detail::no_slot;
constexpr std::uint32_t no_sample = UINT32_MAX;

// What both layouts keep per pixel besides their cells.
struct PixelBase {
  std::vector<SampleRecord> samples;  // front to back, ids increasing
  double t = 1.0;                     // product of (1 - O) over samples, in order (engine::absorb)
  std::uint16_t filled = 0;
  std::uint16_t vacant_from = 0;  // every path position before it is filled
};

// ---- compact layout: 2 bytes a cell -------------------------------------
struct CompactLayout {
  struct Pixel : PixelBase {
    std::vector<std::uint16_t> cells;        // owner slot, no_slot = vacant
    std::vector<std::uint32_t> slot_sample;  // slot -> sample index
    std::vector<std::uint16_t> free_slots;
  };
  static void init(Pixel& p, int n) { p.cells.assign(static_cast<std::size_t>(n), no_slot); }
  static bool vacant(const Pixel& p, int c) { return p.cells[static_cast<std::size_t>(c)] == no_slot; }
  static std::int64_t owner(const Pixel& p, int c) {
    const std::uint16_t s = p.cells[static_cast<std::size_t>(c)];
    return s == no_slot ? -1 : static_cast<std::int64_t>(p.slot_sample[s]);
  }
  static void assign(Pixel& p, int c, std::size_t j) {
    SampleRecord& r = p.samples[j];
    if (r.slot == no_slot) {
      if (!p.free_slots.empty()) {
        r.slot = p.free_slots.back();
        p.free_slots.pop_back();
        p.slot_sample[r.slot] = static_cast<std::uint32_t>(j);
      } else {
        r.slot = static_cast<std::uint16_t>(p.slot_sample.size());
        p.slot_sample.push_back(static_cast<std::uint32_t>(j));
      }
    }
    p.cells[static_cast<std::size_t>(c)] = r.slot;
  }
  static void vacate(Pixel& p, int c) { p.cells[static_cast<std::size_t>(c)] = no_slot; }
  static void release_slot(Pixel& p, std::size_t j) {
    SampleRecord& r = p.samples[j];
    if (r.slot == no_slot) return;
    p.slot_sample[r.slot] = no_sample;
    p.free_slots.push_back(r.slot);
    r.slot = no_slot;
  }
  static void shift_indices(Pixel& p, std::size_t from, std::int64_t by) {
    for (auto& s : p.slot_sample)
      if (s != no_sample && s >= from) s = static_cast<std::uint32_t>(s + by);
  }
  // After the sample records were rebuilt: point every live slot at its record.
  static void reindex(Pixel& p) {
    for (std::size_t j = 0; j < p.samples.size(); ++j)
      if (p.samples[j].slot != no_slot) p.slot_sample[p.samples[j].slot] = static_cast<std::uint32_t>(j);
  }
  static void finish(Pixel& p, const SearchPath&, int, int) {
    for (std::size_t j = 0; j < p.samples.size(); ++j)
      if (p.samples[j].count == 0) release_slot(p, j);
  }
  static void colour_sum(const Pixel& p, std::uint64_t sum[3]) {
    sum[0] = sum[1] = sum[2] = 0;
    for (const auto& r : p.samples)
      for (int ch = 0; ch < 3; ++ch) sum[ch] += std::uint64_t(r.count) * r.rgb[ch];
  }
  static std::size_t cell_bytes(const Pixel& p) { return p.cells.capacity() * sizeof(std::uint16_t); }
  static std::size_t index_bytes(const Pixel& p) {
    return p.slot_sample.capacity() * sizeof(std::uint32_t) + p.free_slots.capacity() * sizeof(std::uint16_t);
  }
  static std::string validate(const Pixel& p, const SearchPath&, int, int) {
    for (std::size_t j = 0; j < p.samples.size(); ++j) {
      const auto& r = p.samples[j];
      if ((r.count > 0) != (r.slot != no_slot)) return "slot present iff the sample owns cells";
      if (r.slot != no_slot && p.slot_sample[r.slot] != j) return "slot table points elsewhere";
    }
    return {};
  }
};

// ---- faithful layout: the paper's Virtual_cell ----------------------------
struct FaithfulLayout {
  struct Pixel : PixelBase {
    std::vector<VirtualCell> cells;
    int headx = -1, heady = -1;  // first cell of the first owner
  };
  static VirtualCell empty_cell() { return VirtualCell{0, 0, 0, -1, 0, -1, -1, -1, -1}; }
  static void init(Pixel& p, int n) { p.cells.assign(static_cast<std::size_t>(n), empty_cell()); }
  static bool vacant(const Pixel& p, int c) { return p.cells[static_cast<std::size_t>(c)].object_num < 0; }
  static std::int64_t owner(const Pixel& p, int c) {
    const int id = p.cells[static_cast<std::size_t>(c)].object_num;
    if (id < 0) return -1;
    auto it = std::lower_bound(p.samples.begin(), p.samples.end(), static_cast<std::uint32_t>(id),
                               [](const SampleRecord& r, std::uint32_t v) { return r.id < v; });
    return it - p.samples.begin();
  }
  static void assign(Pixel& p, int c, std::size_t j) {
    const SampleRecord& r = p.samples[j];
    VirtualCell& v = p.cells[static_cast<std::size_t>(c)];
    v.red = r.rgb[0];
    v.green = r.rgb[1];
    v.blue = r.rgb[2];
    v.object_num = static_cast<int>(r.id);
    v.class_id = r.class_id;
  }
  static void vacate(Pixel& p, int c) { p.cells[static_cast<std::size_t>(c)] = empty_cell(); }
  static void release_slot(Pixel&, std::size_t) {}
  static void shift_indices(Pixel&, std::size_t, std::int64_t) {}
  static void reindex(Pixel&) {}  // owners are found by depth key
  // Rebuild the links along the path: near = next cell of the same owner,
  // hind = first cell of the next owner (depth order), head = first owner.
  static void finish(Pixel& p, const SearchPath& path, int px, int py) {
    const int k = path.rate(), n = path.cells();
    std::vector<int> first(p.samples.size(), -1), last(p.samples.size(), -1);
    for (int pos = 0; pos < n; ++pos) {
      const int c = path.cell(pos);
      VirtualCell& v = p.cells[static_cast<std::size_t>(c)];
      v.nearx = v.neary = v.hindx = v.hindy = -1;
      const std::int64_t j = owner(p, c);
      if (j < 0) continue;
      const auto ju = static_cast<std::size_t>(j);
      if (last[ju] >= 0) {
        VirtualCell& prev = p.cells[static_cast<std::size_t>(last[ju])];
        prev.nearx = px * k + c % k;
        prev.neary = py * k + c / k;
      } else {
        first[ju] = c;
      }
      last[ju] = c;
    }
    p.headx = p.heady = -1;
    int prev_first = -1;
    for (std::size_t j = 0; j < p.samples.size(); ++j) {
      if (first[j] < 0) continue;
      const int gx = px * k + first[j] % k, gy = py * k + first[j] / k;
      if (prev_first < 0) {
        p.headx = gx;
        p.heady = gy;
      } else {
        VirtualCell& pv = p.cells[static_cast<std::size_t>(prev_first)];
        pv.hindx = gx;
        pv.hindy = gy;
      }
      prev_first = first[j];
    }
  }
  static void colour_sum(const Pixel& p, std::uint64_t sum[3]) {
    sum[0] = sum[1] = sum[2] = 0;
    for (const VirtualCell& v : p.cells) {
      sum[0] += v.red;
      sum[1] += v.green;
      sum[2] += v.blue;
    }
  }
  static std::size_t cell_bytes(const Pixel& p) { return p.cells.capacity() * sizeof(VirtualCell); }
  static std::size_t index_bytes(const Pixel&) { return 0; }
  // The links must enumerate exactly each owner's cells, in path order.
  static std::string validate(const Pixel& p, const SearchPath& path, int px, int py) {
    const int k = path.rate();
    auto local = [&](int gx, int gy) { return (gy - py * k) * k + (gx - px * k); };
    std::size_t owners_seen = 0;
    int hx = p.headx, hy = p.heady;
    std::int64_t prev_owner = -1;
    while (hx >= 0) {
      const int c = local(hx, hy);
      if (c < 0 || c >= path.cells()) return "hind link leaves the pixel";
      const std::int64_t j = owner(p, c);
      if (j <= prev_owner) return "owners not in depth order along hind links";
      std::size_t cnt = 0;
      int cx = hx, cy = hy, prev_pos = -1;
      while (cx >= 0) {
        const int cc = local(cx, cy);
        if (cc < 0 || cc >= path.cells() || owner(p, cc) != j) return "near link to another owner";
        if (path.position(cc) <= prev_pos) return "near links not in path order";
        prev_pos = path.position(cc);
        ++cnt;
        const VirtualCell& v = p.cells[static_cast<std::size_t>(cc)];
        cx = v.nearx;
        cy = v.neary;
        if (cnt > static_cast<std::size_t>(path.cells())) return "near links loop";
      }
      if (cnt != p.samples[static_cast<std::size_t>(j)].count) return "near links miss cells";
      ++owners_seen;
      prev_owner = j;
      const VirtualCell& v = p.cells[static_cast<std::size_t>(c)];
      hx = v.hindx;
      hy = v.hindy;
      if (owners_seen > p.samples.size()) return "hind links loop";
    }
    std::size_t owning = 0;
    for (const auto& r : p.samples) owning += r.count > 0;
    if (owning != owners_seen) return "hind links miss owners";
    return {};
  }
};

// Which of m candidates (in path order) to take or give up. On the scan path
// a share is spread by stepping, as in the paper; on the Bayer path the path
// itself spreads a run, so a sample takes the first and gives up the last.
void pick(PathKind kind, bool take, int m, int r, std::vector<int>& out) {
  out.clear();
  if (r <= 0) return;
  if (r >= m) {
    for (int i = 0; i < m; ++i) out.push_back(i);
    return;
  }
  if (kind == PathKind::scan) {
    for (int i = 0; i < m; ++i)
      if (((static_cast<std::int64_t>(i) + 1) * r) / m > (static_cast<std::int64_t>(i) * r) / m)
        out.push_back(i);
  } else if (take) {
    for (int i = 0; i < r; ++i) out.push_back(i);
  } else {
    for (int i = m - r; i < m; ++i) out.push_back(i);
  }
}

}  // namespace

namespace {

template <class L>
class PlaneT final : public VirtualPlane::Impl {
  using Pixel = typename L::Pixel;

 public:
  explicit PlaneT(const PlaneConfig& c)
      : Impl(c),
        carry_(c.policy == Policy::carry ? path.cells() : 0),
        scale_(path.cells()),
        pixels_(static_cast<std::size_t>(c.width) * static_cast<std::size_t>(c.height)) {}

  std::size_t fill(int x, int y, std::span<const Sample> in) override {
    Scratch& sc = scratch();  // once: a thread-local lookup
    if (in.empty()) return 0;
    // Check the whole batch before touching the pixel: a bad batch changes nothing.
    {
      const Pixel* q = find(x, y);
      plane_detail::check_fill(in, q && !q->samples.empty() ? std::int64_t(q->samples.back().id) : -1);
    }
    Pixel& p = get(x, y);
    std::size_t written = 0;
    const int n = path.cells();
    // One allocation for the batch, of the size it needs (no doubling).
    p.samples.reserve(p.samples.size() + in.size());
    for (const Sample& s : in) {
      p.samples.push_back(record(s));
      const double o = p.samples.back().opacity;
      p.t = absorb(p.t, p.samples.back().opacity);
      const int vacant = n - p.filled;
      if (vacant == 0) continue;
      const int take = config.policy == Policy::carry ? carry_.count_from(p.t, p.filled) - p.filled
                                                      : paper_share(vacant, o);
      if (take <= 0) continue;
      const std::size_t j = p.samples.size() - 1;
      sc.cand.clear();
      for (int pos = p.vacant_from; pos < n; ++pos) {
        const int c = path.cell(pos);
        if (L::vacant(p, c)) {
          sc.cand.push_back(c);
          if (config.path == PathKind::bayer && static_cast<int>(sc.cand.size()) == take) break;
        }
      }
      pick(config.path, true, static_cast<int>(sc.cand.size()), take, sc.idx);
      for (int i : sc.idx) L::assign(p, sc.cand[static_cast<std::size_t>(i)], j);
      p.samples[j].count = static_cast<std::uint16_t>(sc.idx.size());
      p.filled = static_cast<std::uint16_t>(p.filled + sc.idx.size());
      written += sc.idx.size();
      advance_vacant_from(p);
    }
    L::finish(p, path, x, y);
    return written;
  }

  EditStats set_opacities(int x, int y, std::span<const std::pair<std::uint32_t, double>> in) override {
    EditStats st;
    Pixel* p = find(x, y);
    if (!p || in.empty()) return st;
    std::vector<std::pair<std::size_t, double>>& edits = scratch().edits;
    edits.clear();
    for (const auto& [id, o] : in) {
      const std::int64_t j = index_of(*p, id);
      if (j < 0) throw std::invalid_argument("virtual plane: no sample with that id in the pixel");
      if (!edits.empty() && static_cast<std::size_t>(j) <= edits.back().first)
        throw std::invalid_argument("virtual plane: edits must be front to back");
      edits.emplace_back(static_cast<std::size_t>(j), sanitize_opacity(o));
    }
    edit_pixel(*p, x, y, edits, st);
    return st;
  }

  EditStats set_opacities_at(int x, int y, std::span<const std::pair<std::size_t, double>> in) override {
    EditStats st;
    Pixel* p = find(x, y);
    if (!p || in.empty()) return st;
    std::vector<std::pair<std::size_t, double>>& edits = scratch().edits;
    edits.clear();
    for (const auto& [j, o] : in) {
      if (j >= p->samples.size()) throw std::invalid_argument("virtual plane: no sample with that index in the pixel");
      if (!edits.empty() && j <= edits.back().first)
        throw std::invalid_argument("virtual plane: edits must be front to back");
      edits.emplace_back(j, sanitize_opacity(o));
    }
    edit_pixel(*p, x, y, edits, st);
    return st;
  }

  void scale_at(int x, int y, const Selection& sel, std::uint64_t, double factor, EditStats& st) override {
    if (Pixel* p = find(x, y)) scale(*p, x, y, sel, factor, st);
  }

  void scale(Pixel& p, int x, int y, const Selection& sel, double factor, EditStats& st) {
    std::vector<std::pair<std::size_t, double>>& edits = scratch().edits;
    edits.clear();
    // Samples are sorted by id: find the depth range, then filter class.
    auto lo = std::lower_bound(p.samples.begin(), p.samples.end(), sel.id_lo,
                               [](const SampleRecord& r, std::uint32_t v) { return r.id < v; });
    for (auto it = lo; it != p.samples.end() && it->id <= sel.id_hi; ++it)
      if (sel.takes_class(it->class_id)) {
        const double o = std::min(1.0, factor * double(it->opacity));
        if (static_cast<float>(o) != it->opacity)
          edits.emplace_back(static_cast<std::size_t>(it - p.samples.begin()), o);
      }
    if (!edits.empty()) edit_pixel(p, x, y, edits, st);
  }

  EditStats refine(int x, int y, std::span<const Replacement> reps) override {
    EditStats st;
    Pixel* pp = find(x, y);
    if (!pp || reps.empty()) return st;
    Pixel& p = *pp;
    const int old_vacant = path.cells() - p.filled;
    // Validate all replacements first so a bad one changes nothing.
    std::vector<std::size_t> where;
    for (const Replacement& r : reps) {
      const std::int64_t j = index_of(p, r.id);
      if (j < 0) throw std::invalid_argument("virtual plane: refine: no sample with that id");
      const auto ju = static_cast<std::size_t>(j);
      const std::uint32_t lo = ju > 0 ? p.samples[ju - 1].id : 0;
      const std::uint32_t hi = ju + 1 < p.samples.size() ? p.samples[ju + 1].id : UINT32_MAX;
      for (std::size_t i = 0; i < r.fine.size(); ++i) {
        const std::uint32_t id = r.fine[i].id;
        if ((ju > 0 && id <= lo) || (ju + 1 < p.samples.size() && id >= hi) ||
            (i > 0 && id <= r.fine[i - 1].id))
          throw std::invalid_argument("virtual plane: refine: fine ids must lie between the neighbours");
      }
      if (!where.empty() && ju <= where.back())
        throw std::invalid_argument("virtual plane: refine: replacements must be front to back");
      where.push_back(ju);
    }
    // The merged sequence must still be strictly increasing (adjacent
    // replacements must not interleave) and within the id range.
    {
      std::int64_t last = -1;
      std::size_t k = 0;
      for (std::size_t j = 0; j < p.samples.size(); ++j) {
        if (k < where.size() && where[k] == j) {
          for (const Sample& s : reps[k].fine) {
            if (std::int64_t(s.id) <= last || s.id > max_sample_id)
              throw std::invalid_argument("virtual plane: refine: fine ids must lie between the neighbours");
            last = s.id;
          }
          ++k;
        } else {
          last = p.samples[j].id;
        }
      }
    }
    ++st.pixels;
    // Back to front, so earlier indices stay valid; one rebalance after all.
    const std::size_t first = where.front();
    if (config.policy == Policy::carry) {
      // A's cells fall vacant and go first to the B's; A's record goes
      // before the B's arrive, so no two records ever share a depth key.
      // One scan of the cells and one rebuild of the records for all
      // replacements at once.
      Scratch& sc = scratch();
      sc.mark.assign(p.samples.size(), 0);
      for (std::size_t a : where) sc.mark[a] = 1;
      std::vector<int>& freed = sc.freed;
      freed.clear();
      for (int pos = 0; pos < path.cells(); ++pos) {
        const int c = path.cell(pos);
        const std::int64_t j = L::owner(p, c);
        if (j >= 0 && sc.mark[static_cast<std::size_t>(j)]) {
          L::vacate(p, c);
          freed.push_back(c);  // in path order
          --p.filled;
          ++st.cells_written;
        }
      }
      std::vector<SampleRecord>& merged = sc.records;
      merged.clear();
      std::size_t k = 0;
      for (std::size_t j = 0; j < p.samples.size(); ++j) {
        if (sc.mark[j]) {
          p.samples[j].count = 0;
          L::release_slot(p, j);
          for (const Sample& f : reps[k].fine) merged.push_back(record(f));
          ++k;
          ++st.samples;
        } else {
          merged.push_back(p.samples[j]);
        }
      }
      p.samples.assign(merged.begin(), merged.end());
      L::reindex(p);
      if (first < p.samples.size()) rebalance_carry(p, first, st, freed);
    } else {
      for (std::size_t k = reps.size(); k-- > 0;) {
        paper_refine(p, where[k], reps[k].fine, st);
        ++st.samples;
      }
    }
    recompute_t(p);
    finish_edit(p, x, y, old_vacant, st);
    return st;
  }

  EditStats insert(int x, int y, std::span<const Sample> in) override {
    EditStats st;
    if (in.empty()) return st;
    {
      const Pixel* q = find(x, y);
      plane_detail::check_insert(in, [&](std::uint32_t id) { return q && index_of(*q, id) >= 0; });
    }
    Pixel& p = get(x, y);
    const int old_vacant = path.cells() - p.filled;
    ++st.pixels;
    std::size_t first = p.samples.size();
    if (config.policy == Policy::carry) {
      // One merge of the records, then one rebalance from the first insert.
      std::vector<SampleRecord>& merged = scratch().records;
      merged.clear();
      std::size_t i = 0;
      for (std::size_t j = 0; j <= p.samples.size(); ++j) {
        while (i < in.size() && (j == p.samples.size() || in[i].id < p.samples[j].id)) {
          first = std::min(first, merged.size());
          merged.push_back(record(in[i++]));
          ++st.samples;
        }
        if (j < p.samples.size()) merged.push_back(p.samples[j]);
      }
      p.samples.assign(merged.begin(), merged.end());
      L::reindex(p);
      rebalance_carry(p, first, st);
      finish_edit(p, x, y, old_vacant, st);
      return st;
    }
    for (const Sample& s : in) {
      const auto it = std::lower_bound(p.samples.begin(), p.samples.end(), s.id,
                                       [](const SampleRecord& r, std::uint32_t v) { return r.id < v; });
      const auto a = static_cast<std::size_t>(it - p.samples.begin());
      L::shift_indices(p, a, 1);
      SampleRecord r = record(s);
      const float o = r.opacity;
      r.opacity = 0.0f;
      p.samples.insert(p.samples.begin() + static_cast<std::ptrdiff_t>(a), r);
      first = std::min(first, a);
      ++st.samples;
      if (config.policy == Policy::paper && o > 0.0f) paper_intensify(p, a, o, st);
      p.samples[a].opacity = o;
    }
    recompute_t(p);
    finish_edit(p, x, y, old_vacant, st);
    return st;
  }

  std::unique_ptr<VirtualPlane::Impl> clone() const override {
    auto c = std::make_unique<PlaneT>(config);
    for (std::size_t i = 0; i < pixels_.size(); ++i)
      if (pixels_[i]) c->pixels_[i] = std::make_unique<Pixel>(*pixels_[i]);
    return c;
  }

  glm::vec4 pixel(int x, int y) const override {
    const Pixel* p = find(x, y);
    if (!p) return glm::vec4(0.0f);
    std::uint64_t sum[3];
    L::colour_sum(*p, sum);
    return scale_(sum, p->filled);
  }
  bool allocated(int x, int y) const override { return find(x, y) != nullptr; }
  int filled(int x, int y) const override {
    const Pixel* p = find(x, y);
    return p ? p->filled : 0;
  }
  double transmittance(int x, int y) const override {
    const Pixel* p = find(x, y);
    return p ? p->t : 1.0;
  }
  std::span<const SampleRecord> samples(int x, int y) const override {
    const Pixel* p = find(x, y);
    if (!p) return {};
    return std::span<const SampleRecord>(p->samples);
  }
  std::int64_t cell_owner(int x, int y, int c) const override {
    const Pixel* p = find(x, y);
    if (!p || c < 0 || c >= path.cells()) return -1;
    const std::int64_t j = L::owner(*p, c);
    return j < 0 ? -1 : static_cast<std::int64_t>(p->samples[static_cast<std::size_t>(j)].id);
  }
  PlaneBytes bytes() const override {
    PlaneBytes b;
    b.index = pixels_.capacity() * sizeof(std::unique_ptr<Pixel>);
    for (const auto& pp : pixels_) {
      if (!pp) continue;
      b.cells += L::cell_bytes(*pp);
      b.samples += pp->samples.capacity() * sizeof(SampleRecord);
      b.index += sizeof(Pixel) + L::index_bytes(*pp);
    }
    return b;
  }
  std::size_t allocated_pixels() const override {
    std::size_t n = 0;
    for (const auto& pp : pixels_) n += pp != nullptr;
    return n;
  }
  std::string validate() const override {
    for (int y = 0; y < config.height; ++y)
      for (int x = 0; x < config.width; ++x) {
        const Pixel* p = find(x, y);
        if (!p) continue;
        std::string e = validate_pixel(*p, x, y);
        if (!e.empty()) return "pixel (" + std::to_string(x) + ", " + std::to_string(y) + "): " + e;
      }
    return {};
  }

 private:
  CarryTable carry_;  // the carry policy's counts (validate() checks them against carry_filled)
  plane_detail::PixelScale scale_;
  std::vector<std::unique_ptr<Pixel>> pixels_;
  // Scratch, reused; per thread, so that distinct pixels can be filled and
  // edited concurrently (a pixel touches nothing but its own memory).
  struct Scratch {
    std::vector<int> cand, idx;
    std::vector<int> target, offset, cursor, owned, vac, pool, rest;  // carry rebalance
    std::vector<std::uint8_t> mark, is_pref;
    std::vector<std::pair<std::size_t, double>> edits;
    std::vector<int> freed;
    std::vector<SampleRecord> records;
  };
  static Scratch& scratch() {
    thread_local Scratch s;
    return s;
  }

  static SampleRecord record(const Sample& s) { return plane_detail::record(s); }

  void check_xy(int x, int y) const {
    if (x < 0 || y < 0 || x >= config.width || y >= config.height)
      throw std::out_of_range("virtual plane: pixel outside the plane");
  }
  Pixel* find(int x, int y) const {
    check_xy(x, y);
    return pixels_[static_cast<std::size_t>(y) * config.width + x].get();
  }
  Pixel& get(int x, int y) {
    check_xy(x, y);
    auto& pp = pixels_[static_cast<std::size_t>(y) * config.width + x];
    if (!pp) {
      pp = std::make_unique<Pixel>();
      L::init(*pp, path.cells());
    }
    return *pp;
  }
  static std::int64_t index_of(const Pixel& p, std::uint32_t id) {
    auto it = std::lower_bound(p.samples.begin(), p.samples.end(), id,
                               [](const SampleRecord& r, std::uint32_t v) { return r.id < v; });
    if (it == p.samples.end() || it->id != id) return -1;
    return it - p.samples.begin();
  }
  void advance_vacant_from(Pixel& p) const {
    while (p.vacant_from < path.cells() && !L::vacant(p, path.cell(p.vacant_from))) ++p.vacant_from;
  }
  void recompute_t(Pixel& p) const {
    double t = 1.0;
    for (const auto& r : p.samples) t = absorb(t, r.opacity);
    p.t = t;
  }
  void erase_record(Pixel& p, std::size_t a) {
    L::release_slot(p, a);
    p.samples.erase(p.samples.begin() + static_cast<std::ptrdiff_t>(a));
    L::shift_indices(p, a + 1, -1);
  }

  // Takes `r` cells from `pool` (path order) for sample j; the rest stay.
  std::size_t take_from(Pixel& p, std::vector<int>& pool, int r, std::size_t j) {
    Scratch& sc = scratch();  // once: a thread-local lookup
    pick(config.path, true, static_cast<int>(pool.size()), r, sc.idx);
    std::size_t next = 0, out = 0;
    for (std::size_t i = 0; i < pool.size(); ++i) {
      if (next < sc.idx.size() && static_cast<std::size_t>(sc.idx[next]) == i) {
        L::assign(p, pool[i], j);
        ++next;
      } else {
        pool[out++] = pool[i];
      }
    }
    pool.resize(out);
    p.samples[j].count = static_cast<std::uint16_t>(p.samples[j].count + next);
    return next;
  }

  void edit_pixel(Pixel& p, int x, int y, const std::vector<std::pair<std::size_t, double>>& edits,
                  EditStats& st) {
    const int old_vacant = path.cells() - p.filled;
    ++st.pixels;
    st.samples += edits.size();
    if (config.policy == Policy::carry) {
      for (const auto& [j, o] : edits) p.samples[j].opacity = static_cast<float>(o);
      rebalance_carry(p, edits.front().first, st);  // also multiplies t
    } else {
      for (const auto& [j, o] : edits) paper_set_opacity(p, j, static_cast<float>(o), st);
      recompute_t(p);
    }
    finish_edit(p, x, y, old_vacant, st);
  }

  void finish_edit(Pixel& p, int x, int y, int old_vacant, EditStats& st) {
    p.vacant_from = 0;
    advance_vacant_from(p);
    L::finish(p, path, x, y);
    const int vacant = path.cells() - p.filled;
    if (vacant > old_vacant) ++st.reopened;
  }

  // Carry policy: the counts of samples [a, n) become those of the edited
  // sequence, round(N (1 - T_j)) differences. Surplus cells are released
  // into a pool (plus vacant cells if the pixel fills up more), and the
  // samples short of cells take from the pool front to back: freed cells
  // flow through the samples behind, as the paper's reduction prescribes.
  // Sets p.t to the product over all samples (as recompute_t would).
  void rebalance_carry(Pixel& p, std::size_t a, EditStats& st, const std::vector<int>& preferred = {}) {
    double l = 1.0;
    for (std::size_t j = 0; j < a; ++j) l = absorb(l, p.samples[j].opacity);
    int prev = carry_.count(l);
    std::vector<int>& target = scratch().target;
    target.resize(p.samples.size() - a);
    int new_filled = prev;
    bool change = false;
    for (std::size_t j = a; j < p.samples.size(); ++j) {
      l = absorb(l, p.samples[j].opacity);
      const int c = carry_.count_from(l, prev);
      target[j - a] = c - prev;
      change = change || target[j - a] != p.samples[j].count;
      prev = c;
      new_filled = c;
    }
    p.t = l;
    // Counts already right (an edit too small to move a cell): nothing to do.
    if (!change && new_filled == p.filled) return;
    if (config.path == PathKind::bayer && preferred.empty())
      apply_counts_bayer(p, a, target, new_filled, st);
    else
      apply_counts(p, a, target, new_filled, st, preferred);
  }

  // apply_counts for the Bayer path in one pass over the cells: on this path
  // a sample gives up the last of its cells and takes the first of a pool,
  // and the pool (freed cells, then as many vacant ones as the pixel fills
  // up by) is consumed in path order, so each cell can be decided, and
  // handed to the first sample still short of cells, as the scan meets it.
  // Gives exactly apply_counts' cells.
  void apply_counts_bayer(Pixel& p, std::size_t a, const std::vector<int>& target, int new_filled, EditStats& st) {
    Scratch& s = scratch();
    const int n = path.cells();
    const std::size_t m = p.samples.size() - a;
    s.offset.resize(m);  // counts before the edit
    for (std::size_t k = 0; k < m; ++k) s.offset[k] = p.samples[a + k].count;
    s.cursor.assign(m, 0);  // cells of each giver met so far
    int need = std::max(0, new_filled - p.filled);  // vacant cells that join the pool
    std::size_t taker = 0;  // first sample (index from a) still short of cells
    auto advance = [&] {
      while (taker < m && int(p.samples[a + taker].count) >= target[taker]) ++taker;
    };
    advance();
    for (int pos = 0; pos < n; ++pos) {
      const int c = path.cell(pos);
      const std::int64_t j = L::owner(p, c);
      bool from_giver = false;
      if (j < 0) {
        if (need == 0) continue;
        --need;
      } else {
        if (static_cast<std::size_t>(j) < a) continue;
        const std::size_t k = static_cast<std::size_t>(j) - a;
        // A giver keeps its first `target` cells, in path order.
        if (s.offset[k] <= target[k] || s.cursor[k]++ < target[k]) continue;
        from_giver = true;
        ++st.cells_written;  // released
      }
      if (taker < m) {
        L::assign(p, c, a + taker);
        ++p.samples[a + taker].count;
        ++st.cells_written;  // taken
        advance();
      } else if (from_giver) {
        L::vacate(p, c);  // the pixel holds fewer cells now
      }
    }
    for (std::size_t k = 0; k < m; ++k)
      if (s.offset[k] > target[k]) p.samples[a + k].count = static_cast<std::uint16_t>(target[k]);
    p.filled = static_cast<std::uint16_t>(new_filled);
  }

  // `preferred`: vacant cells (in path order) that the pixel fills first
  // when it fills up, e.g. the cells of a refined sample for its B's.
  void apply_counts(Pixel& p, std::size_t a, const std::vector<int>& target, int new_filled, EditStats& st,
                    const std::vector<int>& preferred = {}) {
    Scratch& s = scratch();
    const int n = path.cells();
    const std::size_t m = p.samples.size() - a;
    // The cells of samples [a, n), bucketed by sample, each bucket in path
    // order (counting sort on the known counts); vacant cells in path order.
    s.offset.assign(m + 1, 0);
    for (std::size_t k = 0; k < m; ++k) s.offset[k + 1] = s.offset[k] + p.samples[a + k].count;
    s.owned.resize(static_cast<std::size_t>(s.offset[m]));
    s.cursor.assign(s.offset.begin(), s.offset.end() - 1);
    s.vac.clear();
    for (int pos = 0; pos < n; ++pos) {
      const int c = path.cell(pos);
      const std::int64_t j = L::owner(p, c);
      if (j < 0)
        s.vac.push_back(c);
      else if (static_cast<std::size_t>(j) >= a)
        s.owned[static_cast<std::size_t>(s.cursor[static_cast<std::size_t>(j) - a]++)] = c;
    }
    // Cells entering the pool are marked; the pool is then read in path order.
    s.mark.assign(static_cast<std::size_t>(n), 0);
    for (std::size_t k = 0; k < m; ++k) {
      const int have = p.samples[a + k].count, want = target[k];
      if (have <= want) continue;
      pick(config.path, false, have, have - want, s.idx);
      for (int i : s.idx) {
        const int c = s.owned[static_cast<std::size_t>(s.offset[k] + i)];
        L::vacate(p, c);
        s.mark[static_cast<std::size_t>(c)] = 1;
      }
      p.samples[a + k].count = static_cast<std::uint16_t>(want);
      st.cells_written += s.idx.size();
    }
    if (new_filled > p.filled) {
      int need = new_filled - p.filled;
      const std::vector<int>* vac = &s.vac;
      if (!preferred.empty()) {
        pick(config.path, true, static_cast<int>(preferred.size()), need, s.idx);
        for (int i : s.idx) s.mark[static_cast<std::size_t>(preferred[static_cast<std::size_t>(i)])] = 1;
        need -= static_cast<int>(s.idx.size());
        if (need > 0) {
          s.rest.clear();
          s.is_pref.assign(static_cast<std::size_t>(n), 0);
          for (int c : preferred) s.is_pref[static_cast<std::size_t>(c)] = 1;
          for (int c : s.vac)
            if (!s.is_pref[static_cast<std::size_t>(c)]) s.rest.push_back(c);
          vac = &s.rest;
        }
      }
      if (need > 0) {
        pick(config.path, true, static_cast<int>(vac->size()), need, s.idx);
        for (int i : s.idx) s.mark[static_cast<std::size_t>((*vac)[static_cast<std::size_t>(i)])] = 1;
      }
    }
    s.pool.clear();
    for (int pos = 0; pos < n; ++pos)
      if (s.mark[static_cast<std::size_t>(path.cell(pos))]) s.pool.push_back(path.cell(pos));
    if (config.path == PathKind::bayer) {
      // The Bayer path takes the first cells of a pool: consume it from the front.
      std::size_t head = 0;
      for (std::size_t k = 0; k < target.size() && head < s.pool.size(); ++k) {
        const int have = p.samples[a + k].count;
        if (have >= target[k]) continue;
        const std::size_t r = std::min<std::size_t>(static_cast<std::size_t>(target[k] - have), s.pool.size() - head);
        for (std::size_t i = 0; i < r; ++i) L::assign(p, s.pool[head + i], a + k);
        p.samples[a + k].count = static_cast<std::uint16_t>(have + static_cast<int>(r));
        head += r;
        st.cells_written += r;
      }
    } else {
      for (std::size_t k = 0; k < target.size() && !s.pool.empty(); ++k) {
        const int have = p.samples[a + k].count;
        if (have < target[k]) st.cells_written += take_from(p, s.pool, target[k] - have, a + k);
      }
    }
    p.filled = static_cast<std::uint16_t>(new_filled);
  }

  // The paper's tools, each on its own with its own rounding.
  void paper_set_opacity(Pixel& p, std::size_t a, float o_new, EditStats& st) {
    const float o_a = p.samples[a].opacity;
    if (o_new < o_a)
      paper_reduce(p, a, o_new, st);
    else if (o_new > o_a)
      paper_intensify(p, a, o_new, st);
  }

  // A keeps floor(n_A O'/O_A) of its cells; the freed ones flow through the
  // samples behind, each taking floor(flowing * O_B) of what still flows;
  // what is left falls vacant (the ray must be continued to fill it).
  void paper_reduce(Pixel& p, std::size_t a, float o_new, EditStats& st) {
    Scratch& sc = scratch();  // once: a thread-local lookup
    const double o_a = p.samples[a].opacity;
    p.samples[a].opacity = o_new;
    if (p.samples[a].count == 0) return;
    std::vector<int> cells_a, pool;
    for (int pos = 0; pos < path.cells(); ++pos)
      if (L::owner(p, path.cell(pos)) == static_cast<std::int64_t>(a)) cells_a.push_back(path.cell(pos));
    const int have = static_cast<int>(cells_a.size());
    const int keep = o_a > 0.0 ? paper_share(have, double(o_new) / o_a) : 0;
    pick(config.path, false, have, have - keep, sc.idx);
    for (int i : sc.idx) {
      const int c = cells_a[static_cast<std::size_t>(i)];
      L::vacate(p, c);
      pool.push_back(c);
    }
    p.samples[a].count = static_cast<std::uint16_t>(keep);
    st.cells_written += pool.size();
    p.filled = static_cast<std::uint16_t>(p.filled - pool.size());
    if (keep == 0) L::release_slot(p, a);
    for (std::size_t j = a + 1; j < p.samples.size() && !pool.empty(); ++j) {
      const int t = paper_share(static_cast<int>(pool.size()), p.samples[j].opacity);
      if (t <= 0) continue;
      const std::size_t got = take_from(p, pool, t, j);
      st.cells_written += got;
      p.filled = static_cast<std::uint16_t>(p.filled + got);
    }
  }

  // A takes the fraction q of the cells of every sample behind it, each
  // sample's share rounded on its own as the paper's steps are, and q of the
  // vacant cells (design notes section 1: without them a pixel whose ray did
  // not saturate comes out wrong).
  void paper_intensify(Pixel& p, std::size_t a, float o_new, EditStats& st) {
    Scratch& sc = scratch();  // once: a thread-local lookup
    const double q = intensify_fraction(p.samples[a].opacity, o_new);
    p.samples[a].opacity = o_new;
    // groups[0]: the vacant cells; groups[k]: sample a + k's; each in path order.
    std::vector<std::vector<int>> groups(p.samples.size() - a);
    for (int pos = 0; pos < path.cells(); ++pos) {
      const int c = path.cell(pos);
      const std::int64_t j = L::owner(p, c);
      if (j < 0)
        groups[0].push_back(c);
      else if (static_cast<std::size_t>(j) > a)
        groups[static_cast<std::size_t>(j) - a].push_back(c);
    }
    for (std::size_t g = 0; g < groups.size(); ++g) {
      const std::vector<int>& cells = groups[g];
      const int m = static_cast<int>(cells.size());
      pick(config.path, true, m, paper_share(m, q), sc.idx);
      for (int i : sc.idx) {
        if (g == 0) {
          ++p.filled;
        } else {
          const std::size_t j = a + g;
          if (--p.samples[j].count == 0) L::release_slot(p, j);
        }
        L::assign(p, cells[static_cast<std::size_t>(i)], a);
        ++p.samples[a].count;
      }
      st.cells_written += sc.idx.size();
    }
  }

  // The paper's refinement: bring A to the B's composite opacity, then B_i
  // takes f_i of A's cells not yet given away, one after the other.
  void paper_refine(Pixel& p, std::size_t a, std::span<const Sample> fine, EditStats& st) {
    Scratch& sc = scratch();  // once: a thread-local lookup
    std::vector<double> ob;
    for (const Sample& s : fine) ob.push_back(static_cast<float>(sanitize_opacity(s.opacity)));
    const double o_b = composite_opacity(ob);
    paper_set_opacity(p, a, static_cast<float>(o_b), st);
    // A's cells, found before any B (which may share A's depth key) arrives.
    std::vector<int> cells_a;
    for (int pos = 0; pos < path.cells(); ++pos)
      if (L::owner(p, path.cell(pos)) == static_cast<std::int64_t>(a)) cells_a.push_back(path.cell(pos));
    std::vector<SampleRecord> recs;
    for (const Sample& s : fine) recs.push_back(record(s));
    p.samples.insert(p.samples.begin() + static_cast<std::ptrdiff_t>(a) + 1, recs.begin(), recs.end());
    L::shift_indices(p, a + 1, static_cast<std::int64_t>(recs.size()));
    const std::vector<double> f = refine_fractions(ob);
    std::vector<int> rest;
    for (std::size_t i = 0; i < recs.size(); ++i) {
      const int m = static_cast<int>(cells_a.size());
      const int take = i + 1 == recs.size() ? m : paper_share(m, f[i]);
      pick(config.path, true, m, take, sc.idx);
      rest.clear();
      std::size_t next = 0;
      for (int k = 0; k < m; ++k) {
        if (next < sc.idx.size() && sc.idx[next] == k) {
          L::assign(p, cells_a[static_cast<std::size_t>(k)], a + 1 + i);
          ++next;
        } else {
          rest.push_back(cells_a[static_cast<std::size_t>(k)]);
        }
      }
      p.samples[a + 1 + i].count = static_cast<std::uint16_t>(sc.idx.size());
      st.cells_written += sc.idx.size();
      cells_a.swap(rest);
    }
    for (int c : cells_a) {  // only when there are no B's: A's cells fall vacant
      L::vacate(p, c);
      --p.filled;
    }
    p.samples[a].count = 0;
    erase_record(p, a);
  }

  std::string validate_pixel(const Pixel& p, int x, int y) const {
    const int n = path.cells();
    std::vector<int> counted(p.samples.size(), 0);
    int filled = 0;
    for (int c = 0; c < n; ++c) {
      const std::int64_t j = L::owner(p, c);
      if (j < 0) continue;
      if (static_cast<std::size_t>(j) >= p.samples.size()) return "cell owned by an unknown sample";
      ++counted[static_cast<std::size_t>(j)];
      ++filled;
    }
    if (filled != p.filled) return "filled count differs from the owned cells";
    if (filled > n) return "more than N cells filled";
    double l = 1.0;
    int prev = 0;
    for (std::size_t j = 0; j < p.samples.size(); ++j) {
      const SampleRecord& r = p.samples[j];
      if (counted[j] != r.count) return "sample count differs from its cells";
      if (j > 0 && r.id <= p.samples[j - 1].id) return "ids not increasing";
      if (!(r.opacity >= 0.0f && r.opacity <= 1.0f)) return "opacity outside [0, 1]";
      if (config.policy == Policy::carry) {
        l = absorb(l, r.opacity);
        const int c = carry_filled(l, n);
        if (r.count != c - prev) return "count differs from the carry policy's";
        prev = c;
      }
    }
    for (int pos = 0; pos < p.vacant_from; ++pos)
      if (L::vacant(p, path.cell(pos))) return "vacant cell before vacant_from";
    double t = 1.0;
    for (const SampleRecord& r : p.samples) t = absorb(t, r.opacity);
    if (t != p.t) return "pixel transmittance differs from its records' product";
    return L::validate(p, path, x, y);
  }

 public:
  bool corrupt(int x, int y, plane_detail::Corruption what) override {
    Pixel* p = find(x, y);
    if (!p) return false;
    std::size_t j = 0;
    while (j < p->samples.size() && p->samples[j].count == 0) ++j;
    if (j == p->samples.size()) return false;
    int cell = -1;  // the first cell along the path owned by sample j
    for (int pos = 0; pos < path.cells() && cell < 0; ++pos)
      if (L::owner(*p, path.cell(pos)) == static_cast<std::int64_t>(j)) cell = path.cell(pos);
    using C = plane_detail::Corruption;
    switch (what) {
      case C::count:
        ++p->samples[j].count;
        return true;
      case C::owner:
        if constexpr (std::is_same_v<L, FaithfulLayout>) {
          p->cells[static_cast<std::size_t>(cell)].object_num = static_cast<int>(p->samples.back().id + 1);
        } else {
          p->slot_sample.push_back(no_sample);  // a slot no sample holds
          p->cells[static_cast<std::size_t>(cell)] = static_cast<std::uint16_t>(p->slot_sample.size() - 1);
        }
        return true;
      case C::link:
        if constexpr (std::is_same_v<L, FaithfulLayout>) {
          VirtualCell& v = p->cells[static_cast<std::size_t>(cell)];
          if (p->samples[j].count >= 2) {
            v.nearx = v.neary = -1;  // the chain stops short
          } else {
            if (v.hindx < 0) return false;
            v.hindx = v.hindy = -1;  // the owners behind are cut off
          }
          return true;
        }
        return false;
      case C::opacity:
        p->samples[j].opacity = 0.0f;
        return true;
      case C::transmittance:
        p->t = p->t > 0.0 ? p->t * 0.5 : 0.5;
        return true;
    }
    return false;
  }

 private:
};

}  // namespace

VirtualPlane::VirtualPlane(const PlaneConfig& c) {
  if (c.width <= 0 || c.height <= 0) throw std::invalid_argument("virtual plane: size must be positive");
  if (c.rate < 2 || c.rate > 64) throw std::invalid_argument("virtual plane: rate must be in [2, 64]");
  if (c.layout == Layout::faithful)
    impl_ = std::make_unique<PlaneT<FaithfulLayout>>(c);
  else if (c.path == PathKind::bayer)
    impl_ = make_run_plane(c);
  else
    impl_ = std::make_unique<PlaneT<CompactLayout>>(c);
  image_.assign(static_cast<std::size_t>(c.width) * static_cast<std::size_t>(c.height), glm::vec4(0.0f));
  impl_->image = image_.data();
}
VirtualPlane::VirtualPlane(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
void VirtualPlane::resolve(int x, int y) {
  image_[at(x, y)] = impl_->pixel(x, y);
}
VirtualPlane::~VirtualPlane() = default;
VirtualPlane::VirtualPlane(VirtualPlane&&) noexcept = default;
VirtualPlane& VirtualPlane::operator=(VirtualPlane&&) noexcept = default;

const PlaneConfig& VirtualPlane::config() const { return impl_->config; }
const SearchPath& VirtualPlane::path() const { return impl_->path; }
// Each call on a pixel resolves it once the layout has changed it (a call
// that throws has changed nothing).
std::size_t VirtualPlane::fill(int x, int y, std::span<const Sample> s) {
  const std::size_t n = impl_->fill(x, y, s);
  resolve(x, y);
  return n;
}
EditStats VirtualPlane::set_opacity(int x, int y, std::uint32_t id, double o) {
  const std::pair<std::uint32_t, double> e{id, o};
  return set_opacities(x, y, std::span(&e, 1));
}
EditStats VirtualPlane::set_opacities_at(int x, int y, std::span<const std::pair<std::size_t, double>> e) {
  EditStats st = impl_->set_opacities_at(x, y, e);
  resolve(x, y);
  return st;
}
EditStats VirtualPlane::set_opacities(int x, int y, std::span<const std::pair<std::uint32_t, double>> e) {
  EditStats st = impl_->set_opacities(x, y, e);
  resolve(x, y);
  return st;
}
EditStats VirtualPlane::reduce(int x, int y, std::uint32_t id, double o) {
  for (const auto& r : samples(x, y))
    if (r.id == id && double(static_cast<float>(sanitize_opacity(o))) > double(r.opacity))
      throw std::invalid_argument("virtual plane: reduce to a higher opacity");
  return set_opacity(x, y, id, o);
}
EditStats VirtualPlane::intensify(int x, int y, std::uint32_t id, double o) {
  for (const auto& r : samples(x, y))
    if (r.id == id && double(static_cast<float>(sanitize_opacity(o))) < double(r.opacity))
      throw std::invalid_argument("virtual plane: intensify to a lower opacity");
  return set_opacity(x, y, id, o);
}
EditStats VirtualPlane::refine(int x, int y, std::span<const Replacement> r) {
  EditStats st = impl_->refine(x, y, r);
  resolve(x, y);
  return st;
}
// The whole-plane edit is the region edit, its reopened pixels listed.
EditStats VirtualPlane::scale_opacity(const Selection& sel, double factor) {
  std::vector<PixelChange> changed;
  EditStats st = scale_region(sel, factor, changed);
  for (const PixelChange& p : changed)
    if (p.reopened) st.continuations.push_back({p.x, p.y, cells_per_pixel() - impl_->filled(p.x, p.y)});
  return st;
}
// Both implementations edit row by row (Impl::scale_rect); the checks, the
// rectangle and the mask's size are here, once.
EditStats VirtualPlane::scale_region(const Selection& sel, double factor, std::vector<PixelChange>& changed) {
  EditStats st;
  plane_detail::check_factor(factor);
  const PlaneConfig& c = config();
  if (sel.mask && sel.mask->size() != static_cast<std::size_t>(c.width) * c.height)
    throw std::invalid_argument("virtual plane: the selection mask must have one entry per pixel");
  const std::uint64_t folded = sel.folded ? sel.folded : fold_classes(sel.classes);
  const int x0 = std::max(sel.x0, 0), y0 = std::max(sel.y0, 0);
  const int x1 = std::min(sel.x1, c.width), y1 = std::min(sel.y1, c.height);
  // The rows resolve the pixels they edit (Impl::edit_noting).
  if (x0 < x1 && y0 < y1) impl_->scale_rect(x0, y0, x1, y1, sel, folded, factor, st, changed);
  return st;
}
EditStats VirtualPlane::scale_pixel(int x, int y, const Selection& sel, double factor) {
  EditStats st;
  plane_detail::check_factor(factor);
  impl_->scale_at(x, y, sel, sel.folded ? sel.folded : fold_classes(sel.classes), factor, st);
  resolve(x, y);
  return st;
}
glm::vec4 VirtualPlane::pixel(int x, int y) const {
  const PlaneConfig& c = config();
  if (x < 0 || y < 0 || x >= c.width || y >= c.height) throw std::out_of_range("virtual plane: pixel outside the plane");
  return image_[at(x, y)];
}
bool VirtualPlane::allocated(int x, int y) const { return impl_->allocated(x, y); }
int VirtualPlane::filled(int x, int y) const { return impl_->filled(x, y); }
double VirtualPlane::transmittance(int x, int y) const { return impl_->transmittance(x, y); }
EditStats VirtualPlane::insert(int x, int y, std::span<const Sample> s) {
  EditStats st = impl_->insert(x, y, s);
  resolve(x, y);
  return st;
}
// The samples behind a full net own no cell: the pixel's colour stays.
EditStats VirtualPlane::drop_behind_full(int x, int y) { return impl_->drop_behind_full(x, y); }
VirtualPlane VirtualPlane::clone() const {
  VirtualPlane v(impl_->clone());
  v.image_ = image_;
  v.impl_->image = v.image_.data();
  return v;
}
std::span<const SampleRecord> VirtualPlane::samples(int x, int y) const { return impl_->samples(x, y); }
std::int64_t VirtualPlane::cell_owner(int x, int y, int c) const { return impl_->cell_owner(x, y, c); }
PlaneBytes VirtualPlane::bytes() const {
  PlaneBytes b = impl_->bytes();
  b.image = image_.capacity() * sizeof(glm::vec4);
  return b;
}
std::size_t VirtualPlane::allocated_pixels() const { return impl_->allocated_pixels(); }
std::string VirtualPlane::validate() const {
  if (std::string e = impl_->validate(); !e.empty()) return e;
  const PlaneConfig& c = config();
  for (int y = 0; y < c.height; ++y)
    for (int x = 0; x < c.width; ++x) {
      const glm::vec4 want = impl_->pixel(x, y);
      const glm::vec4& have = image_[at(x, y)];
      if (std::memcmp(&want, &have, sizeof want) != 0)
        return "pixel (" + std::to_string(x) + ", " + std::to_string(y) + "): the kept image differs from its cells";
    }
  return {};
}

}  // namespace vplane::engine
