// The command a robot actually applies during one model step. A robot holds each command it
// receives until the next one arrives (zero-order hold), and it applies that signal continuously,
// delayed by d. The canonical model (Eq. 7) takes one command per step of dt, so the command that
// matches the robot over the step [t_k, t_k + dt) is the time average of the held signal over
// [t_k - d, t_k - d + dt). Sampling the signal at t_k - d instead makes a fitted delay absorb half a
// step (issue 14: a 0.13 s robot delay calibrated as 0.104 s). docs/calibration.md, "Commands within
// a step".
#pragma once

#include <algorithm>
#include <cstddef>
#include <vector>

namespace mepnav {

namespace detail {
inline double held_command_value(double x) { return x; }
template <class T>
double held_command_value(const T& x) {
  return held_command_value(x.a);  // a Ceres Jet (possibly nested): its scalar part
}
}  // namespace detail

/// Time average of the held command signal over [s, s + width), width > 0. t: strictly increasing
/// send times, n = t.size() >= 1; a, b: the two command components (e.g. v, omega), sample i acting
/// on [t[i], t[i + 1]); before t[0] the first sample and after t[n - 1] the last one is held.
/// Boundaries closer than `slack` to a send time snap to it, so a window that lies in one hold
/// interval up to rounding returns that sample's value exactly (simulated runs, whose commands sit
/// on the grid, resample bit for bit as with plain hold). T may be a Ceres Jet: the average is
/// piecewise linear in s, with slope (value at s + width - value at s) / width.
template <class T>
void average_held_command(const std::vector<double>& t, const std::vector<double>& a, const std::vector<double>& b,
                          const T& s, double width, double slack, T& a_avg, T& b_avg) {
  const double s0 = detail::held_command_value(s);
  const double e0 = s0 + width;
  // i: the sample acting at s (the last one sent at or before s + slack; 0 before the stream), j:
  // the one acting just before s + width (sent at or before s + width - slack).
  auto acting = [&](double q) -> std::size_t {
    const auto it = std::upper_bound(t.begin(), t.end(), q);
    return it == t.begin() ? 0 : static_cast<std::size_t>(it - t.begin()) - 1;
  };
  const std::size_t i = acting(s0 + slack), j = std::max(i, acting(e0 - slack));
  if (i == j) {
    a_avg = T(a[i]);
    b_avg = T(b[i]);
    return;
  }
  const T end = s + width;
  // First piece: from s to the next send time; middle pieces whole; last piece to s + width.
  T ia = T(a[i]) * (T(t[i + 1]) - s), ib = T(b[i]) * (T(t[i + 1]) - s);
  for (std::size_t m = i + 1; m < j; ++m) {
    const double span = t[m + 1] - t[m];
    ia += T(a[m] * span);
    ib += T(b[m] * span);
  }
  ia += T(a[j]) * (end - T(t[j]));
  ib += T(b[j]) * (end - T(t[j]));
  a_avg = ia / width;
  b_avg = ib / width;
}

}  // namespace mepnav
