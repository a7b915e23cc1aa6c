// The simulator's random source: splitmix64 (Steele, Lea, Flood 2014, written from the published
// algorithm), with uniforms and Box-Muller normals computed in double with the standard library's
// functions, so that the same seed gives the same world, run and image on any thread count and on any
// machine with the same compiler and C library (std:: distributions are implementation-defined;
// these are not; std::log and std::cos may differ in the last bit between C libraries).
#pragma once

#include <cmath>
#include <cstdint>

namespace mepnav::sim {

class Rng {
 public:
  explicit Rng(std::uint64_t seed = 0) : state_(seed) {}
  std::uint64_t next_u64() {
    std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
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

/// Mixes a seed with a stream id, so that independent parts of the simulator (physics, odometry,
/// driver, renderer) draw from unrelated streams of one user seed.
inline std::uint64_t mix_seed(std::uint64_t seed, std::uint64_t stream) {
  Rng r(seed ^ (0xD1B54A32D192ED03ull * (stream + 1)));
  return r.next_u64();
}

}  // namespace mepnav::sim
