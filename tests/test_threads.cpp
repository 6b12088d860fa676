// engine/threads.h: after pin_threads() every thread that runs the
// renderers' tasks is fixed to one CPU of its own, and a child started
// under the saved list gets every CPU back. Its own executable: pinning is
// for the whole process.
#include <sched.h>

#include <atomic>
#include <chrono>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

#include "engine/threads.h"

namespace {

cpu_set_t affinity() {
  cpu_set_t s;
  CPU_ZERO(&s);
  EXPECT_EQ(sched_getaffinity(0, sizeof s, &s), 0);
  return s;
}

// The CPUs of a taskset(1) list ("0-3,6").
std::set<int> parse_list(const std::string& list) {
  std::set<int> out;
  std::size_t at = 0;
  while (at < list.size()) {
    std::size_t end = list.find(',', at);
    if (end == std::string::npos) end = list.size();
    const std::string part = list.substr(at, end - at);
    const std::size_t dash = part.find('-');
    const int lo = std::stoi(part.substr(0, dash));
    const int hi = dash == std::string::npos ? lo : std::stoi(part.substr(dash + 1));
    for (int c = lo; c <= hi; ++c) out.insert(c);
    at = end + 1;
  }
  return out;
}

std::set<int> cpus_of(const cpu_set_t& s) {
  std::set<int> out;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &s)) out.insert(c);
  return out;
}

TEST(Threads, EveryTaskThreadHasACpuOfItsOwn) {
  const std::set<int> before = cpus_of(affinity());
  if (!vplane::engine::pin_threads()) {
    EXPECT_TRUE(vplane::engine::cpus_before_pinning().empty());
    GTEST_SKIP() << "nothing pinned: the process may use " << before.size() << " CPU(s) or the system refused";
  }
  EXPECT_EQ(parse_list(vplane::engine::cpus_before_pinning()), before);
  EXPECT_TRUE(vplane::engine::pin_threads());  // once per process: the same answer
  const int n = tbb::this_task_arena::max_concurrency();
  ASSERT_GE(n, 2);
  for (int round = 0; round < 3; ++round) {
    // n iterations that wait for each other: n distinct threads run them.
    std::atomic<int> arrived{0};
    std::vector<std::set<int>> seen(static_cast<std::size_t>(n));
    std::atomic<bool> timed_out{false};
    tbb::parallel_for(
        0, n,
        [&](int i) {
          seen[static_cast<std::size_t>(i)] = cpus_of(affinity());
          arrived.fetch_add(1);
          const auto t0 = std::chrono::steady_clock::now();
          while (arrived.load() < n)
            if (std::chrono::steady_clock::now() - t0 > std::chrono::seconds(5)) {
              timed_out = true;
              break;
            }
        },
        tbb::static_partitioner());
    ASSERT_FALSE(timed_out) << "fewer than " << n << " threads ran the tasks";
    std::set<int> used;
    for (const auto& s : seen) {
      ASSERT_EQ(s.size(), 1u) << "a task thread may run on " << s.size() << " CPUs";
      EXPECT_TRUE(before.count(*s.begin())) << "pinned to CPU " << *s.begin() << ", outside the process's set";
      used.insert(*s.begin());
    }
    if (static_cast<std::size_t>(n) <= before.size()) EXPECT_EQ(used.size(), static_cast<std::size_t>(n)) << "two task threads share a CPU";
    // Workers sleep between renders and enter again: still pinned.
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

}  // namespace
