// Fuzz target: the raw + JSON sidecar loader. The input is split at the
// first NUL byte into the sidecar text and the raw bytes; both are written
// as FILE.raw.json and FILE.raw and read back. Bad pairs must give an
// InputError, never a crash or an allocation the header alone asks for.
// Then a valid volume made from the same bytes (dims from the first three,
// values from the rest) is written in a type and byte order the fourth
// picks and read back: every voxel must come back as written (integer
// types: its value rounded to the nearest integer, as write_raw documents).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "datasets/error.h"
#include "datasets/volume_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string raw = vplane_fuzz::scratch_path(".raw");
  static const std::string side = raw + ".json";
  const auto* nul = static_cast<const std::uint8_t*>(std::memchr(data, 0, size));
  const std::size_t n = nul ? static_cast<std::size_t>(nul - data) : size;
  vplane_fuzz::write_file(side, data, n);
  const std::size_t rest = nul ? size - n - 1 : 0;
  vplane_fuzz::write_file(raw, nul ? nul + 1 : data, rest);
  try {
    const auto v = vplane::datasets::read_volume(raw);
    if (v.dims().count() != static_cast<std::int64_t>(v.size())) __builtin_trap();
  } catch (const vplane::datasets::InputError&) {
  }
  if (size < 4) return 0;
  using namespace vplane::datasets;
  const Dims d{1 + data[0] % 6, 1 + data[1] % 5, 1 + data[2] % 4};
  const RawType types[] = {RawType::u8, RawType::u16, RawType::i16, RawType::f32};
  const RawType type = types[data[3] % 4];
  const Endian endian = (data[3] >> 2) % 2 ? Endian::big : Endian::little;
  Volume v(d, 0.0f);
  const std::uint8_t* b = data + 4;
  const std::size_t left = size - 4;
  for (std::int64_t i = 0; i < d.count(); ++i) {
    const std::uint8_t x = left ? b[static_cast<std::size_t>(i) % left] : 0;
    const std::uint8_t y = left ? b[static_cast<std::size_t>(i * 7 + 3) % left] : 0;
    float value = 0.0f;
    switch (type) {
      case RawType::u8: value = float(x) + (y % 2 ? 0.25f : 0.0f); break;
      case RawType::u16: value = float(x * 256 + y); break;
      case RawType::i16: value = float(x * 256 + y) - 32768.0f; break;
      case RawType::f32: value = float(x * 256 + y) / 7.0f - 4000.0f; break;
    }
    v.data()[static_cast<std::size_t>(i)] = value;
  }
  static const std::string out = vplane_fuzz::scratch_path("_rt.raw");
  write_raw(out, v, type, endian);
  const Volume back = read_volume(out);
  if (!(back.dims() == d)) __builtin_trap();
  for (std::size_t i = 0; i < v.size(); ++i) {
    const float want = type == RawType::f32 ? v.data()[i] : std::nearbyint(v.data()[i]);
    if (!(back.data()[i] == want)) __builtin_trap();
  }
  return 0;
}
