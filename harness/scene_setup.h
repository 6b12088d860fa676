// What `render` and `protocol` share: reading the volume (or making a
// phantom), the camera from its description, the levels of detail, and the
// checks that come before any big allocation.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include <glm/vec3.hpp>

#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "engine/renderer.h"
#include "engine/scene.h"

namespace vplane::harness {

struct CameraSpec {
  std::string kind = "ortho-z";  // ortho-z | ortho | persp
  int width = 256, height = 256;  // ortho and persp only
  glm::dvec3 view{0.0, 0.0, 1.0};  // ortho: ray direction
  glm::dvec3 up{0.0, 1.0, 0.0};
  double zoom = 1.0;
  std::optional<glm::dvec3> eye, target;  // persp, voxel coordinates
  double fov = 40.0;                      // persp, vertical, degrees
};

// Axis 0/1/2 = x/y/z; factor a power of two >= 2 (pairs averaged log2 times).
struct CompressSpec {
  int axis = 2;
  int factor = 2;
};

// Throws InputError(where, ...) for a camera the volume cannot take.
engine::Camera make_camera(const CameraSpec& spec, const datasets::Volume& full, const std::string& where);

// The scene: level 0 the full volume, level 1 the compressed one if asked
// for (and then the base level of the initial image).
struct SceneSetup {
  std::unique_ptr<engine::Scene> scene;
  engine::SceneState state;  // base level set
};
SceneSetup make_scene(std::shared_ptr<const datasets::Volume> full, datasets::TransferFunction tf,
                      const CameraSpec& camera, const std::optional<CompressSpec>& compress,
                      const engine::SceneOptions& options, const std::string& where);

// Refuses (InputError naming `where`) an image whose structures would need
// more memory than the machine has, before anything is allocated. The vp
// estimate assumes every pixel covered, the sb one (every sample kept) a
// node for every step of the longest ray; splatting at `zoom` ray points
// per pixel side.
void check_memory(const engine::Scene& scene, engine::Method method, const engine::PlaneConfig& plane,
                  engine::Keep sb_samples, const std::string& where, int zoom = 1);

// Peak resident set of this process so far, bytes.
std::size_t peak_rss_bytes();

// "1.5 GiB", "12.0 MiB", "512 B".
std::string human_bytes(double bytes);

}  // namespace vplane::harness
