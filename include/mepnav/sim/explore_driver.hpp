// The scripted explore driver: the simulator's stand-in for the paper's teleoperated data collection.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>

#include "mepnav/config.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/driver.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav::sim {

/// Scripted random driving, the stand-in for the paper's teleoperation: segments of 1-4 s of random
/// wandering, full-speed straights, slow turns, or steering at a random obstacle or grass patch
/// (half of the runs at an obstacle swerve away to a random side 0.6-2.5 m before reaching it);
/// after hitting something it keeps pushing for 0.5-4 s (long pushes end in a stuck reset), then
/// backs off. Outside its region it steers back to the region's centre.
class ExploreDriver : public Driver {
 public:
  /// swerve_fraction: the share of runs at an obstacle that swerve away before reaching it.
  ExploreDriver(const World& world, const Rect& region, const ModelOptions& model, std::uint64_t seed,
                double swerve_fraction = 0.5);
  std::string name() const override { return "explore"; }
  Eigen::Vector2d command(const Observation& obs) override;
  void on_reset(const Observation& obs) override;

 private:
  void new_segment(const Observation& obs);
  const World& world_;
  Rect region_;
  ModelOptions model_;
  Rng rng_;
  enum class Mode { kWander, kTarget, kPush, kBackOff } mode_ = Mode::kWander;
  double segment_end_ = -1;
  Eigen::Vector2d u_{0, 0};
  Eigen::Vector2d target_{0, 0};
  // Swerving runs at an obstacle: turn away once the robot's front is this close to its centre.
  Eigen::Vector2d swerve_center_{0, 0};
  double swerve_clearance_ = -1;  // m; < 0: no swerve in this segment
  double swerve_fraction_ = 0.5;
  static constexpr double kHalfLength = 0.5;  // m, reference point to the front (Husky)
};

}  // namespace mepnav::sim
