// A small, fast, seedable Gaussian source for the planner. MPPI draws N x H x 2 normals per step
// (224 000 at N = 2000, H = 56); std::normal_distribution with std::mt19937_64 costs ~10 ns each,
// which alone would exceed the 3 ms budget. Here uniforms come from xoshiro256** (Blackman & Vigna,
// seeded through splitmix64, both written from the published algorithm descriptions) and become
// normals by a vectorised Box-Muller transform (Eigen's SIMD log/sqrt/sin/cos).
// Same seed -> the same sequence on every machine with the same Eigen SIMD width; nothing depends on
// threads (the planner is single-threaded by design).
#pragma once

#include <Eigen/Core>
#include <cstdint>

namespace mepnav {

class NormalSampler {
 public:
  explicit NormalSampler(std::uint64_t seed = 0) { reseed(seed); }

  void reseed(std::uint64_t seed) {
    std::uint64_t z = seed;
    for (auto& word : s_) word = splitmix64(z);
  }

  /// xoshiro256**: 64 uniformly distributed bits.
  std::uint64_t next_u64() {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }

  /// Fills `out` (any size; element order = memory order) with independent N(0, 1) floats.
  /// `scratch` is reused across calls: no allocation once it has reached out.size() + 1.
  template <class Derived>
  void fill_standard_normal(Eigen::ArrayBase<Derived>& out, Eigen::ArrayXf& scratch) {
    const Eigen::Index n = out.size();
    const Eigen::Index half = (n + 1) / 2;
    if (scratch.size() < 2 * half) scratch.resize(2 * half);
    // Two 24-bit uniforms per 64-bit draw; u1 in (0, 1] so log(u1) is finite, u2 in [0, 1).
    constexpr float kScale = 1.0f / 16777216.0f;  // 2^-24
    float* u = scratch.data();
    for (Eigen::Index k = 0; k < half; ++k) {
      const std::uint64_t bits = next_u64();
      u[k] = (static_cast<float>(bits >> 40) + 1.0f) * kScale;
      u[half + k] = static_cast<float>((bits >> 8) & 0xFFFFFFu) * kScale;
    }
    auto u1 = scratch.head(half);
    auto u2 = scratch.segment(half, half);
    // Box-Muller: r = sqrt(-2 ln u1), angle = 2 pi u2; in place so that no temporary is allocated.
    u1 = (-2.0f * u1.log()).sqrt();
    u2 *= 6.283185307179586f;
    float* o = out.derived().data();
    const Eigen::Index first = n / 2;  // pairs written as cos then sin halves
    Eigen::Map<Eigen::ArrayXf> lo(o, first), hi(o + first, n - first);
    lo = u1.head(first) * u2.head(first).cos();
    hi = u1.head(n - first) * u2.head(n - first).sin();
  }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  static std::uint64_t splitmix64(std::uint64_t& z) {
    std::uint64_t r = (z += 0x9E3779B97F4A7C15ull);
    r = (r ^ (r >> 30)) * 0xBF58476D1CE4E5B9ull;
    r = (r ^ (r >> 27)) * 0x94D049BB133111EBull;
    return r ^ (r >> 31);
  }
  std::uint64_t s_[4];
};

}  // namespace mepnav
