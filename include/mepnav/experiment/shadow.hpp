// The shadow oracle: a diagnostic that runs the simulator's exact tau (sim::OraclePredictor) beside
// the network on every control step of a learned course attempt, so that a failure can be told apart:
// the network ranked the candidates wrongly, or nothing good was sampled (docs/experiment.md).
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/sim/oracle.hpp"
#include "mepnav/sim/robot.hpp"

namespace mepnav::experiment {

/// How a predictor's tau~ agreed with the oracle's on one control step's N candidates.
struct OracleAgreement {
  double t = 0;                  ///< s, simulated time of the control step
  double rank_correlation = 0;   ///< Spearman correlation of predicted and oracle tau over the N candidates
  double median_abs_error = 0;   ///< m, median |tau~ - tau_oracle| over the candidates
  double favourite_tau = 0;      ///< m, predicted tau~ of the candidate the predictor ranks lowest
  double favourite_oracle_tau = 0;  ///< m, the oracle's tau of that candidate
  double best_oracle_tau = 0;    ///< m, the lowest oracle tau among the candidates
};

/// Spearman's rank correlation of two equally long arrays (ties get their average rank); 0 when
/// either has no spread.
double rank_correlation(const Eigen::ArrayXf& a, const Eigen::ArrayXf& b);

/// Wraps a predictor (the network) and answers exactly as it does; on every predict() it also asks
/// an oracle about the same candidates and records an OracleAgreement. The course runs the learned
/// method through it, so that a failure can be told apart: the network ranked the candidates wrongly
/// (low rank correlation, favourite_oracle_tau >> best_oracle_tau) or nothing good was sampled
/// (best_oracle_tau high too). Costs the oracle's N * H physics steps per control step, and the
/// record list grows by one per call: a simulator diagnostic, not for the robot's control loop.
class ShadowedPredictor : public ErrorPredictor {
 public:
  ShadowedPredictor(std::unique_ptr<ErrorPredictor> inner, const Config& config);
  /// robot: as OraclePredictor::attach; clock: the simulated time stamped on each record.
  void attach(const sim::SimRobot* robot, std::function<double()> clock);

  int horizon() const override { return inner_->horizon(); }
  int history_frames() const override { return inner_->history_frames(); }
  void set_image_history(const std::vector<cv::Mat>& frames) override { inner_->set_image_history(frames); }
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override;
  /// Forwarded: with a LookBackPredictor inside, the records compare the scored tau~ (both views).
  bool looks_back() const override { return inner_->looks_back(); }
  void set_past_view(const std::vector<cv::Mat>& frames, const Eigen::ArrayXf& v, const Eigen::ArrayXf& omega) override {
    inner_->set_past_view(frames, v, omega);
  }

  const std::vector<OracleAgreement>& records() const { return records_; }

 private:
  std::unique_ptr<ErrorPredictor> inner_;
  sim::OraclePredictor oracle_;
  std::function<double()> clock_;
  Eigen::ArrayXf oracle_tau_;
  std::vector<float> scratch_;
  std::vector<OracleAgreement> records_;
};

}  // namespace mepnav::experiment
