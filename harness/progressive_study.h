// `vplane progressive --study`: how few level-0 samples a progressive
// schedule could take to reach an error, measured with full knowledge of
// every coarse segment's error (the fine samples of every segment are taken
// once, untimed), against what the schedules' rules choose.
#pragma once

#include <string>
#include <vector>

#include <glm/vec4.hpp>

#include "engine/scene.h"
#include "harness/run_info.h"

namespace vplane::harness {

// For the scene's first image at level `top` and the exact level-0 image
// `truth`: writes DIR/study.csv and DIR/study.md (atomically) with, for
// rmse `target`, the fine samples each selection needs, and the total with
// the first image's samples against one level-0 render. Progress on stderr.
void write_progressive_study(const engine::Scene& scene, int top, const std::vector<glm::vec4>& truth, double target,
                             const std::string& dir, const RunInfo& info);

}  // namespace vplane::harness
