// Cost of the oracle predictor (sim/oracle.hpp): one control step's N x H physics steps, at the
// course's first shrubs in the grassland world (obstacles near, grass under the robot), N = 128,
// H = 20 (paper). The shadow oracle of a learned course attempt pays this on top of the network.
// Run: bench_oracle --benchmark_format=json
#include <benchmark/benchmark.h>

#include <string>

#include "mepnav/config.hpp"
#include "mepnav/sim/oracle.hpp"
#include "mepnav/sim/robot.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/world.hpp"

namespace {

void BM_OraclePredict128x20(benchmark::State& state) {
  const mepnav::sim::World w = mepnav::sim::World::load(std::string(MEPNAV_SOURCE_DIR) + "/worlds/grassland.yaml");
  const mepnav::Config config;
  mepnav::sim::SimRobot robot(w, config.model, config.sim, 1);
  robot.set_pose(Eigen::Vector3d(-1.2, 5.2, 1.5708));  // in the grass band, 1 m before the first shrub
  mepnav::sim::OraclePredictor oracle(config, &robot);
  const int n = 128, h = config.label.horizon;
  mepnav::Rng rng(5);
  Eigen::ArrayXXf v(n, h), omega(n, h);
  for (int i = 0; i < n; ++i)
    for (int t = 0; t < h; ++t) {
      v(i, t) = float(rng.uniform(0.0, 0.8));
      omega(i, t) = float(rng.uniform(-1.0, 1.0));
    }
  Eigen::ArrayXf tau;
  for (auto _ : state) {
    oracle.predict(v, omega, tau);
    benchmark::DoNotOptimize(tau.data());
  }
}
BENCHMARK(BM_OraclePredict128x20)->Unit(benchmark::kMillisecond);

}  // namespace
