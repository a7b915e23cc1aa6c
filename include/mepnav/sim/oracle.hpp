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
#pragma once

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
  void attach(const SimRobot* robot) { robot_ = robot; }

  int horizon() const override { return horizon_; }
  int history_frames() const override { return history_frames_; }
  void set_image_history(const std::vector<cv::Mat>& frames) override;
  /// v, omega: (N, H) as ErrorPredictor::predict; tau: (N) metres. NaN for every sequence if no
  /// robot is attached (the planner then scores them as it scores a broken network: nothing is
  /// thrown into the control loop).
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override;

 private:
  const SimRobot* robot_;
  ModelErrorLabeler labeler_;
  DubinsModeld canonical_;
  int horizon_, history_frames_;
  DubinsModeld::Controls controls_;
  DubinsModeld::States states_, realized_;
  Eigen::VectorXd deviations_;
};

}  // namespace mepnav::sim
