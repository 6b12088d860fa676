// The sloth phantom's materials: label ids, CT-like nominal values and the
// value range of each class in the default transfer function. The phantom
// generator and the default transfer function both read this table, so the
// classes are separable by value range by construction.
#pragma once

#include <array>
#include <cstdint>
#include <string_view>

namespace vplane::datasets {

enum class Material : std::uint8_t { air = 0, skin, fat, soft, lung, heart, bone };
inline constexpr int material_count = 7;

struct MaterialInfo {
  Material id;
  std::string_view name;
  float nominal;      // typical value of the material's interior (CT-like units)
  float range_lo;     // class range [range_lo, range_hi) in the default transfer function
  float range_hi;
};

// Ranges are sorted and disjoint; air (below -900) is transparent and has no class.
inline constexpr std::array<MaterialInfo, material_count> materials = {{
    {Material::air, "air", -1000.0f, -1.0e9f, -900.0f},
    {Material::lung, "lung", -700.0f, -900.0f, -300.0f},
    {Material::fat, "fat", -100.0f, -300.0f, -30.0f},
    {Material::skin, "skin", 0.0f, -30.0f, 30.0f},
    {Material::soft, "soft", 80.0f, 30.0f, 150.0f},
    {Material::heart, "heart", 300.0f, 150.0f, 450.0f},
    {Material::bone, "bone", 1000.0f, 450.0f, 3072.0f},
}};

inline constexpr const MaterialInfo& material_info(Material m) {
  for (const auto& mi : materials)
    if (mi.id == m) return mi;
  return materials[0];
}

}  // namespace vplane::datasets
