// Issue 3 section 7 (a) and issue 15: one planning evaluation of the default network, one thread: the
// image branch on one history plus N = 128 action sequences of H = 20 (the paper's) or H = 40 (the
// simulator experiments' 4 s) through action branch, LSTM and head. Arguments: N, H.
// scripts/bench_vs_pytorch.py runs these beside PyTorch. Run: bench_network --benchmark_format=json
//   --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <random>

#include "mepnav/config.hpp"
#include "mepnav/nn/model_error_net.hpp"

namespace {

using mepnav::nn::ModelErrorNet;
using mepnav::nn::NetworkShape;

NetworkShape shape_with_horizon(int horizon) {
  NetworkShape shape = NetworkShape::from_config(mepnav::Config{});
  shape.horizon = horizon;
  return shape;
}

struct Setup {
  ModelErrorNet<float> net;
  std::vector<float> image;
  Eigen::ArrayXXf v, omega;
  explicit Setup(int N, int horizon = 20) : net(shape_with_horizon(horizon)) {
    Eigen::setNbThreads(1);
    net.initialize(0);
    std::mt19937_64 rng(1);
    std::uniform_real_distribution<float> u(-1, 1);
    image.resize(net.image_size());
    for (auto& x : image) x = u(rng);
    v = (Eigen::ArrayXXf::Random(N, net.horizon()) + 1) * 0.4f;
    omega = Eigen::ArrayXXf::Random(N, net.horizon());
  }
};

void BM_PlanningEvaluation(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  Setup s(N, static_cast<int>(state.range(1)));
  ModelErrorNet<float>::Workspace ws;
  std::vector<float> tau(N);
  s.net.encode_image(s.image.data(), ws);
  s.net.predict_sequences(s.v, s.omega, ws, tau.data());  // warm up the workspace
  for (auto _ : state) {
    s.net.encode_image(s.image.data(), ws);
    s.net.predict_sequences(s.v, s.omega, ws, tau.data());
    benchmark::DoNotOptimize(tau.data());
  }
  state.SetItemsProcessed(state.iterations() * N);
}
BENCHMARK(BM_PlanningEvaluation)->Args({128, 20})->Args({128, 40})->Unit(benchmark::kMillisecond);

void BM_ImageBranch(benchmark::State& state) {
  Setup s(1);
  ModelErrorNet<float>::Workspace ws;
  s.net.encode_image(s.image.data(), ws);
  for (auto _ : state) {
    s.net.encode_image(s.image.data(), ws);
    benchmark::DoNotOptimize(ws.h0c0.data());
  }
}
BENCHMARK(BM_ImageBranch)->Unit(benchmark::kMillisecond);

void BM_SequenceBranch(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  Setup s(N, static_cast<int>(state.range(1)));
  ModelErrorNet<float>::Workspace ws;
  std::vector<float> tau(N);
  s.net.encode_image(s.image.data(), ws);
  s.net.predict_sequences(s.v, s.omega, ws, tau.data());
  for (auto _ : state) {
    s.net.predict_sequences(s.v, s.omega, ws, tau.data());
    benchmark::DoNotOptimize(tau.data());
  }
  state.SetItemsProcessed(state.iterations() * N);
}
BENCHMARK(BM_SequenceBranch)->Args({128, 20})->Args({128, 40})->Unit(benchmark::kMillisecond);

}  // namespace
