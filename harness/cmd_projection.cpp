// vplane projection: splatting on the virtual plane (the paper's
// "Integration with Projection Approach"). Images of one volume at three
// sizes from one splatted plane (compression frames of K, K/2 and K/4
// cells), each against the exact splat composite of the same footprints and
// against an exact splat rendered directly at that size, with the bytes
// held; and the Table I protocol on the splatting methods beside the
// ray-casting ones.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "harness/commands.h"
#include "harness/image_io.h"
#include "harness/interrupt.h"
#include "harness/options.h"
#include "harness/protocol_runner.h"
#include "harness/run_info.h"
#include "harness/scene_setup.h"

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;
using clock_type = std::chrono::steady_clock;

double since(clock_type::time_point t0) { return std::chrono::duration<double>(clock_type::now() - t0).count(); }
std::string fmt(double v, int digits = 4) { return format_number(v, digits); }

struct FrameRow {
  int frame = 0, zoom = 0, width = 0, height = 0;
  double rmse_same = 0, max_same = 0;      // against the exact splat of the same ray points
  double rmse_direct = 0, max_direct = 0;  // against an exact splat rendered at that size
  double seconds_direct = 0;               // median time of that direct exact splat
  std::size_t bytes_direct = 0;
};

}  // namespace

int cmd_projection(Args& args) {
  args.accept({"scale", "runs", "warmup", "out", "rate", "frames-rate", "layout", "policy", "path"},
              {"no-images", "no-table1"});
  if (args.help()) {
    std::printf(
        "usage: vplane projection [--scale S] [--runs N] [--warmup W] [--out DIR] [--rate K] [--frames-rate KF]\n"
        "                         [--layout compact|faithful] [--policy carry|paper] [--no-images] [--no-table1]\n\n"
        "Splatting on the virtual plane, on the sloth phantom (scale S, default 1), ortho-z, shaded.\n"
        "Frames: one splat-vp plane of rate KF (default 16) with nets of KF/4 x KF/4 cells (zoom 4)\n"
        "gives images 1, 2 and 4 times the volume's size per axis (compression frames of KF, KF/2 and\n"
        "KF/4 cells; at KF = 8 the finest nets would hold 4 cells);\n"
        "each is measured against the exact splat of the same ray points (the bound of the plane) and\n"
        "against an exact splat rendered directly at that size, and the bytes held are reported.\n"
        "Table I: the paper's protocol (vplane table1) at rate K (default 8) with vp, exact, splat-vp\n"
        "and splat-exact;\n"
        "splat-vp is measured against splat-exact. Medians of N runs (default 5) after W warm-ups\n"
        "(default 1). Writes DIR/frames.csv, frames.md, table1.csv, table1.md and images (DIR default:\n"
        "results/projection); harness/plots.py projection makes projection.png.\n");
    return 0;
  }
  if (!args.positional().empty()) throw datasets::InputError(args.command(), "takes no positional arguments");
  const int scale = static_cast<int>(args.get_int("scale", 1, 1, 4));
  const int runs = static_cast<int>(args.get_int("runs", 5, 1, 1000));
  const int warmup = static_cast<int>(args.get_int("warmup", 1, 0, 100));
  const engine::PlaneConfig pc_table = plane_config_from(args);
  engine::PlaneConfig pc = pc_table;
  pc.rate = static_cast<int>(args.get_int("frames-rate", 16, 8, 64));
  if (pc.rate % 4 != 0)
    throw datasets::InputError(args.command(), "--frames-rate must be a multiple of 4 (frames KF, KF/2, KF/4)");
  const std::string out =
      args.get("out") ? *args.get("out") : (fs::path(results_dir("")) / "projection").string();
  const bool images = !args.flag("no-images");
  {
    std::error_code ec;
    fs::create_directories(out, ec);
    if (ec || !fs::is_directory(out)) throw datasets::InputError(out, "cannot create the output directory");
  }
  const RunInfo info = run_info();

  // ---- frames: one plane, three image sizes ------------------------------
  datasets::PhantomOptions po;
  po.scale = scale;
  po.labels = false;
  auto vol = std::make_shared<const datasets::Volume>(std::move(datasets::make_phantom(po).volume));
  CameraSpec cam;
  engine::SceneOptions so;
  SceneSetup setup = make_scene(vol, datasets::TransferFunction::sloth_default(), cam, std::nullopt, so, "sloth");
  const engine::Scene& scene = *setup.scene;
  const int zoom = 4, W = scene.width(), H = scene.height();
  check_memory(scene, engine::Method::splat_vp, pc, engine::Keep::visible, args.command(), zoom);
  check_memory(scene, engine::Method::splat_exact, pc, engine::Keep::visible, args.command(), zoom);
  engine::RendererOptions ro;
  ro.plane = pc;
  ro.splat.zoom = zoom;
  std::fprintf(stderr, "projection: frames on the sloth %s, K %d, nets of %d x %d cells\n",
               datasets::to_string(vol->dims()).c_str(), pc.rate, pc.rate / zoom, pc.rate / zoom);
  std::vector<double> t_vp, t_ex;
  std::unique_ptr<engine::Renderer> vp, ex;
  for (int i = -warmup; i < runs && !interrupted(); ++i) {
    auto v = engine::make_renderer(engine::Method::splat_vp, scene, setup.state, ro);
    auto e = engine::make_renderer(engine::Method::splat_exact, scene, setup.state, ro);
    engine::Counters c;
    auto t0 = clock_type::now();
    v->render(c);
    const double tv = since(t0);
    t0 = clock_type::now();
    e->render(c);
    const double te = since(t0);
    if (i >= 0) t_vp.push_back(tv), t_ex.push_back(te);
    vp = std::move(v);
    ex = std::move(e);
    std::fprintf(stderr, "projection: frames run %d/%d: splat-vp %.3f s, splat-exact (zoom 4) %.3f s\n", i + 1, runs, tv,
                 te);
  }
  if (interrupted() || !vp) {
    std::fprintf(stderr, "vplane: projection: interrupted by %s; nothing written\n", interrupt_name());
    return 130;
  }
  const engine::Bytes vp_bytes = vp->bytes(), ex_bytes = ex->bytes();
  std::vector<FrameRow> frames;
  for (int z : {1, 2, 4}) {
    FrameRow row;
    row.zoom = z;
    row.frame = pc.rate / z;
    row.width = W * z;
    row.height = H * z;
    const std::vector<glm::vec4> img = vp->image_at(z), same = ex->image_at(z);
    const ImageError es = image_error(img, same);
    row.rmse_same = es.rmse;
    row.max_same = es.max_abs;
    // An exact splat whose ray points are this image's pixels.
    engine::RendererOptions d = ro;
    d.splat.zoom = z;
    std::vector<double> t;
    std::unique_ptr<engine::Renderer> direct;
    for (int i = -warmup; i < runs && !interrupted(); ++i) {
      auto r = engine::make_renderer(engine::Method::splat_exact, scene, setup.state, d);
      engine::Counters c;
      const auto t0 = clock_type::now();
      r->render(c);
      if (i >= 0) t.push_back(since(t0));
      direct = std::move(r);
    }
    if (!direct) break;
    row.seconds_direct = median(t);
    row.bytes_direct = direct->bytes().total();
    const std::vector<glm::vec4> dimg = direct->image_at(z);
    const ImageError ed = image_error(img, dimg);
    row.rmse_direct = ed.rmse;
    row.max_direct = ed.max_abs;
    if (images) {
      const std::string base = (fs::path(out) / ("frame" + std::to_string(row.frame))).string();
      write_image(base + ".png", row.width, row.height, img);
      write_image(base + "-error.png", row.width, row.height, error_image(img, same, 16.0f));
      write_image(base + "-direct.png", row.width, row.height, dimg);
    }
    std::fprintf(stderr, "projection: frame %d (%dx%d): rmse %.5f vs the same points, %.5f vs a direct splat\n", row.frame,
                 row.width, row.height, row.rmse_same, row.rmse_direct);
    frames.push_back(row);
  }
  std::ostringstream fc, fm;
  fc << info.csv_comment()
     << "frame,zoom,width,height,rmse_same_points,max_same_points,rmse_direct,max_direct,direct_exact_s,direct_exact_bytes,"
        "plane_bytes,plane_cells_bytes,plane_render_s,exact_zoom4_s\n";
  for (const FrameRow& r : frames)
    fc << r.frame << "," << r.zoom << "," << r.width << "," << r.height << "," << fmt(r.rmse_same, 6) << ","
       << fmt(r.max_same, 6) << "," << fmt(r.rmse_direct, 6) << "," << fmt(r.max_direct, 6) << ","
       << fmt(r.seconds_direct, 6) << "," << r.bytes_direct << "," << vp_bytes.total() << "," << vp_bytes.part("cells")
       << "," << fmt(median(t_vp), 6) << "," << fmt(median(t_ex), 6) << "\n";
  fm << "# Compression frames: three image sizes from one splatted plane\n\n"
     << "The sloth phantom " << datasets::to_string(vol->dims()) << ", " << scene.camera().describe()
     << ", shaded, splatted with Gaussian footprints (sigma " << ro.splat.sigma << ", radius " << ro.splat.radius
     << " voxels) onto one virtual plane of K = " << pc.rate << " (" << engine::layout_name(pc.layout) << ", "
     << engine::policy_name(pc.policy) << "): each pixel holds " << zoom << " x " << zoom << " nets of " << pc.rate / zoom
     << " x " << pc.rate / zoom << " cells, the search path filling one net before the next. Made by `harness/run "
     << "projection" << (scale != 1 ? " --scale " + std::to_string(scale) : std::string()) << "`; medians of " << runs
     << " runs after " << warmup << " warm-up.\n\n"
     << "The plane was filled once (" << fmt(median(t_vp), 3) << " s; the exact splat of the same " << W * zoom << " x "
     << H * zoom << " ray points took " << fmt(median(t_ex), 3) << " s). It holds "
     << human_bytes(double(vp_bytes.total())) << " (" << vp_bytes.describe() << "), and every frame below is read from "
     << "it without distributing colours again and without another byte.\n\n"
     << "| frame (cells) | image | rmse vs exact splat of the same points | max | rmse vs exact splat at that size | max "
        "| that exact splat: s | its bytes |\n|---:|---|---:|---:|---:|---:|---:|---:|\n";
  for (const FrameRow& r : frames)
    fm << "| " << r.frame << " x " << r.frame << " | " << r.width << " x " << r.height << " | " << fmt(r.rmse_same) << " | "
       << fmt(r.max_same) << " | " << fmt(r.rmse_direct) << " | " << fmt(r.max_direct) << " | " << fmt(r.seconds_direct, 3)
       << " | " << human_bytes(double(r.bytes_direct)) << " |\n";
  fm << "\nThe first error is the plane's own (its rounding bound: half a cell of a " << pc.rate / zoom << " x "
     << pc.rate / zoom << " net per sample, over the frame's nets). The second adds the difference between averaging "
     << "finer ray points and splatting at the image's own pixel centres: at frame " << pc.rate / zoom
     << " the two references are the same.\n\n"
     << info.markdown_line();
  datasets::write_file_atomically((fs::path(out) / "frames.csv").string(), [&](std::ostream& o) { o << fc.str(); });
  datasets::write_file_atomically((fs::path(out) / "frames.md").string(), [&](std::ostream& o) { o << fm.str(); });
  std::printf("%s", fm.str().c_str());

  if (args.flag("no-table1")) return 0;
  // ---- Table I on the splatting methods beside the ray-casting ones ------
  Protocol p = table1_protocol(scale, runs, pc_table, engine::Keep::all);
  p.methods = {engine::Method::vp, engine::Method::exact, engine::Method::splat_vp, engine::Method::splat_exact};
  RunOptions rop;
  rop.warmup = warmup;
  rop.out = images ? (fs::path(out) / "table1").string() : "";
  const ProtocolRun run = run_protocol(p, rop);
  std::ostringstream csv, md;
  csv << info.csv_comment()
      << "step,method,median_s,min_s,max_s,samples,cells_written,bytes,rmse,max_abs_error,runs,outside_bound\n";
  for (const MethodStep& r : run.rows)
    csv << r.step << "," << r.method << "," << fmt(r.median(), 6) << "," << fmt(r.min(), 6) << "," << fmt(r.max(), 6)
        << "," << r.counters.samples << "," << r.counters.cells_written << "," << r.bytes.total() << ","
        << fmt(r.rmse, 6) << "," << fmt(r.max_abs, 6) << "," << r.seconds.size() << ","
        << (r.outside_bound < 0 ? std::string() : std::to_string(r.outside_bound)) << "\n";
  md << "# Table I with splatting\n\n"
     << "The paper's protocol (`vplane table1`: z/2 initial image, reduction, intensification of the heart, "
        "refinement in front of it from the full data) on the " << run.volume_name << ", " << run.camera
     << ", K = " << pc_table.rate << ", splatting at one ray point per pixel (frame K). vp is measured against exact, "
        "splat-vp against splat-exact (the same footprints composited in double). Medians of " << runs << " runs after "
     << warmup << " warm-up, methods interleaved. Made by `harness/run projection`.\n\n"
     << "| step | vp s | exact s | exact/vp | splat-vp s | splat-exact s | splat-exact/splat-vp | vp rmse | splat-vp rmse |\n"
     << "|---|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const char* step : {"initial", "reduction", "intensification", "refinement"}) {
    const MethodStep *v = run.find(step, "vp"), *e = run.find(step, "exact"), *sv = run.find(step, "splat-vp"),
                     *se = run.find(step, "splat-exact");
    if (!v || !e || !sv || !se) {
      md << "| " << step << " | not run | | | | | | | |\n";
      continue;
    }
    md << "| " << step << " | " << fmt(v->median()) << " | " << fmt(e->median()) << " | " << fmt(e->median() / v->median(), 3)
       << " | " << fmt(sv->median()) << " | " << fmt(se->median()) << " | " << fmt(se->median() / sv->median(), 3) << " | "
       << fmt(v->rmse) << " | " << fmt(sv->rmse) << " |\n";
  }
  md << "\nCounters and bytes (samples: positions classified for ray casting, footprints evaluated for "
        "splatting):\n\n| step | method | samples | cells written | bytes | rmse | max error | pixels outside the "
        "bound |\n|---|---|---:|---:|---:|---:|---:|---:|\n";
  for (const MethodStep& r : run.rows)
    md << "| " << r.step << " | " << r.method << " | " << r.counters.samples << " | " << r.counters.cells_written << " | "
       << human_bytes(double(r.bytes.total())) << " | " << fmt(r.rmse) << " | " << fmt(r.max_abs) << " | "
       << (r.outside_bound < 0 ? std::string() : std::to_string(r.outside_bound)) << " |\n";
  if (run.interrupted) md << "\n**Interrupted by " << interrupt_name() << ".**\n";
  md << "\n" << info.markdown_line();
  datasets::write_file_atomically((fs::path(out) / "table1.csv").string(), [&](std::ostream& o) { o << csv.str(); });
  datasets::write_file_atomically((fs::path(out) / "table1.md").string(), [&](std::ostream& o) { o << md.str(); });
  std::printf("%s", md.str().c_str());
  std::printf("wrote %s/frames.* and %s/table1.*\n", out.c_str(), out.c_str());
  return run.interrupted ? 130 : 0;
}

}  // namespace vplane::harness
