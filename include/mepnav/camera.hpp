// The robot's forward pinhole camera (paper: a RealSense D435i colour stream, 69 degrees horizontal
// field of view). Used by the simulator to render frames (ray()) and by the planner to draw sampled
// trajectories over camera frames (project()), so both agree on one model.
//
// Frames and conventions
//   world   REP-103 planar world: x, y on the ground, z up; a robot pose is (x, y, yaw) with yaw
//           counter-clockwise from the world x axis (the run-log odometry convention).
//   robot   REP-103 body frame: x forward, y left, z up, origin on the ground under the robot's
//           reference point (the pose).
//   camera  optical centre at (mount_forward, 0, mount_height) in the robot frame; the optical axis
//           is the robot's x axis pitched DOWN by pitch_deg; no roll, no yaw offset. Optical frame
//           axes: x_c right, y_c down, z_c forward (OpenCV), so in the robot frame
//             forward = ( cos p, 0, -sin p),  right = (0, -1, 0),  down = (-sin p, 0, -cos p).
//   pixel   (u, v) = (column, row), OpenCV convention: the centre of pixel (c, r) is at u = c, v = r,
//           the image spans u in [-0.5, width - 0.5], v in [-0.5, height - 0.5].
//           u = fx x_c / z_c + cx,  v = fy y_c / z_c + cy.
//   intrinsics  fx = fy = (width / 2) / tan(hfov / 2) unless given (square pixels); cx = (width - 1) / 2,
//           cy = (height - 1) / 2 unless given (a configured 0 means "derive").
#pragma once

#include <Eigen/Core>

#include "mepnav/config.hpp"

namespace mepnav {

class PinholeCamera {
 public:
  using Vector2 = Eigen::Vector2d;  ///< pixel (u, v)
  using Vector3 = Eigen::Vector3d;  ///< a robot pose (x, y, yaw), a world point or a direction

  PinholeCamera() : PinholeCamera(CameraOptions{}) {}
  /// Throws mepnav::Error if the options fail check(CameraOptions).
  explicit PinholeCamera(const CameraOptions& options);

  int width() const { return width_; }
  int height() const { return height_; }
  double fx() const { return fx_; }
  double fy() const { return fy_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  double pitch() const { return pitch_; }          ///< radians, downward positive
  double mount_height() const { return height_m_; }
  double mount_forward() const { return forward_m_; }
  double hfov() const;                               ///< radians, from the intrinsics
  /// K = [fx 0 cx; 0 fy cy; 0 0 1].
  Eigen::Matrix3d intrinsics() const;

  /// The optical centre in the world for a robot pose (x, y, yaw).
  Vector3 position(const Vector3& robot_pose) const;
  /// Columns are the optical axes (right, down, forward) expressed in the world frame, i.e. the
  /// rotation world <- optical.
  Eigen::Matrix3d rotation(const Vector3& robot_pose) const;

  /// Projects a world point for a robot pose. Returns false (pixel untouched) if the point is not
  /// strictly in front of the camera (z_c <= 1e-6 m); true otherwise, even when the pixel falls
  /// outside the image (check with in_image()) so that overlays can clip lines themselves.
  bool project(const Vector3& robot_pose, const Vector3& world_point, Vector2& pixel) const;
  /// Unit direction, in the ROBOT frame, of the ray through pixel (u, v).
  Vector3 ray_robot(double u, double v) const;
  /// Unit direction, in the WORLD frame, of the ray through pixel (u, v) for a robot pose; the ray
  /// starts at position(robot_pose). project(pose, position(pose) + s * ray(pose, u, v)) == (u, v)
  /// for every s > 0.
  Vector3 ray(const Vector3& robot_pose, double u, double v) const;
  /// True if the pixel lies inside the image area.
  bool in_image(const Vector2& pixel) const;

 private:
  int width_ = 0, height_ = 0;
  double fx_ = 0, fy_ = 0, cx_ = 0, cy_ = 0;
  double pitch_ = 0, height_m_ = 0, forward_m_ = 0;
  Vector3 forward_, right_, down_;  ///< optical axes in the robot frame
};

}  // namespace mepnav
