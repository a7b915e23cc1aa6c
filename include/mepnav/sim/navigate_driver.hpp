// The navigate driver: the Navigator (the robot's own control loop) driving to random goals, the
// on-policy data collection of the paper ("Dataset Collection").
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/driver.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav {
class Navigator;
}

namespace mepnav::sim {

/// The Navigator (MPPI + the error predictor, or goal-only without one) driving to random goals in
/// a region: a new goal on arrival (navigator.goal_radius, on odometry) or after sim.goal_time_limit.
class NavigateDriver : public Driver {
 public:
  /// predictor may be null (goal reward only). Throws mepnav::Error as Navigator does.
  NavigateDriver(const World& world, const Rect& region, const Config& config,
                 std::unique_ptr<ErrorPredictor> predictor, std::uint64_t seed);
  ~NavigateDriver() override;
  std::string name() const override { return "navigate"; }
  void on_image(double t, const cv::Mat& bgr) override;
  Eigen::Vector2d command(const Observation& obs) override;
  void on_reset(const Observation& obs) override;
  void add_counts(RunSummary& summary) const override;
  /// The planner's highest-reward samples of the last command, when it was planned (Driver).
  void favourite_candidates(int count, std::vector<Eigen::Matrix<double, Eigen::Dynamic, 2>>& out) const override;
  const Eigen::Vector2d& goal() const { return goal_; }
  Navigator& navigator() { return *navigator_; }

 private:
  void new_goal(const Observation& obs);
  const World& world_;
  Rect region_;
  Config config_;
  std::unique_ptr<Navigator> navigator_;
  Rng rng_;
  Eigen::Vector2d goal_{0, 0};
  double goal_deadline_ = -1;
  bool planned_ = false;  ///< the last command came from planner_.plan (its samples are current)
  int reached_ = 0, given_ = 0, timed_out_ = 0, stops_ = 0;
};

}  // namespace mepnav::sim
