// OpenImageIO output and image differences.
#include "harness/image_io.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>
#include <glm/common.hpp>

#include "datasets/atomic_file.h"
#include "datasets/error.h"

namespace vplane::harness {

namespace {

std::unique_ptr<OIIO::ImageOutput> image_output(const std::string& path) {
  auto out = OIIO::ImageOutput::create(path);
  if (!out) throw datasets::InputError(path, "no image format for this file name");
  return out;
}

// The first `channels` channels of every pixel, clamped to [0, 1],
// non-finite values as 0 (premultiplied colour: RGB is the image over black).
std::vector<float> clamped(int width, int height, const std::vector<glm::vec4>& rgba, int channels) {
  std::vector<float> px(static_cast<std::size_t>(width) * height * static_cast<std::size_t>(channels));
  const auto n = static_cast<std::size_t>(channels);
  for (std::size_t i = 0; i < rgba.size() && i * n < px.size(); ++i)
    for (std::size_t c = 0; c < n; ++c) {
      const float v = rgba[i][static_cast<int>(c)];
      px[i * n + c] = std::isfinite(v) ? std::clamp(v, 0.0f, 1.0f) : 0.0f;
    }
  return px;
}

}  // namespace

void check_image_name(const std::string& path) { image_output(path); }

void write_image(const std::string& path, int width, int height, const std::vector<glm::vec4>& rgba) {
  const std::vector<float> px = clamped(width, height, rgba, 4);
  // The format comes from the final name; the bytes go to the temporary.
  auto out = image_output(path);
  datasets::write_path_atomically(path, [&](const std::string& temp) {
    // Float formats (EXR) get linear float RGBA; the others 8 bits.
    const bool floats = out->supports("channelformats") || std::string(out->format_name()) == "openexr";
    OIIO::ImageSpec spec(width, height, 4, floats ? OIIO::TypeDesc::FLOAT : OIIO::TypeDesc::UINT8);
    spec.attribute("Software", "vplane");
    if (!out->open(temp, spec)) throw datasets::InputError(path, "cannot write: " + out->geterror());
    if (!out->write_image(OIIO::TypeDesc::FLOAT, px.data()))
      throw datasets::InputError(path, "cannot write: " + out->geterror());
    out->close();
  });
}

std::string png_over_black(int width, int height, const std::vector<glm::vec4>& rgba) {
  if (rgba.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height))
    throw std::invalid_argument("png: " + std::to_string(rgba.size()) + " pixels for a " + std::to_string(width) + "x" +
                                std::to_string(height) + " image");
  // The same conversion to 8 bits as write_image's PNGs (OpenImageIO's).
  const std::vector<float> px = clamped(width, height, rgba, 3);
  std::vector<unsigned char> bytes;
  OIIO::Filesystem::IOVecOutput proxy(bytes);
  auto out = OIIO::ImageOutput::create("image.png", &proxy);
  if (!out) throw std::runtime_error("png: OpenImageIO has no PNG writer");
  OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::UINT8);
  spec.attribute("Software", "vplane");
  if (!out->open("image.png", spec) || !out->write_image(OIIO::TypeDesc::FLOAT, px.data()) || !out->close())
    throw std::runtime_error("png: " + out->geterror());
  return std::string(bytes.begin(), bytes.end());
}

ImageError image_error(const std::vector<glm::vec4>& a, const std::vector<glm::vec4>& b) {
  // Images of different sizes have no error to speak of: comparing the
  // shorter prefix would report a number for the wrong pixels.
  if (a.size() != b.size())
    throw std::invalid_argument("image error: images of " + std::to_string(a.size()) + " and " +
                                std::to_string(b.size()) + " pixels");
  ImageError e;
  const std::size_t n = a.size();
  double sum = 0.0;
  for (std::size_t i = 0; i < n; ++i)
    for (int c = 0; c < 4; ++c) {
      const double d = double(a[i][c]) - double(b[i][c]);
      sum += d * d;
      e.max_abs = std::max(e.max_abs, std::abs(d));
    }
  e.rmse = n ? std::sqrt(sum / double(4 * n)) : 0.0;
  return e;
}

std::vector<glm::vec4> error_image(const std::vector<glm::vec4>& a, const std::vector<glm::vec4>& b, float gain) {
  std::vector<glm::vec4> r(std::min(a.size(), b.size()));
  for (std::size_t i = 0; i < r.size(); ++i) {
    glm::vec4 d = glm::abs(a[i] - b[i]) * gain;
    d = glm::clamp(d, glm::vec4(0.0f), glm::vec4(1.0f));
    d.a = 1.0f;
    r[i] = d;
  }
  return r;
}

}  // namespace vplane::harness
