// The vplane subcommands. Each lives in its own cmd_*.cpp and is listed once
// in main.cpp; each returns the process exit code.
#pragma once

#include "harness/args.h"

namespace vplane::harness {

int cmd_phantom(Args& args);
int cmd_info(Args& args);
int cmd_compress(Args& args);
int cmd_stability(Args& args);
int cmd_render(Args& args);
int cmd_protocol(Args& args);
int cmd_table1(Args& args);
int cmd_memory(Args& args);
int cmd_error_time(Args& args);
int cmd_scaling(Args& args);
int cmd_progressive(Args& args);
int cmd_projection(Args& args);
int cmd_peer(Args& args);

}  // namespace vplane::harness
