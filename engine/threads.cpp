#include "engine/threads.h"

#include <sched.h>

#include <atomic>
#include <vector>

#include <tbb/parallel_for.h>
#include <tbb/task_scheduler_observer.h>

namespace vplane::engine {

namespace {

bool pin_to(int cpu) {
  cpu_set_t one;
  CPU_ZERO(&one);
  CPU_SET(cpu, &one);
  return sched_setaffinity(0, sizeof one, &one) == 0;
}

// Pins each worker that enters TBB's default arena to the CPUs other than
// the calling thread's, in turn. The calling thread itself was pinned
// before the observer started; its own entries change nothing.
class Pinning final : public tbb::task_scheduler_observer {
 public:
  explicit Pinning(std::vector<int> others) : others_(std::move(others)) { observe(true); }
  ~Pinning() override { observe(false); }
  void on_scheduler_entry(bool worker) override {
    thread_local bool pinned = false;  // a worker enters again after every sleep
    if (!worker || pinned) return;
    pinned = true;
    const auto k = next_.fetch_add(1, std::memory_order_relaxed);
    pin_to(others_[k % others_.size()]);
  }

 private:
  std::vector<int> others_;
  std::atomic<std::size_t> next_{0};
};

struct State {
  bool pinned = false;
  std::string before;
  Pinning* observer = nullptr;  // lives as long as the process
};

std::string cpu_list(const cpu_set_t& set) {
  std::string s;
  for (int c = 0; c < CPU_SETSIZE; ++c) {
    if (!CPU_ISSET(c, &set)) continue;
    int e = c;
    while (e + 1 < CPU_SETSIZE && CPU_ISSET(e + 1, &set)) ++e;
    if (!s.empty()) s += ',';
    s += std::to_string(c);
    if (e > c) s += '-' + std::to_string(e);
    c = e;
  }
  return s;
}

State& state() {
  static State* s = [] {
    auto* st = new State;  // never destroyed: workers may enter during exit
    cpu_set_t allowed;
    CPU_ZERO(&allowed);
    if (sched_getaffinity(0, sizeof allowed, &allowed) != 0 || CPU_COUNT(&allowed) < 2) return st;
    const int here = sched_getcpu();
    if (here < 0 || !CPU_ISSET(here, &allowed)) return st;
    std::vector<int> others;
    for (int c = 0; c < CPU_SETSIZE; ++c)
      if (CPU_ISSET(c, &allowed) && c != here) others.push_back(c);
    // TBB sizes its pool from the affinity of the thread that first uses
    // it, and an observer made before that thread's arena exists watches
    // none (oneTBB 2021.8): so the arena first, with the process's CPUs,
    // then the calling thread's own pin (refused: nothing pinned), then the
    // observer. A worker already in the arena is told of its entry before
    // its next task.
    tbb::parallel_for(0, 1, [](int) {});
    if (!pin_to(here)) return st;
    st->observer = new Pinning(std::move(others));
    st->pinned = true;
    st->before = cpu_list(allowed);
    return st;
  }();
  return *s;
}

}  // namespace

bool pin_threads() { return state().pinned; }

std::string cpus_before_pinning() { return state().before; }

}  // namespace vplane::engine
