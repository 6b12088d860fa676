// vplane memory: bytes of the virtual plane against the sample buffer, for
// rates K and ray lengths dz, as the structures count them and as the heap
// holds them, beside the paper's model 1.5 K^2 / dz.
#include <malloc.h>

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/transfer_function.h"
#include "engine/renderer.h"
#include "engine/sample_buffer.h"
#include "harness/commands.h"
#include "harness/run_info.h"

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;

std::size_t heap_in_use() {
  const struct mallinfo2 m = mallinfo2();
  return m.uordblks + m.hblkhd;
}

std::size_t part(const engine::Bytes& b, const std::string& name) { return b.part(name); }

struct Measured {
  engine::Bytes bytes;
  std::size_t heap = 0;  // allocator's view: bytes in use after minus before
};

Measured measure(engine::Method m, const engine::Scene& scene, const engine::RendererOptions& ro) {
  malloc_trim(0);
  const std::size_t before = heap_in_use();
  auto r = engine::make_renderer(m, scene, {}, ro);
  engine::Counters c;
  r->render(c);
  Measured out;
  out.heap = heap_in_use() - before;
  out.bytes = r->bytes();
  return out;
}

std::string fmt(double v) { return format_number(v); }

}  // namespace

int cmd_memory(Args& args) {
  args.accept({"out", "size"});
  if (args.help()) {
    std::printf(
        "usage: vplane memory [--out DIR] [--size N]\n\n"
        "For K in {2, 4, 8, 16} and dz in {16, 32, ..., 1024}: an N x N x dz volume (default N 32)\n"
        "whose every sample is visible, rendered along z without early termination by vp\n"
        "(faithful and compact layouts), sb and sb-array. Records the bytes each structure\n"
        "counts (cells, sample records, index; nodes by sizeof, their heap) and the allocator's\n"
        "bytes in use (mallinfo2), beside the paper's model dx dy K^2 sizeof(Virtual_cell) /\n"
        "(dx dy dz sizeof(Samplenode)) = 1.5 K^2 / dz with its 24- and 16-byte structures, and\n"
        "the same model with this machine's sizeof. Writes DIR/memory.csv and DIR/memory.md\n"
        "(DIR default: results, or $VPLANE_ROOT/results); harness/plots.py memory plots it.\n");
    return 0;
  }
  const int n = static_cast<int>(args.get_int("size", 32, 4, 512));
  const std::string out = results_dir(args.get_or("out", ""));
  datasets::check_output_directory((fs::path(out) / "memory.csv").string());
  const double cell = sizeof(engine::VirtualCell), node = sizeof(engine::NodeList::Node);
  std::ostringstream csv;
  const RunInfo info = run_info();
  csv << info.csv_comment()
      << "rate,dz,dx,dy,model_paper,model_machine,ratio_faithful,ratio_compact,ratio_faithful_total,ratio_compact_total,"
         "ratio_heap_faithful,ratio_heap_compact,model_error_percent,vp_faithful_cells,vp_faithful_samples,vp_faithful_index,"
         "vp_faithful_heap,vp_compact_cells,vp_compact_samples,vp_compact_index,vp_compact_heap,sb_nodes,sb_heap_counted,"
         "sb_total,sb_heap,sb_array_nodes,sb_array_total,sb_array_heap\n";
  std::ostringstream md;
  md << "# Memory: virtual plane against sample buffer\n\n"
     << "An " << n << " x " << n << " x dz volume, every sample visible, rays along z without early termination. "
     << "Model: 1.5 K^2 / dz (the paper's 24-byte Virtual_cell, 16-byte Samplenode); with this machine's sizeof: "
     << cell << " / " << node << " bytes. Measured: cell bytes / node bytes as the structures count them; totals add "
     << "the plane's per-sample records and index, and the lists' heads; heap: the allocator's bytes in use. Made by "
        "`harness/run memory`.\n\n"
     << "| K | dz | model 1.5 K^2/dz | model, this machine | faithful cells / sb nodes | compact cells / sb nodes | "
        "faithful total / sb total | compact total / sb total | heap faithful / heap sb |\n"
     << "|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  const auto tf = datasets::TransferFunction::sloth_default();
  double worst = 0.0;
  for (int dz = 16; dz <= 1024; dz *= 2) {
    auto vol = std::make_shared<datasets::Volume>(datasets::Dims{n, n, dz}, -500.0f);  // lung: visible, faint
    engine::SceneOptions so;
    so.termination = 0.0;
    so.shading.enabled = false;
    const engine::Scene scene(engine::Camera::ortho_z(vol->dims(), vol->spacing()), {{vol, 1, "full"}}, tf, so);
    engine::RendererOptions sbo;
    const Measured sb = measure(engine::Method::sb, scene, sbo);
    const Measured sa = measure(engine::Method::sb_array, scene, sbo);
    for (int k : {2, 4, 8, 16}) {
      std::fprintf(stderr, "memory: dz %d, K %d\n", dz, k);
      engine::RendererOptions f, c;
      f.plane.rate = c.plane.rate = k;
      f.plane.layout = engine::Layout::faithful;
      c.plane.layout = engine::Layout::compact;
      const Measured vf = measure(engine::Method::vp, scene, f), vc = measure(engine::Method::vp, scene, c);
      const double sb_nodes = double(part(sb.bytes, "nodes by sizeof"));
      // Everything but the image (which vp computes from its cells).
      const double sb_total = double(sb.bytes.total() - part(sb.bytes, "image"));
      auto plane_total = [&](const Measured& v) { return double(part(v.bytes, "cells") + part(v.bytes, "samples") + part(v.bytes, "index")); };
      const double model_paper = 1.5 * k * k / dz, model_machine = cell * k * k / (node * dz);
      const double rf = double(part(vf.bytes, "cells")) / sb_nodes, rc = double(part(vc.bytes, "cells")) / sb_nodes;
      const double err = 100.0 * std::abs(rf - model_machine) / model_machine;
      worst = std::max(worst, err);
      csv << k << "," << dz << "," << n << "," << n << "," << fmt(model_paper) << "," << fmt(model_machine) << ","
          << fmt(rf) << "," << fmt(rc) << "," << fmt(plane_total(vf) / sb_total) << "," << fmt(plane_total(vc) / sb_total)
          << "," << fmt(double(vf.heap) / double(sb.heap)) << "," << fmt(double(vc.heap) / double(sb.heap)) << ","
          << fmt(err) << "," << part(vf.bytes, "cells") << "," << part(vf.bytes, "samples") << ","
          << part(vf.bytes, "index") << "," << vf.heap << "," << part(vc.bytes, "cells") << ","
          << part(vc.bytes, "samples") << "," << part(vc.bytes, "index") << "," << vc.heap << ","
          << part(sb.bytes, "nodes by sizeof") << "," << part(sb.bytes, "nodes") << "," << sb_total << "," << sb.heap << ","
          << part(sa.bytes, "nodes by sizeof") << "," << (sa.bytes.total() - part(sa.bytes, "image")) << "," << sa.heap
          << "\n";
      md << "| " << k << " | " << dz << " | " << fmt(model_paper) << " | " << fmt(model_machine) << " | " << fmt(rf)
         << " | " << fmt(rc) << " | " << fmt(plane_total(vf) / sb_total) << " | " << fmt(plane_total(vc) / sb_total)
         << " | " << fmt(double(vf.heap) / double(sb.heap)) << " |\n";
    }
  }
  md << "\nThe faithful layout's cells match the model with this machine's sizeof to within " << fmt(worst)
     << " % everywhere. The totals are what a user pays: the plane also keeps a record per sample it "
        "received (the tools need the opacities behind an edited sample): 16 bytes in the faithful layout, 17 in "
        "the compact one, which holds no cells but a prefix transmittance after every 8th record. So its total grows with "
        "dz too, against the sample buffer's 24-byte nodes (32 bytes each on the heap; 12 in sb-array).\n\n"
     << info.markdown_line();
  datasets::write_file_atomically((fs::path(out) / "memory.csv").string(), [&](std::ostream& o) { o << csv.str(); });
  datasets::write_file_atomically((fs::path(out) / "memory.md").string(), [&](std::ostream& o) { o << md.str(); });
  std::printf("%s", md.str().c_str());
  return 0;
}

}  // namespace vplane::harness
