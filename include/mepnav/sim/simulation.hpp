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
#include <utility>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "mepnav/config.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/sim/driver.hpp"
#include "mepnav/sim/renderer.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/robot.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav::sim {

/// The configuration a data-collection run plans with: `config` with planner.noise_std replaced by
/// sim.collection_noise_std when that is set (both entries > 0), and navigator.caution_share set to 0
/// (the collecting robot drives uncapped; docs/planner.md, "Caution"). The
/// on-policy iterations and `mepnav-sim run` collect with it (their navigate driver and the
/// counterfactual draws, which follow the collecting planner's noise unless
/// sim.counterfactual_noise_std is set); labeling, training and the course use `config`.
Config collection_config(const Config& config);

class CounterfactualRecorder;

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
  /// Called with every camera frame's time and Renderer::drawn_obstacles() right after the frame is
  /// rendered, before the driver sees it (the view-limited oracle, sim.oracle_view). Empty = none.
  using FrameObserver = std::function<void(double t, const std::vector<int>& drawn_obstacles)>;
  void set_frame_observer(FrameObserver observer) { frame_observer_ = std::move(observer); }

  /// What the driver sees at the current time: time, odometry, the latest frame and the bumper.
  Observation observation() const;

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
  FrameObserver frame_observer_;
  // Logging.
  bool logging_ = false;
  std::filesystem::path out_dir_, tmp_dir_;
  std::string notes_yaml_;
  RunLog log_;
};

}  // namespace mepnav::sim
