// Images out of the harness: RGBA float pixels written with OpenImageIO
// (format from the file name), atomically; and the error between two images.
#pragma once

#include <string>
#include <vector>

#include <glm/vec4.hpp>

namespace vplane::harness {

// Row 0 is the top of the written image. Non-finite values are written as 0.
// EXR gets linear float RGBA, other formats 8 bits per channel.
void write_image(const std::string& path, int width, int height, const std::vector<glm::vec4>& rgba);

// PNG bytes of the image composited over black (RGB, 8 bits, non-finite
// values as 0): what a page shows.
std::string png_over_black(int width, int height, const std::vector<glm::vec4>& rgba);

// InputError(path, ...) unless OpenImageIO has a writer for the name's
// extension: for commands to refuse an output name before they render.
void check_image_name(const std::string& path);

struct ImageError {
  double rmse = 0.0;     // over all RGBA channels
  double max_abs = 0.0;  // largest channel difference
};
// Over every pixel of two images of the same size; std::invalid_argument
// for images of different sizes.
ImageError image_error(const std::vector<glm::vec4>& a, const std::vector<glm::vec4>& b);

// |a - b| per channel, scaled by `gain` and clamped, alpha 1: to look at.
std::vector<glm::vec4> error_image(const std::vector<glm::vec4>& a, const std::vector<glm::vec4>& b, float gain);

}  // namespace vplane::harness
