// The simulated robot's physics: the canonical model's motion (paper Eq. 7, with the calibrated
// gains, delay and lags of `model:`) plus what the canonical model does not know, which is exactly
// the model error the network learns to predict:
//   - terrain under the robot: speed factor, extra yaw-rate noise, slip (lost yaw rate, lateral drift);
//   - Gaussian actuation noise on the realized speed and yaw rate;
//   - rigid obstacles stop the robot at contact (the robot is a box, sim.robot_length x robot_width);
//   - the world's bounds are a wall (counted separately from collisions: nothing is drawn there);
//   - stuck for sim.stuck_time while commanded to move: reset to a free pose nearby (the paper's
//     human reset).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <deque>

#include "mepnav/config.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav::sim {

/// What happened during one control step.
struct StepEvents {
  bool blocked = false;        ///< some substep was stopped by an obstacle or the bounds
  bool new_collision = false;  ///< a new contact with a rigid obstacle began (counted once per contact)
  bool boundary = false;       ///< the bounds stopped the robot
  bool reset = false;          ///< the robot was stuck and has been reset to a new pose
  int terrain = 0;             ///< terrain type under the robot at the end of the step
};

class SimRobot {
 public:
  /// The world must outlive the robot. Throws mepnav::Error if the options fail their checks.
  SimRobot(const World& world, const ModelOptions& model, const SimOptions& options, std::uint64_t seed);

  /// Places the robot (no collision check) and clears lag, delay, contact and stuck state.
  void set_pose(const Eigen::Vector3d& pose);
  /// The realized (true) pose (x, y, yaw); yaw is continuous (not wrapped).
  const Eigen::Vector3d& pose() const { return pose_; }

  /// Advances one model.dt holding the command (v m/s, omega rad/s; clipped to the model limits,
  /// reverse allowed). Runs round(dt / sim.physics_dt) substeps.
  StepEvents step(double v, double omega);

  int collisions() const { return collisions_; }
  int resets() const { return resets_; }
  int boundary_contacts() const { return boundary_contacts_; }
  bool in_contact() const { return in_contact_; }
  double distance_travelled() const { return distance_; }

  /// Moves the robot to a free pose near its current one (random direction, growing radius,
  /// sim.reset_clearance from every obstacle, inside the bounds) and counts a reset. Returns false
  /// (pose unchanged, still counted) if no free pose was found within 20 m.
  bool reset_nearby();

  /// A copy of this robot, in its current state (pose, lag rates, pending delayed commands,
  /// contact), with the noise switched off and no stuck resets: stepping it answers "where would
  /// this command sequence take the robot from here", the realized trajectory of the model error
  /// without its random part. Used by the oracle predictor (sim/oracle.hpp).
  /// lateral_offset: m, the probe starts this far to the robot's left (negative: right), same yaw
  /// and internal state, with no collision check (a shifted pose inside an obstacle is blocked at
  /// its first substep); the path-smoothed counterfactual labels use it (sim/counterfactual.hpp).
  /// obstacle_margin: m, the probe is stopped by the rigid obstacles as if each were inflated by
  /// min(obstacle_margin, c), c = the clearance the probe's box starts with (ten bisection halvings
  /// of the margin; 0 if it starts in contact), so that a probe that starts closer than the margin can
  /// still move away; the bounds are not inflated (sim.counterfactual_margin).
  /// known_obstacles: null (every obstacle stops the probe), or one flag per World::obstacles()
  /// entry that the caller keeps alive as long as the probe: only flagged obstacles stop it (the
  /// view-limited oracle, sim.oracle_view; the others are driven through as if absent).
  SimRobot noise_free_probe(double lateral_offset = 0.0, double obstacle_margin = 0.0,
                            const std::uint8_t* known_obstacles = nullptr) const;
  const World& world() const { return world_; }

 private:
  bool free(const Eigen::Vector3d& p) const;

  const World& world_;
  ModelOptions model_;
  SimOptions options_;
  Rng rng_;
  Eigen::Vector3d pose_{0, 0, 0};
  double rate_v_ = 0, rate_omega_ = 0;  // lag state: realized rates before terrain effects
  std::deque<Eigen::Vector2d> delay_queue_;
  int delay_steps_ = 0, substeps_ = 1;
  bool in_contact_ = false;
  int collisions_ = 0, resets_ = 0, boundary_contacts_ = 0;
  bool at_boundary_ = false;
  bool noise_free_ = false;  // probe: no noise draws, no stuck resets
  double obstacle_margin_ = 0.0;  // probe: m the obstacles are inflated by (noise_free_probe)
  const std::uint8_t* known_obstacles_ = nullptr;  // probe: only these obstacles count (noise_free_probe)
  double distance_ = 0;
  // Stuck detection: the last stuck_time of (position, |commanded v|), one entry per step.
  std::deque<Eigen::Vector3d> window_;
};

}  // namespace mepnav::sim
