// Labeler: resampling (yaw across +-pi, linear vs hold, delay), tau on synthetic runs with known
// answers (paper Eq. 1), segments and drop counts, and the dataset files.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "mepnav/error.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/model/angles.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

/// Commands at 10 Hz on [0, duration] from cmd(t), images at 10 Hz (names only: the labeler never
/// opens them), odometry from the canonical rollout of the commands (realized = canonical), then
/// optionally altered by `realized`.
struct Synthetic {
  double duration = 10.0;
  std::function<std::pair<double, double>(double)> cmd = [](double t) {
    return std::make_pair(0.5 + 0.2 * std::sin(t), 0.6 * std::cos(0.7 * t));
  };
  ModelOptions model;
  RunLog make() const {
    RunLog log;
    log.dir = "synthetic";
    const int n = static_cast<int>(std::lround(duration / 0.1)) + 1;
    const DubinsModeld dubins(model);
    Eigen::Vector3d x(1.0, -2.0, 3.0);  // start near +pi so that the heading crosses it
    for (int i = 0; i < n; ++i) {
      const double t = i * 0.1;
      const auto [v, w] = cmd(t);
      log.commands.push_back(t, v, w);
      log.images.push_back(t, "images/" + std::to_string(i) + ".png");
      log.odometry.push_back(t, x(0), x(1), wrap_angle_fast(x(2)));
      x = dubins.step(x, Eigen::Vector2d(v, w));
    }
    return log;
  }
};

LabelOptions label_options(ErrorNorm norm = ErrorNorm::kPose) {
  LabelOptions o;
  o.error_norm = norm;
  return o;
}

TEST(Resample, YawIsUnwrappedAcrossPiBeforeInterpolating) {
  RunLog log;
  log.odometry.push_back(0.0, 0, 0, 3.0);
  log.odometry.push_back(0.4, 0, 0, -3.0);  // +0.283 rad the short way round, through +-pi
  log.commands.push_back(0.0, 0, 0);
  log.commands.push_back(0.4, 0, 0);
  log.images.push_back(0.0, "a.png");
  log.images.push_back(0.4, "b.png");
  LabelOptions label;
  label.max_gap = 1.0;
  const ResampledRun g = resample_run(log, ModelOptions{}, label);
  ASSERT_EQ(g.size(), 5u);
  const double step = 2 * kPi - 6.0;
  EXPECT_NEAR(g.yaw(1), 3.0 + 0.25 * step, 1e-9);
  EXPECT_NEAR(g.yaw(3), 3.0 + 0.75 * step - 2 * kPi, 1e-9);  // wrapped to (-pi, pi]
  EXPECT_NEAR(g.yaw(4), -3.0, 1e-12);
  for (int k = 0; k < 5; ++k) EXPECT_GT(std::abs(g.yaw(k)), 2.9) << k;  // never through 0
}

TEST(Resample, LinearVersusHoldCommands) {
  RunLog log;
  for (int i = 0; i <= 10; ++i) log.odometry.push_back(i * 0.1, 0, 0, 0);
  log.commands.push_back(0.0, 0.0, 0.0);
  log.commands.push_back(0.25, 1.0, -0.5);
  log.commands.push_back(1.0, 1.0, -0.5);
  log.images.push_back(0.0, "a.png");
  log.images.push_back(1.0, "b.png");
  LabelOptions label;
  label.max_gap = 2.0;
  const ResampledRun linear = resample_run(log, ModelOptions{}, label);
  EXPECT_NEAR(linear.v(0), 0.0, 1e-12);
  EXPECT_NEAR(linear.v(1), 0.4, 1e-12);
  EXPECT_NEAR(linear.v(2), 0.8, 1e-12);
  EXPECT_NEAR(linear.omega(2), -0.4, 1e-12);
  EXPECT_NEAR(linear.v(3), 1.0, 1e-12);
  label.command_interpolation = CommandInterpolation::kHold;
  const ResampledRun hold = resample_run(log, ModelOptions{}, label);
  // Hold: the held signal averaged over each step [t_k, t_k + 0.1): the command sent at 0.25 acts
  // on the second half of [0.2, 0.3); steps without a new command get the held sample exactly.
  EXPECT_EQ(hold.v(1), 0.0);
  EXPECT_NEAR(hold.v(2), 0.5, 1e-12);
  EXPECT_NEAR(hold.omega(2), -0.25, 1e-12);
  EXPECT_EQ(hold.v(3), 1.0);
  EXPECT_EQ(hold.omega(3), -0.5);
}

TEST(Resample, GridStartsAtLatestFirstTimestampAndImagesWithinTolerance) {
  RunLog log;
  for (int i = 0; i <= 20; ++i) log.odometry.push_back(i * 0.1, i * 0.1, 0, 0);
  for (int i = 0; i <= 20; ++i) log.commands.push_back(0.3 + i * 0.1, 0, 0);
  log.images.push_back(0.52, "a.png");  // 0.02 s after the grid's start 0.5
  log.images.push_back(0.66, "b.png");  // 0.06 s from 0.6 and 0.04 from 0.7
  log.images.push_back(1.9, "c.png");
  const ResampledRun g = resample_run(log, ModelOptions{}, LabelOptions{});
  // t_start = max(0, 0.3, 0.52) = 0.52, t_end = min(2.0, 2.3, 1.9) = 1.9
  EXPECT_DOUBLE_EQ(g.t_start, 0.52);
  EXPECT_DOUBLE_EQ(g.t_end, 1.9);
  ASSERT_EQ(g.size(), 14u);  // 0.52, 0.62, ..., 1.82
  EXPECT_NEAR(g.x(0), 0.52, 1e-12);
  EXPECT_EQ(g.image[0], 0);
  EXPECT_EQ(g.image[1], 1);   // 0.62: b is 0.04 away
  EXPECT_EQ(g.image[2], -1);  // 0.72: b is 0.06 away, over the tolerance
  EXPECT_EQ(g.image[13], -1);  // 1.82: c at 1.9 is 0.08 away
}

TEST(Resample, StreamsThatDoNotOverlapAreAnError) {
  RunLog log;
  log.dir = "run7";
  log.odometry.push_back(0, 0, 0, 0);
  log.odometry.push_back(1, 0, 0, 0);
  log.commands.push_back(2, 0, 0);
  log.commands.push_back(3, 0, 0);
  log.images.push_back(0, "a.png");
  try {
    resample_run(log, ModelOptions{}, LabelOptions{});
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "run7: the streams do not overlap in time: odometry [0, 1], commands (+ delay 0 s) [2, 3], "
                           "images [0, 0]");
  }
}

TEST(Labeler, TauIsZeroWhenRealizedEqualsCanonical) {
  const Synthetic synthetic;
  for (auto interpolation : {CommandInterpolation::kLinear, CommandInterpolation::kHold}) {
    LabelOptions label;
    label.command_interpolation = interpolation;
    const ModelErrorLabeler labeler(synthetic.model, label);
    const LabeledRun run = labeler.label(synthetic.make());
    // 101 grid times; history needs k >= 10, horizon k + 20 <= 100.
    ASSERT_EQ(run.samples.size(), 71u);
    for (double tau : run.samples.tau) EXPECT_NEAR(tau, 0.0, 1e-9);
  }
}

TEST(Labeler, StuckRobotCommandedFullSpeedGivesOnePointSixMetres) {
  RunLog log;
  for (int i = 0; i <= 40; ++i) {
    const double t = i * 0.1;
    log.odometry.push_back(t, 5.0, 5.0, 1.0);  // stuck
    log.commands.push_back(t, 0.8, 0.0);       // v_max for the whole window
    log.images.push_back(t, "i.png");
  }
  for (auto norm : {ErrorNorm::kPosition, ErrorNorm::kPose}) {
    const ModelErrorLabeler labeler(ModelOptions{}, label_options(norm));
    const LabeledRun run = labeler.label(log);
    ASSERT_EQ(run.samples.size(), 11u);  // k = 10 .. 20
    for (double tau : run.samples.tau) EXPECT_NEAR(tau, 1.6, 1e-12);  // 0.8 m/s x 20 x 0.1 s
  }
}

TEST(Labeler, DeviationsGrowLinearlyForAStuckRobotAndTauIsTheirMaximum) {
  // Stuck while commanded 0.8 m/s: e_j = 0.08 j m, so e_H = tau = 1.6 m (S1: deviations row-major
  // (N, H), tau the same double as their maximum).
  RunLog log;
  for (int i = 0; i <= 40; ++i) {
    log.odometry.push_back(i * 0.1, 5.0, 5.0, 1.0);
    log.commands.push_back(i * 0.1, 0.8, 0.0);
    log.images.push_back(i * 0.1, "i.png");
  }
  const ModelErrorLabeler labeler(ModelOptions{}, label_options());
  const LabeledRun run = labeler.label(log);
  const std::size_t h = 20;
  ASSERT_EQ(run.samples.deviations.size(), run.samples.size() * h);
  ASSERT_EQ(run.samples.counterfactual.size(), run.samples.size());
  EXPECT_EQ(run.samples.counterfactual_count(), 0u);
  for (std::size_t s = 0; s < run.samples.size(); ++s) {
    double worst = 0.0;
    for (std::size_t j = 0; j < h; ++j) {
      const double e = run.samples.deviations[s * h + j];
      EXPECT_NEAR(e, 0.08 * static_cast<double>(j + 1), 1e-12) << s << " " << j;
      worst = std::max(worst, e);
    }
    EXPECT_EQ(run.samples.tau[s], worst);
  }
}

TEST(Labeler, DeviationsAreTheTrajectoriesErrors) {
  // On a run with model error, e_j equals the state error between the rows j of trajectories().
  Synthetic synthetic;
  const RunLog clean = synthetic.make();
  RunLog log = clean;
  for (std::size_t i = 0; i < log.odometry.size(); ++i) log.odometry.x[i] += 0.01 * std::sin(0.3 * static_cast<double>(i));
  const ModelErrorLabeler labeler(synthetic.model, label_options());
  const LabeledRun run = labeler.label(log);
  ASSERT_GT(run.samples.size(), 10u);
  DubinsModeld::States canonical, realized;
  for (std::size_t s = 0; s < run.samples.size(); s += 7) {
    labeler.trajectories(run, s, canonical, realized);
    for (int j = 1; j <= 20; ++j) {
      const double e = labeler.state_error(canonical(j, 0) - realized(j, 0), canonical(j, 1) - realized(j, 1),
                                           canonical(j, 2) - realized(j, 2));
      EXPECT_NEAR(run.samples.deviations[s * 20 + static_cast<std::size_t>(j - 1)], e, 1e-12);
    }
    EXPECT_GT(run.samples.tau[s], 0.0);
  }
}

TEST(Labeler, WindowsAgreeWithTheModelsRolloutOverAnHourOfWinding) {
  // Without lags the labeler derives every window's headings from one prefix sum of the yaw rates
  // (angle addition, labeler.cpp); with lags it rolls each window out. Both must give the model's
  // own rollout (trajectories()) to rounding, also after an hour of turning one way (the prefix sum
  // reaches about 600 rad here) and with gains other than 1.
  for (const bool lagged : {false, true}) {
    for (const ErrorNorm norm : {ErrorNorm::kPose, ErrorNorm::kPosition}) {
      Synthetic synthetic;
      synthetic.duration = 3600.0;
      synthetic.cmd = [](double t) { return std::make_pair(0.5 + 0.3 * std::sin(0.01 * t), 0.17 + 0.4 * std::sin(0.05 * t)); };
      synthetic.model.speed_gain = 0.9;
      synthetic.model.yaw_rate_gain = 1.1;
      RunLog log = synthetic.make();
      for (std::size_t i = 0; i < log.odometry.size(); ++i) {
        log.odometry.x[i] += 0.02 * std::sin(0.37 * static_cast<double>(i));
        log.odometry.yaw[i] = wrap_angle_fast(log.odometry.yaw[i] + 0.03 * std::cos(0.23 * static_cast<double>(i)));
      }
      ModelOptions model = synthetic.model;
      if (lagged) model.lag_omega = 0.3;
      const ModelErrorLabeler labeler(model, label_options(norm));
      const LabeledRun run = labeler.label(log);
      ASSERT_GT(run.samples.size(), 35000u);
      DubinsModeld::States canonical, realized;
      double worst = 0.0;
      for (std::size_t s = 0; s < run.samples.size(); ++s) {
        labeler.trajectories(run, s, canonical, realized);
        double tau = 0.0;
        for (int j = 1; j <= 20; ++j) {
          const double e = labeler.state_error(canonical(j, 0) - realized(j, 0), canonical(j, 1) - realized(j, 1),
                                               canonical(j, 2) - realized(j, 2));
          worst = std::max(worst, std::fabs(run.samples.deviations[s * 20 + static_cast<std::size_t>(j - 1)] - e));
          tau = std::max(tau, e);
        }
        worst = std::max(worst, std::fabs(run.samples.tau[s] - tau));
      }
      EXPECT_LT(worst, 1e-9) << "lagged " << lagged << " norm " << static_cast<int>(norm);
      EXPECT_GT(run.samples.tau[run.samples.size() / 2], 0.001);
    }
  }
}

TEST(Labeler, HeadingErrorShowsInPoseNotInPosition) {
  // Commanded to turn in place at 0.5 rad/s; the robot turns at 0.2 rad/s and does not move.
  RunLog log;
  for (int i = 0; i <= 40; ++i) {
    const double t = i * 0.1;
    log.odometry.push_back(t, 1.0, 2.0, wrap_angle_fast(3.0 + 0.2 * t));
    log.commands.push_back(t, 0.0, 0.5);
    log.images.push_back(t, "i.png");
  }
  const LabeledRun position = ModelErrorLabeler(ModelOptions{}, label_options(ErrorNorm::kPosition)).label(log);
  const LabeledRun pose = ModelErrorLabeler(ModelOptions{}, label_options(ErrorNorm::kPose)).label(log);
  LabelOptions weighted = label_options(ErrorNorm::kPose);
  weighted.heading_weight = 2.0;
  const LabeledRun pose2 = ModelErrorLabeler(ModelOptions{}, weighted).label(log);
  ASSERT_EQ(pose.samples.size(), 11u);
  for (std::size_t s = 0; s < pose.samples.size(); ++s) {
    EXPECT_NEAR(position.samples.tau[s], 0.0, 1e-12);
    EXPECT_NEAR(pose.samples.tau[s], 0.3 * 2.0, 1e-9);  // (0.5 - 0.2) rad/s x 2 s
    EXPECT_NEAR(pose2.samples.tau[s], 2.0 * 0.6, 1e-9);
  }
}

TEST(Labeler, HeadingDifferenceIsWrapped) {
  // Commanded 2 rad/s in place, robot does not turn: dyaw reaches 4 rad, which is -2.28 wrapped;
  // the largest wrapped difference over j = 0..20 is at j = 16: |3.2 - 2 pi| = 3.083.
  RunLog log;
  for (int i = 0; i <= 40; ++i) {
    log.odometry.push_back(i * 0.1, 0, 0, 0);
    log.commands.push_back(i * 0.1, 0.0, 2.0);
    log.images.push_back(i * 0.1, "i.png");
  }
  const LabeledRun run = ModelErrorLabeler(ModelOptions{}, label_options()).label(log);
  ASSERT_GT(run.samples.size(), 0u);
  EXPECT_NEAR(run.samples.tau[0], 2 * kPi - 3.2, 1e-9);
}

TEST(Labeler, GapsSplitSegmentsAndEveryGridTimeIsCounted) {
  Synthetic synthetic;
  synthetic.duration = 12.0;
  RunLog log = synthetic.make();
  // A 1 s hole in the odometry between 5.0 and 6.0, and one missing image at 8.0.
  auto& o = log.odometry;
  for (int i = 59; i >= 51; --i) {
    o.t.erase(o.t.begin() + i);
    o.x.erase(o.x.begin() + i);
    o.y.erase(o.y.begin() + i);
    o.yaw.erase(o.yaw.begin() + i);
  }
  log.images.t.erase(log.images.t.begin() + 80);
  log.images.file.erase(log.images.file.begin() + 80);

  const ModelErrorLabeler labeler(synthetic.model, LabelOptions{});
  const LabeledRun run = labeler.label(log);
  EXPECT_EQ(run.grid.size(), 121u);
  EXPECT_EQ(run.grid.segments, 2);
  EXPECT_EQ(run.dropped.in_gap, 9u);  // 5.1 .. 5.9
  // Segment 0 = k 0..50, segment 1 = k 60..120; history m n = 10 steps, horizon 20.
  EXPECT_EQ(run.dropped.history_before_segment_start, 10u + 10u);
  EXPECT_EQ(run.dropped.horizon_past_segment_end, 20u + 20u);
  EXPECT_EQ(run.dropped.no_image, 1u);          // k = 80
  EXPECT_EQ(run.dropped.no_history_image, 1u);  // k = 90 needs the image at k = 80
  EXPECT_EQ(run.samples.size(), 21u + 31u - 2u);
  EXPECT_EQ(run.samples.size() + run.dropped.total(), run.grid.size());
  EXPECT_EQ(run.samples.segment.front(), 0);
  EXPECT_EQ(run.samples.segment.back(), 1);
  for (double tau : run.samples.tau) EXPECT_NEAR(tau, 0.0, 1e-9);  // no window straddles the hole
  // A gap shorter than max_gap does not split.
  LabelOptions lenient;
  lenient.max_gap = 1.5;
  const LabeledRun joined = ModelErrorLabeler(synthetic.model, lenient).label(log);
  EXPECT_EQ(joined.grid.segments, 1);
  EXPECT_EQ(joined.dropped.in_gap, 0u);
}

TEST(Labeler, ImageGapSplitsToo) {
  Synthetic synthetic;
  RunLog log = synthetic.make();
  log.images.t.erase(log.images.t.begin() + 40, log.images.t.begin() + 45);  // 3.9 -> 4.5
  log.images.file.erase(log.images.file.begin() + 40, log.images.file.begin() + 45);
  const LabeledRun run = ModelErrorLabeler(synthetic.model, LabelOptions{}).label(log);
  EXPECT_EQ(run.grid.segments, 2);
  EXPECT_EQ(run.dropped.in_gap, 5u);  // 4.0 .. 4.4
  EXPECT_EQ(run.samples.size() + run.dropped.total(), run.grid.size());
}

TEST(Labeler, CommandDelayShiftsTheCommandStream) {
  // A robot that executes every command 0.3 s late: realized = canonical rollout of the delayed
  // commands. With model.delay = 0.3 the labels are exact; without, they are not.
  Synthetic synthetic;
  synthetic.cmd = [](double t) { return std::make_pair(t < 3.0 ? 0.0 : 0.8, t < 5.0 ? 0.0 : 0.5); };
  RunLog log = synthetic.make();
  // Re-integrate odometry with the commands delayed by 3 steps.
  Eigen::Vector3d x(0, 0, 0);
  const DubinsModeld dubins;
  for (std::size_t i = 0; i < log.odometry.size(); ++i) {
    log.odometry.x[i] = x(0);
    log.odometry.y[i] = x(1);
    log.odometry.yaw[i] = x(2);
    const std::size_t j = i >= 3 ? i - 3 : 0;
    x = dubins.step(x, Eigen::Vector2d(log.commands.v[j], log.commands.omega[j]));
  }
  ModelOptions delayed;
  delayed.delay = 0.3;
  const ResampledRun g = resample_run(log, delayed, LabelOptions{});
  EXPECT_NEAR(g.t_start, 0.3, 1e-12);  // commands start at 0 + delay
  EXPECT_NEAR(g.t_end, 10.0, 1e-12);
  // Grid time t uses the command sent at t - 0.3: the speed step sent at 3.0 acts from 3.3.
  const auto at = [&](double t) { return static_cast<Eigen::Index>(std::lround((t - g.t_start) / 0.1)); };
  EXPECT_NEAR(g.v(at(3.2)), 0.0, 1e-9);
  EXPECT_NEAR(g.v(at(3.3)), 0.8, 1e-9);

  const LabeledRun exact = ModelErrorLabeler(delayed, LabelOptions{}).label(log);
  const LabeledRun undelayed = ModelErrorLabeler(ModelOptions{}, LabelOptions{}).label(log);
  ASSERT_GT(exact.samples.size(), 0u);
  double worst_exact = 0, worst_undelayed = 0;
  for (double tau : exact.samples.tau) worst_exact = std::max(worst_exact, tau);
  for (double tau : undelayed.samples.tau) worst_undelayed = std::max(worst_undelayed, tau);
  EXPECT_LT(worst_exact, 1e-9);
  EXPECT_GT(worst_undelayed, 0.2);  // 0.3 s at 0.8 m/s = 0.24 m behind
}

TEST(Labeler, SampleHoldsActionsImagesAndStartState) {
  const Synthetic synthetic;
  const RunLog log = synthetic.make();
  const ModelErrorLabeler labeler(synthetic.model, LabelOptions{});
  const LabeledRun run = labeler.label(log);
  const LabeledSamples& s = run.samples;
  ASSERT_EQ(s.grid_index.front(), 10u);
  EXPECT_NEAR(s.t[0], 1.0, 1e-12);
  EXPECT_NEAR(s.x0[0], log.odometry.x[10], 1e-12);
  EXPECT_NEAR(s.yaw0[0], log.odometry.yaw[10], 1e-12);
  for (int j = 0; j < 20; ++j) {
    EXPECT_NEAR(run.v_window(0)[j], log.commands.v[10 + j], 1e-12);
    EXPECT_NEAR(run.omega_window(0)[j], log.commands.omega[10 + j], 1e-12);
  }
  EXPECT_EQ(s.images[0], 10);  // current
  EXPECT_EQ(s.images[1], 0);   // 1 s before
  DubinsModeld::States canonical, realized;
  labeler.trajectories(run, 0, canonical, realized);
  ASSERT_EQ(canonical.rows(), 21);
  for (int j = 0; j <= 20; ++j) EXPECT_NEAR(canonical(j, 0), realized(j, 0), 1e-9);
}

TEST(Labeler, RejectsBadOptions) {
  LabelOptions label;
  label.horizon = 0;
  try {
    ModelErrorLabeler(ModelOptions{}, label);
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "field 'label.horizon': must be in [1, 10000], got 0");
  }
}

TEST(Labeler, GapBetweenTwoGridTimesStillSplits) {
  // max_gap below dt: all streams at 20 Hz, the commands miss 2.05 s, so the 0.1 s hole between
  // grid times 2.0 and 2.1 contains no grid time but is still a gap.
  RunLog log;
  for (int i = 0; i <= 100; ++i) {
    const double t = 0.05 * i;
    log.odometry.push_back(t, 0, 0, 0);
    log.images.push_back(t, "i.png");
    if (i != 41) log.commands.push_back(t, 0.5, 0.0);
  }
  LabelOptions label;
  label.max_gap = 0.08;
  const ResampledRun g = resample_run(log, ModelOptions{}, label);
  EXPECT_EQ(g.segments, 2);
  EXPECT_EQ(g.segment[20], 0);  // t = 2.0, the row before the hole
  EXPECT_EQ(g.segment[21], 1);  // t = 2.1, the row after it
  EXPECT_EQ(std::count(g.segment.begin(), g.segment.end(), -1), 0);
}

TEST(Labeler, RunShorterThanTheWindowGivesNoSamplesAndStillWritesTheDataset) {
  test::TempDir temp;
  Synthetic synthetic;
  synthetic.duration = 2.5;  // 26 grid times < 10 + 20 + 1
  Config config;
  const ModelErrorLabeler labeler(config.model, config.label);
  std::vector<LabeledRun> runs{labeler.label(synthetic.make(), "short")};
  EXPECT_EQ(runs[0].samples.size(), 0u);
  EXPECT_EQ(runs[0].dropped.total(), 26u);
  write_dataset(temp / "ds", runs, config);
  EXPECT_EQ(io::CsvTable::read((temp / "ds/labels.csv").string()).rows(), 0u);
  std::ifstream in(temp / "ds/summary.json");
  const nlohmann::json summary = nlohmann::json::parse(in);
  EXPECT_TRUE(summary["tau"].is_null());
  EXPECT_EQ(summary["samples"].get<int>(), 0);
}

TEST(Labeler, InvalidInMemoryLogIsAnError) {
  Synthetic synthetic;
  RunLog log = synthetic.make();
  log.odometry.t[5] = log.odometry.t[4];
  try {
    ModelErrorLabeler(ModelOptions{}, LabelOptions{}).label(log);
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "synthetic/odometry.csv:7:1: field 't': duplicate timestamp 0.4; timestamps must be "
                           "strictly increasing");
  }
  log = synthetic.make();
  log.commands.v[3] = std::nan("");
  EXPECT_THROW(ModelErrorLabeler(ModelOptions{}, LabelOptions{}).label(log), Error);
}

TEST(TauStats, Percentiles) {
  const TauStats s = tau_stats({4.0, 1.0, 3.0, 2.0, 5.0});
  EXPECT_EQ(s.count, 5u);
  EXPECT_DOUBLE_EQ(s.min, 1.0);
  EXPECT_DOUBLE_EQ(s.max, 5.0);
  EXPECT_DOUBLE_EQ(s.mean, 3.0);
  EXPECT_DOUBLE_EQ(s.p50, 3.0);
  EXPECT_DOUBLE_EQ(s.p95, 4.8);
  EXPECT_EQ(tau_stats({}).count, 0u);
}

TEST(Dataset, WritesLabelsSummaryAndTrajectories) {
  test::TempDir temp;
  const Synthetic synthetic;
  RunLog log = synthetic.make();
  log.dir = temp / "runs/r1";
  Config config;
  config.label.horizon = 5;
  const ModelErrorLabeler labeler(config.model, config.label);
  std::vector<LabeledRun> runs{labeler.label(log, "runs/r1")};
  write_dataset(temp / "out/ds", runs, config, temp / "out/traj.csv");

  const io::CsvTable labels = io::CsvTable::read((temp / "out/ds/labels.csv").string());
  std::vector<std::string> expected{"run", "segment", "t", "tau", "x0", "y0", "yaw0"};
  for (int j = 0; j < 5; ++j) {
    expected.push_back("v_" + std::to_string(j));
    expected.push_back("omega_" + std::to_string(j));
  }
  for (int j = 1; j <= 5; ++j) expected.push_back("e_" + std::to_string(j));
  expected.push_back("image_0");
  expected.push_back("image_1");
  expected.push_back("source");
  EXPECT_EQ(labels.header(), expected);
  ASSERT_EQ(labels.rows(), runs[0].samples.size());
  EXPECT_EQ(labels.text(0, 0), "runs/r1");
  EXPECT_EQ(labels.text(0, labels.column("image_0")), "../../runs/r1/images/10.png");
  EXPECT_EQ(labels.text(0, labels.column("image_1")), "../../runs/r1/images/0.png");
  EXPECT_EQ(labels.number(3, labels.column("t")), runs[0].samples.t[3]);  // exact round trip
  EXPECT_EQ(labels.number(3, labels.column("omega_4")), runs[0].omega_window(3)[4]);
  for (std::size_t r = 0; r < labels.rows(); ++r) {
    // tau = max_j e_j exactly, read back from the file (S1).
    double worst = 0.0;
    for (int j = 1; j <= 5; ++j) {
      const double e = labels.number(r, labels.column("e_" + std::to_string(j)));
      EXPECT_EQ(e, runs[0].samples.deviations[r * 5 + static_cast<std::size_t>(j - 1)]);
      worst = std::max(worst, e);
    }
    EXPECT_EQ(labels.number(r, labels.column("tau")), worst) << r;
    EXPECT_EQ(labels.text(r, labels.column("source")), "executed");
  }

  std::ifstream in(temp / "out/ds/summary.json");
  const nlohmann::json summary = nlohmann::json::parse(in);
  EXPECT_EQ(summary["samples"].get<std::size_t>(), runs[0].samples.size());
  EXPECT_EQ(summary["grid_times"].get<std::size_t>(), 101u);
  EXPECT_EQ(summary["dropped"]["total"].get<std::size_t>() + summary["samples"].get<std::size_t>(), 101u);
  EXPECT_EQ(summary["dropped"]["history_before_segment_start"].get<int>(), 10);
  EXPECT_EQ(summary["dropped"]["horizon_past_segment_end"].get<int>(), 5);
  EXPECT_NEAR(summary["tau"]["max"].get<double>(), 0.0, 1e-9);
  EXPECT_EQ(parse_config(summary["config"].get<std::string>()).label.horizon, 5);
  EXPECT_EQ(summary["runs"][0]["run"], "runs/r1");
  EXPECT_EQ(summary["counterfactual_samples"].get<std::size_t>(), 0u);
  EXPECT_EQ(summary["dropped"]["counterfactual_without_sample"].get<std::size_t>(), 0u);

  const io::CsvTable traj = io::CsvTable::read((temp / "out/traj.csv").string());
  EXPECT_EQ(traj.rows(), runs[0].samples.size() * 6);
  EXPECT_TRUE(traj.has_column("x_canonical"));
  EXPECT_TRUE(traj.has_column("yaw_realized"));
}

/// A counterfactual table of `rows` rows at time t, horizon h, action v = 0.3 + 0.01 r, tau the
/// maximum of deviations 0.01 (r + 1) j.
CounterfactualTable counterfactual_rows(double t, int rows, int h) {
  CounterfactualTable table;
  table.horizon = h;
  for (int r = 0; r < rows; ++r) {
    table.t.push_back(t);
    table.x0.push_back(1.0);
    table.y0.push_back(2.0);
    table.yaw0.push_back(3.0);
    for (int j = 0; j < h; ++j) {
      table.v.push_back(0.3 + 0.01 * r);
      table.omega.push_back(-0.1 * j);
      table.deviations.push_back(0.01 * (r + 1) * (j + 1));
    }
    table.tau.push_back(0.01 * (r + 1) * h);
    table.line.push_back(0);
  }
  return table;
}

CounterfactualTable concat(std::vector<CounterfactualTable> parts) {
  CounterfactualTable out = parts.front();
  for (std::size_t p = 1; p < parts.size(); ++p) {
    const CounterfactualTable& t = parts[p];
    for (auto [to, from] : {std::pair{&out.t, &t.t}, {&out.x0, &t.x0}, {&out.y0, &t.y0}, {&out.yaw0, &t.yaw0},
                            {&out.v, &t.v}, {&out.omega, &t.omega}, {&out.tau, &t.tau},
                            {&out.deviations, &t.deviations}})
      to->insert(to->end(), from->begin(), from->end());
    out.line.insert(out.line.end(), t.line.begin(), t.line.end());
  }
  return out;
}

TEST(Counterfactuals, RowsJoinTheirExecutedSiblingAndTheRestAreCounted) {
  test::TempDir temp;
  const Synthetic synthetic;  // 101 grid times at 0.1 s; samples at k = 10 .. 80
  RunLog log = synthetic.make();
  log.dir = temp / "runs/r1";
  Config config;
  config.label.horizon = 5;
  const ModelErrorLabeler labeler(config.model, config.label);
  LabeledRun run = labeler.label(log, "runs/r1");
  const std::size_t executed = run.samples.size();
  ASSERT_EQ(run.samples.grid_index.front(), 10u);
  // 2 rows at t = 2.0 (k = 20, a sample), 1 at t = 3.0 + 2e-12 (k = 30, rounding is a match),
  // 1 at 2.05 (off the grid), 2 at 0.5 (k = 5: dropped for its history), 1 at 20 s (past the end).
  const CounterfactualTable table =
      concat({counterfactual_rows(2.0, 2, 5), counterfactual_rows(3.0 + 2e-12, 1, 5), counterfactual_rows(2.05, 1, 5),
              counterfactual_rows(0.5, 2, 5), counterfactual_rows(20.0, 1, 5)});
  labeler.add_counterfactuals(run, table, "counterfactuals.csv");
  const LabeledSamples& s = run.samples;
  EXPECT_EQ(s.size(), executed + 3);
  EXPECT_EQ(s.counterfactual_count(), 3u);
  EXPECT_EQ(run.dropped.counterfactual_without_sample, 4u);
  EXPECT_EQ(run.dropped.total(), 101u - executed);  // grid-time drops unchanged
  // Sorted by time: the executed sample at k = 20, then its two counterfactual siblings.
  const std::size_t at20 = 10;
  EXPECT_EQ(s.grid_index[at20], 20u);
  EXPECT_EQ(s.counterfactual[at20], 0);
  for (std::size_t i = at20 + 1; i <= at20 + 2; ++i) {
    EXPECT_EQ(s.counterfactual[i], 1);
    EXPECT_EQ(s.grid_index[i], 20u);
    EXPECT_EQ(s.t[i], s.t[at20]);
    EXPECT_EQ(s.segment[i], s.segment[at20]);
    EXPECT_EQ(s.x0[i], s.x0[at20]);  // the executed sample's (odometry) start state
    for (int f = 0; f < s.frames; ++f) EXPECT_EQ(s.images[i * 2 + f], s.images[at20 * 2 + f]);
  }
  EXPECT_DOUBLE_EQ(run.v_window(at20 + 2)[0], 0.31);
  EXPECT_DOUBLE_EQ(s.tau[at20 + 1], 0.05);
  EXPECT_DOUBLE_EQ(s.deviations[(at20 + 2) * 5 + 4], 0.1);
  EXPECT_EQ(s.grid_index[at20 + 3], 21u);
  EXPECT_EQ(s.counterfactual[at20 + 3], 0);
  for (std::size_t i = 1; i < s.size(); ++i) EXPECT_LE(s.t[i - 1], s.t[i]);

  // The dataset: source column, counts in summary.json, executed-only tau statistics.
  write_dataset(temp / "out/ds", {run}, config, temp / "out/traj.csv");
  const io::CsvTable labels = io::CsvTable::read((temp / "out/ds/labels.csv").string());
  ASSERT_EQ(labels.rows(), s.size());
  std::size_t marked = 0;
  for (std::size_t r = 0; r < labels.rows(); ++r) {
    const std::string& source = labels.text(r, labels.column("source"));
    EXPECT_EQ(source, s.counterfactual[r] ? "counterfactual" : "executed");
    marked += source == "counterfactual";
  }
  EXPECT_EQ(marked, 3u);
  std::ifstream in(temp / "out/ds/summary.json");
  const nlohmann::json summary = nlohmann::json::parse(in);
  EXPECT_EQ(summary["samples"].get<std::size_t>(), executed);
  EXPECT_EQ(summary["counterfactual_samples"].get<std::size_t>(), 3u);
  EXPECT_EQ(summary["dropped"]["counterfactual_without_sample"].get<std::size_t>(), 4u);
  EXPECT_EQ(summary["dropped"]["total"].get<std::size_t>() + executed, 101u);
  EXPECT_NEAR(summary["counterfactual_tau"]["max"].get<double>(), 0.1, 1e-12);
  EXPECT_NEAR(summary["tau"]["max"].get<double>(), 0.0, 1e-9);  // executed: realized = canonical
  // Trajectories only for executed samples (a counterfactual was never driven).
  const io::CsvTable traj = io::CsvTable::read((temp / "out/traj.csv").string());
  EXPECT_EQ(traj.rows(), executed * 6);
}

TEST(Counterfactuals, ActionWindowsAreTheGridsCommandsOrTheRowsOwn) {
  // LabeledSamples keeps no per-sample copy of the actions: an executed sample's window points into
  // the grid's commands from its grid index, a counterfactual row's into its own stored row. Both
  // must be exactly the H actions the row had when every sample copied them, in labels.csv too.
  test::TempDir temp;
  const Synthetic synthetic;
  RunLog log = synthetic.make();
  log.dir = temp / "runs/r1";
  Config config;
  config.label.horizon = 5;
  const std::size_t h = 5;
  const ModelErrorLabeler labeler(config.model, config.label);
  LabeledRun run = labeler.label(log, "runs/r1");
  // Rows at k = 20 (two), off the grid (dropped), k = 30, k = 20 again (after the others in the
  // file, so the third sibling at k = 20): every row's actions distinct.
  CounterfactualTable table = concat({counterfactual_rows(2.0, 2, 5), counterfactual_rows(2.05, 1, 5),
                                      counterfactual_rows(3.0, 1, 5), counterfactual_rows(2.0, 1, 5)});
  for (std::size_t r = 0; r < table.size(); ++r)
    for (std::size_t j = 0; j < h; ++j) {
      table.v[r * h + j] = 0.5 + 0.01 * static_cast<double>(r) + 0.001 * static_cast<double>(j);
      table.omega[r * h + j] = -0.2 - 0.01 * static_cast<double>(r) - 0.001 * static_cast<double>(j);
    }
  labeler.add_counterfactuals(run, table, "counterfactuals.csv");
  const LabeledSamples& s = run.samples;
  ASSERT_EQ(s.counterfactual_count(), 4u);
  ASSERT_EQ(s.counterfactual_rows.size(), 4u);
  ASSERT_EQ(s.counterfactual_v.size(), 4 * h);
  ASSERT_EQ(s.counterfactual_omega.size(), 4 * h);
  const std::vector<std::size_t> table_row_of_counterfactual = {0, 1, 4, 3};  // k = 20, 20, 20, 30
  std::size_t c = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double* v = run.v_window(i);
    const double* omega = run.omega_window(i);
    if (s.counterfactual[i]) {
      ASSERT_LT(c, 4u);
      EXPECT_EQ(s.counterfactual_rows[c], i);
      const std::size_t r = table_row_of_counterfactual[c++];
      for (std::size_t j = 0; j < h; ++j) {
        EXPECT_EQ(v[j], table.v[r * h + j]) << i << " " << j;
        EXPECT_EQ(omega[j], table.omega[r * h + j]) << i << " " << j;
      }
    } else {
      const auto k = static_cast<Eigen::Index>(s.grid_index[i]);
      EXPECT_EQ(v, run.grid.v.data() + k);  // not a copy
      EXPECT_EQ(omega, run.grid.omega.data() + k);
      for (std::size_t j = 0; j < h; ++j) {
        EXPECT_EQ(v[j], run.grid.v(k + static_cast<Eigen::Index>(j)));
        EXPECT_EQ(omega[j], run.grid.omega(k + static_cast<Eigen::Index>(j)));
      }
    }
  }
  EXPECT_EQ(c, 4u);
  // A copy of the run gives the same windows from its own arrays.
  const LabeledRun copy = run;
  EXPECT_EQ(copy.v_window(s.counterfactual_rows[2])[1], run.v_window(s.counterfactual_rows[2])[1]);
  EXPECT_NE(copy.v_window(s.counterfactual_rows[2]), run.v_window(s.counterfactual_rows[2]));

  write_dataset(temp / "out/ds", {run}, config);
  const io::CsvTable labels = io::CsvTable::read((temp / "out/ds/labels.csv").string());
  ASSERT_EQ(labels.rows(), s.size());
  for (std::size_t i = 0; i < s.size(); ++i)
    for (std::size_t j = 0; j < h; ++j) {
      EXPECT_EQ(labels.number(i, labels.column("v_" + std::to_string(j))), run.v_window(i)[j]) << i << " " << j;
      EXPECT_EQ(labels.number(i, labels.column("omega_" + std::to_string(j))), run.omega_window(i)[j]) << i << " " << j;
    }
}

TEST(PackedStrings, HoldsEveryStringInOrderAndTheRunHoldsTheLogsImageFiles) {
  PackedStrings packed;
  packed.assign({});
  EXPECT_EQ(packed.size(), 0u);
  const std::vector<std::string> strings = {"images/0.png", "", "a", "images/long/path/with/more/than/sso/12345.png"};
  packed.assign(strings);
  ASSERT_EQ(packed.size(), strings.size());
  for (std::size_t i = 0; i < strings.size(); ++i) EXPECT_EQ(packed[i], strings[i]) << i;
  packed.assign({"x"});  // replaces, does not append
  ASSERT_EQ(packed.size(), 1u);
  EXPECT_EQ(packed[0], "x");

  const Synthetic synthetic;
  const RunLog log = synthetic.make();
  const LabeledRun run = ModelErrorLabeler(synthetic.model, LabelOptions{}).label(log);
  ASSERT_EQ(run.image_files.size(), log.images.file.size());
  for (std::size_t i = 0; i < log.images.file.size(); ++i) EXPECT_EQ(run.image_files[i], log.images.file[i]) << i;
}

TEST(Counterfactuals, TheLabelerReadsTheFileFromTheRunDirectory) {
  test::TempDir temp;
  const Synthetic synthetic;
  RunLog log = synthetic.make();
  log.dir = temp / "runs/r1";
  fs::create_directories(log.dir);
  Config config;
  config.label.horizon = 5;
  const CounterfactualTable table = concat({counterfactual_rows(2.0, 2, 5), counterfactual_rows(2.05, 1, 5)});
  write_counterfactuals(log.dir / "counterfactuals.csv", table);
  const CounterfactualTable back = read_counterfactuals(log.dir / "counterfactuals.csv", 5);
  EXPECT_EQ(back.v, table.v);  // exact round trip
  EXPECT_EQ(back.deviations, table.deviations);
  EXPECT_EQ(back.line[2], 4);
  const LabeledRun run = ModelErrorLabeler(config.model, config.label).label(log, "runs/r1");
  EXPECT_EQ(run.samples.counterfactual_count(), 2u);
  EXPECT_EQ(run.dropped.counterfactual_without_sample, 1u);
  // A horizon that is not label.horizon is one clear error naming the file.
  config.label.horizon = 6;
  try {
    ModelErrorLabeler(config.model, config.label).label(log, "runs/r1");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("counterfactuals.csv"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("label.horizon is 6"), std::string::npos) << e.what();
  }
}

TEST(Counterfactuals, BadFilesAreNamedByLineAndField) {
  test::TempDir temp;
  const fs::path file = temp / "counterfactuals.csv";
  auto write = [&](const std::string& text) { std::ofstream(file) << text; };
  auto message = [&]() -> std::string {
    try {
      read_counterfactuals(file, 2);
    } catch (const Error& e) {
      return e.what();
    }
    return "no error";
  };
  const std::string header = "t,x0,y0,yaw0,v_0,omega_0,v_1,omega_1,tau,e_1,e_2\n";
  write(header + "0.1,0,0,0,0.5,0,0.5,0,0.2,0.1,0.2\n0.2,0,0,0,0.5,0,0.5,0,0.3,0.1,0.2\n");
  EXPECT_NE(message().find("counterfactuals.csv:3:9: field 'tau'"), std::string::npos) << message();
  write(header + "0.1,0,0,0,fast,0,0.5,0,0.2,0.1,0.2\n");
  EXPECT_NE(message().find(":2:5: field 'v_0'"), std::string::npos) << message();
  write("t,x0,y0,yaw0,v_0,omega_0,v_1,omega_1,tau,e_1\n0.1,0,0,0,0.5,0,0.5,0,0.1,0.1\n");
  EXPECT_NE(message().find("e_2"), std::string::npos) << message();
  write("t,x0,y0,yaw0,v_0,omega_0,tau,e_1\n0.1,0,0,0,0.5,0,0.1,0.1\n");
  EXPECT_NE(message().find("label.horizon is 2"), std::string::npos) << message();
  write(header + "0.1,0,0,0,0.5,0,0.5,0,0.2,-0.1,0.2\n");
  EXPECT_NE(message().find("field 'e_1'"), std::string::npos) << message();
}

TEST(Dataset, RejectsRunNamesThatBreakTheCsv) {
  test::TempDir temp;
  const Synthetic synthetic;
  Config config;
  const ModelErrorLabeler labeler(config.model, config.label);
  std::vector<LabeledRun> runs{labeler.label(synthetic.make(), "a,b")};
  EXPECT_THROW(write_dataset(temp / "out", runs, config), Error);
  EXPECT_FALSE(fs::exists(temp / "out/labels.csv"));
}

}  // namespace
}  // namespace mepnav
