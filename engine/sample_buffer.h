// The sample buffer of Ke and Chang (1993), the paper's baseline: every
// non-transparent sample along every ray is kept, so an edit can change
// sample opacities and recomposite the ray front to back, and a refinement
// can splice finer samples in. Two storages with one interface, so that the
// comparison with the virtual plane is not a comparison with malloc:
//
//   NodeList   the paper's: a linked list of individually allocated nodes
//              {r, g, b, opacity, object_num, next} per ray;
//   NodeArray  the same nodes in one contiguous array per ray.
//
// A node has the shape of the paper's Samplenode: 8-bit colour (as the
// virtual plane's cells keep it, engine::quantize_channel), a float
// opacity and an int key, plus the sample's class (which the edits select
// by) in the byte of padding after the colour. So the sample buffer's
// image is the exact composite up to the colour quantization: within
// 0.5/255 times the pixel's alpha per channel, plus float round-off.
// As the paper's baseline, a ray holds a node for every sample along it,
// transparent ones too (Keep::all); with Keep::visible it holds only the
// visible ones, as the virtual plane does (an edit can never make a
// transparent sample visible: 0 * factor = 0).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/sample.h"

namespace vplane::engine {

// What both storages hold of a sample: colour c / 255 per channel.
struct SampleNodeData {
  std::uint8_t r, g, b;
  std::uint8_t class_id;
  float opacity;
  std::int32_t object_num;  // the sample's depth key
};

SampleNodeData make_node(const Sample& s);

class NodeList {
 public:
  // 24 bytes on x86-64 (the data 12, the pointer 8-aligned at 16); 16
  // with the paper's 32-bit pointers. glibc's malloc hands out a 32-byte
  // chunk for it (heap_bytes counts what it hands out).
  struct Node : SampleNodeData {
    Node* next;
  };

  // Front to back over one ray's nodes.
  template <class N>
  class Iter {
   public:
    Iter() = default;
    explicit Iter(N* p) : p_(p) {}
    N& operator*() const { return *p_; }
    Iter& operator++() {
      p_ = p_->next;
      return *this;
    }
    bool operator!=(const Iter& o) const { return p_ != o.p_; }
    bool operator==(const Iter& o) const { return p_ == o.p_; }

   private:
    N* p_ = nullptr;
  };
  using iterator = Iter<Node>;
  using const_iterator = Iter<const Node>;

  NodeList() = default;
  explicit NodeList(std::size_t rays) : heads_(rays, nullptr) {}
  NodeList(const NodeList& o);
  NodeList& operator=(const NodeList&) = delete;
  NodeList(NodeList&& o) noexcept = default;
  NodeList& operator=(NodeList&& o) noexcept;
  ~NodeList();

  std::size_t rays() const { return heads_.size(); }
  // Appends samples at the end of ray i; returns the nodes visited to get
  // there (a singly linked list is walked to its tail).
  std::uint64_t append(std::size_t i, std::span<const Sample> samples);
  // Removes the nodes with keys in [lo, hi) and puts `fine` in their place
  // (keys of `fine` must lie in [lo, hi), increasing); returns nodes visited.
  std::uint64_t replace(std::size_t i, std::uint32_t lo, std::uint32_t hi, std::span<const Sample> fine);
  iterator begin(std::size_t i) { return iterator(heads_[i]); }
  iterator end(std::size_t) { return iterator(); }
  const_iterator begin(std::size_t i) const { return const_iterator(heads_[i]); }
  const_iterator end(std::size_t) const { return const_iterator(); }
  std::size_t nodes() const;
  // Bytes of the nodes as sizeof counts them, and as the heap holds them
  // (malloc's usable size plus its chunk header).
  std::size_t node_bytes() const;
  std::size_t heap_bytes() const;
  std::size_t index_bytes() const { return heads_.capacity() * sizeof(Node*); }

 private:
  void clear();
  std::vector<Node*> heads_;
};

class NodeArray {
 public:
  // 12 bytes on x86-64 (no pointer: the array's order is the ray's).
  using Node = SampleNodeData;
  using iterator = Node*;
  using const_iterator = const Node*;

  NodeArray() = default;
  explicit NodeArray(std::size_t rays) : rays_(rays) {}

  std::size_t rays() const { return rays_.size(); }
  std::uint64_t append(std::size_t i, std::span<const Sample> samples);
  std::uint64_t replace(std::size_t i, std::uint32_t lo, std::uint32_t hi, std::span<const Sample> fine);
  iterator begin(std::size_t i) { return rays_[i].data(); }
  iterator end(std::size_t i) { return rays_[i].data() + rays_[i].size(); }
  const_iterator begin(std::size_t i) const { return rays_[i].data(); }
  const_iterator end(std::size_t i) const { return rays_[i].data() + rays_[i].size(); }
  std::size_t nodes() const;
  std::size_t node_bytes() const;  // by capacity
  std::size_t heap_bytes() const { return node_bytes(); }
  std::size_t index_bytes() const { return rays_.capacity() * sizeof(std::vector<Node>); }

 private:
  std::vector<std::vector<Node>> rays_;
};

static_assert(sizeof(SampleNodeData) == 12, "the paper's Samplenode without its pointer: 3 chars, a class, float, int");
static_assert(sizeof(NodeList::Node) == (sizeof(void*) == 8 ? 24 : 16));

}  // namespace vplane::engine
