// Labeling throughput (issue 2, section 6): a synthetic one-hour run at 10 Hz (36,000 grid times),
// in memory, so image decoding and file I/O are excluded. Target: well over 100,000 samples/s on
// one core. Run: bench_labeler --benchmark_format=json
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <vector>
#include <string>

#include "mepnav/label/labeler.hpp"
#include "mepnav/model/angles.hpp"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace {

double min_of(const std::vector<double>& v) { return *std::min_element(v.begin(), v.end()); }

/// Odometry, commands and images at 10 Hz on slightly offset clocks for `seconds` seconds; the
/// realized motion is a wobbly version of the commanded one so tau is not trivially zero.
mepnav::RunLog synthetic_run(double seconds) {
  mepnav::RunLog log;
  log.dir = "bench";
  const int n = static_cast<int>(seconds * 10.0);
  double x = 0, y = 0, yaw = 0;
  for (int i = 0; i < n; ++i) {
    const double t = 0.1 * i;
    const double v = 0.5 + 0.3 * std::sin(0.01 * t), w = 0.4 * std::sin(0.05 * t);
    log.commands.push_back(t, v, w);
    log.odometry.push_back(t + 0.013, x, y, mepnav::wrap_angle_fast(yaw));
    log.images.push_back(t + 0.021, "images/" + std::to_string(i) + ".png");
    const double slip = 0.8 + 0.2 * std::cos(0.3 * t);
    x += 0.1 * slip * v * std::cos(yaw);
    y += 0.1 * slip * v * std::sin(yaw);
    yaw += 0.1 * (w + 0.05 * std::sin(2.0 * t));
  }
  return log;
}

void BM_LabelOneHour(benchmark::State& state) {
  const mepnav::RunLog log = synthetic_run(3600.0);
  mepnav::LabelOptions label;
  label.error_norm = state.range(0) ? mepnav::ErrorNorm::kPose : mepnav::ErrorNorm::kPosition;
  const mepnav::ModelErrorLabeler labeler(mepnav::ModelOptions{}, label);
  std::size_t samples = 0;
  for (auto _ : state) {
    const mepnav::LabeledRun run = labeler.label(log);
    samples += run.samples.size();
    benchmark::DoNotOptimize(run.samples.tau.data());
  }
  state.counters["samples_per_second"] = benchmark::Counter(static_cast<double>(samples), benchmark::Counter::kIsRate);
  state.counters["samples_per_run"] = static_cast<double>(samples) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_LabelOneHour)->Arg(1)->Arg(0)->ArgName("pose")->Unit(benchmark::kMillisecond)->ComputeStatistics("min", min_of);

/// BM_LabelOneHour with the memory freed by the previous iteration given back to the kernel first
/// (glibc malloc_trim, outside the timing), so every call's output arrays are fresh pages touched for
/// the first time, as when one run is labeled once. BM_LabelOneHour's later iterations may reuse
/// the pages malloc kept; this is the cost without that reuse.
void BM_LabelOneHourFreshMemory(benchmark::State& state) {
  const mepnav::RunLog log = synthetic_run(3600.0);
  const mepnav::ModelErrorLabeler labeler(mepnav::ModelOptions{}, mepnav::LabelOptions{});
  std::size_t samples = 0;
  for (auto _ : state) {
#if defined(__GLIBC__)
    state.PauseTiming();
    malloc_trim(0);
    state.ResumeTiming();
#endif
    const mepnav::LabeledRun run = labeler.label(log);
    samples += run.samples.size();
    benchmark::DoNotOptimize(run.samples.tau.data());
  }
  state.counters["samples_per_second"] = benchmark::Counter(static_cast<double>(samples), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_LabelOneHourFreshMemory)->Unit(benchmark::kMillisecond)->ComputeStatistics("min", min_of);

void BM_ResampleOneHour(benchmark::State& state) {
  const mepnav::RunLog log = synthetic_run(3600.0);
  for (auto _ : state) {
    const mepnav::ResampledRun g = mepnav::resample_run(log, mepnav::ModelOptions{}, mepnav::LabelOptions{});
    benchmark::DoNotOptimize(g.x.data());
  }
  state.counters["grid_times_per_second"] =
      benchmark::Counter(36000.0 * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ResampleOneHour)->Unit(benchmark::kMillisecond)->ComputeStatistics("min", min_of);

}  // namespace
