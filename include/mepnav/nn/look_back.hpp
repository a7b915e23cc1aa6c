// Look back (navigator.look_back; docs/planner.md, "Look back"; mepnav's, not the paper's): score
// each candidate also from the camera's view of k control periods ago.
//
// The network's tau~ (paper, "Problem Formulation") can only know what its image history shows. A
// robot turning past a shrub loses it from its 69-degree view before its side has passed it, and
// most contacts of the simulator's learned arm were such side-swipes (docs/results.md, "Session 26":
// the shrub 55-115 degrees off the heading). k periods earlier the same shrub was ahead. The network
// itself takes no pose, only an image history and a command sequence, so the view of time t - k dt
// can score a candidate u_0..u_{H-1} planned at t as the sequence the robot has really been sent
// since t - k dt, followed by the candidate:
//
//     u^past = (c_{t-k}, ..., c_{t-1}, u_0, ..., u_{H-k-1})                 (H commands)
//     tau~ = max(tau~(I_t, u), tau~(I_{t-k dt}, u^past))
//
// (c the commands sent, oldest first; the candidate's last k commands fall outside the old view's
// horizon, and the current view covers them). The maximum keeps the planner as cautious as the
// more worried of the two views, like Eq. 1's maximum over the steps. The prefix is what was sent,
// not what happened, exactly as in the executed sequences the network was trained on (Eq. 1's
// labels), so the old view is asked an in-distribution question.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "mepnav/nn/error_predictor.hpp"

namespace mepnav::nn {

/// Two instances of one predictor (e.g. two loads of the same weights): current scores the current
/// image history, past the history of k control periods ago (set_past_view). Two instances, not one
/// switched between histories, so that each keeps its own image-branch features: one image branch
/// per view and control step. Costs one more batch of N sequences per predict() while a past view
/// is set, nothing otherwise.
class LookBackPredictor final : public ErrorPredictor {
 public:
  /// Both not null, with the same horizon() and history_frames() (else mepnav::Error).
  LookBackPredictor(std::unique_ptr<ErrorPredictor> current, std::unique_ptr<ErrorPredictor> past);

  int horizon() const override { return current_->horizon(); }
  int history_frames() const override { return current_->history_frames(); }
  void set_image_history(const std::vector<cv::Mat>& frames) override { current_->set_image_history(frames); }
  /// tau (N) = max of both views' tau~ per sequence while a past view is set, else the current
  /// view's; a NaN from either view stays NaN (the planner counts and drops it). No allocation once
  /// warm for N.
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override;

  bool looks_back() const override { return true; }
  /// frames: the history of time t - k dt (runs the past instance's image branch); v, omega: the k
  /// commands sent since, oldest first, 1 <= k < horizon() (else mepnav::Error). Empty frames: off.
  void set_past_view(const std::vector<cv::Mat>& frames, const Eigen::ArrayXf& v, const Eigen::ArrayXf& omega) override;

  bool past_view_set() const { return past_set_; }
  /// The two views' tau~ (N each) of the last predict(); past_tau() is stale when no past view was set.
  const Eigen::ArrayXf& current_tau() const { return current_tau_; }
  const Eigen::ArrayXf& past_tau() const { return past_tau_; }
  /// The (N, H) sequences the past view scored in the last predict() (prefix, then the candidates).
  const Eigen::ArrayXXf& past_v() const { return past_v_; }
  const Eigen::ArrayXXf& past_omega() const { return past_omega_; }

 private:
  std::unique_ptr<ErrorPredictor> current_, past_;
  bool past_set_ = false;
  Eigen::ArrayXf prefix_v_, prefix_omega_;
  Eigen::ArrayXXf past_v_, past_omega_;
  Eigen::ArrayXf current_tau_, past_tau_;
};

}  // namespace mepnav::nn
