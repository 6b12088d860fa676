#include "harness/interrupt.h"

#include <csignal>
#include <cstdlib>
#include <unistd.h>

namespace vplane::harness {

namespace {

volatile std::sig_atomic_t caught = 0;

extern "C" void on_signal(int sig) {
  if (caught != 0) {
    // The second signal: stop now (temporary files are left as *.tmp.*, never
    // under the final names).
    const char msg[] = "vplane: stopped\n";
    (void)!write(2, msg, sizeof msg - 1);
    std::_Exit(128 + sig);
  }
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
