// Planner speed (issue 4, section 6). Run:
//   bench_planner --benchmark_repetitions=5 --benchmark_report_aggregates_only=true --benchmark_format=json
// Figures and the machine they were taken on: docs/performance.md, "## Planner".
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>

#include <memory>
#include <opencv2/core.hpp>

#include "mepnav/experiment/experiment.hpp"
#include "mepnav/nn/ensemble.hpp"
#include "mepnav/nn/look_back.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/plan/mppi.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/plan/rewards.hpp"

namespace {

using namespace mepnav;

// Repetitions report the minimum too: on a shared machine it is the least disturbed figure.
double min_of(const std::vector<double>& v) { return v.empty() ? 0.0 : *std::min_element(v.begin(), v.end()); }

/// Zero-cost predictor: tau = 0 for every sequence, so the step measures the planner's own work.
class ZeroPredictor : public ErrorPredictor {
 public:
  int horizon() const override { return 20; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>&) override {}
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
    tau.setZero(v.rows());
  }
};

void push_history(Navigator& nav) {
  const cv::Mat image(96, 128, CV_8UC3, cv::Scalar(90, 120, 60));
  for (int k = 0; k <= 12; ++k) nav.push_image(-1.2 + 0.1 * k, image);
}

// One full control step at the paper's settings (N = 128, H = 20, goal + traversability reward) through
// Navigator::command with a zero-cost predictor: history selection, sampling, filtering, rollouts, both
// reward terms (the traversability map included), weighting, the mean update.
void BM_ControlStepPaperSettingsZeroCostPredictor(benchmark::State& state) {
  Navigator nav(Config{}, std::make_unique<ZeroPredictor>());
  push_history(nav);
  const Eigen::Vector3d x(0, 0, 0);
  const Eigen::Vector2d goal(10, 3);
  for (auto _ : state) {
    NavCommand c = nav.command(0.0, x, goal);
    benchmark::DoNotOptimize(c.v);
  }
}
BENCHMARK(BM_ControlStepPaperSettingsZeroCostPredictor)->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", min_of);

std::unique_ptr<ErrorPredictor> random_network(const Config& c) {
  auto net = std::make_shared<nn::ModelErrorNet<float>>(nn::NetworkShape::from_config(c));
  net->initialize(7);
  return std::make_unique<nn::ModelErrorPredictor>(net);
}

// The same step with the default network (randomly initialised: the cost does not depend on the values).
void BM_ControlStepPaperSettingsDefaultNetwork(benchmark::State& state) {
  const Config c;
  Navigator nav(c, random_network(c));
  push_history(nav);
  const Eigen::Vector3d x(0, 0, 0);
  const Eigen::Vector2d goal(10, 3);
  for (auto _ : state) {
    NavCommand c2 = nav.command(0.0, x, goal);
    benchmark::DoNotOptimize(c2.v);
  }
}
BENCHMARK(BM_ControlStepPaperSettingsDefaultNetwork)->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", min_of);

// The network's planning evaluation alone (image branch once + N = 128 sequences), to subtract.
void BM_DefaultNetworkPlanningEvaluation(benchmark::State& state) {
  const Config c;
  auto predictor = random_network(c);
  const cv::Mat image(96, 128, CV_8UC3, cv::Scalar(90, 120, 60));
  const std::vector<cv::Mat> frames{image, image};
  Eigen::ArrayXXf v = Eigen::ArrayXXf::Constant(128, 20, 0.5f), w = Eigen::ArrayXXf::Constant(128, 20, 0.1f);
  Eigen::ArrayXf tau;
  for (auto _ : state) {
    predictor->set_image_history(frames);
    predictor->predict(v, w, tau);
    benchmark::DoNotOptimize(tau.data());
  }
}
BENCHMARK(BM_DefaultNetworkPlanningEvaluation)->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", min_of);

// The simulator defaults with the quick network (what `evaluate --quick` trains).
Config protocol_config() {
  Config c = experiment::simulator_defaults();
  experiment::apply_quick_config(c);
  return c;
}
// K randomly initialised quick networks (seeds 7, 8, ...) as the protocol's ensemble.
std::unique_ptr<nn::EnsemblePredictor> protocol_ensemble(const Config& c, int members_count) {
  std::vector<std::unique_ptr<ErrorPredictor>> members;
  for (int k = 0; k < members_count; ++k) {
    auto net = std::make_shared<nn::ModelErrorNet<float>>(nn::NetworkShape::from_config(c));
    net->initialize(7 + static_cast<std::uint64_t>(k));
    members.push_back(std::make_unique<nn::ModelErrorPredictor>(net));
  }
  return std::make_unique<nn::EnsemblePredictor>(std::move(members), c.reward.ensemble_kappa);
}

// The evaluation protocol's planning evaluation (issue 11): the simulator defaults with the quick
// network (apply_quick_config: what `evaluate --quick` trains; path features, per-step outputs) as an
// ensemble of K members, the image branch of each once and N = 128 sequences of H = 20: what one 0.2 s
// control step of the learned course arm asks of the networks. K = 9 is the protocol's (session 15).
void BM_ProtocolEnsemblePlanningEvaluation(benchmark::State& state) {
  const Config c = protocol_config();
  const auto owned = protocol_ensemble(c, static_cast<int>(state.range(0)));
  nn::EnsemblePredictor& ensemble = *owned;
  const cv::Mat image(c.camera.image_height, c.camera.image_width, CV_8UC3, cv::Scalar(90, 120, 60));
  const std::vector<cv::Mat> frames(static_cast<std::size_t>(ensemble.history_frames()), image);
  const int n = c.planner.samples, h = c.label.horizon;
  Eigen::ArrayXXf v = Eigen::ArrayXXf::Constant(n, h, 0.5f), w = Eigen::ArrayXXf::Constant(n, h, 0.1f);
  Eigen::ArrayXf tau;
  for (auto _ : state) {
    ensemble.set_image_history(frames);
    ensemble.predict(v, w, tau);
    benchmark::DoNotOptimize(tau.data());
  }
}
BENCHMARK(BM_ProtocolEnsemblePlanningEvaluation)->Arg(1)->Arg(5)->Arg(9)->Unit(benchmark::kMicrosecond)
    ->ComputeStatistics("min", min_of);

// The same control step with look back (navigator.look_back 1 s = k = 5 periods of 0.2 s): two
// instances of the K-member ensemble in an nn::LookBackPredictor, each view's image branch once and
// N sequences through each (docs/planner.md, "Look back").
void BM_ProtocolLookBackPlanningEvaluation(benchmark::State& state) {
  const Config c = protocol_config();
  const int members = static_cast<int>(state.range(0));
  nn::LookBackPredictor predictor(protocol_ensemble(c, members), protocol_ensemble(c, members));
  const cv::Mat image(c.camera.image_height, c.camera.image_width, CV_8UC3, cv::Scalar(90, 120, 60));
  const std::vector<cv::Mat> frames(static_cast<std::size_t>(predictor.history_frames()), image);
  const int n = c.planner.samples, h = c.label.horizon;
  Eigen::ArrayXXf v = Eigen::ArrayXXf::Constant(n, h, 0.5f), w = Eigen::ArrayXXf::Constant(n, h, 0.1f);
  const Eigen::ArrayXf prefix_v = Eigen::ArrayXf::Constant(5, 0.6f), prefix_w = Eigen::ArrayXf::Constant(5, 0.2f);
  Eigen::ArrayXf tau;
  for (auto _ : state) {
    predictor.set_image_history(frames);
    predictor.set_past_view(frames, prefix_v, prefix_w);
    predictor.predict(v, w, tau);
    benchmark::DoNotOptimize(tau.data());
  }
}
BENCHMARK(BM_ProtocolLookBackPlanningEvaluation)->Arg(1)->Arg(9)->Unit(benchmark::kMicrosecond)
    ->ComputeStatistics("min", min_of);

/// One MPPI step per iteration with the goal reward alone (no network, no Navigator), from the
/// origin toward (10, 3).
void time_goal_only_planner(benchmark::State& state, const Config& c) {
  MppiPlanner<DubinsModelf, CompositeReward> planner(c.planner, c.label.horizon, ControlLimits::from(c.model, false),
                                                     DubinsModelf(c.model), make_paper_reward(c, nullptr));
  const Eigen::Vector3d x(0, 0, 0);
  const Eigen::Vector2d goal(10, 3);
  for (auto _ : state) {
    Eigen::Vector2f u = planner.plan(x, goal);
    benchmark::DoNotOptimize(u.data());
  }
}

// The planner alone: canonical model + goal reward, N = 2000, H = 56 (Nav2 MPPI's benchmark size).
void BM_PlannerGoalOnlyN2000H56(benchmark::State& state) {
  Config c;
  c.planner.samples = 2000;
  c.label.horizon = 56;
  time_goal_only_planner(state, c);
}
BENCHMARK(BM_PlannerGoalOnlyN2000H56)->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", min_of);

// Same planner at the paper's size, goal reward only (no Navigator).
void BM_PlannerGoalOnlyN128H20(benchmark::State& state) {
  time_goal_only_planner(state, Config{});
}
BENCHMARK(BM_PlannerGoalOnlyN128H20)->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", min_of);

// Neighbourhood pessimism (reward.neighbour_radius) alone: N = 128 sampled rollouts of H = 20 steps
// (random turn rates at 0.8 m/s, 0.2 s steps), tau~ in (0, 1) m for every sample, so every pair is
// weighed: the term's whole cost per MPPI iteration on top of the network's.
void BM_NeighbourPessimismN128H20(benchmark::State& state) {
  const int n = 128, h = 20;
  Eigen::ArrayXXf x(n, h + 1), y(n, h + 1);
  Eigen::ArrayXf tau = (Eigen::ArrayXf::Random(n) + 1.0f) * 0.5f, out, scratch;
  const Eigen::ArrayXf omega = Eigen::ArrayXf::Random(n);
  for (int i = 0; i < n; ++i) {
    float px = 0, py = 0, yaw = 0;
    for (int t = 0; t <= h; ++t) {
      x(i, t) = px;
      y(i, t) = py;
      px += 0.16f * std::cos(yaw);
      py += 0.16f * std::sin(yaw);
      yaw += 0.2f * omega[i];
    }
  }
  for (auto _ : state) {
    pool_neighbour_tau(x, y, tau, 0.3f, out, scratch);
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_NeighbourPessimismN128H20)->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", min_of);

}  // namespace
