// SIGINT and SIGTERM during a long harness run: the first one asks the run
// to stop at the next point where its results are whole (between timed
// runs), so the finished rows are kept and written; a second one (more than
// half a second later: one interrupt often arrives twice) ends the process
// at once.
#pragma once

namespace vplane::harness {

void install_interrupt_handlers();
bool interrupted();
const char* interrupt_name();  // "SIGINT", "SIGTERM", or "" when none came

}  // namespace vplane::harness
