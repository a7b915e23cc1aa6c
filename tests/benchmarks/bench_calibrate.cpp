// Calibration speed (docs/calibration.md, docs/performance.md): the whole fit of gains and delay
// (delay scan, Ceres with Jet rollouts, fine scan, covariance, tau before/after) on a simulated run.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "mepnav/calib/calibrate.hpp"
#include "mepnav/model/angles.hpp"

namespace {

/// A robot with k_v = 0.9, k_omega = 1.15, d = 0.15 s driven by smooth commands (50 Hz), odometry
/// at 10 Hz with 2 cm / 0.01 rad Gaussian noise; `seconds` long.
mepnav::RunLog simulated_run(double seconds) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 1.0);
  auto v = [](double t) { return 0.4 + 0.25 * std::sin(1.3 * t) + 0.15 * std::sin(2.9 * t + 1.0); };
  auto w = [](double t) { return 0.6 * std::sin(0.9 * t + 0.3) + 0.3 * std::sin(2.3 * t + 2.0); };
  mepnav::RunLog log;
  log.dir = "bench";
  for (int i = 0; i * 0.02 <= seconds; ++i) log.commands.push_back(i * 0.02, v(i * 0.02), w(i * 0.02));
  double x = 0, y = 0, yaw = 0;
  const int n = static_cast<int>(seconds / 0.1);
  for (int k = 0; k <= n; ++k) {
    const double t = k * 0.1;
    log.odometry.push_back(t, x + 0.02 * noise(rng), y + 0.02 * noise(rng), mepnav::wrap_angle(yaw + 0.01 * noise(rng)));
    x += 0.1 * 0.9 * v(t - 0.15) * std::cos(yaw);
    y += 0.1 * 0.9 * v(t - 0.15) * std::sin(yaw);
    yaw += 0.1 * 1.15 * w(t - 0.15);
  }
  return log;
}

void BM_CalibrateGainsDelay(benchmark::State& state) {
  const std::vector<mepnav::RunLog> runs{simulated_run(static_cast<double>(state.range(0)))};
  const mepnav::Config config;
  std::size_t windows = 0;
  for (auto _ : state) {
    const auto result = mepnav::calib::calibrate(runs, config);
    windows = result.windows;
    benchmark::DoNotOptimize(result.speed_gain.value);
  }
  state.counters["windows"] = static_cast<double>(windows);
  state.counters["windows_per_s"] =
      benchmark::Counter(static_cast<double>(windows) * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_CalibrateGainsDelay)->Arg(60)->Arg(300)->Unit(benchmark::kMillisecond);

}  // namespace
