#include "mepnav/camera.hpp"

#include <cmath>

#include "mepnav/error.hpp"

namespace mepnav {

namespace {
constexpr double kPi = 3.14159265358979323846;
}

PinholeCamera::PinholeCamera(const CameraOptions& o) {
  const auto problems = check(o);
  if (!problems.empty()) throw Error({"", 0, 0, problems.front().first}, problems.front().second);
  width_ = o.image_width;
  height_ = o.image_height;
  const double hfov = o.hfov_deg * kPi / 180.0;
  fx_ = o.fx > 0 ? o.fx : (0.5 * width_) / std::tan(0.5 * hfov);
  fy_ = o.fy > 0 ? o.fy : fx_;
  cx_ = o.cx > 0 ? o.cx : 0.5 * (width_ - 1);
  cy_ = o.cy > 0 ? o.cy : 0.5 * (height_ - 1);
  pitch_ = o.pitch_deg * kPi / 180.0;
  height_m_ = o.mount_height;
  forward_m_ = o.mount_forward;
  const double c = std::cos(pitch_), s = std::sin(pitch_);
  forward_ = Vector3(c, 0, -s);
  right_ = Vector3(0, -1, 0);
  down_ = Vector3(-s, 0, -c);
}

double PinholeCamera::hfov() const { return 2.0 * std::atan(0.5 * width_ / fx_); }

Eigen::Matrix3d PinholeCamera::intrinsics() const {
  Eigen::Matrix3d k;
  k << fx_, 0, cx_, 0, fy_, cy_, 0, 0, 1;
  return k;
}

PinholeCamera::Vector3 PinholeCamera::position(const Vector3& pose) const {
  return Vector3(pose(0) + forward_m_ * std::cos(pose(2)), pose(1) + forward_m_ * std::sin(pose(2)), height_m_);
}

Eigen::Matrix3d PinholeCamera::rotation(const Vector3& pose) const {
  const double c = std::cos(pose(2)), s = std::sin(pose(2));
  Eigen::Matrix3d r_world_robot;
  r_world_robot << c, -s, 0, s, c, 0, 0, 0, 1;
  Eigen::Matrix3d r_robot_optical;
  r_robot_optical.col(0) = right_;
  r_robot_optical.col(1) = down_;
  r_robot_optical.col(2) = forward_;
  return r_world_robot * r_robot_optical;
}

bool PinholeCamera::project(const Vector3& pose, const Vector3& p, Vector2& pixel) const {
  const double c = std::cos(pose(2)), s = std::sin(pose(2));
  const Vector3 o = position(pose);
  const Vector3 d_world = p - o;
  // World -> robot axes (rotate by -yaw), then onto the optical axes.
  const Vector3 d(c * d_world(0) + s * d_world(1), -s * d_world(0) + c * d_world(1), d_world(2));
  const double zc = forward_.dot(d);
  if (!(zc > 1e-6)) return false;
  pixel(0) = fx_ * right_.dot(d) / zc + cx_;
  pixel(1) = fy_ * down_.dot(d) / zc + cy_;
  return true;
}

PinholeCamera::Vector3 PinholeCamera::ray_robot(double u, double v) const {
  const Vector3 d = forward_ + ((u - cx_) / fx_) * right_ + ((v - cy_) / fy_) * down_;
  return d.normalized();
}

PinholeCamera::Vector3 PinholeCamera::ray(const Vector3& pose, double u, double v) const {
  const Vector3 d = ray_robot(u, v);
  const double c = std::cos(pose(2)), s = std::sin(pose(2));
  return Vector3(c * d(0) - s * d(1), s * d(0) + c * d(1), d(2));
}

bool PinholeCamera::in_image(const Vector2& px) const {
  return px(0) >= -0.5 && px(0) <= width_ - 0.5 && px(1) >= -0.5 && px(1) <= height_ - 0.5;
}

}  // namespace mepnav
