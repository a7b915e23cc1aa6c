// bfloat16 weight storage and its matrix-vector product (include/mepnav/nn/bf16.hpp).
#include "mepnav/nn/bf16.hpp"

#include <cmath>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace mepnav::nn {

namespace {

constexpr int kBlock = 32;  // columns per packed block: 16 words of two bf16 each

// The fixed reduction of the header: halves added lane by lane, then pairwise over 16 lanes.
float reduce_lanes(const float* lo, const float* hi) {
  float s[16];
  for (int k = 0; k < 16; ++k) s[k] = lo[k] + hi[k];
  for (int width = 8; width >= 1; width /= 2)
    for (int k = 0; k < width; ++k) s[k] = s[k] + s[k + width];
  return s[0];
}

}  // namespace

void Bf16Matrix::assign(const float* W, int rows, int cols) {
  rows_ = rows;
  cols_ = cols;
  padded_cols_ = (cols + kBlock - 1) / kBlock * kBlock;
  const int words_per_row = padded_cols_ / 2;
  words_.resize(static_cast<Eigen::Index>(rows) * words_per_row);
  for (int r = 0; r < rows; ++r) {
    const float* w = W + static_cast<std::size_t>(r) * cols;
    std::uint32_t* out = words_.data() + static_cast<std::size_t>(r) * words_per_row;
    for (int c0 = 0; c0 < padded_cols_; c0 += kBlock)
      for (int k = 0; k < 16; ++k) {
        const int lo = c0 + k, hi = c0 + 16 + k;
        const std::uint32_t low = lo < cols ? float_to_bf16(w[lo]) : 0u;
        const std::uint32_t high = hi < cols ? float_to_bf16(w[hi]) : 0u;
        out[c0 / 2 + k] = low | (high << 16);
      }
  }
}

float Bf16Matrix::at(int r, int c) const {
  const int c0 = c / kBlock * kBlock, k = c - c0;
  const std::uint32_t word = words_[static_cast<Eigen::Index>(r) * (padded_cols_ / 2) + c0 / 2 + k % 16];
  return bf16_to_float(static_cast<std::uint16_t>(k < 16 ? word & 0xffffu : word >> 16));
}

void bf16_matvec_portable(const Bf16Matrix& W, const float* x, float* y) {
  const int cols = W.cols(), words_per_row = W.padded_cols() / 2;
  for (int r = 0; r < W.rows(); ++r) {
    const std::uint32_t* w = W.data() + static_cast<std::size_t>(r) * words_per_row;
    float lo[16] = {}, hi[16] = {};
    for (int c0 = 0; c0 < W.padded_cols(); c0 += kBlock)
      for (int k = 0; k < 16; ++k) {
        const std::uint32_t word = w[c0 / 2 + k];
        // Past the last column the kernel's masked loads read 0 (and the padded weights are 0).
        const float x_lo = c0 + k < cols ? x[c0 + k] : 0.0f;
        const float x_hi = c0 + 16 + k < cols ? x[c0 + 16 + k] : 0.0f;
        lo[k] = std::fma(bf16_to_float(static_cast<std::uint16_t>(word & 0xffffu)), x_lo, lo[k]);
        hi[k] = std::fma(bf16_to_float(static_cast<std::uint16_t>(word >> 16)), x_hi, hi[k]);
      }
    y[r] = reduce_lanes(lo, hi);
  }
}

#if defined(__AVX512F__)

namespace {

// Each row's words are fetched this far ahead (1 KB): with 8 rows, i.e. 8 streams 18 KB apart, the
// hardware prefetcher alone left the kernel at 64-66 us for fc1 (8960 x 256), 65 GiB/s; with the
// hint 57-58 us, about the 75 GiB/s the float product reaches (BM_Fc1Product, session 19). 512 B and
// 2 KB measured 57-63 and 61 us. Prefetching past a row's or the matrix's end is harmless.
constexpr int kPrefetchWords = 256;

// R rows at once, so that each pair of input loads serves R rows and 2 R independent FMA chains hide
// the FMA latency (R = 8: 64-66 us against 77 us with R = 4; R = 12 no better than 8); each row's
// arithmetic is the same whatever R.
template <int R>
void bf16_rows_avx512(const std::uint32_t* w, int words_per_row, int padded_cols, int cols, const float* x, float* y) {
  __m512 lo[R], hi[R];
  for (int j = 0; j < R; ++j) lo[j] = hi[j] = _mm512_setzero_ps();
  const __m512i high_half = _mm512_set1_epi32(static_cast<int>(0xffff0000u));
  const __mmask16 all_lanes = 0xffff;
  const int full = cols / kBlock * kBlock;
  auto block = [&](int c0, __m512 x_lo, __m512 x_hi) {
    for (int j = 0; j < R; ++j) {
      const __m512i word = _mm512_loadu_si512(w + static_cast<std::size_t>(j) * words_per_row + c0 / 2);
      _mm_prefetch(reinterpret_cast<const char*>(w + static_cast<std::size_t>(j) * words_per_row + c0 / 2 + kPrefetchWords),
                   _MM_HINT_T0);
      // maskz with all lanes is the plain shift (GCC 12 warns of an "uninitialized" operand in the
      // unmasked intrinsic's header code).
      lo[j] = _mm512_fmadd_ps(_mm512_castsi512_ps(_mm512_maskz_slli_epi32(all_lanes, word, 16)), x_lo, lo[j]);
      hi[j] = _mm512_fmadd_ps(_mm512_castsi512_ps(_mm512_and_si512(word, high_half)), x_hi, hi[j]);
    }
  };
  for (int c0 = 0; c0 < full; c0 += kBlock) block(c0, _mm512_loadu_ps(x + c0), _mm512_loadu_ps(x + c0 + 16));
  if (full < padded_cols) {
    // The last, partial block: lanes past the input read 0 (never past its end).
    const int left = cols - full;
    const auto mask = [](int n) {
      return static_cast<__mmask16>(n <= 0 ? 0u : n >= 16 ? 0xffffu : (1u << n) - 1u);
    };
    block(full, _mm512_maskz_loadu_ps(mask(left), x + full), _mm512_maskz_loadu_ps(mask(left - 16), x + full + 16));
  }
  for (int j = 0; j < R; ++j) {
    alignas(64) float l[16], h[16];
    _mm512_store_ps(l, lo[j]);
    _mm512_store_ps(h, hi[j]);
    y[j] = reduce_lanes(l, h);
  }
}

}  // namespace

void bf16_matvec(const Bf16Matrix& W, const float* x, float* y) {
  const int words_per_row = W.padded_cols() / 2;
  int r = 0;
  for (; r + 8 <= W.rows(); r += 8)
    bf16_rows_avx512<8>(W.data() + static_cast<std::size_t>(r) * words_per_row, words_per_row, W.padded_cols(),
                        W.cols(), x, y + r);
  for (; r < W.rows(); ++r)
    bf16_rows_avx512<1>(W.data() + static_cast<std::size_t>(r) * words_per_row, words_per_row, W.padded_cols(),
                        W.cols(), x, y + r);
}

#else

void bf16_matvec(const Bf16Matrix& W, const float* x, float* y) { bf16_matvec_portable(W, x, y); }

#endif

}  // namespace mepnav::nn
