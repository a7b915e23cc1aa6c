// The planner's reward (paper Eqs. 3-6) as a sum of terms, each scoring all N samples at once.
//   R = R_g^n + R_tau                                         (Eq. 6)
// A term is one small class deriving from RewardTerm; CompositeReward adds them up. See
// examples/custom_reward.cpp for a keep-out zone and docs/planner.md for every choice made here.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/plan/rollouts.hpp"

namespace mepnav {

class ErrorPredictor;

/// One additive part of the reward.
class RewardTerm {
 public:
  virtual ~RewardTerm() = default;
  /// Adds this term's value for every sample to reward (N). Must not allocate once warmed up for a
  /// given N; may throw (the Navigator turns exceptions into a stop status).
  virtual void accumulate(const RolloutView& rollouts, Eigen::ArrayXf& reward) = 0;
  /// Short name for diagnostics ("goal", "traversability", ...).
  virtual std::string name() const = 0;
  /// This term's value per sample from the last accumulate() call (N), for inspection.
  const Eigen::ArrayXf& last_values() const { return values_; }

 protected:
  Eigen::ArrayXf values_;
};

/// eta = 1 / (v_max H dt): the largest distance a Dubins car can travel toward the goal in H steps
/// (paper, after Eq. 3). Used by both the goal and the traversability term.
inline double reward_eta(double v_max, int horizon, double dt) { return 1.0 / (v_max * horizon * dt); }

/// Goal progress, Eqs. 3-4:
///   R_g = sum_{t=0}^{H-1} alpha (p_{t+1} - p_t) . (g - p_t) / ||g - p_t||,   R_g^n = clip(eta R_g, 0, 1)
/// (or min(eta R_g, 1) with reward.goal_lower_clip = false: see docs/planner.md, "The goal plateau")
/// over the canonical rollout's positions p_t. The paper writes the sum to H, but p_{H+1} does not
/// exist: the H displacement steps are summed. A step taken from (numerically) on the goal has no
/// direction and contributes 0.
class GoalReward final : public RewardTerm {
 public:
  GoalReward(const RewardOptions& reward, const ModelOptions& model, int horizon)
      : alpha_(float(reward.alpha)),
        eta_(float(reward_eta(model.v_max, horizon, model.dt))),
        lower_clip_(reward.goal_lower_clip) {}
  /// lower_clip = false: min(eta R_g, 1) instead of clip(eta R_g, 0, 1) (reward.goal_lower_clip).
  GoalReward(float alpha, float eta, bool lower_clip = true) : alpha_(alpha), eta_(eta), lower_clip_(lower_clip) {}
  void accumulate(const RolloutView& r, Eigen::ArrayXf& reward) override;
  std::string name() const override { return "goal"; }
  float eta() const { return eta_; }

 private:
  float alpha_, eta_;
  bool lower_clip_ = true;
  Eigen::ArrayXf inv_dist_;
};

/// Eq. 5 on s = eta tau~ (normalised like the goal reward, not clipped):
///   s <= beta:  0
///   continuous (default): -(exp(min(sigma (s - beta), max_exponent)) - 1)   (0 at the threshold)
///   paper (form: paper):   -exp(min(sigma (s - beta), max_exponent)) - 1     (as printed; jumps to -2)
/// A non-finite tau~ gives a non-finite reward, which the planner counts and drops.
float traversability_reward(float s, float beta, float sigma, float max_exponent, TraversabilityForm form);

/// Neighbourhood pessimism (reward.neighbour_radius; docs/planner.md, "Neighbourhood pessimism"):
///   out_i = max(tau_i, max_j exp(-d_ij^2 / (2 r^2)) max(tau_j, 0)),  d_ij = max_{t=1..H} ||p_i(t) - p_j(t)||
/// over the rollouts' positions (x, y: (N, H + 1), column 0 the shared start). A non-finite tau_i
/// stays as it is (the planner counts and drops it) and a non-finite tau_j raises no neighbour.
/// radius <= 0 copies tau. O(N^2 H); d2 is scratch (N), resized only when N changes.
void pool_neighbour_tau(const Eigen::ArrayXXf& x, const Eigen::ArrayXXf& y, const Eigen::ArrayXf& tau,
                        float radius, Eigen::ArrayXf& out, Eigen::ArrayXf& d2);

/// Eq. 5 from an ErrorPredictor, s_i = eta tau~_i (reward.path_floor < 1: s_i = tau~_i / max(L_i,
/// path_floor / eta), L_i = dt sum_t |v_{i,t}| the sample's own commanded path length; docs/planner.md,
/// "Path-relative error"). The N sequences go through the predictor in one batch. The image
/// history must have been set on the predictor (Navigator does this once per control step). The
/// predictor is not owned and must outlive the term.
class TraversabilityReward final : public RewardTerm {
 public:
  TraversabilityReward(ErrorPredictor* predictor, const RewardOptions& reward, const ModelOptions& model,
                       int horizon);
  void accumulate(const RolloutView& r, Eigen::ArrayXf& reward) override;
  std::string name() const override { return "traversability"; }
  /// The predictor's raw output tau~ (N, metres) from the last call.
  const Eigen::ArrayXf& last_tau() const { return tau_; }
  /// The tau~ Eq. 5 scored (N, metres): last_tau() after neighbourhood pessimism, or last_tau() itself
  /// when reward.neighbour_radius is 0.
  const Eigen::ArrayXf& last_scored_tau() const { return neighbour_radius_ > 0.0f ? pooled_ : tau_; }
  /// beta / eta (metres): the tau~ above which Eq. 5 penalises a sample (with the paper's eta, whatever
  /// reward.path_floor is); the navigator's caution counts the samples above it.
  float threshold_tau() const { return beta_ / eta_; }

 private:
  ErrorPredictor* predictor_;
  float eta_, beta_, sigma_, max_exponent_;
  float neighbour_radius_;
  float path_floor_;        ///< reward.path_floor; 1 = the paper's eta for every sample
  float max_path_, dt_;     ///< v_max H dt (= 1 / eta), m; model.dt, s
  Eigen::ArrayXf path_;     ///< path_floor < 1: each sample's commanded path, at least the floor (N, m)
  TraversabilityForm form_;
  Eigen::ArrayXf tau_, pooled_, d2_;
};

/// Look before you turn (docs/planner.md, "Unseen ground"): the network's tau~ is evidence only
/// about ground the current image shows, so a sample is charged for the part of its rollout outside
/// the camera's horizontal field of view at the start pose:
///   R_u = -weight * #{t in 1..H : ||p_t|| > self_radius and |bearing(p_t) - yaw_0| > hfov / 2} / H
/// (p_t the canonical rollout's positions relative to the start, yaw_0 the start yaw). A gentle turn
/// (at most hfov over the horizon) stays in view; a sharp turn toward ground the camera has not shown
/// costs up to `weight`, comparable to the goal reward's [0, 1]. The camera is taken at the robot's
/// reference point looking along yaw_0 (camera.mount_forward is small against the rollout lengths).
class UnseenGroundReward final : public RewardTerm {
 public:
  /// hfov_rad in (0, pi): the horizontal field of view; weight >= 0; self_radius >= 0 (m).
  UnseenGroundReward(double hfov_rad, float weight, float self_radius);
  void accumulate(const RolloutView& r, Eigen::ArrayXf& reward) override;
  std::string name() const override { return "unseen"; }

 private:
  float tan_half_, weight_, self_radius2_;
  Eigen::ArrayXf count_;
};

/// A disc to stay out of, in world coordinates.
struct Circle {
  double x = 0, y = 0, radius = 0;
};

/// Collision penalty for the geometric baseline: `penalty` (negative) is added once to every sample
/// whose rollout states 1..H come within robot_radius of any circle (circle radius inflated by the
/// robot radius). The start state is not tested: a robot already touching an obstacle still needs
/// sequences that lead out, and they should not all score the same.
class ObstaclePenaltyReward final : public RewardTerm {
 public:
  ObstaclePenaltyReward(std::vector<Circle> circles, double robot_radius, float penalty = -10.0f)
      : circles_(std::move(circles)), robot_radius_(robot_radius), penalty_(penalty) {}
  void accumulate(const RolloutView& r, Eigen::ArrayXf& reward) override;
  std::string name() const override { return "obstacles"; }
  void set_circles(std::vector<Circle> circles) { circles_ = std::move(circles); }
  const std::vector<Circle>& circles() const { return circles_; }

 private:
  std::vector<Circle> circles_;
  double robot_radius_;
  float penalty_;
  Eigen::Array<bool, Eigen::Dynamic, 1> hit_;
};

/// The reward the planner calls: the sum of its terms. reward(r, out) sets out (N) to the total.
class CompositeReward {
 public:
  CompositeReward() = default;
  CompositeReward(CompositeReward&&) = default;
  CompositeReward& operator=(CompositeReward&&) = default;

  /// Adds a term and returns a pointer to it (owned by this reward) for later adjustment.
  template <class Term>
  Term* add(std::unique_ptr<Term> term) {
    Term* raw = term.get();
    terms_.push_back(std::move(term));
    return raw;
  }
  template <class Term, class... Args>
  Term* emplace(Args&&... args) {
    return add(std::make_unique<Term>(std::forward<Args>(args)...));
  }

  void operator()(const RolloutView& r, Eigen::ArrayXf& out) {
    out.resize(r.samples());
    out.setZero();
    for (auto& term : terms_) term->accumulate(r, out);
  }

  const std::vector<std::unique_ptr<RewardTerm>>& terms() const { return terms_; }
  /// The first term of a given type, or nullptr.
  template <class Term>
  Term* find() const {
    for (const auto& t : terms_)
      if (auto* p = dynamic_cast<Term*>(t.get())) return p;
    return nullptr;
  }

 private:
  std::vector<std::unique_ptr<RewardTerm>> terms_;
};

/// The paper's reward (Eq. 6): goal progress, plus traversability when predictor is not null.
CompositeReward make_paper_reward(const Config& config, ErrorPredictor* predictor);

}  // namespace mepnav
