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

// The whole planning evaluation (image branch once, then N sequences) of the network config builds;
// the first call warms up the workspace.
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

// The image branch alone (one history -> h0, c0) of the network config builds.
void image_branch(benchmark::State& state, const mepnav::Config& config) {
  Setup s(1, config);
  ModelErrorNet<float>::Workspace ws;
  s.net.encode_image(s.image.data(), ws);
  for (auto _ : state) {
    s.net.encode_image(s.image.data(), ws);
    benchmark::DoNotOptimize(ws.h0c0.data());
  }
}

void BM_PlanningEvaluation(benchmark::State& state) {
  planning_evaluation(state, static_cast<int>(state.range(0)), mepnav::Config{});
}
BENCHMARK(BM_PlanningEvaluation)->Arg(128)->Unit(benchmark::kMillisecond);

void BM_ImageBranch(benchmark::State& state) { image_branch(state, mepnav::Config{}); }
BENCHMARK(BM_ImageBranch)->Unit(benchmark::kMillisecond);

/// Times the planning path's step 2 alone: one encoded image, then N sequences per iteration.
void time_sequence_branch(benchmark::State& state, Setup& s, int N) {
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

void BM_SequenceBranch(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  Setup s(N);
  time_sequence_branch(state, s, N);
}
BENCHMARK(BM_SequenceBranch)->Arg(128)->Unit(benchmark::kMillisecond);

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

// network.fc1_weights float (0) vs bf16 (1), default network, paper head, N = 128, H = 20: the whole
// planning evaluation (BM_PlanningEvaluation's work) and the image branch alone (where fc1 is), so
// both can be compared in one run. Args: N, bf16 (0 or 1); the image branch: bf16.
mepnav::Config fc1_weights_config(bool bf16) {
  mepnav::Config c = form_config(20, false);
  c.network.fc1_weights = bf16 ? mepnav::Fc1Weights::kBf16 : mepnav::Fc1Weights::kFloat;
  return c;
}
void BM_PlanningEvaluationFc1Weights(benchmark::State& state) {
  planning_evaluation(state, static_cast<int>(state.range(0)), fc1_weights_config(state.range(1) != 0));
}
BENCHMARK(BM_PlanningEvaluationFc1Weights)->Args({128, 0})->Args({128, 1})->Unit(benchmark::kMillisecond);

void BM_ImageBranchFc1Weights(benchmark::State& state) { image_branch(state, fc1_weights_config(state.range(0) != 0)); }
BENCHMARK(BM_ImageBranchFc1Weights)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// fc1's product alone (8960 -> 256, one image, the weights already in cache or not as the loop leaves
// them): float (0, Linear::forward, Eigen's matrix-vector product) vs bf16 (1, bf16_matvec).
void BM_Fc1Product(benchmark::State& state) {
  Eigen::setNbThreads(1);
  mepnav::nn::ParameterLayout layout;
  const mepnav::Config c;
  const int in = 64 * 10 * 14, out = c.network.image_fc;
  const mepnav::nn::Linear<float> fc1(layout, "fc1", in, out);
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<float> u(-0.02f, 0.02f);
  std::vector<float> params(layout.size());
  for (auto& p : params) p = u(rng);
  mepnav::nn::MatrixX<float> x = mepnav::nn::MatrixX<float>::Random(in, 1), y(out, 1);
  mepnav::nn::Bf16Matrix w16;
  w16.assign(params.data() + fc1.weight, out, in);
  const bool bf16 = state.range(0) != 0;
  for (auto _ : state) {
    if (bf16) mepnav::nn::bf16_matvec(w16, x.data(), y.data());
    else fc1.forward(params.data(), x, y);
    benchmark::DoNotOptimize(y.data());
  }
  state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(in) * out * (bf16 ? 2 : 4));
}
BENCHMARK(BM_Fc1Product)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

void BM_SequenceBranchByOutput(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  Setup s(N, form_config(static_cast<int>(state.range(1)), state.range(2) != 0));
  time_sequence_branch(state, s, N);
}
BENCHMARK(BM_SequenceBranchByOutput)
    ->Args({128, 20, 0})->Args({128, 20, 1})->Args({128, 40, 0})->Args({128, 40, 1})
    ->Unit(benchmark::kMillisecond);

}  // namespace
