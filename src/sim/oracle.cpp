#include "mepnav/sim/oracle.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <string>

#include "mepnav/error.hpp"

namespace mepnav::sim {

OraclePredictor::OraclePredictor(const Config& config, const SimRobot* robot)
    : robot_(robot),
      labeler_(config.model, config.label),
      canonical_(config.model),
      horizon_(config.label.horizon),
      history_frames_(config.label.history_frames) {}

void OraclePredictor::set_image_history(const std::vector<cv::Mat>& frames) {
  if (static_cast<int>(frames.size()) != history_frames_)
    throw Error("the oracle expects " + std::to_string(history_frames_) + " images per history, got " +
                std::to_string(frames.size()));
}

void OraclePredictor::predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) {
  const Eigen::Index n = v.rows(), h = v.cols();
  tau.resize(n);
  if (!robot_) {
    tau.setConstant(std::numeric_limits<float>::quiet_NaN());
    return;
  }
  controls_.resize(h, 2);
  for (Eigen::Index i = 0; i < n; ++i) {
    SimRobot probe = robot_->noise_free_probe();
    const Eigen::Vector3d x0 = probe.pose();
    for (Eigen::Index t = 0; t < h; ++t) controls_.row(t) << double(v(i, t)), double(omega(i, t));
    // The canonical trajectory the planner's goal reward also uses (lags from the first command's
    // steady state, as the labeler does).
    canonical_.rollout(x0, controls_, states_);
    double worst = 0;
    for (Eigen::Index t = 0; t < h; ++t) {
      probe.step(controls_(t, 0), controls_(t, 1));
      const Eigen::Vector3d& x = probe.pose();
      worst = std::max(worst, labeler_.state_error(states_(t + 1, 0) - x(0), states_(t + 1, 1) - x(1),
                                                   states_(t + 1, 2) - x(2)));
    }
    tau[i] = float(worst);
  }
}

}  // namespace mepnav::sim
