// Dense grids and the paper's pairwise compression, against hand-computed cases.
#include <gtest/gtest.h>

#include "datasets/volume.h"

using namespace vplane::datasets;

TEST(Dims, PrintsWxHxD) { EXPECT_EQ(to_string(Dims{128, 197, 128}), "128x197x128"); }

TEST(Compress, AveragesPairsAlongZ) {
  Volume v(Dims{2, 1, 5}, 0.0f, glm::dvec3(1.0, 2.0, 0.5));
  for (int z = 0; z < 5; ++z) {
    v.at(0, 0, z) = float(z);        // 0 1 2 3 4
    v.at(1, 0, z) = float(10 * z);   // 0 10 20 30 40
  }
  Volume c = compress_pairs(v, 2);
  ASSERT_EQ(c.dims(), (Dims{2, 1, 3}));
  EXPECT_FLOAT_EQ(c.at(0, 0, 0), 0.5f);
  EXPECT_FLOAT_EQ(c.at(0, 0, 1), 2.5f);
  EXPECT_FLOAT_EQ(c.at(0, 0, 2), 4.0f);  // odd last voxel kept
  EXPECT_FLOAT_EQ(c.at(1, 0, 0), 5.0f);
  EXPECT_FLOAT_EQ(c.at(1, 0, 1), 25.0f);
  EXPECT_DOUBLE_EQ(c.spacing().z, 1.0);
  EXPECT_DOUBLE_EQ(c.spacing().y, 2.0);
}

TEST(Compress, SlothShapeAlongEachAxis) {
  Volume v(Dims{128, 197, 128}, 1.0f);
  EXPECT_EQ(compress_pairs(v, 2).dims(), (Dims{128, 197, 64}));
  EXPECT_EQ(compress_pairs(v, 1).dims(), (Dims{128, 99, 128}));
  EXPECT_EQ(compress_pairs(v, 0).dims(), (Dims{64, 197, 128}));
}

TEST(ValueRange, SkipsNonFinite) {
  Volume v(Dims{3, 1, 1});
  v.data() = {1.0f, std::numeric_limits<float>::quiet_NaN(), -2.0f};
  auto r = value_range(v);
  EXPECT_EQ(r.non_finite, 1u);
  EXPECT_FLOAT_EQ(r.min, -2.0f);
  EXPECT_FLOAT_EQ(r.max, 1.0f);
}
