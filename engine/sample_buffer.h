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
// Colours are kept as floats (the paper's nodes kept 8-bit colours), so the
// sample buffer's image equals the exact composite to float round-off.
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

// What both storages expose of a node to the algorithm.
struct SampleNodeData {
  float r, g, b;
  float opacity;
  std::int32_t object_num;  // the sample's depth key
  std::uint8_t class_id;
};

class NodeList {
 public:
  struct Node : SampleNodeData {
    Node* next;
  };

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
  // f(SampleNodeData&) front to back while it returns true; returns nodes visited.
  template <class F>
  std::uint64_t for_each(std::size_t i, F&& f) {
    std::uint64_t n = 0;
    for (Node* p = heads_[i]; p; p = p->next) {
      ++n;
      if (!f(static_cast<SampleNodeData&>(*p))) break;
    }
    return n;
  }
  template <class F>
  void for_each(std::size_t i, F&& f) const {
    for (const Node* p = heads_[i]; p; p = p->next)
      if (!f(static_cast<const SampleNodeData&>(*p))) break;
  }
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
  using Node = SampleNodeData;

  NodeArray() = default;
  explicit NodeArray(std::size_t rays) : rays_(rays) {}

  std::size_t rays() const { return rays_.size(); }
  std::uint64_t append(std::size_t i, std::span<const Sample> samples);
  std::uint64_t replace(std::size_t i, std::uint32_t lo, std::uint32_t hi, std::span<const Sample> fine);
  template <class F>
  std::uint64_t for_each(std::size_t i, F&& f) {
    std::uint64_t n = 0;
    for (Node& p : rays_[i]) {
      ++n;
      if (!f(p)) break;
    }
    return n;
  }
  template <class F>
  void for_each(std::size_t i, F&& f) const {
    for (const Node& p : rays_[i])
      if (!f(p)) break;
  }
  std::size_t nodes() const;
  std::size_t node_bytes() const;
  std::size_t heap_bytes() const { return node_bytes(); }
  std::size_t index_bytes() const { return rays_.capacity() * sizeof(std::vector<Node>); }

 private:
  std::vector<std::vector<Node>> rays_;
};

SampleNodeData make_node(const Sample& s);

}  // namespace vplane::engine
