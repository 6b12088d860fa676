// vplane serve: the viewer (viewer/session.h, viewer/server.h) on a volume
// file or a phantom, until interrupted.
#include <cstdio>
#include <filesystem>
#include <memory>

#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/volume_io.h"
#include "harness/interrupt.h"
#include "harness/options.h"
#include "viewer/server.h"

namespace vplane::viewer {

int cmd_serve(harness::Args& args) {
  args.accept({"volume", "tf", "grid", "phantom", "scale", "port", "host", "levels"});
  if (args.help()) {
    std::printf(
        "usage: vplane serve [[--volume] FILE [--grid NAME] | --phantom sloth [--scale S]] [--tf TF.json]\n"
        "                    [--port P] [--host ADDR] [--levels L]\n\n"
        "A local viewer in the browser: the image appears coarse (pyramid level L, default 3) and\n"
        "refines progressively; pick classes, drag a region, reduce, intensify or refine in place,\n"
        "with each edit's time and counters, undo, the exact re-render beside it, and the session\n"
        "as a protocol for `vplane protocol`. Without a volume, the sloth phantom at scale 1.\n"
        "Serves http://ADDR:P/ (default 127.0.0.1:8080; --port 0 takes a free port) and prints the\n"
        "address on stdout; stops on Ctrl-C.\n");
    return 0;
  }
  const std::string expects = "expects one volume: a file (--volume FILE) or --phantom KIND";
  const std::string file = harness::volume_argument(args, expects);
  if (!file.empty() && args.get("phantom")) throw datasets::InputError(args.command(), expects);
  if (args.get("scale") && !file.empty()) throw datasets::InputError(args.command(), "--scale goes with --phantom");
  const int port = static_cast<int>(args.get_int("port", 8080, 0, 65535));
  const int levels = static_cast<int>(args.get_int("levels", 3, 0, 6));
  const std::string host = args.get_or("host", "127.0.0.1");
  const std::string phantom = args.get_or("phantom", "sloth");  // when no file
  datasets::PhantomOptions po;
  if (file.empty()) {
    const auto kind = datasets::phantom_kind_from_name(phantom);
    if (!kind) throw datasets::InputError(args.command(), "--phantom: unknown kind '" + phantom + "'");
    po.kind = *kind;
    po.scale = static_cast<int>(args.get_int("scale", 1, 1, 8));
    po.labels = false;
  } else {
    datasets::precheck_volume(file);
  }
  // Everything that can be refused cheaply first (the transfer function, the
  // address), then the volume and the scene.
  Source src;
  src.levels = levels;
  if (auto tf = args.get("tf")) {
    src.tf = datasets::TransferFunction::load(*tf);
    src.tf_file = std::filesystem::absolute(*tf).lexically_normal().string();
  } else {
    src.tf = datasets::TransferFunction::sloth_default();
  }
  std::unique_ptr<Session> session;
  ServeOptions so;
  so.host = host;
  so.port = port;
  so.on_listen = [](const std::string& url) {
    std::printf("vplane: serving %s\n", url.c_str());
    std::fflush(stdout);
  };
  so.stop = [] { return harness::interrupted(); };
  return serve(
      [&]() -> Session& {
        if (file.empty()) {
          std::fprintf(stderr, "serve: making the %s phantom at scale %d\n", phantom.c_str(), po.scale);
          src.volume = std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
          src.name = "phantom " + phantom + " (scale " + std::to_string(po.scale) + ")";
          src.volume_json = {{"phantom", phantom}, {"scale", po.scale}, {"seed", po.seed}};
        } else {
          src.volume = std::make_shared<const datasets::Volume>(datasets::read_volume(file, {}, args.get_or("grid", "density")));
          std::fprintf(stderr, "serve: read %s\n", file.c_str());
          src.name = std::filesystem::path(file).filename().string();
          src.volume_json = std::filesystem::absolute(file).lexically_normal().string();
          if (const std::string grid = args.get_or("grid", "density"); grid != "density")
            src.protocol_problem = "the session's volume is grid '" + grid + "' of " + file +
                                   ", and a protocol reads a file's 'density' grid: no protocol to download";
        }
        std::fprintf(stderr, "serve: building the scene (levels 0..%d)\n", levels);
        session = std::make_unique<Session>(std::move(src));
        return *session;
      },
      so);
}

}  // namespace vplane::viewer
