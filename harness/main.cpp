// vplane: the command-line tool. Dispatches to one subcommand; bad input ends
// in one error line on stderr and a non-zero exit, never a crash.
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "datasets/error.h"
#include "engine/threads.h"
#include "harness/commands.h"
#include "harness/interrupt.h"
#include "viewer/server.h"

namespace {

struct Entry {
  const char* name;
  const char* summary;
  int (*run)(vplane::harness::Args&);
};

const Entry entries[] = {
    {"phantom", "generate a seeded phantom volume (.vdb or raw)", vplane::harness::cmd_phantom},
    {"info", "dims, spacing, value range and voxels per class of a volume", vplane::harness::cmd_info},
    {"compress", "average pairs of voxels along one axis (the paper's preparation)",
     vplane::harness::cmd_compress},
    {"render", "one shaded image by one renderer (ray casting or splatting)",
     vplane::harness::cmd_render},
    {"protocol", "run an exploration protocol on several renderers side by side",
     vplane::harness::cmd_protocol},
    {"table1", "the paper's Table I on the sloth phantom, beside the paper's numbers",
     vplane::harness::cmd_table1},
    {"memory", "bytes of the virtual plane and the sample buffer against the paper's model",
     vplane::harness::cmd_memory},
    {"error-time", "error against run time over K, step, level and policy, with fitted models",
     vplane::harness::cmd_error_time},
    {"scaling", "time and memory of each Table I step against the volume's size and K",
     vplane::harness::cmd_scaling},
    {"progressive", "a coarse image at once, refined pass by pass to level 0, with an anytime log",
     vplane::harness::cmd_progressive},
    {"projection", "splatting on the virtual plane: three image sizes from one plane, and Table I",
     vplane::harness::cmd_projection},
    {"peer", "VTK's CPU ray caster beside exact and vp on the same scene (needs python3-vtk9, xvfb)",
     vplane::harness::cmd_peer},
    {"stability", "numerical stability report of the virtual plane's tools",
     vplane::harness::cmd_stability},
    {"serve", "a viewer in the browser: progressive preview and selective edits, live",
     vplane::viewer::cmd_serve},
};

int usage(std::FILE* out) {
  std::fprintf(out, "usage: vplane COMMAND [OPTIONS]   (vplane COMMAND --help for its options)\n\n");
  for (const auto& e : entries) std::fprintf(out, "  %-10s %s\n", e.name, e.summary);
  return out == stdout ? 0 : 2;
}

}  // namespace

int main(int argc, char** argv) {
  vplane::harness::install_interrupt_handlers();
  if (argc < 2) return usage(stderr);
  const std::string name = argv[1];
  if (name == "help" || name == "--help" || name == "-h") return usage(stdout);
  // One thread per CPU for every timing (engine/threads.h);
  // VPLANE_PIN_THREADS=0 lets them float. Not for the viewer: its session
  // and server threads would all inherit the main thread's single CPU.
  if (const char* pin = std::getenv("VPLANE_PIN_THREADS"); name != "serve" && (!pin || std::string(pin) != "0"))
    vplane::engine::pin_threads();
  for (const auto& e : entries) {
    if (name != e.name) continue;
    try {
      vplane::harness::Args args("vplane " + name, std::vector<std::string>(argv + 2, argv + argc));
      return e.run(args);
    } catch (const vplane::datasets::InputError& err) {
      // what() already names the file or the subcommand.
      std::fprintf(stderr, "vplane: error: %s\n", err.what());
      return 2;
    } catch (const std::exception& err) {
      std::fprintf(stderr, "vplane %s: error: %s\n", name.c_str(), err.what());
      return 1;
    }
  }
  std::fprintf(stderr, "vplane: unknown command '%s'\n", name.c_str());
  return usage(stderr);
}
