// mepnav's one random-number module. Every class that samples takes a seed; the same seed gives the
// same numbers on any thread count and on any machine with the same compiler, C library and Eigen
// SIMD width (std:: distributions are implementation-defined; these are written out here).
//
//   splitmix64  (Steele, Lea, Flood 2014): the seeding / stream-mixing step, shared by both sources;
//   Rng         scalar source of the simulator (worlds, physics noise, drivers, renderer): splitmix64
//               with uniforms and Box-Muller normals in double;
//   NormalSampler  the planner's vectorised Gaussian source: xoshiro256** (Blackman & Vigna) seeded
//               through splitmix64, normals by Box-Muller with Eigen's SIMD log/sqrt/sin/cos. MPPI
//               draws N x H x 2 normals per step (224 000 at N = 2000, H = 56); std::normal_distribution
//               with std::mt19937_64 costs ~10 ns each, which alone would exceed the 3 ms budget.
// All three are written from the published algorithm descriptions.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>

namespace mepnav {

/// One splitmix64 step: advances `state` and returns 64 well-mixed bits.
inline std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

/// Scalar random source (splitmix64). Uniforms use 53 bits; normals are Box-Muller in double with
/// the standard library's functions (std::log and std::cos may differ in the last bit between C
/// libraries).
class Rng {
 public:
  explicit Rng(std::uint64_t seed = 0) : state_(seed) {}
  std::uint64_t next_u64() { return splitmix64(state_); }
  /// Uniform in [0, 1), 53 random bits.
  double uniform() { return static_cast<double>(next_u64() >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Integer in [0, n), n > 0.
  int index(int n) { return static_cast<int>(uniform() * n); }
  /// Standard normal (Box-Muller, the cosine branch only: simple and stateless).
  double normal() {
    const double u1 = 1.0 - uniform();  // (0, 1]
    const double u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  double normal(double mean, double stddev) { return mean + stddev * normal(); }

 private:
  std::uint64_t state_;
};

/// Mixes a seed with a stream id, so that independent parts (physics, odometry, driver, renderer,
/// experiment steps) draw from unrelated streams of one user seed.
inline std::uint64_t mix_seed(std::uint64_t seed, std::uint64_t stream) {
  Rng r(seed ^ (0xD1B54A32D192ED03ull * (stream + 1)));
  return r.next_u64();
}

/// Vectorised N(0, 1) source for the planner (see the file comment).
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
  std::uint64_t s_[4];
};

}  // namespace mepnav
