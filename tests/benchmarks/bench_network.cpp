// Issue 3 section 7 (a): one planning evaluation of the default network, one thread: the image branch
// on one history plus N = 128 action sequences of H = 20 through action branch, LSTM and head.
// Target <= 2 ms. Run: bench_network --benchmark_format=json --benchmark_repetitions=5
//   --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <random>

#include "mepnav/config.hpp"
#include "mepnav/nn/model_error_net.hpp"

namespace {

using mepnav::nn::ModelErrorNet;
using mepnav::nn::NetworkShape;

mepnav::Config form_config(int horizon, bool per_step) {
  mepnav::Config c;
  c.label.horizon = horizon;
  c.network.output = per_step ? mepnav::NetworkOutput::kPerStep : mepnav::NetworkOutput::kPaper;
  return c;
}

struct Setup {
  ModelErrorNet<float> net;
  std::vector<float> image;
  Eigen::ArrayXXf v, omega;
  explicit Setup(int N, const mepnav::Config& config = mepnav::Config{}) : net(NetworkShape::from_config(config)) {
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
  Setup s(N);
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
BENCHMARK(BM_PlanningEvaluation)->Arg(128)->Unit(benchmark::kMillisecond);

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
  Setup s(N);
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
BENCHMARK(BM_SequenceBranch)->Arg(128)->Unit(benchmark::kMillisecond);

// The whole planning evaluation (image branch once, then N sequences) of the network config builds.
void planning_evaluation(benchmark::State& state, int N, const mepnav::Config& config) {
  Setup s(N, config);
  ModelErrorNet<float>::Workspace ws;
  std::vector<float> tau(N);
  s.net.encode_image(s.image.data(), ws);
  s.net.predict_sequences(s.v, s.omega, ws, tau.data());
  for (auto _ : state) {
    s.net.encode_image(s.image.data(), ws);
    s.net.predict_sequences(s.v, s.omega, ws, tau.data());
    benchmark::DoNotOptimize(tau.data());
  }
  state.SetItemsProcessed(state.iterations() * N);
}

// network.output paper (0) vs per_step (1) at H = 20 and 40, N = 128: the whole planning evaluation
// and the sequence branch alone (the only part that differs). Args: N, H, per_step.
void BM_PlanningEvaluationByOutput(benchmark::State& state) {
  planning_evaluation(state, static_cast<int>(state.range(0)),
                      form_config(static_cast<int>(state.range(1)), state.range(2) != 0));
}
BENCHMARK(BM_PlanningEvaluationByOutput)
    ->Args({128, 20, 0})->Args({128, 20, 1})->Args({128, 40, 0})->Args({128, 40, 1})
    ->Unit(benchmark::kMillisecond);

// network.path_layers off (0) vs [2, 3] with heights [0, 0.6] (1), default network, N = 128, H = 20:
// the whole planning evaluation (the path features are sampled in the sequence branch). Args: N, path.
void BM_PlanningEvaluationPathFeatures(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  mepnav::Config c = form_config(20, false);
  if (state.range(1) != 0) c.network.path_layers = {2, 3};
  planning_evaluation(state, N, c);
}
BENCHMARK(BM_PlanningEvaluationPathFeatures)->Args({128, 0})->Args({128, 1})->Unit(benchmark::kMillisecond);

void BM_SequenceBranchByOutput(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  Setup s(N, form_config(static_cast<int>(state.range(1)), state.range(2) != 0));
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
BENCHMARK(BM_SequenceBranchByOutput)
    ->Args({128, 20, 0})->Args({128, 20, 1})->Args({128, 40, 0})->Args({128, 40, 1})
    ->Unit(benchmark::kMillisecond);

}  // namespace
