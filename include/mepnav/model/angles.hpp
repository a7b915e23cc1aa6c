// Angle helpers shared by the model, labeler, planner and simulator.
#pragma once

#include <cmath>

namespace mepnav {

inline constexpr double kPi = 3.14159265358979323846;

/// Wraps an angle to (-pi, pi]. Templated so that it works for float, double and Ceres Jets
/// (for Jets, the derivative passes through unchanged: wrapping subtracts a constant).
template <class Scalar>
Scalar wrap_angle(const Scalar& a) {
  using std::atan2;
  using std::cos;
  using std::sin;
  return atan2(sin(a), cos(a));
}

/// Wraps to (-pi, pi] for plain doubles without trig, exact for in-range inputs.
inline double wrap_angle_fast(double a) {
  if (a > -kPi && a <= kPi) return a;
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a <= 0.0) a += 2.0 * kPi;
  return a - kPi;
}

}  // namespace mepnav
