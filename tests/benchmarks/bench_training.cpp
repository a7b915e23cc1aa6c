// Issue 3 section 7 (b): training throughput of the default network, batch 32, in samples/s
// (items_per_second), with 1 thread and with all threads. One iteration = a Trainer run of 3 epochs over a
// synthetic 96 x 128, H = 20 dataset held in memory (fill_batch, forward, backward, fixed-order
// reduction, Adam, the per-epoch log and, with the default train.checkpoint_seconds (60 s; an epoch
// here is about a second), the checkpoint and plot once, after the last epoch; train.val_fraction 0,
// so there is no validation pass: the epoch's validation figures are its running ones). Target >= 500 samples/s on
// one thread.
// BM_QuickTrainingStateGroups/G (session 29): the quick schedule's network on data shaped like the
// simulator's (each state 1 executed + 12 counterfactual samples), two epochs, one thread, with
// train.state_group G = 0 (the plain shuffle), 2, 4, 8 and 16 (docs/training.md, "State groups").
// Run: bench_training --benchmark_format=json --benchmark_repetitions=5
//   --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <filesystem>
#include <memory>
#include <thread>
#include <unistd.h>

#include "../synthetic_dataset.hpp"
#include "mepnav/config.hpp"
#include "mepnav/experiment/experiment.hpp"
#include "mepnav/train/dataset.hpp"
#include "mepnav/train/trainer.hpp"

namespace {

struct Data {
  std::filesystem::path dir;
  mepnav::Config config;
  mepnav::train::Dataset dataset;
  Data() {
    dir = std::filesystem::temp_directory_path() / ("mepnav-bench-training-" + std::to_string(::getpid()));
    mepnav::test::SyntheticDatasetOptions o;
    o.runs = 2;
    o.samples_per_run = 320;  // 640 samples per epoch
    o.rows = 96;
    o.cols = 128;
    o.horizon = 20;
    o.history_spacing = 10;
    mepnav::test::write_synthetic_dataset(dir / "data", o);
    config.train.val_fraction = 0.0;  // every sample is a training sample
    config.train.epochs = 1000000;
    config.train.patience = 1000000;
    dataset = mepnav::train::Dataset::load({(dir / "data").string()}, config);
  }
  ~Data() {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
};

Data& data() {
  static Data d;
  return d;
}

void BM_TrainingEpoch(benchmark::State& state) {
  Data& d = data();
  mepnav::Config c = d.config;
  c.train.threads = static_cast<int>(state.range(0));
  c.train.epochs = 3;  // amortises train()'s set-up (workspaces, gradient buffers) as a long run does
  const mepnav::train::Trainer trainer(c);
  mepnav::train::TrainRequest req;
  req.out = (d.dir / ("w" + std::to_string(c.train.threads)) / "w.safetensors").string();
  std::size_t samples = 0;
  for (auto _ : state) {
    const auto r = trainer.train(d.dataset, req);
    samples += r.train_samples * r.log.size();  // samples per epoch x epochs
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(samples));
  state.counters["threads"] = c.train.threads;
}
BENCHMARK(BM_TrainingEpoch)
    ->Arg(1)
    ->Arg(static_cast<int>(std::max(1u, std::thread::hardware_concurrency())))
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->MinTime(2.0);

/// The quick schedule's network and data shaped like the simulator's: 48 x 64 images, H = 20 at
/// dt 0.2 s, per-step outputs, path features; every state has its executed sample and 12
/// counterfactuals (the simulator's 8 sampled and 4 favourites), 2 x 100 states = 2,600 samples.
struct QuickData {
  std::filesystem::path dir;
  mepnav::Config config;
  mepnav::train::Dataset dataset;
  QuickData() {
    dir = std::filesystem::temp_directory_path() / ("mepnav-bench-quick-training-" + std::to_string(::getpid()));
    config = mepnav::experiment::simulator_defaults();
    mepnav::experiment::apply_quick_config(config);
    mepnav::test::SyntheticDatasetOptions o;
    o.runs = 2;
    o.samples_per_run = 100;
    o.rows = config.network.image_rows;
    o.cols = config.network.image_cols;
    o.horizon = config.label.horizon;
    o.history_frames = config.label.history_frames;
    o.history_spacing = config.label.history_spacing;
    o.dt = config.model.dt;
    o.counterfactuals = 12;
    mepnav::test::write_synthetic_dataset(dir / "data", o);
    config.train.val_fraction = 0.0;
    config.train.epochs = 1000000;
    config.train.patience = 1000000;
    config.train.threads = 1;
    dataset = mepnav::train::Dataset::load({(dir / "data").string()}, config);
  }
  ~QuickData() {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
};

void BM_QuickTrainingStateGroups(benchmark::State& state) {
  static QuickData d;
  mepnav::Config c = d.config;
  c.train.state_group = static_cast<int>(state.range(0));
  c.train.epochs = 2;
  const mepnav::train::Trainer trainer(c);
  mepnav::train::TrainRequest req;
  req.out = (d.dir / ("g" + std::to_string(c.train.state_group)) / "w.safetensors").string();
  std::size_t samples = 0;
  for (auto _ : state) {
    const auto r = trainer.train(d.dataset, req);
    samples += r.train_samples * r.log.size();
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(samples));
  state.counters["state_group"] = c.train.state_group;
}
BENCHMARK(BM_QuickTrainingStateGroups)->Arg(0)->Arg(2)->Arg(4)->Arg(8)->Arg(16)->Unit(benchmark::kSecond)->UseRealTime()->MinTime(2.0);

}  // namespace
