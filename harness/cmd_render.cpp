// vplane render: one shaded parallel ray cast along z, composited exactly or
// on the virtual plane; the plane's image is always measured against the
// exact one of the same rays.
#include <chrono>
#include <cstdio>
#include <string>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "datasets/volume_io.h"
#include "engine/axis_caster.h"
#include "engine/virtual_plane.h"
#include "harness/commands.h"
#include "harness/image_io.h"

namespace vplane::harness {

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Volume y grows towards the head: the image shows the head at the top.
std::vector<glm::vec4> flip_rows(const std::vector<glm::vec4>& img, int w, int h) {
  std::vector<glm::vec4> r(img.size());
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      r[static_cast<std::size_t>(h - 1 - y) * w + x] = img[static_cast<std::size_t>(y) * w + x];
  return r;
}

}  // namespace

int cmd_render(Args& args) {
  args.accept({"tf", "grid", "method", "rate", "layout", "policy", "path", "termination", "out", "error"},
              {"no-shading"});
  if (args.help()) {
    std::printf(
        "usage: vplane render FILE --out IMAGE.png [--method exact|vp] [--tf TF.json] [--grid NAME]\n"
        "                     [--rate K] [--layout compact|faithful] [--policy carry|paper]\n"
        "                     [--path bayer|scan] [--termination T] [--no-shading] [--error ERR.png]\n\n"
        "Parallel rays along z, one per voxel column, shaded (Blinn-Phong, headlight).\n"
        "--method vp composites on a virtual plane of K x K cells per pixel (default K 8)\n"
        "and reports its error against the exact composite of the same samples; --error\n"
        "writes |vp - exact| x 16. --termination: transmittance below which a ray stops\n"
        "(default 1e-4, 0 = never).\n");
    return 0;
  }
  if (args.positional().size() != 1) throw datasets::InputError(args.command(), "expects one volume file");
  const std::string file = args.positional()[0], out = args.require("out");
  const std::string method = args.get_or("method", "exact");
  if (method != "exact" && method != "vp") throw datasets::InputError(args.command(), "--method must be exact or vp");
  engine::PlaneConfig pc;
  pc.rate = static_cast<int>(args.get_int("rate", 8, 2, 64));
  const std::string layout = args.get_or("layout", "compact"), policy = args.get_or("policy", "carry"),
                    path = args.get_or("path", "bayer");
  if (layout != "compact" && layout != "faithful") throw datasets::InputError(args.command(), "--layout must be compact or faithful");
  if (policy != "carry" && policy != "paper") throw datasets::InputError(args.command(), "--policy must be carry or paper");
  if (path != "bayer" && path != "scan") throw datasets::InputError(args.command(), "--path must be bayer or scan");
  pc.layout = layout == "compact" ? engine::Layout::compact : engine::Layout::faithful;
  pc.policy = policy == "carry" ? engine::Policy::carry : engine::Policy::paper;
  pc.path = path == "bayer" ? engine::PathKind::bayer : engine::PathKind::scan;
  engine::CastOptions co;
  co.termination = args.get_double("termination", 1e-4, 0.0, 1.0);
  co.shading.enabled = !args.flag("no-shading");
  datasets::check_output_directory(out);
  if (auto e = args.get("error")) datasets::check_output_directory(*e);

  const datasets::Volume vol = datasets::read_volume(file, {}, args.get_or("grid", "density"));
  const datasets::TransferFunction tf =
      args.get("tf") ? datasets::TransferFunction::load(*args.get("tf")) : datasets::TransferFunction::sloth_default();
  const engine::AxisCaster caster(vol, tf, co);
  const int w = caster.width(), h = caster.height();

  engine::CastStats exact_stats;
  auto t0 = std::chrono::steady_clock::now();
  const std::vector<glm::vec4> exact = caster.render_exact(exact_stats);
  const double exact_s = seconds_since(t0);
  std::printf("exact: %dx%d pixels, %.3f s, %llu samples, %llu composited, %llu rays terminated at T < %g\n", w, h,
              exact_s, static_cast<unsigned long long>(exact_stats.samples),
              static_cast<unsigned long long>(exact_stats.composited),
              static_cast<unsigned long long>(exact_stats.terminated), co.termination);
  std::vector<glm::vec4> img = exact;
  if (method == "vp") {
    engine::CastStats st;
    t0 = std::chrono::steady_clock::now();
    const engine::VirtualPlane vp = caster.render_plane(pc, st);
    const double vp_s = seconds_since(t0);
    img = vp.image();
    const ImageError err = image_error(img, exact);
    const engine::PlaneBytes b = vp.bytes();
    std::printf("vp (%s, %s, %s, K %d): %.3f s, rmse %.6f, max |error| %.6f, %zu pixels allocated, "
                "bytes: cells %zu, samples %zu, index %zu\n",
                layout.c_str(), policy.c_str(), path.c_str(), pc.rate, vp_s, err.rmse, err.max_abs,
                vp.allocated_pixels(), b.cells, b.samples, b.index);
    if (auto e = args.get("error")) write_image(*e, w, h, flip_rows(error_image(img, exact, 16.0f), w, h));
  }
  write_image(out, w, h, flip_rows(img, w, h));
  std::printf("wrote %s\n", out.c_str());
  return 0;
}

}  // namespace vplane::harness
