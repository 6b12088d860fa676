#include "harness/scene_setup.h"

#include <sys/resource.h>
#include <unistd.h>

#include <cstdio>
#include <stdexcept>

#include "datasets/error.h"
#include "datasets/memory_limit.h"

namespace vplane::harness {

engine::Camera make_camera(const CameraSpec& c, const datasets::Volume& v, const std::string& where) {
  try {
    if (c.kind == "ortho-z") return engine::Camera::ortho_z(v.dims(), v.spacing());
    if (c.kind == "ortho") return engine::Camera::ortho(v.dims(), v.spacing(), c.view, c.up, c.width, c.height, c.zoom);
    if (c.kind == "persp") {
      const auto& d = v.dims();
      const glm::dvec3 centre(0.5 * double(d.x), 0.5 * double(d.y), 0.5 * double(d.z));
      const glm::dvec3 target = c.target.value_or(centre);
      const glm::dvec3 eye = c.eye.value_or(centre - glm::dvec3(0.0, 0.0, 2.0 * double(std::max({d.x, d.y, d.z}))));
      return engine::Camera::perspective(d, v.spacing(), eye, target, c.up, c.fov, c.width, c.height);
    }
  } catch (const std::invalid_argument& e) {
    throw datasets::InputError(where, e.what());
  }
  throw datasets::InputError(where, "unknown camera '" + c.kind + "' (ortho-z, ortho or persp)");
}

SceneSetup make_scene(std::shared_ptr<const datasets::Volume> full, datasets::TransferFunction tf,
                      const CameraSpec& camera, const std::optional<CompressSpec>& compress,
                      const engine::SceneOptions& options, const std::string& where) {
  std::vector<engine::LevelSpec> levels{{full, 1, "full"}};
  SceneSetup s;
  if (compress) {
    const int f = compress->factor;
    if (f < 2 || f > 64 || (f & (f - 1)) != 0) throw datasets::InputError(where, "compress factor must be 2, 4, 8, 16, 32 or 64");
    if (compress->axis < 0 || compress->axis > 2) throw datasets::InputError(where, "compress axis must be x, y or z");
    auto v = std::make_shared<datasets::Volume>(datasets::compress_pairs(*full, compress->axis));
    for (int k = 4; k <= f; k *= 2) v = std::make_shared<datasets::Volume>(datasets::compress_pairs(*v, compress->axis));
    const char axis = "xyz"[compress->axis];
    levels.push_back({v, f, std::string(1, axis) + "/" + std::to_string(f)});
    s.state.base = 1;
  }
  try {
    s.scene = std::make_unique<engine::Scene>(make_camera(camera, *full, where), std::move(levels), std::move(tf), options);
  } catch (const std::invalid_argument& e) {
    throw datasets::InputError(where, e.what());
  }
  return s;
}

std::string human_bytes(double b) {
  char buf[64];
  if (b >= 1024.0 * 1024 * 1024)
    std::snprintf(buf, sizeof buf, "%.1f GiB", b / (1024.0 * 1024 * 1024));
  else if (b >= 1024.0 * 1024)
    std::snprintf(buf, sizeof buf, "%.1f MiB", b / (1024.0 * 1024));
  else if (b >= 1024.0)
    std::snprintf(buf, sizeof buf, "%.1f KiB", b / 1024.0);
  else
    std::snprintf(buf, sizeof buf, "%.0f B", b);
  return buf;
}

void check_memory(const engine::Scene& scene, engine::Method method, const engine::PlaneConfig& plane,
                  engine::Keep sb_samples, const std::string& where, int zoom) {
  const double pixels = double(scene.width()) * double(scene.height());
  const double depth = scene.camera().max_depth() / (scene.options().step * scene.camera().voxel()) + 1.0;
  double need = pixels * 16.0;  // an image
  switch (method) {
    case engine::Method::exact: break;
    case engine::Method::vp: {
      if (plane.layout == engine::Layout::compact && plane.path == engine::PathKind::bayer) {
        // No cells: a 16-byte record and an eighth of a prefix product (8
        // bytes after every 8th record) per visible sample, at most one per
        // step of the longest ray, and the pixel table and class mask.
        need += pixels * (16.0 + 17.0 * depth);
      } else {
        const double cell = plane.layout == engine::Layout::faithful ? sizeof(engine::VirtualCell) : 2.0;
        need += pixels * (double(plane.rate) * plane.rate * cell + 8.0);
      }
      break;
    }
    case engine::Method::sb:
    case engine::Method::sb_array:
      // Every sample: a node per step along the longest ray (an upper bound:
      // rays stop early or miss). Visible only: unknown before the render,
      // so the per-pixel part and one node a pixel.
      // 24-byte list nodes take 32 on glibc's heap; array nodes are 12.
      need += pixels * (8.0 + 8.0 + 32.0 * (sb_samples == engine::Keep::all ? depth : 1.0));
      break;
    case engine::Method::splat_exact: need += pixels * (double(zoom) * zoom - 1.0) * 16.0; break;
    case engine::Method::splat_vp: {
      // The cells of one K x K net per pixel whatever the zoom; an image
      // and a ray end per ray point.
      const double cell = plane.layout == engine::Layout::faithful ? sizeof(engine::VirtualCell) : 2.0;
      need += pixels * (double(plane.rate) * plane.rate * cell + double(zoom) * zoom * 24.0);
      break;
    }
  }
  datasets::check_allocation(need, where, std::string(engine::method_name(method)) + " at " +
                                             std::to_string(scene.width()) + "x" + std::to_string(scene.height()));
}

std::size_t peak_rss_bytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<std::size_t>(u.ru_maxrss) * 1024;
}

}  // namespace vplane::harness
