// Renderer throughput: frames per second of the simulator's camera (issue 5: 96 x 128 at >= 500
// frames/s on one core). Run: bench_renderer --benchmark_format=json
#include <benchmark/benchmark.h>

#include <opencv2/core.hpp>

#include <cmath>
#include <string>

#include "mepnav/config.hpp"
#include "mepnav/sim/renderer.hpp"
#include "mepnav/sim/world.hpp"

namespace {

const mepnav::sim::World& world(const std::string& name) {
  static const mepnav::sim::World trees = mepnav::sim::World::load(std::string(MEPNAV_SOURCE_DIR) + "/worlds/trees.yaml");
  static const mepnav::sim::World grass = mepnav::sim::World::load(std::string(MEPNAV_SOURCE_DIR) + "/worlds/grassland.yaml");
  return name == "trees" ? trees : grass;
}

// A robot driving a circle through the world, so that frames see open ground, grass and obstacles.
void render_frames(benchmark::State& state, const std::string& name) {
  const auto& w = world(name);
  mepnav::CameraOptions camera;  // 128 x 96, 69 degrees
  mepnav::sim::Renderer renderer(w, camera, 1);
  cv::Mat frame;
  const Eigen::Vector3d s = w.start();
  int k = 0;
  for (auto _ : state) {
    const double a = 0.01 * k++;
    const Eigen::Vector3d pose(s(0) + 6 * std::cos(a) + 6, s(1) + 6 * std::sin(a), a + 1.5707963);
    renderer.render(pose, frame);
    benchmark::DoNotOptimize(frame.data);
  }
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

void BM_RenderTrees(benchmark::State& state) { render_frames(state, "trees"); }
void BM_RenderGrassland(benchmark::State& state) { render_frames(state, "grassland"); }
BENCHMARK(BM_RenderTrees)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_RenderGrassland)->Unit(benchmark::kMicrosecond);

}  // namespace
