#include "mepnav/sim/oracle.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <string>

#include "mepnav/error.hpp"
#include "mepnav/sim/counterfactual.hpp"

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
    for (Eigen::Index t = 0; t < h; ++t) controls_.row(t) << double(v(i, t)), double(omega(i, t));
    tau[i] = float(probe_deviations(*robot_, canonical_, labeler_.norm(), controls_, states_, realized_, deviations_));
  }
}

}  // namespace mepnav::sim
