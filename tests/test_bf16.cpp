// bf16.hpp: rounding to bfloat16, the packed layout, and the matrix-vector product against a double
// reference computed from the rounded weights (and the AVX-512 kernel against the portable code).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "mepnav/nn/bf16.hpp"

namespace {

using namespace mepnav::nn;

float from_bits(std::uint32_t b) {
  float x;
  std::memcpy(&x, &b, sizeof x);
  return x;
}

TEST(Bf16, RoundsToNearestEven) {
  EXPECT_EQ(float_to_bf16(1.0f), 0x3f80);
  EXPECT_EQ(float_to_bf16(-2.0f), 0xc000);
  EXPECT_EQ(float_to_bf16(-0.0f), 0x8000);
  // 1 + 2^-8 lies halfway between 1 (even last bit) and 1 + 2^-7: to 1.
  EXPECT_EQ(float_to_bf16(1.0f + 0x1p-8f), 0x3f80);
  // 1 + 3 * 2^-8 lies halfway between 1 + 2^-7 (odd) and 1 + 2^-6 (even): up.
  EXPECT_EQ(float_to_bf16(1.0f + 3 * 0x1p-8f), 0x3f82);
  // Just above the halfway point rounds up, just below down.
  EXPECT_EQ(float_to_bf16(from_bits(0x3f808001u)), 0x3f81);
  EXPECT_EQ(float_to_bf16(from_bits(0x3f807fffu)), 0x3f80);
  EXPECT_EQ(float_to_bf16(std::numeric_limits<float>::infinity()), 0x7f80);
  EXPECT_EQ(float_to_bf16(std::numeric_limits<float>::max()), 0x7f80);  // past the largest bf16
  EXPECT_TRUE(std::isnan(bf16_to_float(float_to_bf16(std::numeric_limits<float>::quiet_NaN()))));
  EXPECT_TRUE(std::isnan(bf16_to_float(float_to_bf16(from_bits(0x7f800001u)))));  // a NaN that would round to inf
  EXPECT_EQ(bf16_to_float(0x3f81), 1.0f + 0x1p-7f);
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<float> u(-3, 3);
  for (int i = 0; i < 10000; ++i) {
    const float x = u(rng);
    const float r = bf16_to_float(float_to_bf16(x));
    EXPECT_LE(std::abs(r - x), 0x1p-8f * std::abs(x)) << x;  // the unit roundoff of an 8-bit significand
  }
}

struct Case {
  int rows, cols;
};

std::vector<float> random_matrix(std::mt19937_64& rng, std::size_t n, float scale) {
  std::uniform_real_distribution<float> u(-scale, scale);
  std::vector<float> v(n);
  for (auto& x : v) x = u(rng);
  return v;
}

// Shapes with full blocks only, a partial last block (below and above 16 columns into it), fewer
// columns than one block, row counts that are not a multiple of the kernel's 8, and fc1's.
const Case kCases[] = {{1, 1}, {3, 7}, {5, 16}, {6, 17}, {7, 31}, {9, 33}, {4, 64}, {13, 100}, {256, 8960}};

TEST(Bf16, PackedLayoutHoldsTheRoundedWeights) {
  std::mt19937_64 rng(2);
  for (const Case c : kCases) {
    const auto W = random_matrix(rng, static_cast<std::size_t>(c.rows) * c.cols, 0.1f);
    Bf16Matrix m;
    m.assign(W.data(), c.rows, c.cols);
    ASSERT_EQ(m.padded_cols() % 32, 0);
    ASSERT_GE(m.padded_cols(), c.cols);
    ASSERT_LT(m.padded_cols() - c.cols, 32);
    for (int r = 0; r < c.rows; ++r)
      for (int k = 0; k < c.cols; ++k)
        ASSERT_EQ(m.at(r, k), bf16_to_float(float_to_bf16(W[static_cast<std::size_t>(r) * c.cols + k])))
            << c.rows << "x" << c.cols << " (" << r << ", " << k << ")";
    // The documented word layout: column c0 + k in the low half of word k, c0 + 16 + k in the high half.
    if (c.cols >= 32) {
      const std::uint32_t word = m.data()[static_cast<std::size_t>(c.rows - 1) * (m.padded_cols() / 2) + 3];
      const float* last_row = W.data() + static_cast<std::size_t>(c.rows - 1) * c.cols;
      EXPECT_EQ(word & 0xffffu, float_to_bf16(last_row[3]));
      EXPECT_EQ(word >> 16, float_to_bf16(last_row[19]));
    }
  }
}

TEST(Bf16, ProductMatchesTheRoundedWeightsInDouble) {
  std::mt19937_64 rng(3);
  for (const Case c : kCases) {
    const auto W = random_matrix(rng, static_cast<std::size_t>(c.rows) * c.cols, 0.05f);
    const auto x = random_matrix(rng, static_cast<std::size_t>(c.cols), 2.0f);
    Bf16Matrix m;
    m.assign(W.data(), c.rows, c.cols);
    std::vector<float> y(static_cast<std::size_t>(c.rows), std::numeric_limits<float>::quiet_NaN());
    std::vector<float> y_portable = y;
    bf16_matvec(m, x.data(), y.data());
    bf16_matvec_portable(m, x.data(), y_portable.data());
    // Float accumulation of n = cols / 32 terms per lane plus 5 additions: each result is within
    // (n + 6) u sum |w x| of the exact product of the rounded weights (u = 2^-24, the standard bound).
    const double per_lane = std::ceil(c.cols / 32.0);
    const double u = 0x1p-24;
    bool any_differs_from_float_weights = false;
    for (int r = 0; r < c.rows; ++r) {
      double exact = 0, magnitude = 0, with_float_weights = 0;
      for (int k = 0; k < c.cols; ++k) {
        const double w = m.at(r, k);
        exact += w * x[static_cast<std::size_t>(k)];
        magnitude += std::abs(w * x[static_cast<std::size_t>(k)]);
        with_float_weights += double(W[static_cast<std::size_t>(r) * c.cols + k]) * x[static_cast<std::size_t>(k)];
      }
      const double bound = (per_lane + 6) * u * magnitude;
      EXPECT_LE(std::abs(y[static_cast<std::size_t>(r)] - exact), bound) << c.rows << "x" << c.cols << " row " << r;
      // The same bits from the AVX-512 kernel and the portable code.
      EXPECT_EQ(y[static_cast<std::size_t>(r)], y_portable[static_cast<std::size_t>(r)]) << c.rows << "x" << c.cols << " row " << r;
      if (std::abs(y[static_cast<std::size_t>(r)] - with_float_weights) > bound) any_differs_from_float_weights = true;
    }
    // The rounding happened: at least one row is farther from the float weights' product than the
    // summation bound (with 7 or more columns per row; a single weight may round exactly).
    if (c.cols >= 7) EXPECT_TRUE(any_differs_from_float_weights) << c.rows << "x" << c.cols;
  }
}

}  // namespace
