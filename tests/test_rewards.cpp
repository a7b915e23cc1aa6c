// Reward terms (paper Eqs. 3-6) against closed forms.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "mepnav/error.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/plan/rewards.hpp"

namespace mepnav {
namespace {

/// Straight-line rollouts: sample i moves from `start` along heading[i] at speed[i] for H steps of dt.
struct Lines {
  Eigen::ArrayXXf v, w, x, y, yaw;
  RolloutView view;
  Lines(const std::vector<float>& speed, const std::vector<float>& heading, int horizon, float dt,
        Eigen::Vector2f goal, Eigen::Vector2d origin = Eigen::Vector2d::Zero()) {
    const int n = int(speed.size());
    v.resize(n, horizon);
    w.setZero(n, horizon);
    x.resize(n, horizon + 1);
    y.resize(n, horizon + 1);
    yaw.resize(n, horizon + 1);
    for (int i = 0; i < n; ++i) {
      v.row(i).setConstant(speed[i]);
      yaw.row(i).setConstant(heading[i]);
      for (int t = 0; t <= horizon; ++t) {
        x(i, t) = speed[i] * dt * t * std::cos(heading[i]);
        y(i, t) = speed[i] * dt * t * std::sin(heading[i]);
      }
    }
    view.origin = origin;
    view.goal = goal;
    view.dt = dt;
    view.v = &v;
    view.omega = &w;
    view.x = &x;
    view.y = &y;
    view.yaw = &yaw;
  }
};

constexpr float kPiF = 3.14159265f;

TEST(GoalReward, ClosedFormsForStraightLinesTowardAFarGoal) {
  // eta = 1 / (v_max H dt) = 1 / (0.8 * 20 * 0.1) = 0.625
  const Config c;
  GoalReward goal(c.reward, c.model, 20);
  EXPECT_FLOAT_EQ(goal.eta(), 0.625f);
  // Goal 1 km ahead: direction (g - p_t)/|g - p_t| is (almost) constant.
  Lines l({0.8f, 0.4f, 0.8f, 0.8f, 0.8f}, {0.0f, 0.0f, kPiF / 3, kPiF / 2, kPiF}, 20, 0.1f, {1000.0f, 0.0f});
  Eigen::ArrayXf r = Eigen::ArrayXf::Zero(5);
  goal.accumulate(l.view, r);
  EXPECT_NEAR(r[0], 1.0, 1e-5);  // full speed straight at the goal: the normalisation's maximum
  EXPECT_NEAR(r[1], 0.5, 1e-5);  // half speed
  EXPECT_NEAR(r[2], 0.5, 1e-3);  // 60 degrees off: cos = 0.5
  EXPECT_NEAR(r[3], 0.0, 1e-3);  // perpendicular
  EXPECT_EQ(r[4], 0.0f);         // away: -1 clipped to 0 (Eq. 4)
  EXPECT_TRUE(goal.last_values().isApprox(r));

  // alpha scales before the clip: 2 * 0.5 -> 1, 2 * 1 -> clipped to 1.
  RewardOptions ro = c.reward;
  ro.alpha = 2.0;
  GoalReward doubled(ro, c.model, 20);
  r.setZero();
  doubled.accumulate(l.view, r);
  EXPECT_NEAR(r[0], 1.0, 1e-5);
  EXPECT_NEAR(r[1], 1.0, 1e-5);

  // Without the lower clip, moving away is -1.
  ro = c.reward;
  ro.goal_lower_clip = false;
  GoalReward unclipped(ro, c.model, 20);
  r.setZero();
  unclipped.accumulate(l.view, r);
  EXPECT_NEAR(r[4], -1.0, 1e-5);
  EXPECT_NEAR(r[0], 1.0, 1e-5);
}

TEST(GoalReward, PassingTheGoalCountsTheStepsBeyondItAsNegative) {
  // 0.08 m steps along x, goal at x = 1: steps 0..12 start before the goal (+0.08 each), steps
  // 13..19 start beyond it (-0.08 each): R_g = 0.08 (13 - 7) = 0.48, eta R_g = 0.3.
  const Config c;
  GoalReward goal(c.reward, c.model, 20);
  Lines l({0.8f}, {0.0f}, 20, 0.1f, {1.0f, 0.0f});
  Eigen::ArrayXf r = Eigen::ArrayXf::Zero(1);
  goal.accumulate(l.view, r);
  EXPECT_NEAR(r[0], 0.3, 1e-5);
}

TEST(GoalReward, AStepFromTheGoalItselfContributesNothing) {
  const Config c;
  GoalReward goal(c.reward, c.model, 20);
  Lines l({0.8f}, {0.0f}, 20, 0.1f, {0.0f, 0.0f});  // starts on the goal, then moves away
  Eigen::ArrayXf r = Eigen::ArrayXf::Zero(1);
  goal.accumulate(l.view, r);
  EXPECT_TRUE(std::isfinite(r[0]));
  EXPECT_EQ(r[0], 0.0f);
  RewardOptions ro = c.reward;
  ro.goal_lower_clip = false;
  GoalReward unclipped(ro, c.model, 20);
  r.setZero();
  unclipped.accumulate(l.view, r);
  EXPECT_NEAR(r[0], -0.625 * 0.08 * 19, 1e-5);  // the 19 steps after leaving it, each -0.08
}

TEST(TraversabilityReward, BothFormsAndTheClamp) {
  const float beta = 0.1f, sigma = 10.0f, clamp = 30.0f;
  const auto cont = TraversabilityForm::kContinuous, paper = TraversabilityForm::kPaper;
  // At or below the threshold: 0 in both forms.
  EXPECT_EQ(traversability_reward(0.0f, beta, sigma, clamp, cont), 0.0f);
  EXPECT_EQ(traversability_reward(0.1f, beta, sigma, clamp, cont), 0.0f);
  EXPECT_EQ(traversability_reward(0.1f, beta, sigma, clamp, paper), 0.0f);
  // Above: sigma (s - beta) = 1.
  EXPECT_NEAR(traversability_reward(0.2f, beta, sigma, clamp, cont), -(std::exp(1.0) - 1.0), 1e-5);
  EXPECT_NEAR(traversability_reward(0.2f, beta, sigma, clamp, paper), -std::exp(1.0) - 1.0, 1e-5);
  // Just above the threshold: the continuous form starts at 0, the paper's jumps to -2.
  EXPECT_NEAR(traversability_reward(0.1001f, beta, sigma, clamp, cont), 0.0, 1e-2);
  EXPECT_NEAR(traversability_reward(0.1001f, beta, sigma, clamp, paper), -2.0, 1e-2);
  // Far above: the exponent is clamped, nothing overflows.
  const float big = traversability_reward(1e6f, beta, sigma, clamp, cont);
  EXPECT_TRUE(std::isfinite(big));
  EXPECT_NEAR(big, -(std::exp(30.0) - 1.0), 1e7);
  EXPECT_TRUE(std::isfinite(traversability_reward(std::numeric_limits<float>::max(), beta, sigma, 80.0f, paper)));
  EXPECT_EQ(traversability_reward(1e6f, beta, sigma, clamp, paper),
            traversability_reward(100.0f, beta, sigma, clamp, paper));
  // NaN propagates (the planner counts and drops it).
  EXPECT_TRUE(std::isnan(traversability_reward(std::nanf(""), beta, sigma, clamp, cont)));
}

/// Returns tau_i = scale * i (metres) for sample i.
class LinearPredictor : public ErrorPredictor {
 public:
  explicit LinearPredictor(float scale, int horizon = 20, int extra = 0)
      : scale_(scale), horizon_(horizon), extra_(extra) {}
  int horizon() const override { return horizon_; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>&) override {}
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
    tau.resize(v.rows() + extra_);
    for (Eigen::Index i = 0; i < tau.size(); ++i) tau[i] = scale_ * float(i);
  }

 private:
  float scale_;
  int horizon_, extra_;
};

TEST(TraversabilityReward, FromAPredictorNormalisedByEta) {
  const Config c;
  LinearPredictor predictor(0.16f);  // tau = 0, 0.16, 0.32 m -> s = eta tau = 0, 0.1, 0.2
  TraversabilityReward term(&predictor, c.reward, c.model, 20);
  Lines l({0.5f, 0.5f, 0.5f}, {0.0f, 0.0f, 0.0f}, 20, 0.1f, {5.0f, 0.0f});
  Eigen::ArrayXf r = Eigen::ArrayXf::Constant(3, 1.0f);
  term.accumulate(l.view, r);
  EXPECT_NEAR(r[0], 1.0, 1e-6);
  EXPECT_NEAR(r[1], 1.0, 1e-5);
  EXPECT_NEAR(r[2], 1.0 - (std::exp(1.0) - 1.0), 1e-4);
  EXPECT_NEAR(term.last_tau()[2], 0.32, 1e-6);

  RewardOptions paper = c.reward;
  paper.form = TraversabilityForm::kPaper;
  TraversabilityReward literal(&predictor, paper, c.model, 20);
  r.setZero();
  literal.accumulate(l.view, r);
  EXPECT_NEAR(r[2], -std::exp(1.0) - 1.0, 1e-4);
}

// Neighbourhood pessimism (reward.neighbour_radius): straight lines of 1 m (0.5 m/s, 20 x 0.1 s);
// headings 0 and 0.1 rad end d = 2 sin(0.05) = 0.09996 m apart (their largest gap), heading 2 rad far
// away. tau = 0, 0.16, 0.32 m (LinearPredictor).
TEST(TraversabilityReward, NeighbourhoodPessimismRaisesASampleToItsNeighboursDanger) {
  Config c;
  c.reward.neighbour_radius = 0.1;
  LinearPredictor predictor(0.16f);
  TraversabilityReward term(&predictor, c.reward, c.model, 20);
  Lines l({0.5f, 0.5f, 0.5f}, {0.0f, 0.1f, 2.0f}, 20, 0.1f, {5.0f, 0.0f});
  Eigen::ArrayXf r = Eigen::ArrayXf::Zero(3);
  term.accumulate(l.view, r);
  const double d01 = 2.0 * std::sin(0.05);
  const double pooled0 = std::exp(-d01 * d01 / (2.0 * 0.1 * 0.1)) * 0.16;  // 0.0971: sample 1's danger
  ASSERT_EQ(term.last_scored_tau().size(), 3);
  EXPECT_NEAR(term.last_scored_tau()[0], pooled0, 1e-5);
  EXPECT_NEAR(term.last_scored_tau()[1], 0.16, 1e-6);  // its neighbour is safer: its own tau~
  EXPECT_NEAR(term.last_scored_tau()[2], 0.32, 1e-6);  // far from both
  EXPECT_NEAR(term.last_tau()[0], 0.0, 1e-7);          // the predictor's output is kept as it was
  // Eq. 5 scored the pooled values: sample 2 (s = 0.625 * 0.32 = 0.2) as before, sample 0 below beta.
  const float eta = float(reward_eta(c.model.v_max, 20, 0.1));
  EXPECT_NEAR(r[2], traversability_reward(eta * 0.32f, 0.1f, 10.0f, 30.0f, TraversabilityForm::kContinuous), 1e-5);

  // Off (0): the scored tau~ is the raw one.
  Config off;
  TraversabilityReward plain(&predictor, off.reward, off.model, 20);
  plain.accumulate(l.view, r);
  EXPECT_EQ(plain.last_scored_tau()[0], 0.0f);

  // A wider radius takes the far sample in too: exp(-d02^2 / (2 r^2)) 0.32 with d02 = 2 sin(1).
  Eigen::ArrayXf out, scratch;
  pool_neighbour_tau(l.x, l.y, term.last_tau(), 2.0f, out, scratch);
  const double d02 = 2.0 * std::sin(1.0);
  EXPECT_NEAR(out[0], std::max(std::exp(-d01 * d01 / 8.0) * 0.16, std::exp(-d02 * d02 / 8.0) * 0.32), 1e-5);
  EXPECT_GE(out[1], 0.16f);
}

// Path-relative error (reward.path_floor = 0.25): defaults v_max 0.8 m/s, H = 20, dt 0.1 s, so
// v_max H dt = 1.6 m and the floor 0.4 m. tau = 0, 0.16, 0.32, 0.48 m (LinearPredictor) for samples
// at 0.8, 0.4, 0.1 and 0.8 m/s: commanded paths 1.6, 0.8, 0.2 (-> the floor 0.4) and 1.6 m.
TEST(TraversabilityReward, PathRelativeErrorChargesSlowSamplesByTheirOwnPath) {
  Config c;
  c.reward.path_floor = 0.25;
  LinearPredictor predictor(0.16f);
  TraversabilityReward term(&predictor, c.reward, c.model, 20);
  Lines l({0.8f, 0.4f, 0.1f, 0.8f}, {0.0f, 0.0f, 0.0f, 0.0f}, 20, 0.1f, {5.0f, 0.0f});
  Eigen::ArrayXf r = Eigen::ArrayXf::Zero(4);
  term.accumulate(l.view, r);
  auto eq5 = [](double s) { return traversability_reward(float(s), 0.1f, 10.0f, 30.0f, TraversabilityForm::kContinuous); };
  EXPECT_NEAR(r[0], 0.0, 1e-6);                     // no error
  EXPECT_NEAR(r[1], eq5(0.16 / 0.8), 1e-4);        // s = 0.2: the paper's eta would give 0.1, no charge
  EXPECT_NEAR(r[1], -(std::exp(1.0) - 1.0), 1e-4);
  EXPECT_NEAR(r[2], eq5(0.32 / 0.4), 1e-4 * std::exp(7.0));  // the floor, not 0.2 m: s = 0.8
  EXPECT_NEAR(r[3], eq5(0.48 / 1.6), 1e-3);        // at v_max: the paper's s = eta tau
  // 1 (the default) is the paper's eta for every sample, bit for bit.
  Config paper;
  TraversabilityReward plain(&predictor, paper.reward, paper.model, 20);
  Eigen::ArrayXf q = Eigen::ArrayXf::Zero(4);
  plain.accumulate(l.view, q);
  const float eta = float(reward_eta(paper.model.v_max, 20, 0.1));
  for (int i = 0; i < 4; ++i) EXPECT_EQ(q[i], eq5(eta * (0.16f * float(i)))) << i;
}

TEST(TraversabilityReward, NeighbourhoodPessimismKeepsNonFiniteValuesToThemselves) {
  Lines l({0.5f, 0.5f, 0.5f}, {0.0f, 0.05f, 0.1f}, 20, 0.1f, {5.0f, 0.0f});
  Eigen::ArrayXf tau(3), out, scratch;
  tau << 0.1f, std::nanf(""), std::numeric_limits<float>::infinity();
  pool_neighbour_tau(l.x, l.y, tau, 0.5f, out, scratch);
  EXPECT_NEAR(out[0], 0.1f, 1e-7);  // neither the NaN nor the infinity spread to it
  EXPECT_TRUE(std::isnan(out[1]));  // and they stay what they were: the planner drops them
  EXPECT_TRUE(std::isinf(out[2]));
  // Negative outputs raise no neighbour, and a sample keeps its own value.
  tau << -0.2f, 0.05f, -1.0f;
  pool_neighbour_tau(l.x, l.y, tau, 0.5f, out, scratch);
  EXPECT_GT(out[0], 0.0f);
  EXPECT_LT(out[0], 0.05f);
  EXPECT_NEAR(out[1], 0.05f, 1e-7);
}

TEST(TraversabilityReward, RejectsAMismatchedPredictor) {
  const Config c;
  LinearPredictor wrong_h(0.1f, 10);
  EXPECT_THROW(TraversabilityReward(&wrong_h, c.reward, c.model, 20), Error);
  EXPECT_THROW(TraversabilityReward(nullptr, c.reward, c.model, 20), Error);
  LinearPredictor wrong_n(0.1f, 20, 1);  // returns N + 1 values
  TraversabilityReward term(&wrong_n, c.reward, c.model, 20);
  Lines l({0.5f, 0.5f}, {0.0f, 0.0f}, 20, 0.1f, {5.0f, 0.0f});
  Eigen::ArrayXf r = Eigen::ArrayXf::Zero(2);
  EXPECT_THROW(term.accumulate(l.view, r), Error);
}

TEST(ObstaclePenaltyReward, PenalisesRolloutsEnteringAnInflatedCircle) {
  // Origin at (1000, 2000): circles are world coordinates, rollouts are relative to the origin.
  const Eigen::Vector2d origin(1000.0, 2000.0);
  Lines l({0.8f, 0.8f, 0.8f}, {0.0f, kPiF / 2, kPiF}, 20, 0.1f, {5.0f, 0.0f}, origin);
  // A circle 1 m ahead on the x axis, radius 0.3; robot radius 0.2: sample 0 (along +x) passes
  // through it; sample 1 (along +y) stays > 1 m away; sample 2 drives away.
  ObstaclePenaltyReward term({{1001.0, 2000.0, 0.3}}, 0.2, -7.0f);
  Eigen::ArrayXf r = Eigen::ArrayXf::Zero(3);
  term.accumulate(l.view, r);
  EXPECT_EQ(r[0], -7.0f);
  EXPECT_EQ(r[1], 0.0f);
  EXPECT_EQ(r[2], 0.0f);
  // Inflation: a circle at distance 1.0 beside the +y line (at (1000.45, 2001)) is missed by the bare
  // radius 0.3 but hit with the robot radius 0.2 (0.45 < 0.5).
  term.set_circles({{1000.45, 2001.0, 0.3}});
  r.setZero();
  term.accumulate(l.view, r);
  EXPECT_EQ(r[1], -7.0f);
  ObstaclePenaltyReward bare({{1000.45, 2001.0, 0.3}}, 0.0, -7.0f);
  r.setZero();
  bare.accumulate(l.view, r);
  EXPECT_EQ(r[1], 0.0f);
  // The start state is not tested: a robot inside a circle is not penalised for where it is.
  ObstaclePenaltyReward around_start({{1000.0, 2000.0, 0.05}}, 0.0, -7.0f);  // state 1 is 0.08 m out
  r.setZero();
  around_start.accumulate(l.view, r);
  EXPECT_TRUE((r == 0.0f).all());
}

TEST(UnseenGroundReward, ChargesTheShareOfTheRolloutOutsideTheFieldOfView) {
  // Start yaw 0 for every sample (the camera looks along +x), straight lines at 0, 30, 60, 90 and
  // 180 degrees; 69 degree field of view (half 34.5): 0 and 30 stay in view. The others leave the
  // 0.5 m self radius at t = 7 (0.08 m per step), so 14 of their 20 positions are unseen.
  Lines l({0.8f, 0.8f, 0.8f, 0.8f, 0.8f}, {0.0f, kPiF / 6, kPiF / 3, kPiF / 2, kPiF}, 20, 0.1f, {5.0f, 0.0f});
  l.yaw.col(0).setZero();
  UnseenGroundReward term(69.0 * 3.14159265358979 / 180.0, 2.0f, 0.5f);
  Eigen::ArrayXf r = Eigen::ArrayXf::Constant(5, 1.0f);
  term.accumulate(l.view, r);
  EXPECT_FLOAT_EQ(r[0], 1.0f);
  EXPECT_FLOAT_EQ(r[1], 1.0f);
  for (int i = 2; i < 5; ++i) EXPECT_NEAR(r[i], 1.0f - 2.0f * 14.0f / 20.0f, 1e-6) << i;
  // A wider camera (120 degrees, half 60) sees the 60-degree line too (on its edge: in view).
  UnseenGroundReward wide(120.0 * 3.14159265358979 / 180.0 + 1e-6, 2.0f, 0.5f);
  r.setZero();
  wide.accumulate(l.view, r);
  EXPECT_EQ(r[2], 0.0f);
  EXPECT_LT(r[3], 0.0f);
  // The self radius: with 2 m nothing of the 1.6 m lines counts.
  UnseenGroundReward blind_spot(69.0 * 3.14159265358979 / 180.0, 2.0f, 2.0f);
  r.setZero();
  blind_spot.accumulate(l.view, r);
  EXPECT_TRUE((r == 0.0f).all());
  EXPECT_THROW(UnseenGroundReward(0.0, 1.0f, 0.5f), Error);
  EXPECT_THROW(UnseenGroundReward(3.2, 1.0f, 0.5f), Error);
  // make_paper_reward adds it only with a predictor and a positive weight.
  Config c;
  c.reward.unseen_weight = 1.0;
  LinearPredictor predictor(0.16f);
  EXPECT_NE(make_paper_reward(c, &predictor).find<UnseenGroundReward>(), nullptr);
  EXPECT_EQ(make_paper_reward(c, nullptr).find<UnseenGroundReward>(), nullptr);
  c.reward.unseen_weight = 0.0;
  EXPECT_EQ(make_paper_reward(c, &predictor).find<UnseenGroundReward>(), nullptr);
}

TEST(CompositeReward, SumsItsTerms) {
  const Config c;
  LinearPredictor predictor(0.16f);
  CompositeReward reward = make_paper_reward(c, &predictor);
  ASSERT_EQ(reward.terms().size(), 2u);
  EXPECT_EQ(reward.terms()[0]->name(), "goal");
  EXPECT_EQ(reward.terms()[1]->name(), "traversability");
  ASSERT_NE(reward.find<GoalReward>(), nullptr);
  EXPECT_EQ(reward.find<ObstaclePenaltyReward>(), nullptr);
  Lines l({0.8f, 0.4f, 0.8f}, {0.0f, 0.0f, 0.0f}, 20, 0.1f, {1000.0f, 0.0f});
  Eigen::ArrayXf r;
  reward(l.view, r);
  ASSERT_EQ(r.size(), 3);
  EXPECT_NEAR(r[0], 1.0, 1e-5);
  EXPECT_NEAR(r[1], 0.5, 1e-5);
  EXPECT_NEAR(r[2], 1.0 - (std::exp(1.0) - 1.0), 1e-4);
  EXPECT_EQ(make_paper_reward(c, nullptr).terms().size(), 1u);
}

}  // namespace
}  // namespace mepnav
