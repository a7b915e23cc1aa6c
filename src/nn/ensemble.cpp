// EnsemblePredictor: see include/mepnav/nn/ensemble.hpp and docs/network.md ("Ensembles").
#include "mepnav/nn/ensemble.hpp"

#include <cmath>
#include <string>

#include "mepnav/error.hpp"

namespace mepnav::nn {

EnsemblePredictor::EnsemblePredictor(std::vector<std::unique_ptr<ErrorPredictor>> members, double kappa)
    : members_(std::move(members)), kappa_(kappa) {
  if (members_.empty()) throw Error("EnsemblePredictor: no members");
  if (!(kappa_ >= 0) || !std::isfinite(kappa_))
    throw Error(SourceLocation{"", 0, 0, "reward.ensemble_kappa"}, "must be finite and >= 0");
  for (const auto& m : members_)
    if (!m) throw Error("EnsemblePredictor: a member is null");
  horizon_ = members_.front()->horizon();
  history_frames_ = members_.front()->history_frames();
  for (std::size_t k = 1; k < members_.size(); ++k) {
    if (members_[k]->horizon() != horizon_ || members_[k]->history_frames() != history_frames_)
      throw Error("EnsemblePredictor: member " + std::to_string(k + 1) + " has horizon " +
                  std::to_string(members_[k]->horizon()) + " and " + std::to_string(members_[k]->history_frames()) +
                  " history frames, member 1 has " + std::to_string(horizon_) + " and " +
                  std::to_string(history_frames_));
  }
  member_tau_.resize(members_.size());
}

void EnsemblePredictor::set_image_history(const std::vector<cv::Mat>& frames) {
  for (auto& m : members_) m->set_image_history(frames);
}

void EnsemblePredictor::predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) {
  const Eigen::Index N = v.rows();
  for (std::size_t k = 0; k < members_.size(); ++k) members_[k]->predict(v, omega, member_tau_[k]);
  // Eigen's resize is a no-op for an unchanged size: a warm ensemble does not allocate.
  if (tau.size() != N) tau.resize(N);
  mean_.resize(N);
  variance_.resize(N);
  const float K = static_cast<float>(members_.size());
  mean_ = member_tau_[0];
  for (std::size_t k = 1; k < members_.size(); ++k) mean_ += member_tau_[k];
  mean_ /= K;
  variance_.setZero();
  for (const auto& t : member_tau_) variance_ += (t - mean_).square();
  variance_ /= K;
  tau = mean_ + static_cast<float>(kappa_) * variance_.sqrt();
}

}  // namespace mepnav::nn
