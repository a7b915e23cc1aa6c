#include "mepnav/plan/rewards.hpp"

#include <algorithm>
#include <cmath>

#include "mepnav/error.hpp"
#include "mepnav/nn/error_predictor.hpp"

namespace mepnav {
namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

void GoalReward::accumulate(const RolloutView& r, Eigen::ArrayXf& reward) {
  const Eigen::Index n = r.samples(), horizon = r.horizon();
  const auto& x = *r.x;
  const auto& y = *r.y;
  values_.resize(n);
  values_.setZero();
  inv_dist_.resize(n);
  const float gx = r.goal.x(), gy = r.goal.y();
  for (Eigen::Index t = 0; t < horizon; ++t) {
    inv_dist_ = ((gx - x.col(t)).square() + (gy - y.col(t)).square()).sqrt();
    // On the goal the direction (g - p_t) / ||g - p_t|| is undefined: that step contributes 0.
    inv_dist_ = (inv_dist_ > 1e-6f).select(inv_dist_.inverse(), 0.0f);
    values_ += ((x.col(t + 1) - x.col(t)) * (gx - x.col(t)) + (y.col(t + 1) - y.col(t)) * (gy - y.col(t))) *
               inv_dist_;
  }
  // Eq. 4: alpha is inside R_g (Eq. 3), so it scales before the clip to [0, 1].
  if (lower_clip_)
    values_ = (values_ * (alpha_ * eta_)).max(0.0f).min(1.0f);
  else
    values_ = (values_ * (alpha_ * eta_)).min(1.0f);
  reward += values_;
}

float traversability_reward(float s, float beta, float sigma, float max_exponent, TraversabilityForm form) {
  if (s <= beta) return 0.0f;  // false for NaN: NaN goes on and stays NaN
  const float e = sigma * (s - beta);
  const float clamped = (std::isnan(e) || e < max_exponent) ? e : max_exponent;  // NaN stays NaN
  const float g = std::exp(clamped);
  return form == TraversabilityForm::kPaper ? -g - 1.0f : -(g - 1.0f);
}

TraversabilityReward::TraversabilityReward(ErrorPredictor* predictor, const RewardOptions& reward,
                                           const ModelOptions& model, int horizon)
    : predictor_(predictor),
      eta_(float(reward_eta(model.v_max, horizon, model.dt))),
      beta_(float(reward.beta)),
      sigma_(float(reward.sigma)),
      max_exponent_(float(reward.max_exponent)),
      neighbour_radius_(float(reward.neighbour_radius)),
      path_floor_(float(reward.path_floor)),
      max_path_(float(model.v_max * horizon * model.dt)),
      dt_(float(model.dt)),
      form_(reward.form) {
  if (!predictor_) throw Error("TraversabilityReward needs a predictor (got null)");
  if (predictor_->horizon() != horizon)
    throw Error({"", 0, 0, "label.horizon"}, "the predictor expects H = " + std::to_string(predictor_->horizon()) +
                                                   " actions, the planner uses " + std::to_string(horizon));
}

void TraversabilityReward::accumulate(const RolloutView& r, Eigen::ArrayXf& reward) {
  const Eigen::Index n = r.samples();
  predictor_->predict(*r.v, *r.omega, tau_);
  if (tau_.size() != n)
    throw Error("the error predictor returned " + std::to_string(tau_.size()) + " values for " +
                std::to_string(n) + " sequences");
  if (neighbour_radius_ > 0.0f) pool_neighbour_tau(*r.x, *r.y, tau_, neighbour_radius_, pooled_, d2_);
  const Eigen::ArrayXf& scored = last_scored_tau();
  values_.resize(n);
  if (path_floor_ < 1.0f) {
    // Path-relative error: each sample's tau~ over its own commanded path (at least the floor).
    // v is column-major (N, H): one pass down its columns, not N strided row reads.
    path_ = (dt_ * r.v->abs().rowwise().sum()).max(path_floor_ * max_path_);
    for (Eigen::Index i = 0; i < n; ++i)
      values_[i] = traversability_reward(scored[i] / path_[i], beta_, sigma_, max_exponent_, form_);
  } else {
    for (Eigen::Index i = 0; i < n; ++i)
      values_[i] = traversability_reward(eta_ * scored[i], beta_, sigma_, max_exponent_, form_);
  }
  reward += values_;
}

void pool_neighbour_tau(const Eigen::ArrayXXf& x, const Eigen::ArrayXXf& y, const Eigen::ArrayXf& tau,
                        float radius, Eigen::ArrayXf& out, Eigen::ArrayXf& d2) {
  const Eigen::Index n = tau.size(), steps = x.cols();
  out = tau;
  if (!(radius > 0.0f) || n < 2) return;
  d2.resize(n);
  const float inv_two_r2 = 1.0f / (2.0f * radius * radius);
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(tau[i])) continue;  // stays non-finite: the planner drops it
    // d_ij^2 = max_t ||p_i(t) - p_j(t)||^2 over t = 1..H, for all j at once (j is the fast dimension).
    d2.setZero();
    for (Eigen::Index t = 1; t < steps; ++t)
      d2 = d2.max((x.col(t) - x(i, t)).square() + (y.col(t) - y(i, t)).square());
    float worst = tau[i];
    for (Eigen::Index j = 0; j < n; ++j) {
      const float tj = tau[j];
      if (!(tj > 0.0f) || !std::isfinite(tj)) continue;  // NaN, infinite or <= 0: no neighbour's danger
      const float e = d2[j] * inv_two_r2;
      if (e < 40.0f) worst = std::max(worst, std::exp(-e) * tj);  // exp(-40) * tau is nothing
    }
    out[i] = worst;
  }
}

void ObstaclePenaltyReward::accumulate(const RolloutView& r, Eigen::ArrayXf& reward) {
  const Eigen::Index n = r.samples(), horizon = r.horizon();
  const auto& x = *r.x;
  const auto& y = *r.y;
  hit_.resize(n);
  hit_.setConstant(false);
  for (const Circle& c : circles_) {
    // Circles are in world coordinates; the rollouts are relative to r.origin (double -> float
    // after the subtraction, so precision is kept near the robot).
    const float cx = float(c.x - r.origin.x()), cy = float(c.y - r.origin.y());
    const float reach = float(c.radius + robot_radius_);
    const float reach2 = reach * reach;
    for (Eigen::Index t = 1; t <= horizon; ++t)
      hit_ = hit_ || ((x.col(t) - cx).square() + (y.col(t) - cy).square() < reach2);
  }
  values_.resize(n);
  values_ = hit_.select(Eigen::ArrayXf::Constant(n, penalty_), 0.0f);
  reward += values_;
}

UnseenGroundReward::UnseenGroundReward(double hfov_rad, float weight, float self_radius)
    : tan_half_(float(std::tan(0.5 * hfov_rad))), weight_(weight), self_radius2_(self_radius * self_radius) {
  if (!(hfov_rad > 0.0 && hfov_rad < kPi)) throw Error("unseen-ground reward: the field of view must be in (0, 180) degrees");
}

void UnseenGroundReward::accumulate(const RolloutView& r, Eigen::ArrayXf& reward) {
  const Eigen::Index n = r.samples(), horizon = r.horizon();
  const auto& x = *r.x;
  const auto& y = *r.y;
  count_.setZero(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    // The start yaw is the same for every sample; reading it per sample keeps the term exact if a
    // caller ever mixes starts. In view: ahead (along >= 0) and |across| <= tan(hfov / 2) * along.
    const float c = std::cos((*r.yaw)(i, 0)), s = std::sin((*r.yaw)(i, 0));
    float unseen = 0;
    for (Eigen::Index t = 1; t <= horizon; ++t) {
      const float px = x(i, t), py = y(i, t);
      const float along = c * px + s * py, across = -s * px + c * py;
      const bool near = px * px + py * py <= self_radius2_;
      const bool in_view = along >= 0.0f && std::abs(across) <= tan_half_ * along;
      unseen += (near || in_view) ? 0.0f : 1.0f;
    }
    count_[i] = unseen;
  }
  values_ = -weight_ / float(horizon) * count_;
  reward += values_;
}

CompositeReward make_paper_reward(const Config& config, ErrorPredictor* predictor) {
  CompositeReward reward;
  reward.emplace<GoalReward>(config.reward, config.model, config.label.horizon);
  if (predictor) reward.emplace<TraversabilityReward>(predictor, config.reward, config.model, config.label.horizon);
  if (predictor && config.reward.unseen_weight > 0.0)
    reward.emplace<UnseenGroundReward>(config.camera.hfov_deg * kPi / 180.0, float(config.reward.unseen_weight),
                                       float(config.reward.unseen_self_radius));
  return reward;
}

}  // namespace mepnav
