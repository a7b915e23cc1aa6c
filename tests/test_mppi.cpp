// MppiPlanner: the PDDM step order against hand-computed values, clipping, determinism, and a
// goal-only planner driving the canonical Dubins car to goals all around it.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "mepnav/model/angles.hpp"
#include "mepnav/model/dubins.hpp"
#include "mepnav/plan/mppi.hpp"
#include "mepnav/random.hpp"
#include "mepnav/plan/rewards.hpp"

namespace mepnav {

// Every member of the planner compiles for the Navigator's instantiation.
template class MppiPlanner<DubinsModelf, CompositeReward>;

namespace {

/// A reward that returns fixed values, whatever the rollouts.
struct FixedReward {
  Eigen::ArrayXf values;
  int calls = 0;
  void operator()(const RolloutView& r, Eigen::ArrayXf& out) {
    ++calls;
    ASSERT_EQ(values.size(), r.samples());
    out = values;
  }
};

using FixedPlanner = MppiPlanner<DubinsModelf, FixedReward>;

constexpr int kSmallHorizon = 2;

PlannerOptions small_options() {
  PlannerOptions o;
  o.samples = 3;
  o.noise_std = {0.5, 0.5};
  o.smoothing = 0.5;
  o.gamma = 50;
  o.gamma_reference_samples = 0;  // the hand values below use gamma itself
  return o;
}

ControlLimits paper_limits() { return ControlLimits::from(ModelOptions{}, false); }

TEST(Mppi, FilterClipAndWeightsMatchHandValuesN3H2) {
  FixedReward reward;
  reward.values.resize(3);
  reward.values << 1.0f, 0.98f, 0.9f;
  FixedPlanner planner(small_options(), kSmallHorizon, paper_limits(), DubinsModelf(ModelOptions{}), reward);
  planner.set_previous_action({0.4f, 0.2f});
  Eigen::ArrayXXf ev(3, 2), ew(3, 2);
  ev << 1, 2, -2, 0.5, 0.4, -1;  // standard normal draws; scaled by 0.5
  ew << 4, 0, 0, 0, -4, 1;
  planner.set_noise_override(ev, ew);
  const Eigen::Vector2f u = planner.plan({0, 0, 0}, {5, 0});

  // By hand, beta = 0.5, mu = 0, u_{-1} = (0.4, 0.2):
  //   v_0 = 0.5 (0.5 e) + 0.2         -> 0.45, -0.3, 0.3   -> clip [0, 0.8] -> 0.45, 0, 0.3
  //   v_1 = 0.5 (0.5 e) + 0.5 v_0     -> 0.725, -0.025, -0.1 (unclipped v_0 filtered) -> 0.725, 0, 0
  //   w_0 = 0.5 (0.5 e) + 0.1         -> 1.1, 0.1, -0.9    -> clip [-1, 1] -> 1, 0.1, -0.9
  //   w_1 = 0.5 (0.5 e) + 0.5 w_0     -> 0.55, 0.05, -0.2  (filtered from the unclipped 1.1)
  Eigen::ArrayXXf v(3, 2), w(3, 2);
  v << 0.45, 0.725, 0, 0, 0.3, 0;
  w << 1.0, 0.55, 0.1, 0.05, -0.9, -0.2;
  EXPECT_TRUE(planner.samples_v().isApprox(v, 1e-6f)) << planner.samples_v();
  EXPECT_TRUE(planner.samples_omega().isApprox(w, 1e-6f)) << planner.samples_omega();

  // w_i = exp(50 (R_i - 1)) = 1, e^-1, e^-5
  const double w0 = 1, w1 = std::exp(-1.0), w2 = std::exp(-5.0), sum = w0 + w1 + w2;
  EXPECT_NEAR(planner.weights()[0], w0 / sum, 1e-6);
  EXPECT_NEAR(planner.weights()[1], w1 / sum, 1e-6);
  EXPECT_NEAR(planner.weights()[2], w2 / sum, 1e-6);
  EXPECT_NEAR(planner.effective_sample_size(), sum * sum / (w0 * w0 + w1 * w1 + w2 * w2), 1e-4);
  const double mu_v0 = (0.45 * w0 + 0 * w1 + 0.3 * w2) / sum;
  const double mu_v1 = (0.725 * w0 + 0 * w1 + 0 * w2) / sum;
  const double mu_w0 = (1.0 * w0 + 0.1 * w1 - 0.9 * w2) / sum;
  const double mu_w1 = (0.55 * w0 + 0.05 * w1 - 0.2 * w2) / sum;
  EXPECT_NEAR(planner.mean()(0, 0), mu_v0, 1e-6);
  EXPECT_NEAR(planner.mean()(1, 0), mu_v1, 1e-6);
  EXPECT_NEAR(planner.mean()(0, 1), mu_w0, 1e-6);
  EXPECT_NEAR(planner.mean()(1, 1), mu_w1, 1e-6);
  // Executed: mu_0.
  EXPECT_NEAR(u.x(), mu_v0, 1e-6);
  EXPECT_NEAR(u.y(), mu_w0, 1e-6);
  EXPECT_EQ(planner.previous_action(), u);
  EXPECT_EQ(planner.stats().best_sample, 0);
  EXPECT_FLOAT_EQ(planner.stats().best_reward, 1.0f);
  EXPECT_NEAR(planner.stats().mean_reward, (1.0 + 0.98 + 0.9) / 3, 1e-6);

  // Next step: mu is shifted (mu_0 <- mu_1, mu_1 repeated) and the filter starts from the executed u.
  Eigen::ArrayXXf zero = Eigen::ArrayXXf::Zero(3, 2);
  planner.set_noise_override(zero, zero);
  planner.plan({0, 0, 0}, {5, 0});
  // All three samples are identical: v_0 = 0.5 mu_v1 + 0.5 u_v, v_1 = 0.5 mu_v1 + 0.5 v_0.
  const double v0 = 0.5 * mu_v1 + 0.5 * mu_v0, v1 = 0.5 * mu_v1 + 0.5 * v0;
  const double om0 = 0.5 * mu_w1 + 0.5 * mu_w0, om1 = 0.5 * mu_w1 + 0.5 * om0;
  EXPECT_NEAR(planner.mean()(0, 0), v0, 1e-6);
  EXPECT_NEAR(planner.mean()(1, 0), v1, 1e-6);
  EXPECT_NEAR(planner.mean()(0, 1), om0, 1e-6);
  EXPECT_NEAR(planner.mean()(1, 1), om1, 1e-6);
}

TEST(Mppi, ShiftRepeatsTheLastEntry) {
  PlannerOptions o = small_options();
  o.samples = 4;
  o.smoothing = 1.0;  // no filtering: with zero noise the samples equal the shifted mean
  FixedReward reward;
  reward.values = Eigen::ArrayXf::Zero(4);
  FixedPlanner planner(o, 3, paper_limits(), DubinsModelf(ModelOptions{}), reward);
  Eigen::ArrayXXf ev(4, 3), ew(4, 3);
  ev << 0.2, 0.4, 0.6, 0.2, 0.4, 0.6, 0.2, 0.4, 0.6, 0.2, 0.4, 0.6;
  ew = -ev;
  planner.set_noise_override(ev, ew);
  planner.plan({0, 0, 0}, {1, 0});
  const auto before = planner.mean();
  EXPECT_NEAR(before(2, 0), 0.3, 1e-6);
  planner.set_noise_override(Eigen::ArrayXXf::Zero(4, 3), Eigen::ArrayXXf::Zero(4, 3));
  planner.plan({0, 0, 0}, {1, 0});
  EXPECT_NEAR(planner.mean()(0, 0), before(1, 0), 1e-6);
  EXPECT_NEAR(planner.mean()(1, 0), before(2, 0), 1e-6);
  EXPECT_NEAR(planner.mean()(2, 0), before(2, 0), 1e-6);
  EXPECT_NEAR(planner.mean()(2, 1), before(2, 1), 1e-6);
}

TEST(Mppi, SamplesAreClippedToTheLimits) {
  PlannerOptions o;
  o.samples = 500;
  o.noise_std = {5.0, 5.0};
  FixedReward reward;
  reward.values = Eigen::ArrayXf::Zero(500);
  ModelOptions m;
  m.v_max = 0.8;
  m.omega_max = 1.0;
  {
    FixedPlanner planner(o, kSmallHorizon, ControlLimits::from(m, false), DubinsModelf(m), reward);
    planner.plan({0, 0, 0}, {3, 0});
    EXPECT_EQ(planner.samples_v().minCoeff(), 0.0f);  // many samples hit the bound
    EXPECT_EQ(planner.samples_v().maxCoeff(), 0.8f);
    EXPECT_EQ(planner.samples_omega().minCoeff(), -1.0f);
    EXPECT_EQ(planner.samples_omega().maxCoeff(), 1.0f);
  }
  {
    o.allow_reverse = true;
    FixedPlanner planner(o, kSmallHorizon, ControlLimits::from(m, true), DubinsModelf(m), reward);
    const Eigen::Vector2f u = planner.plan({0, 0, 0}, {3, 0});
    EXPECT_EQ(planner.samples_v().minCoeff(), -0.8f);
    EXPECT_EQ(planner.samples_v().maxCoeff(), 0.8f);
    EXPECT_LE(std::fabs(u.x()), 0.8f);
  }
  // set_previous_action clips too.
  FixedPlanner planner(small_options(), kSmallHorizon, paper_limits(), DubinsModelf(m), reward);
  planner.set_previous_action({-3.0f, 7.0f});
  EXPECT_EQ(planner.previous_action(), Eigen::Vector2f(0.0f, 1.0f));
}

TEST(Mppi, NoiseHasTheConfiguredStandardDeviation) {
  PlannerOptions o;
  o.samples = 2000;
  o.smoothing = 1.0;
  o.noise_std = {0.3, 0.7};
  FixedReward reward;
  reward.values = Eigen::ArrayXf::Zero(2000);
  ControlLimits wide{-100.0f, 100.0f, 100.0f};
  FixedPlanner planner(o, 50, wide, DubinsModelf(ModelOptions{}), reward);
  planner.plan({0, 0, 0}, {3, 0});
  auto stats = [](const Eigen::ArrayXXf& a) {
    const double mean = a.mean();
    return std::make_pair(mean, std::sqrt((a - float(mean)).square().mean()));
  };
  const auto [mv, sv] = stats(planner.samples_v());
  const auto [mw, sw] = stats(planner.samples_omega());
  EXPECT_NEAR(mv, 0.0, 0.01);
  EXPECT_NEAR(sv, 0.3, 0.005);
  EXPECT_NEAR(mw, 0.0, 0.02);
  EXPECT_NEAR(sw, 0.7, 0.01);
}

MppiPlanner<DubinsModelf, CompositeReward> goal_planner(const Config& c) {
  return {c.planner, c.label.horizon, ControlLimits::from(c.model, c.planner.allow_reverse), DubinsModelf(c.model),
          make_paper_reward(c, nullptr)};
}

TEST(Mppi, SameSeedSameCommandsAndResetRestarts) {
  Config c;
  c.planner.seed = 42;
  auto a = goal_planner(c);
  auto b = goal_planner(c);
  c.planner.seed = 43;
  auto other = goal_planner(c);
  std::vector<Eigen::Vector2f> first;
  bool differs = false;
  for (int k = 0; k < 5; ++k) {
    const Eigen::Vector3d s(0.1 * k, 0.0, 0.05 * k);
    const Eigen::Vector2f ua = a.plan(s, {4, 3}), ub = b.plan(s, {4, 3}), uo = other.plan(s, {4, 3});
    EXPECT_EQ(ua, ub);
    differs = differs || ua != uo;
    first.push_back(ua);
  }
  EXPECT_TRUE(differs);
  a.reset();
  for (int k = 0; k < 5; ++k) EXPECT_EQ(a.plan({0.1 * k, 0.0, 0.05 * k}, {4, 3}), first[k]);
}

TEST(Mppi, WeightsNeverDenormalAndNonFiniteRewardsAreDropped) {
  PlannerOptions o = small_options();
  o.samples = 5;
  FixedReward reward;
  reward.values.resize(5);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  // gamma (R - max) = -50 * 1.7 = -85 for sample 1: exp would be 1.2e-37 (normal but tiny); -1e13
  // (a clamped traversability penalty) would underflow through the denormals.
  reward.values << 0.0f, -1.7f, -1e13f, nan, -inf;
  FixedPlanner planner(o, kSmallHorizon, paper_limits(), DubinsModelf(ModelOptions{}), reward);
  planner.plan({0, 0, 0}, {1, 0});
  for (int i = 0; i < 5; ++i) EXPECT_NE(std::fpclassify(planner.weights()[i]), FP_SUBNORMAL);
  EXPECT_EQ(planner.weights()[0], 1.0f);
  EXPECT_EQ(planner.weights()[1], 0.0f);
  EXPECT_EQ(planner.weights()[2], 0.0f);
  EXPECT_EQ(planner.weights()[3], 0.0f);
  EXPECT_EQ(planner.weights()[4], 0.0f);
  EXPECT_EQ(planner.stats().dropped_samples, 2);
  EXPECT_TRUE(planner.stats().valid);
  EXPECT_FLOAT_EQ(planner.effective_sample_size(), 1.0f);
  EXPECT_EQ(planner.mean()(0, 0), planner.samples_v()(0, 0));

  // All rewards non-finite: the mean is left alone and the step is reported invalid.
  reward.values.setConstant(nan);
  FixedPlanner bad(o, kSmallHorizon, paper_limits(), DubinsModelf(ModelOptions{}), reward);
  bad.plan({0, 0, 0}, {1, 0});
  EXPECT_FALSE(bad.stats().valid);
  EXPECT_EQ(bad.stats().dropped_samples, 5);
  EXPECT_TRUE(bad.mean().isZero());
}

TEST(Mppi, IterationsRescoreEachTime) {
  PlannerOptions o = small_options();
  o.iterations = 3;
  FixedReward reward;
  reward.values = Eigen::ArrayXf::Zero(3);
  FixedPlanner planner(o, kSmallHorizon, paper_limits(), DubinsModelf(ModelOptions{}), reward);
  planner.plan({0, 0, 0}, {1, 0});
  EXPECT_EQ(planner.reward().calls, 3);
}

/// A dynamics that is not a DubinsModel: a holonomic point that moves v dt along x and omega dt along y.
struct PointModel {
  float dt = 0.1f;
  void rollout_batch(const Eigen::Vector3f& x0, const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega,
                     Eigen::ArrayXXf& x, Eigen::ArrayXXf& y, Eigen::ArrayXXf& yaw) const {
    x.resize(v.rows(), v.cols() + 1);
    y.resizeLike(x);
    yaw.resizeLike(x);
    x.col(0).setConstant(x0.x());
    y.col(0).setConstant(x0.y());
    yaw.setConstant(x0.z());
    for (Eigen::Index t = 0; t < v.cols(); ++t) {
      x.col(t + 1) = x.col(t) + dt * v.col(t);
      y.col(t + 1) = y.col(t) + dt * omega.col(t);
    }
  }
};

TEST(Mppi, AnyDynamicsWithTheBatchedRolloutInterface) {
  Config c;
  MppiPlanner<PointModel, CompositeReward> planner(c.planner, c.label.horizon, ControlLimits::from(c.model, false), PointModel{},
                                                   make_paper_reward(c, nullptr));
  // Goal straight "up" (+y): for the point model that is reached with omega > 0, not by turning.
  Eigen::Vector2f u;
  for (int k = 0; k < 20; ++k) u = planner.plan({0, 0, 0}, {0, 5});
  EXPECT_GT(u.y(), 0.5f);
  EXPECT_FLOAT_EQ(planner.rollouts().dt, 0.1f);
  EXPECT_NEAR(planner.rollout_x()(0, 1), 0.1f * planner.samples_v()(0, 0), 1e-6);
  EXPECT_NEAR(planner.rollout_y()(0, 1), 0.1f * planner.samples_omega()(0, 0), 1e-6);
}

// Drives the canonical model from the origin (yaw 0) to goals 4 m away in eight directions, straight
// behind included; returns the number of steps for each (max_steps when not reached).
std::vector<int> steps_to_goals(Config c, int max_steps) {
  const DubinsModeld robot(c.model);
  std::vector<int> result;
  for (int k = 0; k < 8; ++k) {
    c.planner.seed = 100 + k;
    auto planner = goal_planner(c);
    const double angle = k * kPi / 4;
    const Eigen::Vector2d goal(4.0 * std::cos(angle), 4.0 * std::sin(angle));
    Eigen::Vector3d x(0, 0, 0);
    int steps = 0;
    while ((goal - x.head<2>()).norm() > c.navigator.goal_radius && steps < max_steps) {
      const Eigen::Vector2f u = planner.plan(x, goal);
      x = robot.step(x, u.cast<double>());
      ++steps;
    }
    result.push_back(steps);
  }
  return result;
}

// With the goal reward alone (Eqs. 3-4) and reward.goal_lower_clip = false, every sample keeps its
// (negative) progress when the goal is behind, so the planner turns at once: a straight 3.5 m run
// takes 44 steps at v_max; turning around costs a few dozen more.
TEST(Mppi, GoalOnlyPlannerReachesGoalsInEightDirections) {
  Config c;
  c.reward.goal_lower_clip = false;
  const int max_steps = 200;
  const auto steps = steps_to_goals(c, max_steps);
  for (int k = 0; k < 8; ++k) {
    EXPECT_LT(steps[k], max_steps) << "goal at " << k * 45 << " deg not reached";
    std::printf("goal at %3d deg: %d steps\n", k * 45, steps[k]);
  }
  EXPECT_LT(steps[0], 70);  // straight ahead: close to the 44-step minimum
}

// The paper's Eq. 4 clips eta R_g below at 0. A goal behind then gives every sample the same reward 0
// (all weights equal), and the mean drifts as a random walk until some sample sees positive progress.
// The goals are still reached (fixed seeds, so this is deterministic), but behind takes far longer.
TEST(Mppi, GoalOnlyPlannerWithThePaperClipReachesGoalsButSlowlyBehind) {
  Config c;
  ASSERT_TRUE(c.reward.goal_lower_clip);
  const int max_steps = 3000;
  const auto steps = steps_to_goals(c, max_steps);
  for (int k = 0; k < 8; ++k) {
    EXPECT_LT(steps[k], max_steps) << "goal at " << k * 45 << " deg not reached";
    std::printf("goal at %3d deg: %d steps\n", k * 45, steps[k]);
  }
  for (int k : {0, 1, 2, 6, 7}) EXPECT_LT(steps[k], 100) << k * 45 << " deg";  // goal ahead or beside
}


// The temperature follows N (docs/planner.md, "Temperature and N"): rewards whose gap to the best is
// uniform on [0, 1] give about 2 N / gamma effective samples with a fixed gamma; with gamma scaled by
// N / N_ref the count stays near 2 N_ref / gamma for any N.
TEST(Mppi, GammaFollowsN) {
  auto mean_effective_samples = [](int n, int reference) {
    PlannerOptions o;
    o.samples = n;
    o.gamma = 20;
    o.gamma_reference_samples = reference;
    FixedReward reward;
    reward.values.resize(n);
    mepnav::Rng rng(7);
    double sum = 0;
    const int trials = 20;
    for (int k = 0; k < trials; ++k) {
      for (int i = 0; i < n; ++i) reward.values[i] = static_cast<float>(rng.uniform());
      FixedPlanner planner(o, kSmallHorizon, paper_limits(), DubinsModelf(ModelOptions{}), reward);
      planner.plan({0, 0, 0}, {1, 0});
      sum += planner.effective_sample_size();
    }
    return sum / trials;
  };
  EXPECT_DOUBLE_EQ(effective_gamma(PlannerOptions{}, 128), 50.0);  // the paper's N: unchanged
  EXPECT_DOUBLE_EQ(effective_gamma(PlannerOptions{}, 1024), 400.0);
  const double at_128 = mean_effective_samples(128, 128);
  const double at_1024 = mean_effective_samples(1024, 128);
  const double fixed_1024 = mean_effective_samples(1024, 0);
  EXPECT_NEAR(at_128, 2.0 * 128 / 20, 3.0);           // ~12.8
  EXPECT_NEAR(at_1024 / at_128, 1.0, 0.25);           // the rule keeps the count
  EXPECT_NEAR(fixed_1024 / at_128, 8.0, 2.0);         // without it the count grows like N
}


TEST(Mppi, EscapeSamplesBendTheMeanAndLeaveTheDrawsAlone) {
  PlannerOptions o;
  o.samples = 16;
  o.noise_std = {0.3, 0.3};
  o.seed = 11;
  FixedReward reward;
  reward.values = Eigen::ArrayXf::Zero(16);
  const int horizon = 6;
  FixedPlanner drawn(o, horizon, paper_limits(), DubinsModelf(ModelOptions{}), reward);
  o.escape_samples = 5;
  FixedPlanner escape(o, horizon, paper_limits(), DubinsModelf(ModelOptions{}), reward);
  drawn.plan({0, 0, 0}, {3, 0});
  escape.plan({0, 0, 0}, {3, 0});
  // The first 11 samples are the same draws, bit for bit.
  EXPECT_TRUE((drawn.samples_v().topRows(11) == escape.samples_v().topRows(11)).all());
  EXPECT_TRUE((drawn.samples_omega().topRows(11) == escape.samples_omega().topRows(11)).all());
  // The last five: mu = 0, u_{-1} = 0, beta = 0.5, so omega_t = offset (1 - 0.5^(t+1)) with the
  // offsets -1, -0.5, 0, 0.5, 1 (omega_max = 1) and v_t = 0.
  const float offsets[5] = {-1.0f, -0.5f, 0.0f, 0.5f, 1.0f};
  for (int j = 0; j < 5; ++j)
    for (int t = 0; t < horizon; ++t) {
      EXPECT_FLOAT_EQ(escape.samples_omega()(11 + j, t), offsets[j] * (1.0f - std::pow(0.5f, float(t + 1))))
          << "sample " << 11 + j << ", step " << t;
      EXPECT_EQ(escape.samples_v()(11 + j, t), 0.0f);
    }
}

TEST(Mppi, EscapeSamplesTurnAwayFromADangerSeenLate) {
  // The planner has settled on driving straight at full speed; then an obstacle appears 1.2 m ahead.
  // With narrow noise every drawn sample runs into it; an escape sample turns away.
  auto best_reward_after_the_obstacle_appears = [](int escape_samples) {
    PlannerOptions o;
    o.samples = 32;
    o.noise_std = {0.05, 0.05};
    o.escape_samples = escape_samples;
    const ModelOptions m;
    const int horizon = 20;
    CompositeReward reward;
    reward.emplace<GoalReward>(1.0f, float(reward_eta(m.v_max, horizon, m.dt)));
    auto* obstacles = reward.emplace<ObstaclePenaltyReward>(std::vector<Circle>{}, 0.2);
    MppiPlanner<DubinsModelf, CompositeReward> planner(o, horizon, ControlLimits::from(m, false), DubinsModelf(m),
                                                       std::move(reward));
    for (int k = 0; k < 300; ++k) planner.plan({0, 0, 0}, {10, 0});
    // Settled: straight ahead at 0.4-0.6 m/s (the narrow noise moves the mean slowly), so the
    // straight rollouts reach 0.8-1.2 m, into the disc's reach (0.3 + 0.2 m around x = 1.2 m).
    EXPECT_GT(planner.mean()(0, 0), 0.35f);
    EXPECT_LT(std::fabs(planner.mean()(0, 1)), 0.05f);
    obstacles->set_circles({Circle{1.2, 0.0, 0.3}});
    planner.plan({0, 0, 0}, {10, 0});
    return planner.stats().best_reward;
  };
  EXPECT_LT(best_reward_after_the_obstacle_appears(0), 0.0f);  // every sample hits (-10 + progress)
  EXPECT_GT(best_reward_after_the_obstacle_appears(7), 0.0f);  // a bent sample misses it
}

}  // namespace
}  // namespace mepnav
