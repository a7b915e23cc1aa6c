// Counterfactual labels (issue 11 item 5, SPEC S3; sim/counterfactual.hpp): the recorder's
// candidates, its tau (the oracle's), the file it leaves in the run directory, and the labeler's
// merge of that file into source = counterfactual samples.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <filesystem>
#include <memory>
#include <vector>
#include <fstream>
#include <sstream>
#include <string>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/label/counterfactuals.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/sim/counterfactual.hpp"
#include "mepnav/sim/explore_driver.hpp"
#include "mepnav/sim/navigate_driver.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/sim/oracle.hpp"
#include "mepnav/sim/simulation.hpp"
#include "mepnav/sim/world.hpp"
#include "test_support.hpp"

namespace mepnav::sim {
namespace {

namespace fs = std::filesystem;

// Tall grass (speed 0.9) without its yaw noise, a mud patch without slip noise, and shrubs to push
// against: model error everywhere, and no random draw in the robot once the noise options are 0.
World quiet_world() {
  return World::parse(
      "bounds: [-12, -12, 12, 12]\nstart: [0, 0, 0]\n"
      "terrain_types:\n  tall_grass: {yaw_noise: 0}\n  mud: {yaw_noise: 0, slip: 0}\n"
      "terrain:\n  - {type: tall_grass, circle: {center: [3, 2], radius: 3}}\n"
      "  - {type: mud, circle: {center: [-3, -3], radius: 2.5}}\n"
      "obstacles:\n  - {type: shrub, center: [5, -2], radius: 0.6, height: 1.0}\n"
      "  - {type: shrub, center: [-2, 4], radius: 0.8, height: 1.0}\n"
      "regions: {train: [-9, -9, 9, 9]}\n",
      "counterfactual.yaml");
}

Config noise_free_config() {
  Config c;
  c.sim.odometry_noise = 0;
  c.sim.odometry_yaw_noise = 0;
  c.sim.actuation_noise_v = 0;
  c.sim.actuation_noise_omega = 0;
  return c;
}

/// Drives the explore driver for `minutes`, logging into dir, recording K counterfactuals every
/// `every` steps. Returns the run's summary.
RunSummary record_run(const World& world, const Config& config, const fs::path& dir, int k, int every,
                      std::uint64_t seed, double minutes = 1.0) {
  Simulation sim(world, config, seed);
  CounterfactualRecorder::Options options;
  options.sequences = k;
  options.every = every;
  CounterfactualRecorder recorder(config, options, seed);
  if (k > 0) sim.set_counterfactual_recorder(&recorder);
  ExploreDriver driver(world, driver_region(world, "train"), config.model, seed);
  sim.start_log(dir);
  const RunSummary s = sim.run(driver, minutes);
  sim.finish_log(s);
  return s;
}

/// Mean and std over the table's rows of the first action (v_0, omega_0); h = the horizon.
struct FirstActionMoments {
  double mean_v = 0, std_v = 0, mean_omega = 0, std_omega = 0;
};
FirstActionMoments first_action_moments(const CounterfactualTable& t, std::size_t h) {
  double sv = 0, sv2 = 0, sw = 0, sw2 = 0;
  for (std::size_t r = 0; r < t.size(); ++r) {
    sv += t.v[r * h];
    sv2 += t.v[r * h] * t.v[r * h];
    sw += t.omega[r * h];
    sw2 += t.omega[r * h] * t.omega[r * h];
  }
  const double n = static_cast<double>(t.size());
  return {sv / n, std::sqrt(sv2 / n - (sv / n) * (sv / n)), sw / n, std::sqrt(sw2 / n - (sw / n) * (sw / n))};
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(Counterfactual, ZeroNoiseCandidateEqualToTheExecutedSequenceHasTheExecutedTau) {
  // With planner.noise_std = 0 every candidate is the executed command held for H steps; where the
  // driver did hold it, the candidate IS the executed sequence, and with the robot's noise off its
  // probe is what the robot then did: the counterfactual's tau and e_j are the executed row's.
  const World world = quiet_world();
  Config config = noise_free_config();
  config.planner.noise_std = {0.0, 0.0};
  test::TempDir temp;
  record_run(world, config, temp / "run", 2, 10, 4, 2.0);
  const RunLog log = read_run_log(temp / "run", {DuplicateTimestamps::kReject, ImageCheck::kNone});
  const LabeledRun run = ModelErrorLabeler(config.model, config.label).label(log, "run");
  const LabeledSamples& s = run.samples;
  const std::size_t h = static_cast<std::size_t>(config.label.horizon);
  ASSERT_GT(s.counterfactual_count(), 50u);
  std::size_t compared = 0, with_error = 0;
  for (std::size_t i = 1; i < s.size(); ++i) {
    if (!s.counterfactual[i]) continue;
    std::size_t e = i;  // the executed sibling precedes its counterfactuals
    while (s.counterfactual[e]) --e;
    ASSERT_EQ(s.grid_index[e], s.grid_index[i]);
    bool same_actions = true;
    for (std::size_t j = 0; j < h; ++j)
      same_actions &= run.v_window(i)[j] == run.v_window(e)[j] && run.omega_window(i)[j] == run.omega_window(e)[j];
    if (!same_actions) continue;
    ++compared;
    with_error += s.tau[e] > 0.05;
    EXPECT_NEAR(s.tau[i], s.tau[e], 1e-9) << "t = " << s.t[i];
    for (std::size_t j = 0; j < h; ++j)
      EXPECT_NEAR(s.deviations[i * h + j], s.deviations[e * h + j], 1e-9) << "t = " << s.t[i] << ", j = " << j + 1;
  }
  EXPECT_GT(compared, 10u);
  EXPECT_GT(with_error, 2u);  // not only open ground: the comparison covers real model error
}

TEST(Counterfactual, SameSeedSameFileAndTheRunItselfIsUnchanged) {
  const World world = World::load((test::source_dir() / "worlds/tiny.yaml").string());
  const Config config;  // noise on
  test::TempDir temp;
  const RunSummary summary = record_run(world, config, temp / "a", 3, 10, 7, 0.5);
  record_run(world, config, temp / "b", 3, 10, 7, 0.5);
  record_run(world, config, temp / "plain", 0, 10, 7, 0.5);
  record_run(world, config, temp / "other", 3, 10, 8, 0.5);
  const std::string a = read_text(temp / "a/counterfactuals.csv");
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, read_text(temp / "b/counterfactuals.csv"));
  EXPECT_NE(a, read_text(temp / "other/counterfactuals.csv"));
  EXPECT_FALSE(fs::exists(temp / "plain/counterfactuals.csv"));
  // Recording draws from its own generator and steps only copies of the robot.
  for (const char* f : {"odometry.csv", "commands.csv", "images.csv"})
    EXPECT_EQ(read_text(temp / "a" / f), read_text(temp / "plain" / f)) << f;
  // Recorded at steps 0, 10, 20, ...: 3 rows each.
  const CounterfactualTable table = read_counterfactuals(temp / "a/counterfactuals.csv", config.label.horizon);
  EXPECT_EQ(table.size(), 3 * ((summary.steps + 9) / 10));
  EXPECT_GT(summary.steps, 250u);
  EXPECT_DOUBLE_EQ(table.t[3], 1.0);  // step 10 at dt 0.1 s (no reset before it)
  // Every row either became a sample or was counted.
  const RunLog log = read_run_log(temp / "a", {DuplicateTimestamps::kReject, ImageCheck::kNone});
  const LabeledRun run = ModelErrorLabeler(config.model, config.label).label(log, "a");
  EXPECT_EQ(run.samples.counterfactual_count() + run.dropped.counterfactual_without_sample, table.size());
  EXPECT_GT(run.dropped.counterfactual_without_sample, 0u);  // at least the first second: no history image
}

TEST(Counterfactual, TauIsTheOraclesAndCandidatesArePlannerLike) {
  const World world = quiet_world();
  Config config;
  config.planner.noise_std = {0.2, 0.4};
  config.planner.smoothing = 0.5;
  SimRobot robot(world, config.model, config.sim, 5);
  for (int k = 0; k < 15; ++k) robot.step(0.6, 0.3);  // into the grass, lag and contact state as they are
  CounterfactualRecorder::Options options;
  options.sequences = 4000;
  CounterfactualRecorder recorder(config, options, 1);
  const Eigen::Vector2d u(0.4, -0.2);
  recorder.on_control_step(1, 1.5, robot, u);  // 1 % 10 != 0: not recorded
  EXPECT_EQ(recorder.table().size(), 0u);
  recorder.on_control_step(20, 2.0, robot, u);
  const CounterfactualTable& t = recorder.table();
  ASSERT_EQ(t.size(), 4000u);
  const std::size_t h = 20;
  EXPECT_EQ(t.x0[0], robot.pose()(0));  // the true pose
  EXPECT_EQ(t.yaw0[0], robot.pose()(2));
  // First action: beta (u + eps) + (1 - beta) u, so mean u and std beta * noise_std (the clip to
  // the control box is 4 sigma away or more here).
  for (std::size_t r = 0; r < t.size(); ++r) {
    for (std::size_t j = 0; j < h; ++j) {
      ASSERT_GE(t.v[r * h + j], 0.0);
      ASSERT_LE(t.v[r * h + j], config.model.v_max);
      ASSERT_LE(std::fabs(t.omega[r * h + j]), config.model.omega_max);
    }
  }
  const FirstActionMoments m = first_action_moments(t, h);
  EXPECT_NEAR(m.mean_v, 0.4, 0.005);
  EXPECT_NEAR(m.std_v, 0.5 * 0.2, 0.005);
  EXPECT_NEAR(m.mean_omega, -0.2, 0.01);
  EXPECT_NEAR(m.std_omega, 0.5 * 0.4, 0.01);
  // tau and e_j are exactly what the oracle computes for the same sequences.
  OraclePredictor oracle(config, &robot);
  Eigen::ArrayXXf v(10, 20), omega(10, 20);
  for (int r = 0; r < 10; ++r)
    for (int j = 0; j < 20; ++j) {
      // Float sequences (the planner's type), so that the oracle and the recorder see the same numbers.
      v(r, j) = float(t.v[static_cast<std::size_t>(r) * h + static_cast<std::size_t>(j)]);
      omega(r, j) = float(t.omega[static_cast<std::size_t>(r) * h + static_cast<std::size_t>(j)]);
    }
  Eigen::ArrayXf tau;
  oracle.predict(v, omega, tau);
  const DubinsModeld model(config.model);
  DubinsModeld::Controls c(20, 2);
  DubinsModeld::States canonical, realized;
  Eigen::VectorXd e;
  for (int r = 0; r < 10; ++r) {
    for (int j = 0; j < 20; ++j) c.row(j) << double(v(r, j)), double(omega(r, j));
    const double tr = probe_deviations(robot, model, StateErrorNorm::from(config.label), c, canonical, realized, e);
    EXPECT_EQ(float(tr), tau[r]) << r;
    EXPECT_EQ(tr, e.maxCoeff());
    EXPECT_NEAR(t.tau[static_cast<std::size_t>(r)], tr, 1e-5) << r;  // float rounding of the actions only
  }
}

// sim.counterfactual_noise_std, when set, replaces planner.noise_std for the counterfactual draws only.
TEST(Counterfactual, ItsOwnNoiseStdReplacesThePlanners) {
  const World world = quiet_world();
  Config config;
  config.planner.noise_std = {0.2, 0.4};
  config.planner.smoothing = 0.5;
  config.sim.counterfactual_noise_std = {0.1, 0.05};
  SimRobot robot(world, config.model, config.sim, 5);
  for (int k = 0; k < 15; ++k) robot.step(0.6, 0.3);
  CounterfactualRecorder::Options options;
  options.sequences = 4000;
  CounterfactualRecorder recorder(config, options, 1);
  recorder.on_control_step(20, 2.0, robot, Eigen::Vector2d(0.4, -0.2));
  const CounterfactualTable& t = recorder.table();
  ASSERT_EQ(t.size(), 4000u);
  // First action: std beta * s (beta = 0.5) with s the counterfactual noise, not the planner's.
  const FirstActionMoments m = first_action_moments(t, 20);
  EXPECT_NEAR(m.std_v, 0.5 * 0.1, 0.0025);
  EXPECT_NEAR(m.std_omega, 0.5 * 0.05, 0.00125);
}

// Path-smoothed labels (sim.counterfactual_smoothing): the mean over sideways-shifted starts,
// checked against robots placed at the shifted poses by hand (not the probe's own shift), and the
// ramp they are for: a straight path that passes a shrub with 0.17 m to spare has exact tau 0, the
// smoothed label of a 0.4 m band is positive because its left-shifted starts touch the shrub.
TEST(Counterfactual, SmoothedLabelIsTheMeanOverShiftedStartsAndRampsBesideAShrub) {
  const World world = World::parse(
      "bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\n"
      "obstacles:\n  - {type: shrub, center: [1.5, 0.8], radius: 0.3, height: 1.0}\n",
      "beside_shrub.yaml");
  Config config = noise_free_config();
  const DubinsModeld model(config.model);
  const StateErrorNorm norm = StateErrorNorm::from(config.label);
  DubinsModeld::Controls u(config.label.horizon, 2);
  u.col(0).setConstant(0.8);  // 1.6 m in 2 s: the robot's front reaches past the shrub's centre
  u.col(1).setZero();
  SimRobot robot(world, config.model, config.sim, 3);
  robot.set_pose(Eigen::Vector3d(0, 0, 0));
  DubinsModeld::States canonical, realized;
  Eigen::VectorXd e_exact, e_smooth, e_p;
  const double exact = probe_deviations(robot, model, norm, u, canonical, realized, e_exact);
  EXPECT_LT(exact, 0.02);  // passes: only the lag's model error
  const double half_width = 0.4;
  const int points = 5;
  const double smooth = smoothed_probe_deviations(robot, model, norm, u, half_width, points, canonical, realized, e_smooth);
  double tau_sum = 0;
  Eigen::VectorXd e_sum = Eigen::VectorXd::Zero(u.rows());
  int touching = 0;
  for (int p = 0; p < points; ++p) {
    const double y = -0.4 + 0.2 * p;  // yaw 0: left is +y
    SimRobot placed(world, config.model, config.sim, 3);
    placed.set_pose(Eigen::Vector3d(0, y, 0));
    const double tau_p = probe_deviations(placed, model, norm, u, canonical, realized, e_p);
    if (tau_p > 0.2) ++touching;
    tau_sum += tau_p;
    e_sum += e_p;
  }
  EXPECT_EQ(touching, 2);  // y = 0.2 and 0.4 reach the shrub (contact beyond y = 0.8 - 0.3 - 0.335)
  EXPECT_LT((e_smooth - e_sum / points).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(smooth, (e_sum / points).maxCoeff(), 1e-12);  // Eq. 1 on the mean deviations
  EXPECT_LE(smooth, tau_sum / points + 1e-12);               // never above the mean of the shifted taus
  EXPECT_GT(smooth, exact + 0.1);
  // Zero half-width is the exact label.
  EXPECT_EQ(smoothed_probe_deviations(robot, model, norm, u, 0.0, points, canonical, realized, e_p), exact);
  // Mirrored: a shrub on the right is found by the right-shifted starts.
  const World mirrored = World::parse(
      "bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\n"
      "obstacles:\n  - {type: shrub, center: [1.5, -0.8], radius: 0.3, height: 1.0}\n",
      "beside_shrub_right.yaml");
  SimRobot right(mirrored, config.model, config.sim, 3);
  right.set_pose(Eigen::Vector3d(0, 0, 0));
  EXPECT_NEAR(smoothed_probe_deviations(right, model, norm, u, half_width, points, canonical, realized, e_p), smooth, 1e-9);

  // The recorder writes the smoothed label of each of its sequences.
  CounterfactualRecorder::Options options;
  options.sequences = 6;
  options.every = 1;
  options.smoothing = half_width;
  options.smoothing_points = points;
  CounterfactualRecorder recorder(config, options, 4);
  recorder.on_control_step(0, 0.0, robot, Eigen::Vector2d(0.8, 0.0));
  const CounterfactualTable& t = recorder.table();
  ASSERT_EQ(t.size(), 6u);
  const std::size_t h = static_cast<std::size_t>(config.label.horizon);
  for (std::size_t r = 0; r < t.size(); ++r) {
    for (std::size_t j = 0; j < h; ++j)
      u.row(static_cast<Eigen::Index>(j)) << t.v[r * h + j], t.omega[r * h + j];
    EXPECT_EQ(t.tau[r], smoothed_probe_deviations(robot, model, norm, u, half_width, points, canonical, realized, e_p));
    EXPECT_EQ(t.deviations[r * h + h - 1], e_p[static_cast<Eigen::Index>(h) - 1]);
  }
}

// sim.counterfactual_margin: the probe is stopped by the obstacles inflated by the margin, i.e. the
// label is the exact tau in a world whose shrubs are that much larger; a probe that starts closer
// than the margin is not held where it stands; the recorder's labels use it.
TEST(Counterfactual, MarginLabelIsTheExactTauWithInflatedObstacles) {
  const auto shrub_world = [](double radius) {
    return World::parse("bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\nobstacles:\n  - {type: shrub, center: [1.5, 0.8], radius: " +
                            std::to_string(radius) + ", height: 1.0}\n",
                        "margin.yaml");
  };
  const World world = shrub_world(0.3), inflated = shrub_world(0.4);
  Config config = noise_free_config();
  const DubinsModeld model(config.model);
  const StateErrorNorm norm = StateErrorNorm::from(config.label);
  DubinsModeld::Controls u(config.label.horizon, 2);
  u.col(0).setConstant(0.8);
  u.col(1).setZero();
  // Lateral clearance of the straight path: 0.8 - 0.3 - 0.335 - 0.1 = 0.065 m.
  SimRobot robot(world, config.model, config.sim, 3), robot_inflated(inflated, config.model, config.sim, 3);
  robot.set_pose(Eigen::Vector3d(0, 0.1, 0));
  robot_inflated.set_pose(Eigen::Vector3d(0, 0.1, 0));
  DubinsModeld::States canonical, realized;
  Eigen::VectorXd e_exact, e_margin, e_inflated;
  const double exact = probe_deviations(robot, model, norm, u, canonical, realized, e_exact);
  EXPECT_LT(exact, 0.02);  // passes 6.5 cm from the shrub
  EXPECT_EQ(probe_deviations(robot, model, norm, u, canonical, realized, e_margin, 0.0, 0.05), exact);
  const double with_margin = probe_deviations(robot, model, norm, u, canonical, realized, e_margin, 0.0, 0.1);
  const double in_inflated = probe_deviations(robot_inflated, model, norm, u, canonical, realized, e_inflated);
  EXPECT_GT(with_margin, 0.3);  // held as if it touched
  EXPECT_NEAR(with_margin, in_inflated, 1e-9);
  EXPECT_LT((e_margin - e_inflated).cwiseAbs().maxCoeff(), 1e-9);
  // The margin is not applied to the robot itself: it still passes.
  EXPECT_EQ(probe_deviations(robot, model, norm, u, canonical, realized, e_exact), exact);

  // Starting 5 cm in front of the shrub and backing away: a 0.1 m margin does not hold the probe.
  SimRobot close(world, config.model, config.sim, 3);
  close.set_pose(Eigen::Vector3d(1.5 - 0.3 - 0.495 - 0.05, 0.8, 0));
  DubinsModeld::Controls back(config.label.horizon, 2);
  back.col(0).setConstant(-0.5);
  back.col(1).setZero();
  const double away = probe_deviations(close, model, norm, back, canonical, realized, e_exact);
  EXPECT_LT(away, 0.02);
  EXPECT_NEAR(probe_deviations(close, model, norm, back, canonical, realized, e_margin, 0.0, 0.1), away, 1e-12);
  // Driving on into it is held either way (about 5 cm later with the margin's rest, at once with it).
  EXPECT_GT(probe_deviations(close, model, norm, u, canonical, realized, e_margin, 0.0, 0.1), 1.0);

  // The recorder labels its sequences with the margin.
  CounterfactualRecorder::Options options;
  options.sequences = 6;
  options.every = 1;
  options.margin = 0.1;
  CounterfactualRecorder recorder(config, options, 4);
  recorder.on_control_step(0, 0.0, robot, Eigen::Vector2d(0.8, 0.0));
  const CounterfactualTable& t = recorder.table();
  ASSERT_EQ(t.size(), 6u);
  const std::size_t h = static_cast<std::size_t>(config.label.horizon);
  int above_exact = 0;
  for (std::size_t r = 0; r < t.size(); ++r) {
    for (std::size_t j = 0; j < h; ++j)
      u.row(static_cast<Eigen::Index>(j)) << t.v[r * h + j], t.omega[r * h + j];
    EXPECT_EQ(t.tau[r], probe_deviations(robot, model, norm, u, canonical, realized, e_margin, 0.0, 0.1));
    if (t.tau[r] > probe_deviations(robot, model, norm, u, canonical, realized, e_exact) + 1e-9) ++above_exact;
  }
  EXPECT_GT(above_exact, 0);  // some of the six pass within 0.1 m of the shrub
}

// sim.counterfactual_favourites: a driver's planned favourites are recorded after the K sampled
// rows, clipped to the limits, each with the tau of a probe from the true state; sequences of the
// wrong horizon are skipped; no driver or a driver that does not plan adds nothing.
class FixedPlanDriver : public Driver {
 public:
  std::vector<DubinsModeld::Controls> plan;
  mutable int asked = 0;
  std::string name() const override { return "fixed"; }
  Eigen::Vector2d command(const Observation&) override { return Eigen::Vector2d::Zero(); }
  void favourite_candidates(int count, std::vector<DubinsModeld::Controls>& out) const override {
    EXPECT_EQ(count, 3);
    ++asked;
    out = plan;
  }
};

TEST(Counterfactual, FavouritesAreTheDriversSequencesWithTheirExactTau) {
  const World world = quiet_world();
  const Config config;
  SimRobot robot(world, config.model, config.sim, 5);
  for (int k = 0; k < 15; ++k) robot.step(0.6, 0.3);
  FixedPlanDriver driver;
  DubinsModeld::Controls straight(20, 2), too_fast(20, 2), short_one(5, 2);
  straight.col(0).setConstant(0.8);
  straight.col(1).setZero();
  too_fast.col(0).setConstant(5.0);  // above model.v_max: recorded clipped
  too_fast.col(1).setConstant(-9.0);
  short_one.setConstant(0.5);        // not the label's horizon: skipped
  driver.plan = {straight, short_one, too_fast};
  CounterfactualRecorder::Options options;
  options.sequences = 2;
  options.favourites = 3;
  CounterfactualRecorder recorder(config, options, 1);
  const Eigen::Vector2d u(0.4, -0.2);
  recorder.on_control_step(3, 0.3, robot, u, &driver);  // not a recorded step: the driver is not asked
  EXPECT_EQ(driver.asked, 0);
  recorder.on_control_step(10, 1.0, robot, u, &driver);
  EXPECT_EQ(driver.asked, 1);
  const CounterfactualTable& t = recorder.table();
  ASSERT_EQ(t.size(), 4u);  // 2 sampled + 2 favourites (the short one skipped)
  EXPECT_EQ(recorder.favourite_rows(), 2u);
  DubinsModeld::Controls clipped = too_fast;
  clipped.col(0).setConstant(config.model.v_max);
  clipped.col(1).setConstant(-config.model.omega_max);
  const DubinsModeld model(config.model);
  DubinsModeld::States canonical, realized;
  Eigen::VectorXd e;
  const DubinsModeld::Controls* expected[] = {&straight, &clipped};
  for (std::size_t r = 2; r < 4; ++r) {
    const DubinsModeld::Controls& want = *expected[r - 2];
    for (int j = 0; j < 20; ++j) {
      EXPECT_EQ(t.v[r * 20 + static_cast<std::size_t>(j)], want(j, 0)) << r << " " << j;
      EXPECT_EQ(t.omega[r * 20 + static_cast<std::size_t>(j)], want(j, 1)) << r << " " << j;
    }
    EXPECT_EQ(t.tau[r], probe_deviations(robot, model, StateErrorNorm::from(config.label), want, canonical, realized, e));
    EXPECT_EQ(t.t[r], 1.0);
    EXPECT_EQ(t.x0[r], robot.pose()(0));
  }
  EXPECT_GT(t.tau[3], 0.0);  // 5 m/s commanded, 1 m/s possible at most: a real model error
  // No driver: the K sampled rows only.
  recorder.on_control_step(20, 2.0, robot, u, nullptr);
  EXPECT_EQ(t.size(), 6u);
  EXPECT_EQ(recorder.favourite_rows(), 2u);
  // A driver that does not plan (the explore driver) has no favourites.
  ExploreDriver explore(world, driver_region(world, "train"), config.model, 1);
  recorder.on_control_step(30, 3.0, robot, u, &explore);
  EXPECT_EQ(t.size(), 8u);
  // K = 0 is off, whatever F.
  options.sequences = 0;
  CounterfactualRecorder off(config, options, 1);
  off.on_control_step(10, 1.0, robot, u, &driver);
  EXPECT_EQ(off.table().size(), 0u);
}

// The navigate driver's favourites are its planner's samples of that step in order of reward, and
// a simulation run hands them to the recorder on every recorded step.
TEST(Counterfactual, NavigateDriverGivesItsPlannersBestSamplesToTheRecorder) {
  const World world = quiet_world();
  Config config = noise_free_config();
  NavigateDriver driver(world, driver_region(world, "train"), config, nullptr, 4);  // goal reward only
  std::vector<DubinsModeld::Controls> best;
  driver.favourite_candidates(5, best);
  EXPECT_TRUE(best.empty());  // no command yet
  Observation obs;
  obs.t = 0;
  obs.odometry = Eigen::Vector3d(0, 0, 0);
  driver.command(obs);
  const auto& planner = driver.navigator().planner();
  const Eigen::ArrayXf& reward = planner.rewards();
  driver.favourite_candidates(5, best);
  ASSERT_EQ(best.size(), 5u);
  float previous = std::numeric_limits<float>::infinity();
  for (const auto& u : best) {
    ASSERT_EQ(u.rows(), config.label.horizon);
    // Find the sample it is: equal actions, and its reward is no higher than the one before it.
    int found = -1;
    for (int i = 0; i < planner.samples(); ++i)
      if ((planner.samples_v().row(i).transpose().cast<double>().matrix() - u.col(0)).cwiseAbs().maxCoeff() == 0 &&
          (planner.samples_omega().row(i).transpose().cast<double>().matrix() - u.col(1)).cwiseAbs().maxCoeff() == 0)
        found = i;
    ASSERT_GE(found, 0);
    EXPECT_LE(reward[found], previous);
    previous = reward[found];
  }
  // Nothing left out: no sample outside the five has a higher reward than the fifth.
  int higher = 0;
  for (int i = 0; i < planner.samples(); ++i) higher += reward[i] > previous ? 1 : 0;
  EXPECT_LE(higher, 4);
  driver.favourite_candidates(100000, best);
  EXPECT_EQ(best.size(), static_cast<std::size_t>(planner.samples()));
  driver.on_reset(obs);
  driver.favourite_candidates(5, best);
  EXPECT_TRUE(best.empty());  // the reset made the samples stale

  // In a run: K = 1 sampled and F = 2 favourites on every 5th step; the planner plans every step.
  Simulation sim(world, config, 4);
  CounterfactualRecorder::Options options;
  options.sequences = 1;
  options.every = 5;
  options.favourites = 2;
  CounterfactualRecorder recorder(config, options, 4);
  sim.set_counterfactual_recorder(&recorder);
  NavigateDriver navigate(world, driver_region(world, "train"), config, nullptr, 4);
  const RunSummary s = sim.run(navigate, 0.1);  // 6 s, 60 steps at the default dt
  const std::size_t recorded = (s.steps + 4) / 5;
  EXPECT_EQ(recorder.table().size(), 3 * recorded);
  EXPECT_EQ(recorder.favourite_rows(), 2 * recorded);
}

TEST(Counterfactual, BadOptionsAreNamed) {
  const Config config;
  CounterfactualRecorder::Options options;
  options.sequences = 2;
  options.every = 0;
  try {
    CounterfactualRecorder recorder(config, options, 0);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--counterfactual-every"), std::string::npos) << e.what();
  }
  options.every = 10;
  options.sequences = -1;
  EXPECT_THROW(CounterfactualRecorder(config, options, 0), Error);
  options.sequences = 2;
  options.smoothing = -0.1;
  EXPECT_CONTAINS(test::error_of([&] { CounterfactualRecorder r(config, options, 0); }), "counterfactual_smoothing");
  options.smoothing = 0.3;
  options.smoothing_points = 1;
  EXPECT_CONTAINS(test::error_of([&] { CounterfactualRecorder r(config, options, 0); }), "counterfactual_smoothing_points");
  options.smoothing_points = 5;
  options.favourites = -1;
  EXPECT_CONTAINS(test::error_of([&] { CounterfactualRecorder r(config, options, 0); }), "counterfactual_favourites");
  options.favourites = 0;
  options.margin = -0.01;
  EXPECT_CONTAINS(test::error_of([&] { CounterfactualRecorder r(config, options, 0); }), "counterfactual_margin");
  options.margin = 0;
  options.hard_sequences = -1;
  EXPECT_CONTAINS(test::error_of([&] { CounterfactualRecorder r(config, options, 0); }), "counterfactual_hard_sequences");
  options.hard_sequences = 4;
  options.hard_tau = -0.5;
  EXPECT_CONTAINS(test::error_of([&] { CounterfactualRecorder r(config, options, 0); }), "counterfactual_hard_tau");
}

// sim.counterfactual_hard_sequences: a step where one of the K sampled candidates reaches hard_tau
// gets E more, drawn and labelled like the K; a step where none does gets the K alone; the first K
// rows (and, with E = 0, all rows) are those of a recorder without the option.
TEST(Counterfactual, HardStepsGetMoreSampledLabels) {
  // A shrub 1.2 m ahead on the robot's line: driving on at 0.8 m/s touches it inside the 4 s horizon.
  const World world = World::parse(
      "bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\n"
      "obstacles:\n  - {type: shrub, center: [1.7, 0], radius: 0.4, height: 1.0}\n",
      "shrub_ahead.yaml");
  const World open_field = World::parse("bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\n", "open.yaml");
  Config config = noise_free_config();
  config.model.dt = 0.2;
  config.label.horizon = 20;
  SimRobot blocked(world, config.model, config.sim, 3), free(open_field, config.model, config.sim, 3);
  blocked.set_pose(Eigen::Vector3d(0, 0, 0));
  free.set_pose(Eigen::Vector3d(0, 0, 0));
  const Eigen::Vector2d ahead(0.8, 0.0);

  CounterfactualRecorder::Options plain;
  plain.sequences = 4;
  plain.every = 1;
  CounterfactualRecorder::Options hard = plain;
  hard.hard_sequences = 6;
  hard.hard_tau = 0.32;
  CounterfactualRecorder without(config, plain, 8), with(config, hard, 8);
  without.on_control_step(0, 0.0, blocked, ahead);
  with.on_control_step(0, 0.0, blocked, ahead);
  const CounterfactualTable& a = without.table();
  const CounterfactualTable& b = with.table();
  ASSERT_EQ(a.size(), 4u);
  ASSERT_GE(*std::max_element(a.tau.begin(), a.tau.end()), hard.hard_tau);  // the shrub makes it hard
  ASSERT_EQ(b.size(), 10u);
  EXPECT_EQ(with.hard_steps(), 1u);
  EXPECT_EQ(with.hard_rows(), 6u);
  const std::size_t h = 20;
  for (std::size_t i = 0; i < 4 * h; ++i) EXPECT_EQ(a.v[i], b.v[i]) << i;
  for (std::size_t r = 0; r < 4; ++r) EXPECT_EQ(a.tau[r], b.tau[r]) << r;
  // The extra rows are new draws around the same command, each with its exact tau.
  const DubinsModeld model(config.model);
  const StateErrorNorm norm = StateErrorNorm::from(config.label);
  DubinsModeld::Controls u(20, 2);
  DubinsModeld::States canonical, realized;
  Eigen::VectorXd e;
  for (std::size_t r = 4; r < 10; ++r) {
    for (std::size_t j = 0; j < h; ++j) u.row(static_cast<Eigen::Index>(j)) << b.v[r * h + j], b.omega[r * h + j];
    EXPECT_NE(b.v[r * h + 3], b.v[(r - 1) * h + 3]) << r;
    EXPECT_EQ(b.tau[r], probe_deviations(blocked, model, norm, u, canonical, realized, e)) << r;
    EXPECT_EQ(b.t[r], 0.0);
  }
  // In the open field no candidate reaches 0.32 m: the K alone.
  CounterfactualRecorder open_with(config, hard, 8);
  open_with.on_control_step(0, 0.0, free, ahead);
  ASSERT_EQ(open_with.table().size(), 4u);
  EXPECT_LT(*std::max_element(open_with.table().tau.begin(), open_with.table().tau.end()), hard.hard_tau);
  EXPECT_EQ(open_with.hard_steps(), 0u);
  // From the config keys, and off by default.
  EXPECT_EQ(CounterfactualRecorder::Options::from(Config{}.sim).hard_sequences, 0);
  config.sim.counterfactual_hard_sequences = 6;
  config.sim.counterfactual_hard_tau = 0.5;
  EXPECT_EQ(CounterfactualRecorder::Options::from(config.sim).hard_sequences, 6);
  EXPECT_EQ(CounterfactualRecorder::Options::from(config.sim).hard_tau, 0.5);
}

TEST(CounterfactualCli, RunWritesTheFileAndTheLabelerUsesIt) {
  test::TempDir temp;
  const std::string sim_tool = (test::tools_dir() / "mepnav-sim").string();
  const std::string world = (test::source_dir() / "worlds/tiny.yaml").string();
  const std::string run = (temp / "run").string();
  std::string output;
  ASSERT_EQ(test::run_command(sim_tool + " run --world " + world + " --minutes 0.2 --seed 2 --out " + run +
                                  " --counterfactual 2 --counterfactual-every 5",
                              &output),
            0)
      << output;
  const CounterfactualTable table = read_counterfactuals(temp / "run/counterfactuals.csv", 20);
  EXPECT_GE(table.size(), 2u * 20u);  // 12 s with resets: at least 100 steps, recorded every 5th
  EXPECT_EQ(table.size() % 2, 0u);
  ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-label").string() + " --log " + run + " --out " +
                                  (temp / "ds").string(),
                              &output),
            0)
      << output;
  EXPECT_NE(output.find("counterfactuals.csv: "), std::string::npos) << output;
  EXPECT_NE(read_text(temp / "ds/labels.csv").find(",counterfactual\n"), std::string::npos);
  // A bad K is refused before anything runs.
  EXPECT_NE(test::run_command(sim_tool + " run --world " + world + " --minutes 0.1 --out " + (temp / "bad").string() +
                                  " --counterfactual -1",
                              &output),
            0);
  EXPECT_NE(output.find("--counterfactual"), std::string::npos) << output;
  EXPECT_FALSE(fs::exists(temp / "bad"));
}

}  // namespace
}  // namespace mepnav::sim
