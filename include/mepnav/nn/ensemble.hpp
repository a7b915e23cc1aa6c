// A pessimistic ensemble of model-error predictors (issue 11 item 4): K members, e.g. networks trained
// with different seeds (train.seed) or data, scored together as
//
//     tau~ = mean_k tau~_k + kappa * std_k tau~_k        (std = population standard deviation, / K)
//
// per action sequence, kappa = reward.ensemble_kappa (default 1). Where the members were trained on
// plenty of similar data they agree and the spread is small; where the data is thin they disagree and
// the planner sees a larger error than their mean (docs/network.md, "Ensembles").
#pragma once

#include <Eigen/Core>

#include <memory>
#include <vector>

#include "mepnav/nn/error_predictor.hpp"

namespace mepnav::nn {

class EnsemblePredictor : public ErrorPredictor {
 public:
  /// members: at least one, all with the same horizon() and history_frames() (else mepnav::Error).
  /// kappa: finite and >= 0.
  EnsemblePredictor(std::vector<std::unique_ptr<ErrorPredictor>> members, double kappa);

  int horizon() const override { return horizon_; }
  int history_frames() const override { return history_frames_; }
  /// Passes the history to every member (each runs its image branch once).
  void set_image_history(const std::vector<cv::Mat>& frames) override;
  /// Each member predicts the N sequences into its own buffer; then mean + kappa * population std
  /// per sequence (two passes: the mean first, then the squared deviations from it). No allocation
  /// once every member and the buffers are warm for N.
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override;

  std::size_t size() const { return members_.size(); }
  double kappa() const { return kappa_; }
  /// Member k's predictions of the last predict() call (N values).
  const Eigen::ArrayXf& member_predictions(std::size_t k) const { return member_tau_[k]; }

 private:
  std::vector<std::unique_ptr<ErrorPredictor>> members_;
  std::vector<Eigen::ArrayXf> member_tau_;
  Eigen::ArrayXf mean_, variance_;
  double kappa_ = 1.0;
  int horizon_ = 0, history_frames_ = 0;
};

}  // namespace mepnav::nn
