// The simulation loop: a world, a robot, a camera and a driver, stepping at model.dt and writing the
// run-log format (docs/data-format.md) that a real robot would, so that simulated data is labeled
// and trained on by the same code as real data (issue 5, section 3).
//
// Timing, per control step k at t_k = t_0 + k dt:
//   1. odometry row (t_k, realized pose + GPS-like noise);
//   2. a camera frame at t_k when one is due (sim.camera_rate), rendered at the realized pose;
//   3. the driver's command u_k from what it observes (odometry, frames), logged as (t_k, v, omega);
//   4. the robot moves for dt under u_k, so odometry at t_{k+1} is the result of u_k (paper Eq. 7's
//      indexing, which the labeler assumes).
// A reset (robot stuck) jumps the clock forward by sim.reset_gap with nothing logged, so that the
// log has a gap longer than label.max_gap and no labeled window spans the jump.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "mepnav/config.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/sim/renderer.hpp"
#include "mepnav/sim/rng.hpp"
#include "mepnav/sim/robot.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav {
class Navigator;
}

namespace mepnav::sim {

class Simulation;
class CounterfactualRecorder;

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

/// Decides the command once per control step. Drivers see what a robot would: noisy odometry and
/// camera frames; the scripted explore driver also peeks at the world to aim at obstacles and grass.
class Driver {
 public:
  virtual ~Driver() = default;
  virtual std::string name() const = 0;
  /// A camera frame (BGR, t seconds) was taken. The image is only valid during the call.
  virtual void on_image(double /*t*/, const cv::Mat& /*bgr*/) {}
  /// The command (v m/s, omega rad/s) for time sim.time() given the odometry sim.odometry().
  virtual Eigen::Vector2d command(Simulation& sim) = 0;
  /// The robot was reset (the clock has jumped).
  virtual void on_reset(Simulation& /*sim*/) {}
  virtual void add_counts(RunSummary& /*summary*/) const {}
};

class Simulation {
 public:
  /// Throws mepnav::Error if config fails check(). The world must outlive the simulation.
  Simulation(const World& world, const Config& config, std::uint64_t seed);
  ~Simulation();

  /// Starts logging into out_dir: everything is written into a sibling temporary directory that
  /// finish_log() renames onto out_dir. out_dir must not exist, be empty, or be an earlier run
  /// (it has a run.yaml); anything else is refused (mepnav::Error) rather than deleted.
  void start_log(const std::filesystem::path& out_dir, const std::string& notes_yaml = "");
  /// Writes the CSVs and run.yaml (write_run_log), counterfactuals.csv when a recorder with K > 0
  /// is set, and moves the run into place.
  void finish_log(const RunSummary& summary);
  /// Counterfactual labels (sim/counterfactual.hpp): step() hands the recorder every control step's
  /// true state and command before the robot moves. Not owned; null (the default) = none.
  void set_counterfactual_recorder(CounterfactualRecorder* recorder) { counterfactuals_ = recorder; }

  /// Runs the driver for `minutes` of simulated time. progress: called about every simulated minute
  /// (may be empty).
  RunSummary run(Driver& driver, double minutes, const std::function<void(const RunSummary&)>& progress = {});
  /// One control step (see the file comment). Returns the robot's events.
  StepEvents step(Driver& driver);

  double time() const { return t_; }
  const World& world() const { return world_; }
  const Config& config() const { return config_; }
  const SimRobot& robot() const { return robot_; }
  SimRobot& robot() { return robot_; }
  Renderer& renderer() { return renderer_; }
  /// The realized (true) pose.
  const Eigen::Vector3d& pose() const { return robot_.pose(); }
  /// The latest odometry reading (realized pose + noise), as logged.
  const Eigen::Vector3d& odometry() const { return odometry_; }
  /// The latest camera frame (BGR), empty before the first.
  const cv::Mat& last_image() const { return image_; }
  double last_image_time() const { return image_t_; }
  const RunLog& log() const { return log_; }
  std::uint64_t seed() const { return seed_; }

 private:
  const World& world_;
  Config config_;
  std::uint64_t seed_;
  SimRobot robot_;
  Renderer renderer_;
  Rng odometry_rng_;
  double t_ = 0;
  double gaps_ = 0;  // total reset gaps so far
  double next_image_t_ = 0;
  Eigen::Vector3d odometry_{0, 0, 0};
  cv::Mat image_;
  double image_t_ = -1;
  std::size_t steps_ = 0, frames_ = 0;
  CounterfactualRecorder* counterfactuals_ = nullptr;
  // Logging.
  bool logging_ = false;
  std::filesystem::path out_dir_, tmp_dir_;
  std::string notes_yaml_;
  RunLog log_;
};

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
  Eigen::Vector2d command(Simulation& sim) override;
  void on_reset(Simulation& sim) override;

 private:
  void new_segment(Simulation& sim);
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
  Eigen::Vector2d command(Simulation& sim) override;
  void on_reset(Simulation& sim) override;
  void add_counts(RunSummary& summary) const override;
  const Eigen::Vector2d& goal() const { return goal_; }
  Navigator& navigator() { return *navigator_; }

 private:
  void new_goal(Simulation& sim);
  const World& world_;
  Rect region_;
  Config config_;
  std::unique_ptr<Navigator> navigator_;
  Rng rng_;
  Eigen::Vector2d goal_{0, 0};
  double goal_deadline_ = -1;
  int reached_ = 0, given_ = 0, timed_out_ = 0, stops_ = 0;
};

/// The region a driver keeps to: regions[name] if name is not empty, else the bounds shrunk by 1 m.
Rect driver_region(const World& world, const std::string& name);

}  // namespace mepnav::sim
