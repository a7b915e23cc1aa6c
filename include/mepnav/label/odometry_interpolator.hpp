// Odometry as a function of continuous time, the one resampler of realized states: the labeler
// samples it on its dt grid (resample_run) and the calibration at its window times (make_windows),
// so that both see the same xhat (paper Eq. 1) down to the last bit.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <vector>

#include "mepnav/log/run_log.hpp"

namespace mepnav {

/// x and y are interpolated linearly between the two odometry rows around a time. Yaw is first
/// unwrapped along the whole stream (row i adds wrap(yaw_i - yaw_{i-1}) to row i-1, which assumes
/// consecutive rows are less than pi apart in heading), interpolated linearly, then wrapped to
/// (-pi, pi], so that interpolating +3.0 and -3.0 half way gives pi, not 0. Outside the stream the
/// first or last row is held. Keeps a reference to the stream, which must outlive it and be
/// non-empty with strictly increasing t (validate_run_log).
class OdometryInterpolator {
 public:
  explicit OdometryInterpolator(const OdometryStream& odometry);

  /// The index i of the last row with t_i <= s (0 when s is before the first row): the row a
  /// forward-walking cursor stands on after advancing to s.
  std::size_t row_at_or_before(double s) const;

  /// The pose (x, y, yaw wrapped to (-pi, pi]) at time s, interpolated between rows i and i + 1.
  /// i must be row_at_or_before(s) (a cursor's index may be passed to skip the search).
  Eigen::Vector3d pose(double s, std::size_t i) const;
  Eigen::Vector3d pose(double s) const { return pose(s, row_at_or_before(s)); }

  /// The unwrapped yaw of every row (rad, continuous along the stream).
  const std::vector<double>& unwrapped_yaw() const { return yaw_unwrapped_; }

 private:
  /// values at s between rows i and i + 1 (the end value past either end).
  double linear(const std::vector<double>& values, double s, std::size_t i) const;

  const OdometryStream& odometry_;
  std::vector<double> yaw_unwrapped_;
};

}  // namespace mepnav
