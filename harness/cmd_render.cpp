// vplane render: one image of a volume by one renderer, with its counters,
// its bytes and (for approximate renderers) its error against the exact
// image of the same scene.
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "datasets/volume_io.h"
#include "engine/renderer.h"
#include "harness/commands.h"
#include "harness/image_io.h"
#include "harness/options.h"
#include "harness/run_info.h"
#include "harness/scene_setup.h"
#include "harness/target.h"

namespace vplane::harness {

int cmd_render(Args& args) {
  std::vector<std::string> valued{"volume", "tf",          "grid",  "method",      "out",  "error",
                                  "stats",  "compress", "sb-samples", "target-rmse", "model", "model-phantom",
                                  "frame", "sigma", "radius"};
  for (const auto& o : scene_option_names()) valued.push_back(o);
  for (const auto& o : plane_option_names()) valued.push_back(o);
  args.accept(valued, {"no-shading"});
  if (args.help()) {
    std::printf(
        "usage: vplane render [--volume] FILE --out IMAGE.png|.exr\n"
        "                     [--method exact|vp|sb|sb-array|splat-exact|splat-vp] [--frame N] [--sigma S] [--radius R]\n"
        "                     [--tf TF.json] [--grid NAME] [--compress AXIS[:FACTOR]]\n"
        "                     [--camera ortho-z|ortho|persp] [--size WxH] [--view X,Y,Z] [--up X,Y,Z]\n"
        "                     [--zoom Z] [--eye X,Y,Z] [--target X,Y,Z] [--fov DEG]\n"
        "                     [--step S] [--termination T] [--brick B] [--no-shading]\n"
        "                     [--rate K] [--layout compact|faithful] [--policy carry|paper] [--path bayer|scan]\n"
        "                     [--sb-samples all|visible] [--error ERR.png] [--stats STATS.json]\n"
        "                     [--target-rmse E [--model MODEL.json] [--model-phantom NAME]]\n\n"
        "Shaded ray casting (trilinear, Blinn-Phong headlight, opacity corrected for the step).\n"
        "ortho-z: parallel rays along z, one per voxel column (the paper's set-up); ortho and\n"
        "persp take --size (default 256x256). Eye and target are in voxel coordinates.\n"
        "--compress z[:2] renders the volume averaged in pairs along that axis (the paper's\n"
        "coarse image). --method vp composites on a virtual plane of K x K cells per pixel;\n"
        "vp, sb and sb-array are measured against the exact image of the same scene, and\n"
        "--error writes |image - exact| x 16. sb and sb-array keep a node for every sample\n"
        "along the ray, as the paper's baseline (--sb-samples all, default) or for the visible\n"
        "ones only. --termination: transmittance below which a ray\n"
        "stops (default 1e-4, 0 = never). --stats writes the counters as JSON. EXR output is\n"
        "linear float RGBA (premultiplied).\n"
        "Splatting (splat-exact, splat-vp): every voxel a Gaussian footprint (--sigma, default 0.6,\n"
        "--radius, default 1.6, in voxels) projected front to back in slice order. --frame N (N divides\n"
        "K, default K) writes an image K/N times larger per axis: splat-vp fills nets of N x N cells\n"
        "(K/N x K/N nets per pixel, the cells of one K x K net) and splat-vp is measured against\n"
        "splat-exact at the same ray points.\n"
        "--target-rmse E (vp only): chooses the cheapest K and level (full or z/2) that the fitted\n"
        "models of `vplane error-time` (MODEL.json, default results/error_time_model.json, entry\n"
        "NAME, default sloth) predict will meet E against the exact image at step 0.25, renders\n"
        "it, measures that error and says whether the target was met.\n");
    return 0;
  }
  const std::string expects = "expects one volume file (--volume FILE)";
  const std::string file = volume_argument(args, expects);
  if (file.empty()) throw datasets::InputError(args.command(), expects);
  const std::string out = args.require("out");
  const std::string mname = args.get_or("method", "exact");
  const auto method = engine::method_from_name(mname);
  if (!method)
    throw datasets::InputError(args.command(), "--method must be exact, vp, sb, sb-array, splat-exact or splat-vp");
  engine::PlaneConfig pc = plane_config_from(args);
  const bool splat = engine::is_splat(*method);
  int zoom = 1;
  if (args.get("frame")) {
    if (!splat) throw datasets::InputError(args.command(), "--frame needs --method splat-vp or splat-exact");
    const int n = static_cast<int>(args.get_int("frame", pc.rate, 1, pc.rate));
    if (pc.rate % n != 0 || (*method == engine::Method::splat_vp && n < 2))
      throw datasets::InputError(args.command(), "--frame must divide --rate " + std::to_string(pc.rate) +
                                                     (*method == engine::Method::splat_vp ? " and be at least 2" : ""));
    zoom = pc.rate / n;
  }
  if (!splat && (args.get("sigma") || args.get("radius")))
    throw datasets::InputError(args.command(), "--sigma and --radius need --method splat-vp or splat-exact");
  engine::SplatOptions splat_options;
  splat_options.zoom = zoom;
  splat_options.sigma = args.get_double("sigma", 0.6, 0.06, 7.9);
  splat_options.radius = args.get_double("radius", 1.6, 0.5, 15.9);
  const CameraSpec cam = camera_from(args);
  const engine::SceneOptions so = scene_options_from(args);
  std::optional<CompressSpec> compress;
  if (auto c = args.get("compress")) compress = parse_compress(*c, args.command());
  std::optional<TargetChoice> target;
  const double target_rmse = args.get_double("target-rmse", 0.0, 1e-6, 1.0);
  if (args.get("target-rmse")) {
    if (*method != engine::Method::vp) throw datasets::InputError(args.command(), "--target-rmse needs --method vp");
    if (args.get("rate") || args.get("compress"))
      throw datasets::InputError(args.command(), "--target-rmse chooses --rate and the level itself");
  }
  datasets::check_output_directory(out);
  check_image_name(out);
  if (auto e = args.get("error")) {
    datasets::check_output_directory(*e);
    check_image_name(*e);
  }
  if (auto e = args.get("stats")) datasets::check_output_directory(*e);

  auto vol = std::make_shared<const datasets::Volume>(datasets::read_volume(file, {}, args.get_or("grid", "density")));
  if (args.get("target-rmse")) {
    const double e = target_rmse;
    std::string model = args.get_or("model", "");
    if (model.empty()) model = (std::filesystem::path(results_dir("")) / "error_time_model.json").string();
    target = choose_for_target(e, model, args.get_or("model-phantom", "sloth"), vol->dims(), so.step);
    pc.rate = target->rate;
    if (target->factor > 1) compress = CompressSpec{2, target->factor};
    std::printf("target rmse %g: the model (%s) predicts K %d from %s: rmse %.5f, %.3f s%s\n", e, model.c_str(),
                target->rate, target->factor > 1 ? "the z/2 level" : "the full data", target->predicted_rmse,
                target->predicted_seconds, target->feasible ? "" : " (no candidate is predicted to meet the target: the most accurate one)");
  }
  datasets::TransferFunction tf =
      args.get("tf") ? datasets::TransferFunction::load(*args.get("tf")) : datasets::TransferFunction::sloth_default();
  SceneSetup setup = make_scene(vol, std::move(tf), cam, compress, so, file);
  const engine::Scene& scene = *setup.scene;
  const engine::Keep keep = parse_keep(args.get_or("sb-samples", "all"), args.command() + " --sb-samples");
  check_memory(scene, *method, pc, keep, file, zoom);
  const int w = scene.width() * zoom, h = scene.height() * zoom;

  engine::RendererOptions ro;
  ro.plane = pc;
  ro.sb_samples = keep;
  ro.splat = splat_options;
  std::unique_ptr<engine::Renderer> r;
  try {
    r = engine::make_renderer(*method, scene, setup.state, ro);
  } catch (const std::invalid_argument& e) {
    throw datasets::InputError(args.command(), e.what());
  }
  engine::Counters counters;
  const auto t0 = std::chrono::steady_clock::now();
  r->render(counters);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::vector<glm::vec4> img = r->image_at(zoom);
  const engine::Bytes bytes = r->bytes();

  nlohmann::json stats = {{"method", mname},
                          {"volume", file},
                          {"camera", scene.camera().describe()},
                          {"level", scene.level(setup.state.base).name},
                          {"width", w},
                          {"height", h},
                          {"seconds", secs},
                          {"samples", counters.samples},
                          {"composited", counters.composited},
                          {"skipped", counters.skipped},
                          {"terminated", counters.terminated},
                          {"termination", so.termination},
                          {"cells_written", counters.cells_written},
                          {"nodes_visited", counters.nodes_visited},
                          {"bytes", bytes.total()},
                          // The sampler's precomputed values and gradients
                          // (all levels), made with the scene, not timed above.
                          {"gradient_brick_bytes", scene.brick_bytes()},
                          {"gradient_brick_seconds", scene.brick_seconds()}};
  for (const auto& [name, b] : bytes.parts) stats["bytes_parts"][name] = b;
  if (*method == engine::Method::sb || *method == engine::Method::sb_array)
    stats["sb_samples"] = keep == engine::Keep::all ? "all" : "visible";
  if (splat) {
    stats["frame"] = pc.rate / zoom;
    stats["zoom"] = zoom;
    stats["sigma"] = splat_options.sigma;
    stats["radius"] = splat_options.radius;
  }
  if (*method == engine::Method::vp || *method == engine::Method::splat_vp) {
    stats["rate"] = pc.rate;
    stats["layout"] = engine::layout_name(pc.layout);
    stats["policy"] = engine::policy_name(pc.policy);
  }
  std::printf("%s: %dx%d pixels (%s), %.3f s, %llu samples (%llu skipped in empty bricks), %llu rays terminated at T < %g, "
              "bytes %s (%s)\n",
              mname.c_str(), w, h, scene.camera().describe().c_str(), secs,
              static_cast<unsigned long long>(counters.samples), static_cast<unsigned long long>(counters.skipped),
              static_cast<unsigned long long>(counters.terminated), so.termination, human_bytes(double(bytes.total())).c_str(),
              bytes.describe().c_str());
  if (*method != engine::reference_method(*method)) {
    auto ex = engine::make_renderer(engine::reference_method(*method), scene, setup.state, ro);
    engine::Counters ec;
    ex->render(ec);
    const std::vector<glm::vec4> exact = ex->image_at(zoom);
    const ImageError err = image_error(img, exact);
    stats["rmse"] = err.rmse;
    stats["max_abs_error"] = err.max_abs;
    std::printf("error against %s: rmse %.6f, max |error| %.6f\n",
                std::string(engine::method_name(engine::reference_method(*method))).c_str(), err.rmse, err.max_abs);
    if (auto e = args.get("error")) write_image(*e, w, h, error_image(img, exact, 16.0f));
  }
  if (target) {
    // The model's reference: exact, step 0.25, full data, termination 1e-6.
    engine::SceneOptions ro_opt = so;
    ro_opt.step = 0.25;
    ro_opt.termination = 1e-6;
    SceneSetup ref = make_scene(vol, scene.tf(), cam, std::nullopt, ro_opt, file);
    auto ex = engine::make_renderer(engine::Method::exact, *ref.scene, ref.state);
    engine::Counters ec;
    ex->render(ec);
    const ImageError err = image_error(img, ex->image());
    const double want = target_rmse;
    std::printf("target rmse %g: measured %.5f against the step-0.25 reference: %s\n", want, err.rmse,
                err.rmse <= want ? "met" : "missed");
    stats["target_rmse"] = want;
    stats["predicted_rmse"] = target->predicted_rmse;
    stats["predicted_seconds"] = target->predicted_seconds;
    stats["reference_rmse"] = err.rmse;
    stats["target_met"] = err.rmse <= want;
  }
  stats["peak_rss"] = peak_rss_bytes();
  for (const auto& [k, v] : run_info().fields()) stats["run"][k] = v;
  write_image(out, w, h, img);
  if (auto s = args.get("stats"))
    datasets::write_file_atomically(*s, [&](std::ostream& o) { o << stats.dump(2) << "\n"; });
  std::printf("wrote %s\n", out.c_str());
  return 0;
}

}  // namespace vplane::harness
