// Calibration of the canonical model (issue 6, section 3): recovery of known gains and delay from
// simulated runs with odometry noise, robustness to collision windows, degenerate runs, the YAML
// the CLI writes, and the real ANYmal twist data.
#include <gtest/gtest.h>

#include <ceres/jet.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "mepnav/calib/calibrate.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/twist_import.hpp"
#include "mepnav/model/angles.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

using calib::calibrate;
using calib::CalibrationResult;

/// The robot that made a simulated run. Defaults: the k_v = 0.9, k_omega = 1.15, d = 0.15 s.
struct Truth {
  double speed_gain = 0.9;
  double yaw_rate_gain = 1.15;
  double delay = 0.15;
  double lag_v = 0.0;
  double lag_omega = 0.0;
};

struct SimOptions {
  double duration = 300.0;       ///< s
  double position_noise = 0.02;  ///< m, Gaussian, per odometry sample and axis
  double yaw_noise = 0.01;       ///< rad
  bool turn = true;              ///< false: omega is always 0
  bool move = true;              ///< false: v is always 0
  bool steps = false;            ///< true: add piecewise-constant random commands (new values every 1.5 s)
  std::vector<std::pair<double, double>> stuck;  ///< [start, end) intervals where the robot does not move
};

/// Smooth random commands: a sum of two sinusoids per axis with random periods (2..8 s) and phases.
struct SmoothCommands {
  explicit SmoothCommands(std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> period(2.0, 8.0), phase(0.0, 2.0 * kPi);
    for (int i = 0; i < 2; ++i) {
      fv[i] = 2.0 * kPi / period(rng); pv[i] = phase(rng);
      fw[i] = 2.0 * kPi / period(rng); pw[i] = phase(rng);
    }
  }
  double v(double t) const { return 0.4 + 0.25 * std::sin(fv[0] * t + pv[0]) + 0.15 * std::sin(fv[1] * t + pv[1]); }
  double omega(double t) const { return 0.6 * std::sin(fw[0] * t + pw[0]) + 0.3 * std::sin(fw[1] * t + pw[1]); }
  double fv[2], pv[2], fw[2], pw[2];
};

/// Step commands, as a teleoperated or planner-driven robot often gets: a new random (v, omega)
/// every 1.5 s, held in between. Steps tell a lag (exponential response) from a delay (a shift).
struct StepCommands {
  explicit StepCommands(std::uint64_t seed) : seed_(seed) {}
  double v(double t) const { return 0.1 + 0.7 * unit(t, 0); }
  double omega(double t) const { return -0.8 + 1.6 * unit(t, 1); }

 private:
  double unit(double t, int axis) const {
    const long k = static_cast<long>(std::floor(t / 1.5));
    std::mt19937_64 rng(seed_ * 1000003u + static_cast<std::uint64_t>(k + 1000) * 2 + axis);
    return std::uniform_real_distribution<double>(0.0, 1.0)(rng);
  }
  std::uint64_t seed_;
};

/// A run driven with smooth commands (sent at 50 Hz, held in between) through the true model (Eq. 7
/// with gains, lags carried across the whole run) at dt = 0.1 s, each step driven by the held command
/// signal averaged over the step's delayed interval [t - d, t - d + dt) (computed here independently
/// of average_held_command), with Gaussian odometry noise on every 10 Hz odometry sample. This is the
/// canonical model's own discretisation; tests/test_calibrate_delay.cpp checks the delay against a
/// continuous-time robot instead.
RunLog simulate(std::uint64_t seed, const Truth& truth, const SimOptions& sim) {
  const SmoothCommands c(seed);
  const StepCommands steps(seed);
  std::mt19937_64 rng(seed + 1000);
  std::normal_distribution<double> pos_noise(0.0, sim.position_noise), yaw_noise(0.0, sim.yaw_noise);
  // With steps, half step and half smooth: the steps tell a lag from a delay, the smooth part
  // resolves the delay below the 0.1 s grid (a pure step is seen only at grid times).
  auto v_of = [&](double t) { return sim.move ? (sim.steps ? 0.5 * (steps.v(t) + c.v(t)) : c.v(t)) : 0.0; };
  auto w_of = [&](double t) {
    return sim.turn ? (sim.steps ? 0.5 * (steps.omega(t) + c.omega(t)) : c.omega(t)) : 0.0;
  };
  RunLog log;
  log.dir = "sim-" + std::to_string(seed);
  for (int i = 0; i * 0.02 <= sim.duration + 1e-9; ++i) {
    const double t = i * 0.02;
    log.commands.push_back(t, v_of(t), w_of(t));
  }
  const double dt = 0.1;
  const double av = truth.lag_v > 0 ? 1.0 - std::exp(-dt / truth.lag_v) : 1.0;
  const double aw = truth.lag_omega > 0 ? 1.0 - std::exp(-dt / truth.lag_omega) : 1.0;
  // The command sent at i * 0.02 s holds until the next; before the first, the first holds.
  auto held_average = [](const auto& f, double from, double width) {
    double sum = 0.0, x = from;
    const double to = from + width;
    while (x < to - 1e-12) {
      const long i = static_cast<long>(std::floor(x / 0.02 + 1e-9));
      const double piece_end = std::min((i + 1) * 0.02, to);
      sum += f(std::max(0L, i) * 0.02) * (piece_end - x);
      x = piece_end;
    }
    return sum / width;
  };
  double x = 0, y = 0, yaw = 0;
  double rv = truth.speed_gain * v_of(0.0), rw = truth.yaw_rate_gain * w_of(0.0);
  const int n = static_cast<int>(std::lround(sim.duration / dt));
  for (int k = 0; k <= n; ++k) {
    const double t = k * dt;
    log.odometry.push_back(t, x + pos_noise(rng), y + pos_noise(rng), wrap_angle(yaw + yaw_noise(rng)));
    rv += av * (truth.speed_gain * held_average(v_of, t - truth.delay, dt) - rv);
    rw += aw * (truth.yaw_rate_gain * held_average(w_of, t - truth.delay, dt) - rw);
    bool stuck = false;
    for (const auto& [a, b] : sim.stuck) stuck = stuck || (t >= a && t < b);
    if (stuck) continue;  // collided: commanded, but going nowhere
    x += dt * rv * std::cos(yaw);
    y += dt * rv * std::sin(yaw);
    yaw += dt * rw;
  }
  return log;
}

Config default_config() {
  Config c;
  return c;
}

TEST(Calibrate, InterpolateCommandJetDerivativeIsTheSlope) {
  CommandStream s;
  s.push_back(0.0, 0.0, 1.0);
  s.push_back(1.0, 2.0, 0.0);
  s.push_back(3.0, 2.0, 4.0);
  using J = ceres::Jet<double, 1>;
  J v, w;
  calib::interpolate_command(s, J(0.25, 0), v, w);
  EXPECT_DOUBLE_EQ(v.a, 0.5);
  EXPECT_DOUBLE_EQ(v.v[0], 2.0);
  EXPECT_DOUBLE_EQ(w.a, 0.75);
  EXPECT_DOUBLE_EQ(w.v[0], -1.0);
  calib::interpolate_command(s, J(2.0, 0), v, w);
  EXPECT_DOUBLE_EQ(v.a, 2.0);
  EXPECT_DOUBLE_EQ(v.v[0], 0.0);
  EXPECT_DOUBLE_EQ(w.a, 2.0);
  EXPECT_DOUBLE_EQ(w.v[0], 2.0);
  // Outside the stream the end value is held, derivative 0.
  calib::interpolate_command(s, J(-1.0, 0), v, w);
  EXPECT_DOUBLE_EQ(v.a, 0.0);
  EXPECT_DOUBLE_EQ(v.v[0], 0.0);
  calib::interpolate_command(s, J(5.0, 0), v, w);
  EXPECT_DOUBLE_EQ(w.a, 4.0);
  EXPECT_DOUBLE_EQ(w.v[0], 0.0);
  // A delay as the Jet variable: d(command(t - d))/dd = -slope.
  J d(0.5, 0);
  calib::interpolate_command(s, J(1.0) - d, v, w);
  EXPECT_DOUBLE_EQ(v.a, 1.0);
  EXPECT_DOUBLE_EQ(v.v[0], -2.0);
}

TEST(Calibrate, LaggedRatesContinueTheLagAcrossTheWindowStart) {
  // A rollout over history + window equals, from the window on, a rollout of the window alone that
  // starts from lagged_rates(history): the lag state is carried, not restarted.
  ModelOptions o;
  o.speed_gain = 0.9;
  o.yaw_rate_gain = 1.2;
  o.lag_v = 0.3;
  o.lag_omega = 0.15;
  const DubinsModeld m(o);
  DubinsModeld::Controls history(12, 2), window(8, 2), all(20, 2);
  for (int t = 0; t < 20; ++t) all.row(t) << (t < 12 ? 0.2 : 0.7), (t < 12 ? -0.5 : 0.4) + 0.01 * t;
  history = all.topRows(12);
  window = all.bottomRows(8);
  DubinsModeld::States s_all, s_window;
  m.rollout(DubinsModeld::Vector3(0, 0, 0), all, s_all);
  const DubinsModeld::Vector2 rates = m.lagged_rates(history);
  m.rollout(DubinsModeld::Vector3(s_all.row(12).transpose()), window, s_window, &rates);
  for (int j = 0; j <= 8; ++j) {
    EXPECT_NEAR(s_window(j, 0), s_all(12 + j, 0), 1e-12);
    EXPECT_NEAR(s_window(j, 2), s_all(12 + j, 2), 1e-12);
  }
  // Without lags it is the gains times the last command.
  ModelOptions plain;
  plain.speed_gain = 0.9;
  const DubinsModeld::Vector2 r = DubinsModeld(plain).lagged_rates(history);
  EXPECT_DOUBLE_EQ(r(0), 0.9 * 0.2);
  EXPECT_DOUBLE_EQ(r(1), -0.5 + 0.11);
}

TEST(Calibrate, WindowsCountDropsByReason) {
  Truth truth;
  SimOptions sim;
  sim.duration = 30.0;
  RunLog run = simulate(1, truth, sim);
  // A 1 s hole in the odometry between 10 s and 11 s.
  RunLog holed;
  holed.dir = run.dir;
  holed.commands = run.commands;
  for (std::size_t i = 0; i < run.odometry.size(); ++i) {
    const double t = run.odometry.t[i];
    if (t > 10.05 && t < 10.95) continue;
    holed.odometry.push_back(t, run.odometry.x[i], run.odometry.y[i], run.odometry.yaw[i]);
  }
  Config config = default_config();
  calib::WindowDrops drops;
  const auto windows = calib::make_windows({holed}, config, &drops);
  // Grid 0..30 s at 0.1 s: 301 candidate starts. 10 need commands before 0 (delay bound 1 s),
  // 20 run past the end (2 s horizon), and the starts whose window (t0, t0 + 2 s) overlaps the
  // gap (10.0, 11.0) are t0 in (8.0, 11.0): 29 of them.
  EXPECT_EQ(drops.before_commands, 10u);
  EXPECT_EQ(drops.past_end, 20u);
  EXPECT_EQ(drops.gap, 29u);
  EXPECT_EQ(windows.size() + drops.total(), 301u);
  // Every window is a resampled copy of the odometry: row 0 at t0.
  const auto& w = windows.front();
  EXPECT_NEAR(w.t0, 1.0, 1e-12);
  EXPECT_NEAR(w.realized(0, 0), holed.odometry.x[10], 1e-12);
  EXPECT_NEAR(w.realized(20, 1), holed.odometry.y[30], 1e-12);
}

TEST(Calibrate, WindowTauIsZeroForTheTrueModelWithoutNoise) {
  Truth truth;
  SimOptions sim;
  sim.duration = 20.0;
  sim.position_noise = 0.0;
  sim.yaw_noise = 0.0;
  const RunLog run = simulate(2, truth, sim);
  Config config = default_config();
  const auto windows = calib::make_windows({run}, config);
  ASSERT_FALSE(windows.empty());
  ModelOptions m = config.model;
  m.speed_gain = truth.speed_gain;
  m.yaw_rate_gain = truth.yaw_rate_gain;
  m.delay = truth.delay;
  double worst_true = 0.0, worst_default = 0.0;
  for (const auto& w : windows) {
    worst_true = std::max(worst_true, calib::window_tau(m, config.label, run.commands, w));
    worst_default = std::max(worst_default, calib::window_tau(config.model, config.label, run.commands, w));
  }
  // The simulation is the canonical model with the windows' command average: only rounding differs.
  EXPECT_LT(worst_true, 1e-9);
  EXPECT_GT(worst_default, 0.05);
}

TEST(Calibrate, WindowTauIsTheLabelersTau) {
  // The same run through the labeler and through the calibration windows gives the same tau at
  // the same grid times, for a model with gains and a delay. Commands start 1 s early so that both
  // grids start at the first odometry time.
  Truth truth;
  SimOptions sim;
  sim.duration = 20.0;
  RunLog run = simulate(3, truth, sim);
  RunLog shifted = run;
  shifted.commands = CommandStream{};
  for (std::size_t i = 0; i < run.commands.size(); ++i)
    shifted.commands.push_back(run.commands.t[i] - 1.0, run.commands.v[i], run.commands.omega[i]);
  for (std::size_t i = 0; i < run.odometry.size(); ++i) shifted.images.push_back(run.odometry.t[i], "none.png");
  Config config = default_config();
  config.model.speed_gain = 0.95;
  config.model.yaw_rate_gain = 1.1;
  config.model.delay = 0.13;
  // hold: the labeler's held-command average, the calibration's command model (linear would differ).
  config.label.command_interpolation = CommandInterpolation::kHold;
  const ModelErrorLabeler labeler(config.model, config.label);
  const LabeledRun labeled = labeler.label(shifted, "sim");
  ASSERT_GT(labeled.samples.size(), 100u);
  config.calibrate.fit_delay = false;  // windows for exactly model.delay
  const auto windows = calib::make_windows({shifted}, config);
  std::size_t compared = 0;
  for (std::size_t s = 0; s < labeled.samples.size(); ++s) {
    for (const auto& w : windows) {
      if (std::fabs(w.t0 - labeled.samples.t[s]) > 1e-9) continue;
      EXPECT_NEAR(calib::window_tau(config.model, config.label, shifted.commands, w), labeled.samples.tau[s], 1e-9)
          << "t = " << w.t0;
      // One odometry resampler (OdometryInterpolator): the realized states agree to the rounding of
      // the query times (t0 + j dt here, t_start + (k + j) dt in the labeler).
      const auto k = static_cast<Eigen::Index>(labeled.samples.grid_index[s]);
      for (int j = 0; j <= config.label.horizon; ++j) {
        EXPECT_NEAR(w.realized(j, 0), labeled.grid.x(k + j), 1e-12) << "t = " << w.t0 << ", j = " << j;
        EXPECT_NEAR(w.realized(j, 1), labeled.grid.y(k + j), 1e-12) << "t = " << w.t0 << ", j = " << j;
        EXPECT_NEAR(w.realized(j, 2), labeled.grid.yaw(k + j), 1e-12) << "t = " << w.t0 << ", j = " << j;
      }
      ++compared;
    }
  }
  EXPECT_GT(compared, 100u);
}

void expect_recovered(const CalibrationResult& r, const Truth& truth) {
  EXPECT_NEAR(r.speed_gain.value, truth.speed_gain, 0.02 * truth.speed_gain);
  EXPECT_NEAR(r.yaw_rate_gain.value, truth.yaw_rate_gain, 0.02 * truth.yaw_rate_gain);
  EXPECT_NEAR(r.delay.value, truth.delay, 0.010);
  EXPECT_TRUE(r.speed_gain.fitted && r.yaw_rate_gain.fitted && r.delay.fitted);
  EXPECT_FALSE(r.lag_v.fitted);
  EXPECT_EQ(r.model.lag_v, 0.0);
  EXPECT_EQ(r.model.lag_omega, 0.0);
  EXPECT_GT(r.speed_gain.std_dev, 0.0);
  EXPECT_GT(r.delay.std_dev, 0.0);
  EXPECT_LT(r.tau_after.p50, r.tau_before.p50);
  EXPECT_LT(r.tau_after.p95, r.tau_before.p95);
}

TEST(Calibrate, RecoversGainsAndDelayFromNoisySimulatedRuns) {
  Truth truth;
  SimOptions sim;
  sim.duration = 150.0;
  const std::vector<RunLog> runs{simulate(11, truth, sim), simulate(12, truth, sim)};
  std::ostringstream progress;
  const CalibrationResult r = calibrate(runs, default_config(), &progress);
  std::cout << calib::format_report(r);
  expect_recovered(r, truth);
  // The estimates agree with the truth within a few of their own (cluster-robust) standard deviations.
  EXPECT_LT(std::fabs(r.speed_gain.value - truth.speed_gain), 4 * r.speed_gain.std_dev);
  EXPECT_LT(std::fabs(r.yaw_rate_gain.value - truth.yaw_rate_gain), 4 * r.yaw_rate_gain.std_dev);
  EXPECT_LT(std::fabs(r.delay.value - truth.delay), 4 * r.delay.std_dev);
  EXPECT_GT(r.speed_gain.std_dev, r.speed_gain.std_dev_independent);
  EXPECT_EQ(r.windows, 2u * (1501u - 10u - 20u));
  EXPECT_NE(progress.str().find("calibrate:"), std::string::npos);  // Ceres' progress went to our stream
}

TEST(Calibrate, SameResultTwice) {
  Truth truth;
  SimOptions sim;
  sim.duration = 40.0;
  const std::vector<RunLog> runs{simulate(5, truth, sim)};
  const CalibrationResult a = calibrate(runs, default_config());
  const CalibrationResult b = calibrate(runs, default_config());
  EXPECT_EQ(a.speed_gain.value, b.speed_gain.value);
  EXPECT_EQ(a.delay.value, b.delay.value);
}

TEST(Calibrate, RobustToTenPercentCollisionWindows) {
  Truth truth;
  SimOptions sim;
  sim.duration = 300.0;
  // Ten 1 s collisions: each spoils the windows that overlap it, (1 s + 2 s horizon) / 0.1 s = 30
  // window starts, so 300 of the ~2970 windows (10%).
  for (int i = 0; i < 10; ++i) sim.stuck.emplace_back(15.0 + 29.0 * i, 16.0 + 29.0 * i);
  const std::vector<RunLog> runs{simulate(21, truth, sim)};
  Config config = default_config();
  const auto windows = calib::make_windows(runs, config);
  std::size_t spoiled = 0;
  for (const auto& w : windows) {
    bool hit = false;
    for (const auto& [a, b] : sim.stuck) hit = hit || (w.t0 < b && w.t0 + 2.0 > a);
    spoiled += hit;
  }
  const double fraction = static_cast<double>(spoiled) / windows.size();
  EXPECT_GT(fraction, 0.095);
  EXPECT_LT(fraction, 0.12);
  const CalibrationResult r = calibrate(runs, config);
  std::cout << calib::format_report(r);
  expect_recovered(r, truth);
  // The collisions are still visible after calibration: they are terrain, not model error.
  EXPECT_GT(r.tau_after.max, 0.3);
  // Plain least squares on the same windows is pulled further by the collisions.
  Config plain = config;
  plain.calibrate.loss = RobustLoss::kNone;
  const CalibrationResult ls = calibrate(runs, plain);
  std::cout << "least squares: " << calib::format_report(ls);
  EXPECT_GT(std::fabs(ls.speed_gain.value - truth.speed_gain), 2 * std::fabs(r.speed_gain.value - truth.speed_gain));
}

TEST(Calibrate, RecoversLagsWhenAsked) {
  Truth truth;
  truth.lag_v = 0.3;
  truth.lag_omega = 0.2;
  SimOptions sim;
  sim.duration = 100.0;
  sim.steps = true;
  const std::vector<RunLog> runs{simulate(31, truth, sim)};
  Config config = default_config();
  calib::parse_fit_list("gains,delay,lag", config.calibrate);
  const CalibrationResult r = calibrate(runs, config);
  std::cout << calib::format_report(r);
  EXPECT_NEAR(r.speed_gain.value, truth.speed_gain, 0.02 * truth.speed_gain);
  EXPECT_NEAR(r.yaw_rate_gain.value, truth.yaw_rate_gain, 0.02 * truth.yaw_rate_gain);
  EXPECT_NEAR(r.lag_v.value, truth.lag_v, 0.02);
  EXPECT_NEAR(r.lag_omega.value, truth.lag_omega, 0.02);
  EXPECT_NEAR(r.delay.value, truth.delay, 0.010);
  EXPECT_TRUE(r.lag_v.fitted && r.lag_omega.fitted);
  EXPECT_FALSE(r.lag_v.at_bound || r.lag_omega.at_bound);
}

TEST(Calibrate, NeverTurnedIsDegenerate) {
  Truth truth;
  SimOptions sim;
  sim.duration = 30.0;
  sim.turn = false;
  const std::vector<RunLog> runs{simulate(41, truth, sim)};
  try {
    calibrate(runs, default_config());
    FAIL() << "expected mepnav::Error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("never turned"), std::string::npos) << m;
    EXPECT_NE(m.find("yaw-rate gain cannot be fitted"), std::string::npos) << m;
  }
  // Without the gains the delay is still identifiable from the speed alone.
  Config config = default_config();
  calib::parse_fit_list("delay", config.calibrate);
  config.model.speed_gain = truth.speed_gain;
  const CalibrationResult r = calibrate(runs, config);
  EXPECT_NEAR(r.delay.value, truth.delay, 0.02);
  EXPECT_FALSE(r.speed_gain.fitted);
}

TEST(Calibrate, NeverMovedIsDegenerate) {
  Truth truth;
  SimOptions sim;
  sim.duration = 30.0;
  sim.move = false;
  try {
    calibrate({simulate(42, truth, sim)}, default_config());
    FAIL() << "expected mepnav::Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("never moved"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("speed gain cannot be fitted"), std::string::npos) << e.what();
  }
}

TEST(Calibrate, TooFewWindows) {
  Truth truth;
  SimOptions sim;
  sim.duration = 4.0;  // 41 grid times, of which only 11 start a whole window
  try {
    calibrate({simulate(43, truth, sim)}, default_config());
    FAIL() << "expected mepnav::Error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("too few windows: 11 usable"), std::string::npos) << m;
    EXPECT_NE(m.find("need at least 20"), std::string::npos) << m;
    EXPECT_NE(m.find("20 past the end"), std::string::npos) << m;
  }
}

TEST(Calibrate, BadInputsAreNamed) {
  RunLog run;
  run.dir = "runs/a";
  run.odometry.push_back(0.0, 0, 0, 0);
  run.odometry.push_back(0.0, 0, 0, 0);
  run.commands.push_back(0.0, 0, 0);
  try {
    calib::make_windows({run}, default_config());
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "runs/a/odometry.csv:3: field 't': timestamps must be strictly increasing");
  }
  CalibrateOptions o;
  EXPECT_THROW(calib::parse_fit_list("gains,speed", o), Error);
  calib::parse_fit_list("lag, delay", o);
  EXPECT_FALSE(o.fit_gains);
  EXPECT_TRUE(o.fit_lag && o.fit_delay);
}

TEST(Calibrate, YamlIsAModelSectionTheConfigAccepts) {
  Truth truth;
  SimOptions sim;
  sim.duration = 40.0;
  const Config config = default_config();
  const CalibrationResult r = calibrate({simulate(51, truth, sim)}, config);
  const std::string text = calib::calibration_yaml(r, config, {"sim-51"});
  const Config back = parse_config(text, "model.yaml");
  EXPECT_NEAR(back.model.speed_gain, r.model.speed_gain, 1e-8);
  EXPECT_NEAR(back.model.yaw_rate_gain, r.model.yaw_rate_gain, 1e-8);
  EXPECT_NEAR(back.model.delay, r.model.delay, 1e-9);
  EXPECT_EQ(back.model.lag_v, 0.0);
  EXPECT_EQ(back.model.dt, config.model.dt);
  EXPECT_NE(text.find("fit:"), std::string::npos);
  EXPECT_NE(text.find("tau_before"), std::string::npos);
  EXPECT_NE(text.find("std_dev"), std::string::npos);
  // A misspelt section is still rejected: only fit: is informational.
  EXPECT_THROW(parse_config(text + "fitt: {}\n", "model.yaml"), Error);
}

TEST(Calibrate, RealAnymalTwistLowersTauAndFindsAShortDelay) {
  const auto dir = test::shared_data_dir() / "anymal-twist";
  if (!std::filesystem::exists(dir / "desired_robot_twist_short.csv")) GTEST_SKIP() << "no " << dir;
  TwistImportOptions import;
  import.image_period = 0.0;  // calibration needs no images
  import.write_log = false;
  test::TempDir temp;
  const RunLog log = import_twist_run((dir / "desired_robot_twist_short.csv").string(),
                                      (dir / "current_robot_twist_short.csv").string(), temp / "anymal", import);
  const Config config = default_config();
  const CalibrationResult r = calibrate({log}, config);
  std::cout << calib::format_report(r);
  EXPECT_LT(r.tau_after.p50, r.tau_before.p50);
  // The raw streams show the response starting 0.02-0.07 s after a command step, then a slow rise
  // (docs/calibration.md). With the held-command average the cost is nearly flat in the delay on
  // this recording and lowest at 0 (tau p50 0.238 m at 0, 0.240 m at 0.12 s); the fitted delay
  // must at least not exceed the visible response time. (It was 0.122 s, the middle of a flat
  // staircase, while the command was sampled at each grid time.)
  EXPECT_GE(r.delay.value, 0.0);
  EXPECT_LE(r.delay.value, 0.1);
  EXPECT_GT(r.windows, 300u);
}

TEST(CalibrateCli, FitsARunAndWritesAModelTheOtherToolsAccept) {
  test::TempDir temp;
  Truth truth;
  SimOptions sim;
  sim.duration = 60.0;
  RunLog run = simulate(61, truth, sim);
  for (std::size_t i = 0; i < run.odometry.size(); ++i) run.images.push_back(run.odometry.t[i], "images/none.png");
  write_run_log(run, temp / "run");
  const std::string tool = (test::tools_dir() / "mepnav-calibrate").string();
  const std::string model = (temp / "model.yaml").string();
  std::string output;
  ASSERT_EQ(test::run_command(tool + " --log " + (temp / "run").string() + " --out " + model, &output), 0) << output;
  EXPECT_NE(output.find("calibrate: iter"), std::string::npos) << output;  // progress (stderr)
  EXPECT_NE(output.find("yaw_rate_gain"), std::string::npos) << output;    // report (stdout)
  const Config fitted = load_config(model);
  EXPECT_NEAR(fitted.model.speed_gain, truth.speed_gain, 0.02 * truth.speed_gain);
  EXPECT_NEAR(fitted.model.yaw_rate_gain, truth.yaw_rate_gain, 0.02 * truth.yaw_rate_gain);
  EXPECT_NEAR(fitted.model.delay, truth.delay, 0.01);

  // The labeler takes the file as its --config, fit: section and all.
  const std::string label = (test::tools_dir() / "mepnav-label").string();
  if (std::filesystem::exists(label)) {
    EXPECT_EQ(test::run_command(label + " --log " + (temp / "run").string() + " --out " + (temp / "ds").string() +
                                    " --config " + model + " --image-check none",
                                &output),
              0)
        << output;
  }

  // Only the stdout report without progress when quiet; bad --fit and degenerate runs fail in one line.
  ASSERT_EQ(test::run_command(tool + " --quiet --log " + (temp / "run").string() + " --out " + model, &output), 0);
  EXPECT_EQ(output.find("calibrate: iter"), std::string::npos) << output;
  EXPECT_EQ(test::run_command(tool + " --log " + (temp / "run").string() + " --out " + model + " --fit gains,speed",
                              &output),
            1);
  EXPECT_NE(output.find("unknown parameter group 'speed'"), std::string::npos) << output;
  sim.turn = false;
  RunLog straight = simulate(62, truth, sim);
  straight.images = run.images;
  write_run_log(straight, temp / "straight");
  EXPECT_EQ(test::run_command(tool + " --log " + (temp / "straight").string() + " --out " + model, &output), 1);
  EXPECT_NE(output.find("never turned"), std::string::npos) << output;
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 2) << output;  // "reading ..." + the error
  EXPECT_EQ(test::run_command(tool + " --log " + (temp / "missing").string() + " --out " + model, &output), 1);
}

TEST(CalibrateConfig, SectionParsesAndChecksRanges) {
  const Config c = parse_config("calibrate:\n  loss: huber\n  loss_scale: 0.3\n  delay_bounds: [0.0, 0.5]\n");
  EXPECT_EQ(c.calibrate.loss, RobustLoss::kHuber);
  EXPECT_EQ(c.calibrate.loss_scale, 0.3);
  EXPECT_EQ(c.calibrate.delay_bounds[1], 0.5);
  try {
    parse_config("calibrate:\n  delay_bounds: [0.5, 0.1]\n", "m.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("m.yaml:2:17: field 'calibrate.delay_bounds'"), std::string::npos) << e.what();
  }
  EXPECT_THROW(parse_config("calibrate:\n  loss: l1\n"), Error);
  EXPECT_THROW(parse_config("calibrate:\n  min_windows: 0\n"), Error);
  // to_yaml round trip
  const Config back = parse_config(to_yaml(c));
  EXPECT_EQ(back.calibrate.loss, RobustLoss::kHuber);
  EXPECT_EQ(back.calibrate.fit_lag, false);
}

}  // namespace
}  // namespace mepnav
