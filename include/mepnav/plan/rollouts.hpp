// What a reward term sees: the N sampled control sequences of one MPPI iteration and their canonical
// rollouts, all at once (the batch is the fast dimension, as in DubinsModel::rollout_batch).
#pragma once

#include <Eigen/Core>

namespace mepnav {

/// Positions are in a frame centred on the start position (origin), axes parallel to the world
/// frame: world = origin + local. The planner works this way so that float keeps millimetres even
/// with large world coordinates (UTM, RTK-GPS); yaw is the absolute world yaw.
struct RolloutView {
  Eigen::Vector2d origin;  ///< world position of the start state (double precision)
  Eigen::Vector2f goal;    ///< goal in the local frame (goal_world - origin)
  float dt = 0.1f;         ///< s, the model's time step
  /// (N, H): element (i, t) = command t of sample i (clipped to the limits). Column-major.
  const Eigen::ArrayXXf* v = nullptr;
  const Eigen::ArrayXXf* omega = nullptr;
  /// (N, H + 1): element (i, t) = state t of sample i; column 0 is the start for every sample.
  /// x, y local metres; yaw world radians (not wrapped).
  const Eigen::ArrayXXf* x = nullptr;
  const Eigen::ArrayXXf* y = nullptr;
  const Eigen::ArrayXXf* yaw = nullptr;

  Eigen::Index samples() const { return v->rows(); }
  Eigen::Index horizon() const { return v->cols(); }
};

}  // namespace mepnav
