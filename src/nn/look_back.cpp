#include "mepnav/nn/look_back.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "mepnav/error.hpp"

namespace mepnav::nn {

LookBackPredictor::LookBackPredictor(std::unique_ptr<ErrorPredictor> current, std::unique_ptr<ErrorPredictor> past)
    : current_(std::move(current)), past_(std::move(past)) {
  if (!current_ || !past_) throw Error("LookBackPredictor needs two predictors (got null)");
  if (current_->horizon() != past_->horizon() || current_->history_frames() != past_->history_frames())
    throw Error("LookBackPredictor: the two predictors differ (horizon " + std::to_string(current_->horizon()) + " and " +
                std::to_string(past_->horizon()) + ", history frames " + std::to_string(current_->history_frames()) +
                " and " + std::to_string(past_->history_frames()) + ")");
}

void LookBackPredictor::set_past_view(const std::vector<cv::Mat>& frames, const Eigen::ArrayXf& v,
                                      const Eigen::ArrayXf& omega) {
  if (frames.empty()) {
    past_set_ = false;
    return;
  }
  const Eigen::Index k = v.size();
  if (k < 1 || k >= horizon() || omega.size() != k)
    throw Error("LookBackPredictor: the past view needs 1 to " + std::to_string(horizon() - 1) +
                " commands sent since (got " + std::to_string(v.size()) + " speeds and " + std::to_string(omega.size()) +
                " yaw rates)");
  past_set_ = false;  // stays off if the image branch throws
  past_->set_image_history(frames);
  prefix_v_ = v;
  prefix_omega_ = omega;
  past_set_ = true;
}

void LookBackPredictor::predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) {
  current_->predict(v, omega, current_tau_);
  if (!past_set_) {
    tau = current_tau_;
    return;
  }
  // u^past = (c_{t-k}, ..., c_{t-1}, u_0, ..., u_{H-k-1}) for every candidate (column-major (N, H): a
  // prefix column is one command for the whole batch).
  const Eigen::Index n = v.rows(), h = v.cols(), k = prefix_v_.size();
  past_v_.resize(n, h);
  past_omega_.resize(n, h);
  for (Eigen::Index t = 0; t < k; ++t) {
    past_v_.col(t).setConstant(prefix_v_[t]);
    past_omega_.col(t).setConstant(prefix_omega_[t]);
  }
  past_v_.rightCols(h - k) = v.leftCols(h - k);
  past_omega_.rightCols(h - k) = omega.leftCols(h - k);
  past_->predict(past_v_, past_omega_, past_tau_);
  tau.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const float a = current_tau_[i], b = past_tau_[i];
    tau[i] = (std::isnan(a) || std::isnan(b)) ? std::numeric_limits<float>::quiet_NaN() : std::max(a, b);
  }
}

}  // namespace mepnav::nn
