#include "engine/sample_buffer.h"

#include <malloc.h>

#include <algorithm>

namespace vplane::engine {

SampleNodeData make_node(const Sample& s) {
  SampleNodeData n;
  std::uint8_t rgb[3];
  quantize_rgb(s.colour, rgb);
  n.r = rgb[0];
  n.g = rgb[1];
  n.b = rgb[2];
  n.class_id = s.class_id;
  n.opacity = static_cast<float>(sanitize_opacity(s.opacity));
  n.object_num = static_cast<std::int32_t>(s.id);
  return n;
}

// ---- NodeList ----------------------------------------------------------------

NodeList::NodeList(const NodeList& o) : heads_(o.heads_.size(), nullptr) {
  for (std::size_t i = 0; i < o.heads_.size(); ++i) {
    Node** tail = &heads_[i];
    for (const Node* p = o.heads_[i]; p; p = p->next) {
      *tail = new Node(*p);
      (*tail)->next = nullptr;
      tail = &(*tail)->next;
    }
  }
}

NodeList& NodeList::operator=(NodeList&& o) noexcept {
  if (this != &o) {
    clear();
    heads_ = std::move(o.heads_);
    o.heads_.clear();
  }
  return *this;
}

NodeList::~NodeList() { clear(); }

void NodeList::clear() {
  for (Node*& h : heads_) {
    while (h) {
      Node* n = h->next;
      delete h;
      h = n;
    }
  }
}

std::uint64_t NodeList::append(std::size_t i, std::span<const Sample> samples) {
  std::uint64_t visited = 0;
  Node** tail = &heads_[i];
  while (*tail) {
    tail = &(*tail)->next;
    ++visited;
  }
  for (const Sample& s : samples) {
    Node* n = new Node;
    static_cast<SampleNodeData&>(*n) = make_node(s);
    n->next = nullptr;
    *tail = n;
    tail = &n->next;
    ++visited;
  }
  return visited;
}

std::uint64_t NodeList::replace(std::size_t i, std::uint32_t lo, std::uint32_t hi, std::span<const Sample> fine) {
  std::uint64_t visited = 0;
  Node** link = &heads_[i];
  while (*link && std::uint32_t((*link)->object_num) < lo) {
    link = &(*link)->next;
    ++visited;
  }
  while (*link && std::uint32_t((*link)->object_num) < hi) {
    Node* dead = *link;
    *link = dead->next;
    delete dead;
    ++visited;
  }
  for (const Sample& s : fine) {
    Node* n = new Node;
    static_cast<SampleNodeData&>(*n) = make_node(s);
    n->next = *link;
    *link = n;
    link = &n->next;
    ++visited;
  }
  return visited;
}

std::size_t NodeList::nodes() const {
  std::size_t n = 0;
  for (const Node* h : heads_)
    for (const Node* p = h; p; p = p->next) ++n;
  return n;
}

std::size_t NodeList::node_bytes() const { return nodes() * sizeof(Node); }

std::size_t NodeList::heap_bytes() const {
  std::size_t b = 0;
  for (const Node* h : heads_)
    for (const Node* p = h; p; p = p->next) b += malloc_usable_size(const_cast<Node*>(p)) + sizeof(std::size_t);
  return b;
}

// ---- NodeArray ---------------------------------------------------------------

std::uint64_t NodeArray::append(std::size_t i, std::span<const Sample> samples) {
  auto& r = rays_[i];
  r.reserve(r.size() + samples.size());
  for (const Sample& s : samples) r.push_back(make_node(s));
  return samples.size();
}

std::uint64_t NodeArray::replace(std::size_t i, std::uint32_t lo, std::uint32_t hi, std::span<const Sample> fine) {
  auto& r = rays_[i];
  auto key_less = [](const Node& n, std::uint32_t v) { return std::uint32_t(n.object_num) < v; };
  const auto a = std::lower_bound(r.begin(), r.end(), lo, key_less);
  const auto b = std::lower_bound(a, r.end(), hi, key_less);
  const auto pos = static_cast<std::size_t>(a - r.begin());
  const auto removed = static_cast<std::size_t>(b - a), moved = static_cast<std::size_t>(r.end() - b);
  const std::size_t n = fine.size(), size = r.size();
  // In place: the nodes behind move once (no temporary, no second shift),
  // and the array grows only when the span gains nodes.
  if (n > removed) {
    r.resize(size + (n - removed));
    std::move_backward(r.begin() + static_cast<std::ptrdiff_t>(pos + removed), r.begin() + static_cast<std::ptrdiff_t>(size),
                       r.end());
  } else if (n < removed) {
    std::move(r.begin() + static_cast<std::ptrdiff_t>(pos + removed), r.end(), r.begin() + static_cast<std::ptrdiff_t>(pos + n));
    r.resize(size - (removed - n));
  }
  for (std::size_t k = 0; k < n; ++k) r[pos + k] = make_node(fine[k]);
  // Binary search to the place, then the nodes removed, written and moved.
  return removed + n + moved;
}

std::size_t NodeArray::nodes() const {
  std::size_t n = 0;
  for (const auto& r : rays_) n += r.size();
  return n;
}

std::size_t NodeArray::node_bytes() const {
  std::size_t n = 0;
  for (const auto& r : rays_) n += r.capacity() * sizeof(Node);
  return n;
}

}  // namespace vplane::engine
