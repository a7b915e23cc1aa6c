// The driver seam of the simulation loop: what a driver observes (Observation: what a robot has),
// the interface it implements, and the counts of one run.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "mepnav/sim/world.hpp"

namespace mepnav::sim {

/// Counts of one run (the CLI's one-line JSON summary).
struct RunSummary {
  std::string driver;
  double minutes = 0;          ///< simulated minutes, including reset gaps
  int goals_reached = 0;       ///< navigate: goals reached
  int goals_given = 0;         ///< navigate: goals handed out
  int goals_timed_out = 0;     ///< navigate: goals abandoned after sim.goal_time_limit
  int collisions = 0;          ///< contacts with rigid obstacles (once per contact)
  int resets = 0;              ///< stuck resets
  int boundary_contacts = 0;   ///< times the world's bounds stopped the robot
  int planner_stops = 0;       ///< navigate: control steps where the Navigator returned a stop status
  std::size_t steps = 0;       ///< control steps
  std::size_t frames = 0;      ///< camera frames
  double distance_m = 0;       ///< realized path length
  /// One line of JSON: {"minutes":..,"goals_reached":..,"collisions":..,"resets":..,...}.
  std::string to_json() const;
};

/// What a robot has at one control step, and all a driver is given: the clock, its odometry, the
/// latest camera frame and a bumper switch. Nothing of the simulator's true state.
struct Observation {
  double t = 0;                              ///< s, the control step's time
  Eigen::Vector3d odometry{0, 0, 0};         ///< (x, y, yaw) as logged: realized pose + GPS-like noise
  const cv::Mat* image = nullptr;            ///< the latest camera frame (BGR), null before the first;
                                             ///< valid only during the call
  double image_t = -1;                       ///< s, the time of that frame (-1 before the first)
  bool bumper = false;                       ///< in contact with a rigid obstacle (a bumper switch)
};

/// Decides the command once per control step from an Observation. The scripted explore driver (the
/// paper's teleoperation) is also given the world map at construction, as a human driver sees it.
class Driver {
 public:
  virtual ~Driver() = default;
  virtual std::string name() const = 0;
  /// A camera frame (BGR, t seconds) was taken. The image is only valid during the call.
  virtual void on_image(double /*t*/, const cv::Mat& /*bgr*/) {}
  /// The command (v m/s, omega rad/s) for the observation's time.
  virtual Eigen::Vector2d command(const Observation& observation) = 0;
  /// The robot was reset (the clock has jumped); observation is the one after the reset.
  virtual void on_reset(const Observation& /*observation*/) {}
  virtual void add_counts(RunSummary& /*summary*/) const {}
  /// The planner's favourites of the last command() (sim.counterfactual_favourites): up to `count`
  /// of its sampled action sequences with the highest reward, best first, each (H, 2) with row
  /// t = (v, omega) sent at step t. Empty for a driver that does not plan (the default) and when the
  /// last command was not planned (a stop or a stuck recovery).
  virtual void favourite_candidates(int /*count*/, std::vector<Eigen::Matrix<double, Eigen::Dynamic, 2>>& out) const {
    out.clear();
  }
};

/// The region a driver keeps to: regions[name] if name is not empty, else the bounds shrunk by 1 m.
Rect driver_region(const World& world, const std::string& name);

}  // namespace mepnav::sim
