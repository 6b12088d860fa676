// One thread per core: the renderers' threads pinned to distinct CPUs.
//
// Every renderer runs its tiles on TBB's threads: the calling thread and
// TBB's workers, which sleep between renders. Woken for the next render, a
// worker is put by Linux on the CPU of the thread that woke it when that
// CPU looks busy enough to share, and the two threads then take turns on
// one core until the scheduler moves one of them, some milliseconds later.
// Measured on this project's 2-core machine (results/README.md): a first
// render of the sloth took 14 or 25 ms at random, the slow ones with the
// worker not running for about half the render; pinned, 13 to 15 ms every
// time. pin_threads() fixes the calling thread to the CPU it runs on and
// each TBB worker, as it starts, to one of the other CPUs the process may
// use (round robin), so that no two of them ever share a core.
#pragma once

#include <string>

namespace vplane::engine {

// Pins as above, once per process (later calls return the first result).
// False, with nothing pinned, where the process may use a single CPU or the
// system refuses (a container's policy, say): threads then float as before.
bool pin_threads();

// The CPUs the process could use before pin_threads() as a list for
// taskset(1), "0-3" or "0,2"; empty when nothing is pinned. A child process
// (a peer renderer) started under `taskset -c LIST` gets them all back
// instead of inheriting the calling thread's single CPU.
std::string cpus_before_pinning();

}  // namespace vplane::engine
