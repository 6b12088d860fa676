#include "harness/interrupt.h"

#include <csignal>
#include <cstdlib>
#include <ctime>
#include <unistd.h>

namespace vplane::harness {

namespace {

volatile std::sig_atomic_t caught = 0;
timespec first{};  // when the first signal came

extern "C" void on_signal(int sig) {
  timespec now{};
  clock_gettime(CLOCK_MONOTONIC, &now);  // async-signal-safe
  if (caught != 0) {
    // One interrupt often arrives twice at once (timeout(1) and a terminal
    // signal the process and then its group): within half a second it is
    // the same request.
    const double since = double(now.tv_sec - first.tv_sec) + 1e-9 * double(now.tv_nsec - first.tv_nsec);
    if (since < 0.5) return;
    // The second signal: stop now (temporary files are left as *.tmp.*, never
    // under the final names).
    const char msg[] = "vplane: stopped\n";
    (void)!write(2, msg, sizeof msg - 1);
    std::_Exit(128 + sig);
  }
  first = now;
  caught = sig;
}

}  // namespace

void install_interrupt_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

bool interrupted() { return caught != 0; }

const char* interrupt_name() {
  if (caught == SIGINT) return "SIGINT";
  if (caught == SIGTERM) return "SIGTERM";
  return "";
}

}  // namespace vplane::harness
