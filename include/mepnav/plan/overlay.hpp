// Pictures of one planning step, like the paper's Fig. 7: the current camera image with the sampled
// trajectories (red) and the chosen one (blue) projected onto the ground plane through the camera
// model, beside a top-down plot of the same trajectories in the robot's frame.
#pragma once

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "mepnav/camera.hpp"

namespace mepnav {

struct PlanPicture {
  Eigen::Vector3d start = Eigen::Vector3d::Zero();  ///< world pose (x, y, yaw) the plan starts from
  Eigen::Vector2d goal = Eigen::Vector2d::Zero();   ///< world goal
  /// (N, H + 1) sampled rollouts, positions relative to start (RolloutView's local frame).
  const Eigen::ArrayXXf* sample_x = nullptr;
  const Eigen::ArrayXXf* sample_y = nullptr;
  /// (N) normalised MPPI weights or null; with weights the red lines of heavy samples are drawn darker.
  const Eigen::ArrayXf* weights = nullptr;
  /// (1, H + 1) rollout of the chosen (mean) sequence, same frame.
  const Eigen::ArrayXXf* chosen_x = nullptr;
  const Eigen::ArrayXXf* chosen_y = nullptr;
};

/// Draws the two panels side by side, each panel_height pixels high: left the camera image (scaled up,
/// any size and 1/3/4 channels, 8 bit; a grey placeholder if empty) with the trajectories projected on
/// the ground (z = 0), right a top-down view with the robot at the bottom centre, heading up, 1 m grid,
/// the camera's field of view and the goal (on the border when it lies outside). Returns 8-bit BGR.
cv::Mat draw_plan_picture(const cv::Mat& camera_image, const PinholeCamera& camera, const PlanPicture& plan,
                          int panel_height = 384);

/// Same from a planner (MppiPlanner or anything with its accessors), after plan().
template <class Planner>
cv::Mat draw_plan_picture(const cv::Mat& camera_image, const PinholeCamera& camera, const Planner& planner,
                          const Eigen::Vector3d& start, const Eigen::Vector2d& goal, int panel_height = 384) {
  PlanPicture p;
  p.start = start;
  p.goal = goal;
  p.sample_x = &planner.rollout_x();
  p.sample_y = &planner.rollout_y();
  p.weights = &planner.weights();
  p.chosen_x = &planner.mean_rollout_x();
  p.chosen_y = &planner.mean_rollout_y();
  return draw_plan_picture(camera_image, camera, p, panel_height);
}

}  // namespace mepnav
