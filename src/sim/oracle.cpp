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
      view_(config.sim.oracle_view),
      frame_spacing_(config.label.history_spacing * config.model.dt),
      frame_tolerance_(config.navigator.max_image_age),
      labeler_(config.model, config.label),
      canonical_(config.model),
      horizon_(config.label.horizon),
      history_frames_(config.label.history_frames) {}

void OraclePredictor::observe_frame(double t, const std::vector<int>& drawn_obstacles) {
  if (view_ == OracleView::kExact || !robot_) return;
  const std::size_t count = robot_->world().obstacles().size();
  if (known_.size() != count) known_.assign(count, 0);
  if (view_ == OracleView::kSeen) {
    for (int i : drawn_obstacles)
      if (i >= 0 && static_cast<std::size_t>(i) < count) known_[static_cast<std::size_t>(i)] = 1;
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
  const std::size_t count = robot_->world().obstacles().size();
  known_.assign(count, 0);
  if (frames_.empty()) return;
  const double now = clock_ ? clock_() : frames_.back().first;
  // The frame nearest t - k spacing for k = 0..m, within the tolerance (Navigator::nearest_frames).
  for (int k = 0; k < history_frames_; ++k) {
    const double target = now - k * frame_spacing_;
    const std::pair<double, std::vector<int>>* nearest = nullptr;
    for (const auto& f : frames_)
      if (!nearest || std::fabs(f.first - target) < std::fabs(nearest->first - target)) nearest = &f;
    if (std::fabs(nearest->first - target) > frame_tolerance_) continue;
    for (int i : nearest->second)
      if (i >= 0 && static_cast<std::size_t>(i) < count) known_[static_cast<std::size_t>(i)] = 1;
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
  const std::size_t count = robot_->world().obstacles().size();
  if (view_ != OracleView::kExact && known_.size() != count) known_.assign(count, 0);
  const std::uint8_t* known = view_ == OracleView::kExact ? nullptr : known_.data();
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Eigen::Index t = 0; t < h; ++t) controls_.row(t) << double(v(i, t)), double(omega(i, t));
    tau[i] = float(probe_deviations(*robot_, canonical_, labeler_.norm(), controls_, states_, realized_, deviations_,
                                    0.0, 0.0, known));
  }
}

}  // namespace mepnav::sim
