#include "mepnav/sim/oracle.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <string>

#include "mepnav/error.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/sim/counterfactual.hpp"

namespace mepnav::sim {

OraclePredictor::OraclePredictor(const Config& config, const SimRobot* robot)
    : robot_(robot),
      view_(config.sim.oracle_view),
      frame_spacing_(config.label.history_spacing * config.model.dt),
      frame_tolerance_(config.navigator.max_image_age),
      labeler_(config.model, config.label),
      canonical_(config.model),
      horizon_(config.label.horizon),
      history_frames_(config.label.history_frames) {
  attach(robot);
}

void OraclePredictor::attach(const SimRobot* robot, std::function<double()> clock) {
  robot_ = robot;
  clock_ = std::move(clock);
  frames_.clear();
  known_.assign(view_ != OracleView::kExact && robot_ ? robot_->world().obstacles().size() : 0, 0);
}

void OraclePredictor::mark_known(const std::vector<int>& obstacles) {
  for (const int i : obstacles)
    if (i >= 0 && static_cast<std::size_t>(i) < known_.size()) known_[static_cast<std::size_t>(i)] = 1;
}

void OraclePredictor::observe_frame(double t, const std::vector<int>& drawn_obstacles) {
  if (view_ == OracleView::kExact || !robot_) return;
  if (view_ == OracleView::kSeen) {
    mark_known(drawn_obstacles);
    return;
  }
  frames_.emplace_back(t, drawn_obstacles);
  // Keep what a history can still use (as Navigator keeps its images).
  const double span = (history_frames_ - 1) * frame_spacing_ + 2.0 * frame_tolerance_;
  while (frames_.size() > 1 && frames_.front().first < t - span) frames_.pop_front();
}

void OraclePredictor::set_image_history(const std::vector<cv::Mat>& frames) {
  if (static_cast<int>(frames.size()) != history_frames_)
    throw Error("the oracle expects " + std::to_string(history_frames_) + " images per history, got " +
                std::to_string(frames.size()));
  if (view_ != OracleView::kFrames || !robot_) return;
  std::fill(known_.begin(), known_.end(), std::uint8_t{0});
  if (frames_.empty()) return;
  const double now = clock_ ? clock_() : frames_.back().first;
  // The frame nearest t - k spacing for k = 0..m, within the tolerance, by Navigator's rule.
  for (int k = 0; k < history_frames_; ++k) {
    const double target = now - k * frame_spacing_;
    const auto nearest = nearest_in_time(frames_.begin(), frames_.end(), target);
    if (std::fabs(nearest->first - target) <= frame_tolerance_) mark_known(nearest->second);
  }
}

void OraclePredictor::predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) {
  const Eigen::Index n = v.rows(), h = v.cols();
  tau.resize(n);
  if (!robot_) {
    tau.setConstant(std::numeric_limits<float>::quiet_NaN());
    return;
  }
  controls_.resize(h, 2);
  // Exact: every obstacle. View-limited: only the known ones (none known yet: none stop the probe).
  const std::uint8_t* known = view_ == OracleView::kExact ? nullptr : known_.data();
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Eigen::Index t = 0; t < h; ++t) controls_.row(t) << double(v(i, t)), double(omega(i, t));
    tau[i] = float(probe_deviations(*robot_, canonical_, labeler_.norm(), controls_, states_, realized_, deviations_,
                                    0.0, 0.0, known));
  }
}

}  // namespace mepnav::sim
