// The oracle error predictor: the model error tau of each candidate sequence computed by the
// simulator itself instead of predicted by the network. For every sequence it steps a noise-free
// copy of the simulated robot (SimRobot::noise_free_probe: true pose, lag state, pending delayed
// commands; terrain speed factors, slip and obstacles; no random draws) and compares with the
// canonical rollout of the same commands from the same pose, with the labeler's state error
// (paper Eq. 1-2): tau = max_j || x_j - x^_j ||.
//
// What it is for: an upper bound. `mepnav-sim course --method oracle` plans with the paper's reward
// (Eq. 6) and a perfect, noise-free tau; if the oracle fails a course, no network trained on this
// simulator's labels can be expected to pass it with the same planner, and the limit is the
// planner, the reward or the world, not the learning (docs/results.md).
//
// It ignores the images (set_image_history only checks the count), so it sees through grass and
// around corners. Cost: N * H physics steps per control step (about 1 ms for 128 x 20 near a few
// obstacles); not for the robot, there is no oracle outside the simulator.
//
// The view-limited oracle (sim.oracle_view: frames or seen; mepnav's, not the paper's): the same
// exact tau, but the probe is stopped only by the rigid obstacles the camera has shown, so that the
// arm measures what a perfect predictor of what the images show could do. `frames`: the obstacles
// drawn in at least one pixel of the frames the network's history would hold (label.history_frames
// frames, the nearest to t - k label.history_spacing model.dt within navigator.max_image_age, as
// Navigator selects them); `seen`: drawn in any frame since the oracle was made. Obstacles not shown
// are driven through as if absent; terrain and the bounds stay exact. It learns the frames from
// observe_frame (Simulation::set_frame_observer hands it every rendered frame's
// Renderer::drawn_obstacles) and the time from the clock given to attach().
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <utility>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/sim/robot.hpp"

namespace mepnav::sim {

class OraclePredictor : public ErrorPredictor {
 public:
  /// robot: the simulated robot whose state the predictions start from; must outlive the oracle
  /// (attach() may set it later, before the first predict()). Throws mepnav::Error if config fails
  /// the labeler's checks.
  OraclePredictor(const Config& config, const SimRobot* robot = nullptr);
  /// clock: the simulated time (s) at which the history is set; only the view-limited modes use it
  /// (empty: the newest observed frame's time).
  void attach(const SimRobot* robot, std::function<double()> clock = {});
  OracleView view() const { return view_; }
  /// A rendered frame at time t (s) showed these obstacles (indices into the attached robot's
  /// World::obstacles()). Ignored in the exact mode; out-of-range indices are ignored.
  void observe_frame(double t, const std::vector<int>& drawn_obstacles);
  /// The flags the probes use (one per obstacle; 1 = known), as set by the last
  /// set_image_history; empty in the exact mode. For tests and diagnostics.
  const std::vector<std::uint8_t>& known_obstacles() const { return known_; }

  int horizon() const override { return horizon_; }
  int history_frames() const override { return history_frames_; }
  void set_image_history(const std::vector<cv::Mat>& frames) override;
  /// v, omega: (N, H) as ErrorPredictor::predict; tau: (N) metres. NaN for every sequence if no
  /// robot is attached (the planner then scores them as it scores a broken network: nothing is
  /// thrown into the control loop).
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override;

 private:
  const SimRobot* robot_;
  std::function<double()> clock_;
  OracleView view_;
  double frame_spacing_, frame_tolerance_;  // s: label.history_spacing model.dt, navigator.max_image_age
  std::deque<std::pair<double, std::vector<int>>> frames_;  // frames mode: recent (t, drawn obstacles)
  // Per obstacle of the attached robot's world: known to the probes (frames, seen; sized by attach,
  // empty in the exact mode or without a robot).
  std::vector<std::uint8_t> known_;
  void mark_known(const std::vector<int>& obstacles);  // sets known_ for the in-range indices
  ModelErrorLabeler labeler_;
  DubinsModeld canonical_;
  int horizon_, history_frames_;
  DubinsModeld::Controls controls_;
  DubinsModeld::States states_, realized_;
  Eigen::VectorXd deviations_;
};

}  // namespace mepnav::sim
