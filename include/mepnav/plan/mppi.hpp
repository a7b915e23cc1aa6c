// The paper's controller ("Controller"): the gradient-free MPPI of Nagabandi et al. 2020 (PDDM).
// One control step (plan()) does, in this order (PDDM's own code does the same):
//   1. shift the mean sequence mu one step, repeating its last entry;
//   2. sample eps_{i,t} ~ N(0, diag(s_v^2, s_omega^2)) for N x H (escape_samples M > 0: the last M rows set instead);
//   3. filter  u_{i,t} = beta (mu_t + eps_{i,t}) + (1 - beta) u_{i,t-1},  u_{i,-1} = the action
//      executed at the previous step (PDDM filters the unclipped values, then clips);
//   4. clip every u_{i,t} to [v_min, v_cap] x [-omega_max, omega_max] (v_cap = v_max unless
//      set_speed_cap() lowered it: the Navigator's caution, docs/planner.md);
//   5. roll all N out with the dynamics and score them with the reward R_i;
//   6. w_i = exp(gamma (R_i - max_j R_j)),  mu_t = sum_i w_i u_{i,t} / sum_i w_i;
//   (steps 2-6 repeat `iterations` times, rewards recomputed each time)
//   7. execute mu_0.
// docs/planner.md explains every choice; the defaults are the paper's (config.hpp, PlannerOptions).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>

#include "mepnav/config.hpp"
#include "mepnav/random.hpp"
#include "mepnav/plan/rollouts.hpp"

namespace mepnav {

/// The box the commands are clipped to.
struct ControlLimits {
  float v_min = 0.0f;      ///< m/s; 0, or -v_max when reverse is allowed
  float v_max = 0.8f;      ///< m/s
  float omega_max = 1.0f;  ///< rad/s, symmetric

  static ControlLimits from(const ModelOptions& model, bool allow_reverse) {
    ControlLimits l;
    l.v_max = float(model.v_max);
    l.v_min = allow_reverse ? -l.v_max : 0.0f;
    l.omega_max = float(model.omega_max);
    return l;
  }
};

/// The temperature the weights use with N samples (docs/planner.md, "Temperature and N"): with a
/// fixed gamma, the number of samples within 1/gamma of the best reward grows like N (for rewards
/// with a density near their maximum, e.g. (R_max - R) ~ uniform: effective samples ~ 2 N / gamma),
/// so at large N the mean averages many near-equal samples and drifts (issue 11: N = 1024 with the
/// paper's gamma made even the oracle fail). Scaling gamma with N / N_ref keeps that count constant.
/// gamma_reference_samples = 0 keeps the paper's fixed gamma.
inline double effective_gamma(const PlannerOptions& o, int samples) {
  if (o.gamma_reference_samples <= 0) return o.gamma;
  return o.gamma * static_cast<double>(samples) / static_cast<double>(o.gamma_reference_samples);
}

/// Summary of the last plan() call.
struct MppiStats {
  float best_reward = 0;        ///< max_i R_i over finite rewards (last iteration)
  float mean_reward = 0;        ///< mean of the finite R_i (last iteration)
  float effective_samples = 0;  ///< (sum w)^2 / sum w^2, in [1, N]; 0 when no reward was finite
  int best_sample = -1;         ///< index of the best sample, -1 when none was finite
  int dropped_samples = 0;      ///< samples whose reward was NaN or infinite (weight 0), last iteration
  bool valid = false;           ///< false when no sample had a finite reward (mu was left unchanged)
};

/// MPPI planner templated on
///   Dynamics: any type with DubinsModel<float>'s batched rollout,
///     void rollout_batch(const Eigen::Vector3f& x0, const ArrayXXf& v, const ArrayXXf& omega,
///                        ArrayXXf& x, ArrayXXf& y, ArrayXXf& yaw) const;   // (N, H) in, (N, H+1) out
///   Reward: callable as reward(const RolloutView&, Eigen::ArrayXf& out) that sets out (N) to the
///     reward of every sample (CompositeReward, or any functor).
/// All batch arrays are (N, H) or (N, H + 1), column-major, sample index i = row (the fast dimension).
/// Single-threaded and allocation-free per step once warmed up (the first plan() sizes the buffers).
template <class Dynamics, class Reward>
class MppiPlanner {
 public:
  using Array = Eigen::ArrayXXf;
  using Sequence = Eigen::Matrix<float, Eigen::Dynamic, 2>;  ///< (H, 2): row t = (v_t, omega_t)

  /// horizon: H, the number of actions per sequence (label.horizon in a Config).
  MppiPlanner(const PlannerOptions& options, int horizon, const ControlLimits& limits, Dynamics dynamics,
              Reward reward)
      : options_(options), limits_(limits), dynamics_(std::move(dynamics)), reward_(std::move(reward)) {
    n_ = options_.samples;
    h_ = horizon;
    mu_.setZero(h_, 2);
    v_.resize(n_, h_);
    w_.resize(n_, h_);
    eps_v_.resize(n_, h_);
    eps_w_.resize(n_, h_);
    rewards_.setZero(n_);
    weights_.setZero(n_);
    mean_v_.resize(1, h_);
    mean_w_.resize(1, h_);
    reset();
  }

  /// One control step from `start` = (x, y, yaw) toward `goal` = (x, y), world frame, double so that
  /// large coordinates are safe: internally positions are relative to start (see RolloutView).
  /// Returns the command to execute now, mu_0 = (v, omega). The reward may throw; then the planner
  /// state (mu, previous action) is left as it was before the call except for the shift.
  Eigen::Vector2f plan(const Eigen::Vector3d& start, const Eigen::Vector2d& goal) {
    // 1. Shift: mu_t <- mu_{t+1}, the last entry repeated (PDDM).
    for (int t = 0; t + 1 < h_; ++t) mu_.row(t) = mu_.row(t + 1);

    view_.origin = start.head<2>();
    view_.goal = (goal - start.head<2>()).cast<float>();
    view_.dt = dt_of(dynamics_);
    view_.v = &v_;
    view_.omega = &w_;
    view_.x = &x_;
    view_.y = &y_;
    view_.yaw = &yaw_;
    const Eigen::Vector3f x0(0.0f, 0.0f, float(start.z()));
    const bool use_override = noise_override_;
    noise_override_ = false;  // one step only, even if the reward throws

    for (int it = 0; it < options_.iterations; ++it) {
      sample_and_filter(use_override);
      dynamics_.rollout_batch(x0, v_, w_, x_, y_, yaw_);
      reward_(view_, rewards_);
      update_mean();
    }

    // 7. Execute mu_0 (a convex combination of clipped samples, so already inside the limits).
    executed_ = clip(mu_.row(0).transpose());
    mean_v_ = mu_.col(0).transpose().array();
    mean_w_ = mu_.col(1).transpose().array();
    dynamics_.rollout_batch(x0, mean_v_, mean_w_, mean_x_, mean_y_, mean_yaw_);
    return executed_;
  }

  /// Clears mu and the previous action and restores the seed: after reset() the planner gives the
  /// same commands as a freshly constructed one.
  void reset() {
    mu_.setZero();
    executed_.setZero();
    speed_cap_ = limits_.v_max;
    sampler_.reseed(options_.seed);
    stats_ = MppiStats{};
    noise_override_ = false;
  }
  /// Tells the planner what the robot really executed (e.g. a stop command from the Navigator), so
  /// that the next filter starts from it (u_{i,-1}).
  void set_previous_action(const Eigen::Vector2f& u) { executed_ = clip(u); }

  /// The next plan() uses these standard-normal draws (N, H each, before scaling by noise_std) for
  /// every iteration instead of sampling; for tests against hand-computed values and for replays.
  void set_noise_override(const Array& eps_v, const Array& eps_w) {
    eps_v_ = eps_v;
    eps_w_ = eps_w;
    noise_override_ = true;
  }

  /// Lowers the largest speed the next plan() samples (and clip() allows) to cap, clamped to
  /// [max(v_min, 0), v_max]; v_max lifts it. reset() restores v_max. For the Navigator's caution
  /// (navigator.caution_share): the samples themselves are capped, so the reward scores the
  /// sequences that will be driven.
  void set_speed_cap(float cap) {
    speed_cap_ = std::min(std::max(cap, std::max(limits_.v_min, 0.0f)), limits_.v_max);
  }
  float speed_cap() const { return speed_cap_; }

  Eigen::Vector2f clip(const Eigen::Vector2f& u) const {
    return {std::min(std::max(u.x(), limits_.v_min), speed_cap_),
            std::min(std::max(u.y(), -limits_.omega_max), limits_.omega_max)};
  }

  // ---- inspection (valid after plan(); last iteration) ----
  const PlannerOptions& options() const { return options_; }
  const ControlLimits& limits() const { return limits_; }
  int samples() const { return n_; }
  int horizon() const { return h_; }
  /// (N, H) standard-normal draws of the last iteration (eps / noise_std).
  const Array& noise_v() const { return eps_v_; }
  const Array& noise_omega() const { return eps_w_; }
  /// (N, H) clipped samples u_{i,t}.
  const Array& samples_v() const { return v_; }
  const Array& samples_omega() const { return w_; }
  /// (N, H + 1) canonical rollouts, positions relative to the start (RolloutView).
  const Array& rollout_x() const { return x_; }
  const Array& rollout_y() const { return y_; }
  const Array& rollout_yaw() const { return yaw_; }
  const RolloutView& rollouts() const { return view_; }
  /// (N) rewards R_i and normalised weights w_i / sum w (sum to 1; 0 for dropped samples).
  const Eigen::ArrayXf& rewards() const { return rewards_; }
  const Eigen::ArrayXf& weights() const { return weights_; }
  float effective_sample_size() const { return stats_.effective_samples; }
  const MppiStats& stats() const { return stats_; }
  /// (H, 2) mean sequence mu after the last update (before the next shift).
  const Sequence& mean() const { return mu_; }
  /// (1, H + 1) rollout of the mean sequence: the trajectory the executed plan follows.
  const Array& mean_rollout_x() const { return mean_x_; }
  const Array& mean_rollout_y() const { return mean_y_; }
  const Array& mean_rollout_yaw() const { return mean_yaw_; }
  /// The command returned by the last plan() (or set by set_previous_action), u_{-1} of the next step.
  const Eigen::Vector2f& previous_action() const { return executed_; }
  Reward& reward() { return reward_; }
  const Dynamics& dynamics() const { return dynamics_; }

 private:
  template <class D>
  static auto dt_of_impl(const D& d, int) -> decltype(float(d.dt)) { return float(d.dt); }
  template <class D>
  static float dt_of_impl(const D&, long) { return 0.0f; }
  static float dt_of(const Dynamics& d) { return dt_of_impl(d, 0); }

  // 2-4: sample, filter, clip.
  void sample_and_filter(bool use_override) {
    if (!use_override) {
      sampler_.fill_standard_normal(eps_v_, scratch_);
      sampler_.fill_standard_normal(eps_w_, scratch_);
    }
    const float beta = float(options_.smoothing), keep = 1.0f - beta;
    const float sv = float(options_.noise_std[0]), sw = float(options_.noise_std[1]);
    // Escape samples (PlannerOptions::escape_samples): the last M rows get eps_v = 0 and a constant
    // eps_omega = offset_j / s_omega, so that after the filter they follow mu_t + (0, offset_j); the
    // offsets are spread evenly over [-omega_max, omega_max] (M = 1: 0, the mean itself). They are
    // written over the draws (or the override), so the random stream is the same for every M.
    const int escape = std::min(std::max(options_.escape_samples, 0), n_ - 1);
    for (int j = 0; j < escape; ++j) {
      const float offset = escape == 1 ? 0.0f : limits_.omega_max * (2.0f * float(j) / float(escape - 1) - 1.0f);
      const int row = n_ - escape + j;
      eps_v_.row(row).setZero();
      eps_w_.row(row).setConstant(offset / sw);
    }
    // PDDM filters the unclipped samples (u_{i,t-1} before clipping) and clips afterwards; the first
    // step is anchored to the action actually executed last.
    v_.col(0) = beta * (mu_(0, 0) + sv * eps_v_.col(0)) + keep * executed_.x();
    w_.col(0) = beta * (mu_(0, 1) + sw * eps_w_.col(0)) + keep * executed_.y();
    for (int t = 1; t < h_; ++t) {
      v_.col(t) = beta * (mu_(t, 0) + sv * eps_v_.col(t)) + keep * v_.col(t - 1);
      w_.col(t) = beta * (mu_(t, 1) + sw * eps_w_.col(t)) + keep * w_.col(t - 1);
    }
    v_ = v_.max(limits_.v_min).min(speed_cap_);
    w_ = w_.max(-limits_.omega_max).min(limits_.omega_max);
  }

  // 6: exponential weights and the weighted mean.
  void update_mean() {
    MppiStats s;
    float best = -std::numeric_limits<float>::infinity();
    double sum = 0;
    int finite = 0;
    for (int i = 0; i < n_; ++i) {
      const float r = rewards_[i];
      if (!std::isfinite(r)) continue;
      ++finite;
      sum += r;
      if (r > best) {
        best = r;
        s.best_sample = i;
      }
    }
    s.dropped_samples = n_ - finite;
    if (finite == 0) {
      // Nothing to learn from: leave mu as it is and say so (the Navigator stops).
      weights_.setZero();
      stats_ = s;
      return;
    }
    s.best_reward = best;
    s.mean_reward = float(sum / finite);
    const float gamma = float(effective_gamma(options_, n_));
    // gamma (R_i - max R) <= 0. Below -80 exp() is < 2e-35: flush to 0 so that no weight is denormal
    // (denormals are slow and carry no information); NaN / inf rewards get weight 0 (counted above).
    for (int i = 0; i < n_; ++i) {
      const float r = rewards_[i];
      const float e = gamma * (r - best);
      weights_[i] = (std::isfinite(r) && e > -80.0f) ? std::exp(e) : 0.0f;
    }
    const float total = weights_.sum();  // >= 1: the best sample has weight exp(0) = 1
    weights_ /= total;
    s.effective_samples = 1.0f / weights_.square().sum();
    for (int t = 0; t < h_; ++t) {
      mu_(t, 0) = (weights_ * v_.col(t)).sum();
      mu_(t, 1) = (weights_ * w_.col(t)).sum();
    }
    s.valid = true;
    stats_ = s;
  }

  PlannerOptions options_;
  ControlLimits limits_;
  float speed_cap_ = 0.0f;  ///< v_cap of step 4, in [max(v_min, 0), v_max]; reset() sets v_max
  Dynamics dynamics_;
  Reward reward_;
  int n_ = 0, h_ = 0;
  NormalSampler sampler_;
  Sequence mu_;
  Eigen::Vector2f executed_ = Eigen::Vector2f::Zero();
  Array v_, w_, eps_v_, eps_w_, x_, y_, yaw_;
  Array mean_v_, mean_w_, mean_x_, mean_y_, mean_yaw_;
  Eigen::ArrayXf rewards_, weights_, scratch_;
  RolloutView view_;
  MppiStats stats_;
  bool noise_override_ = false;
};

}  // namespace mepnav
