// bfloat16 storage of a weight matrix for a memory-bound matrix-vector product (network.fc1_weights:
// bf16, docs/network.md "fc1's weights in bf16"). Only the weights are rounded: the product widens each
// weight back to float (a left shift by 16 bits, exact) and accumulates in float with FMA against the
// float input, so the result is the float product of the ROUNDED weights, up to float summation order.
#pragma once

#include <cstdint>
#include <cstring>

#include <Eigen/Core>

namespace mepnav::nn {

/// float -> bfloat16 bits, round to nearest, ties to even (the top 16 bits of the float after
/// rounding). NaN stays a quiet NaN of the same sign; values that round past the largest bf16 become
/// +-infinity, as IEEE rounding does.
inline std::uint16_t float_to_bf16(float x) {
  std::uint32_t bits;
  std::memcpy(&bits, &x, sizeof bits);
  if ((bits & 0x7fffffffu) > 0x7f800000u) return static_cast<std::uint16_t>((bits >> 16) | 0x0040u);
  bits += 0x7fffu + ((bits >> 16) & 1u);
  return static_cast<std::uint16_t>(bits >> 16);
}

/// bfloat16 bits -> float (exact: bf16 is float with the low 16 mantissa bits zero).
inline float bf16_to_float(std::uint16_t h) {
  const std::uint32_t bits = static_cast<std::uint32_t>(h) << 16;
  float x;
  std::memcpy(&x, &bits, sizeof x);
  return x;
}

/// A (rows, cols) matrix in bfloat16, packed for bf16_matvec.
///
/// Memory layout: each row is padded with zero weights to padded_cols() = cols rounded up to a
/// multiple of 32, and rows follow each other (row r starts at word r * padded_cols() / 2; 64-byte
/// aligned storage, so every row starts on a cache line). Within a row, block b of 32 consecutive
/// columns (c0 = 32 b) is 16 32-bit words, word k = bf16(W[r, c0 + k]) | bf16(W[r, c0 + 16 + k]) << 16:
/// the low halves hold columns c0..c0+15 and the high halves c0+16..c0+31, so that one 512-bit load
/// gives two 16-lane float vectors by a shift (low halves) and a mask (high halves) that line up with
/// two plain loads of the input, without any shuffle.
class Bf16Matrix {
 public:
  Bf16Matrix() = default;
  /// Rounds the row-major (rows, cols) float matrix W (PyTorch's Linear.weight layout, element
  /// (r, c) at W[r * cols + c]) with float_to_bf16 and packs it as above.
  void assign(const float* W, int rows, int cols);

  int rows() const { return rows_; }
  int cols() const { return cols_; }
  int padded_cols() const { return padded_cols_; }
  bool empty() const { return rows_ == 0; }
  /// Element (r, c) as the product uses it (the rounded weight, widened to float).
  float at(int r, int c) const;
  /// The packed words, padded_cols() / 2 per row (the layout above).
  const std::uint32_t* data() const { return words_.data(); }

 private:
  int rows_ = 0, cols_ = 0, padded_cols_ = 0;
  Eigen::Array<std::uint32_t, Eigen::Dynamic, 1> words_;  // Eigen's allocator: 64-byte aligned with AVX-512
};

/// y[r] = sum_c W[r, c] x[c] for the bf16 matrix W (cols() floats in x, rows() floats out in y).
/// Per row, 32 float lanes (one per column of a 32-column block, in the layout's order) are each
/// accumulated with one FMA per block in column order; then the two 16-lane halves are added lane by
/// lane and the 16 lanes are summed pairwise (lanes k and k + 8, then k and k + 4, k + 2, k + 1). The
/// AVX-512 kernel (built with __AVX512F__) and the portable code do exactly this arithmetic, so their
/// results are the same bits. No allocation.
void bf16_matvec(const Bf16Matrix& W, const float* x, float* y);
/// The portable code of bf16_matvec (what it runs without AVX-512), for tests to compare against.
void bf16_matvec_portable(const Bf16Matrix& W, const float* x, float* y);

}  // namespace mepnav::nn
