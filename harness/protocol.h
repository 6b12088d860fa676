// Exploration protocols: a volume, a transfer function, a camera, the
// methods to compare and a list of steps (render, reduce, intensify,
// refine) applied cumulatively, in order. The JSON format is described in
// README, section "Protocols". Parsing checks everything that does not need
// the volume; `resolve` checks the rest against the scene.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "engine/renderer.h"
#include "harness/options.h"
#include "harness/scene_setup.h"

namespace vplane::harness {

struct ProtocolStep {
  std::string name;
  std::string op;  // render | reduce | intensify | refine
  std::optional<CompressSpec> compress;  // render only
  std::vector<std::string> classes;      // reduce, intensify; empty = all
  std::optional<std::array<int, 4>> region;  // [x0, y0, x1, y1); absent = whole image
  std::optional<std::array<double, 2>> depth;  // [d0, d1) voxels along the ray
  double factor = 1.0;
  std::string to = "full";  // refine: target level
};

struct Protocol {
  std::string path;  // the protocol file, named in error messages
  std::string dir;   // its directory: relative paths start here
  // Volume: a file, or a phantom.
  std::string volume_file;
  std::optional<std::string> phantom;
  int phantom_scale = 1;
  std::uint64_t phantom_seed = 1;
  std::optional<std::string> tf_file;
  CameraSpec camera;
  engine::SceneOptions scene;
  engine::PlaneConfig plane;
  engine::Keep sb_samples = engine::Keep::all;
  engine::VpRays vp_rays = engine::VpRays::full;  // where vp's rays stop (RendererOptions::vp_rays)
  int runs = 5;
  std::vector<engine::Method> methods;
  std::vector<ProtocolStep> steps;
  std::optional<std::string> out;  // output directory, relative to `dir`
};

// Throws InputError(path, problem) for anything that is not a valid protocol.
Protocol parse_protocol(const std::string& json_text, const std::string& path);
Protocol load_protocol(const std::string& path);

// A step as the renderers take it, checked against the scene (regions
// inside the image, classes of the transfer function, a finer level).
struct ResolvedStep {
  const ProtocolStep* step;
  engine::OpacityEdit edit;
  engine::Refinement refinement;
};
std::vector<ResolvedStep> resolve_steps(const Protocol& p, const engine::Scene& scene,
                                        const engine::SceneState& initial);

// The paper's Table I protocol on the scale-S sloth phantom, regions from
// its geometry (harness/cmd_table1.cpp; also used by `vplane scaling`).
Protocol table1_protocol(int scale, int runs, const engine::PlaneConfig& plane, engine::Keep sb_samples,
                         engine::VpRays vp_rays = engine::VpRays::full);

}  // namespace vplane::harness
