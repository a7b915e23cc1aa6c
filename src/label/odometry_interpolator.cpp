#include "mepnav/label/odometry_interpolator.hpp"

#include <algorithm>

#include "mepnav/model/angles.hpp"

namespace mepnav {

OdometryInterpolator::OdometryInterpolator(const OdometryStream& odometry)
    : odometry_(odometry), yaw_unwrapped_(odometry.size()) {
  if (odometry.size() == 0) return;
  yaw_unwrapped_[0] = odometry.yaw[0];
  for (std::size_t i = 1; i < odometry.size(); ++i) {
    yaw_unwrapped_[i] = yaw_unwrapped_[i - 1] + wrap_angle_fast(odometry.yaw[i] - odometry.yaw[i - 1]);
  }
}

std::size_t OdometryInterpolator::row_at_or_before(double s) const {
  const std::vector<double>& t = odometry_.t;
  const auto after = std::upper_bound(t.begin(), t.end(), s);
  return after == t.begin() ? 0 : static_cast<std::size_t>(after - t.begin()) - 1;
}

double OdometryInterpolator::linear(const std::vector<double>& values, double s, std::size_t i) const {
  const std::vector<double>& t = odometry_.t;
  if (s <= t[i] || i + 1 >= t.size()) return values[i];
  const double t0 = t[i], t1 = t[i + 1];
  if (s >= t1) return values[i + 1];
  const double a = (s - t0) / (t1 - t0);
  return values[i] + a * (values[i + 1] - values[i]);
}

Eigen::Vector3d OdometryInterpolator::pose(double s, std::size_t i) const {
  return {linear(odometry_.x, s, i), linear(odometry_.y, s, i), wrap_angle_fast(linear(yaw_unwrapped_, s, i))};
}

}  // namespace mepnav
