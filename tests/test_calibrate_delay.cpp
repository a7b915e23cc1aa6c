// Calibration's delay is the robot's delay (issue 14): a continuous-time robot, not the canonical
// model's own discretisation, applies held commands sent at an irregular 15-25 Hz, d seconds late;
// odometry is sampled at 50 Hz with jitter. mepnav-calibrate must recover d in 0.05-0.25 s within
// 15 ms (it reported 0.104 s for 0.13 s while it sampled the command at each grid time).
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

#include "mepnav/calib/calibrate.hpp"
#include "mepnav/model/held_command.hpp"
#include "mepnav/config.hpp"
#include "mepnav/model/angles.hpp"

namespace mepnav {
namespace {

struct Robot {
  double speed_gain = 0.83;
  double yaw_rate_gain = 1.21;
  double delay = 0.13;
};

/// Exact unicycle motion for `span` seconds at constant rates (arcs, not Euler steps).
void drive(double& x, double& y, double& yaw, double v, double w, double span) {
  if (std::abs(w) < 1e-12) {
    x += v * span * std::cos(yaw);
    y += v * span * std::sin(yaw);
  } else {
    x += v / w * (std::sin(yaw + w * span) - std::sin(yaw));
    y -= v / w * (std::cos(yaw + w * span) - std::cos(yaw));
  }
  yaw += w * span;
}

/// One run of `duration` s. Commands: sent at intervals drawn from [1/25, 1/15] s, each a smooth
/// random signal at its send time plus a random step every 1-2 s (so the held signal has both
/// small and large jumps). The robot applies the command sent last at or before t - d with its
/// gains, integrated exactly between events (command changes and odometry samples). Odometry: every
/// 20 ms +- 4 ms (uniform jitter), with 5 mm and 2 mrad Gaussian noise.
RunLog continuous_robot_run(std::uint64_t seed, const Robot& robot, double duration) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> interval(1.0 / 25.0, 1.0 / 15.0), jitter(-0.004, 0.004),
      phase(0.0, 2.0 * kPi), period(2.0, 8.0), step_every(1.0, 2.0), step_v(-0.2, 0.2), step_w(-0.5, 0.5);
  std::normal_distribution<double> pos_noise(0.0, 0.005), yaw_noise(0.0, 0.002);
  const double fv = 2 * kPi / period(rng), pv = phase(rng), fw = 2 * kPi / period(rng), pw = phase(rng);
  RunLog log;
  log.dir = "continuous-" + std::to_string(seed);
  double next_step = step_every(rng), sv = 0.0, sw = 0.0;
  for (double t = 0.0; t <= duration + 0.5; t += interval(rng)) {
    if (t >= next_step) {
      sv = step_v(rng);
      sw = step_w(rng);
      next_step += step_every(rng);
    }
    log.commands.push_back(t, 0.5 + 0.25 * std::sin(fv * t + pv) + sv, 0.7 * std::sin(fw * t + pw) + sw);
  }
  // Events in time order: command i takes effect at t_i + d; odometry sample at its jittered time.
  double x = 0, y = 0, yaw = 0, now = 0.0;
  std::size_t next_command = 0;
  double v = 0.0, w = 0.0;  // nothing applied before the first command arrives
  for (int i = 0;; ++i) {
    const double t_odo = 0.3 + i * 0.02 + jitter(rng);
    if (t_odo > duration) break;
    while (next_command < log.commands.size() && log.commands.t[next_command] + robot.delay <= t_odo) {
      const double t_apply = log.commands.t[next_command] + robot.delay;
      drive(x, y, yaw, v, w, t_apply - now);
      now = t_apply;
      v = robot.speed_gain * log.commands.v[next_command];
      w = robot.yaw_rate_gain * log.commands.omega[next_command];
      ++next_command;
    }
    drive(x, y, yaw, v, w, t_odo - now);
    now = t_odo;
    log.odometry.push_back(t_odo, x + pos_noise(rng), y + pos_noise(rng), wrap_angle(yaw + yaw_noise(rng)));
  }
  return log;
}

TEST(CalibrateDelay, ContinuousRobotDelayIsRecoveredWithin15Ms) {
  const double delays[] = {0.05, 0.10, 0.13, 0.18, 0.25};
  double worst = 0.0;
  for (std::size_t i = 0; i < std::size(delays); ++i) {
    Robot robot;
    robot.delay = delays[i];
    const std::vector<RunLog> runs{continuous_robot_run(100 + i, robot, 120.0)};
    const calib::CalibrationResult r = calib::calibrate(runs, Config{});
    const double error = r.delay.value - robot.delay;
    std::cout << "delay " << robot.delay << " s: fitted " << r.delay.value << " s (error " << error * 1000
              << " ms), speed gain " << r.speed_gain.value << ", yaw-rate gain " << r.yaw_rate_gain.value << "\n";
    EXPECT_NEAR(r.delay.value, robot.delay, 0.015) << "delay " << robot.delay;
    EXPECT_NEAR(r.speed_gain.value, robot.speed_gain, 0.01 * robot.speed_gain) << "delay " << robot.delay;
    EXPECT_NEAR(r.yaw_rate_gain.value, robot.yaw_rate_gain, 0.01 * robot.yaw_rate_gain) << "delay " << robot.delay;
    worst = std::max(worst, std::abs(error));
  }
  std::cout << "worst delay error " << worst * 1000 << " ms\n";
}

TEST(CalibrateDelay, HeldCommandAverageIsTheIntegralOverTheStep) {
  // Commands 1 at t = 0, 3 at t = 0.25, 2 at t = 0.3: over [0.2, 0.4) the held signal is 1 for
  // 0.05 s, 3 for 0.05 s and 2 for 0.1 s: mean 2.0; its derivative in the window start s is
  // (value at s + width - value at s) / width = (2 - 1) / 0.2.
  const std::vector<double> t{0.0, 0.25, 0.3}, a{1.0, 3.0, 2.0}, b{0.0, 1.0, 0.0};
  double va = 0, vb = 0;
  average_held_command(t, a, b, 0.2, 0.2, 1e-9, va, vb);
  EXPECT_NEAR(va, 2.0, 1e-12);
  EXPECT_NEAR(vb, 0.25, 1e-12);
  using Jet = ceres::Jet<double, 1>;
  Jet ja, jb;
  average_held_command(t, a, b, Jet(0.2, 0), 0.2, 1e-9, ja, jb);
  EXPECT_NEAR(ja.v[0], (2.0 - 1.0) / 0.2, 1e-9);
  // Inside one hold interval (up to the slack) the sample comes back exactly; before the stream
  // the first sample holds, after it the last.
  average_held_command(t, a, b, 0.05 - 1e-12, 0.2 + 1e-12, 1e-9, va, vb);
  EXPECT_EQ(va, 1.0);
  average_held_command(t, a, b, -5.0, 0.1, 1e-9, va, vb);
  EXPECT_EQ(va, 1.0);
  average_held_command(t, a, b, 7.0, 0.1, 1e-9, va, vb);
  EXPECT_EQ(va, 2.0);
}

}  // namespace
}  // namespace mepnav
