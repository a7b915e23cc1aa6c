// Dataset loading (decode + resize every distinct image once) and batch assembly, the data side of
// the trainer's throughput. Run: bench_dataset --benchmark_format=json
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>
#include <unistd.h>
#include <vector>

#include "../synthetic_dataset.hpp"
#include "mepnav/train/dataset.hpp"

namespace {

namespace fs = std::filesystem;

// A dataset of camera-sized frames (240 x 320, resized to the network's 96 x 128), written once.
struct Fixture {
  fs::path dir;
  std::size_t images = 0;
  Fixture() {
    dir = fs::temp_directory_path() / ("mepnav-bench-dataset-" + std::to_string(::getpid()));
    mepnav::test::SyntheticDatasetOptions o;
    o.runs = 2;
    o.samples_per_run = 100;
    o.rows = 240;
    o.cols = 320;
    o.horizon = 20;
    o.history_frames = 2;
    o.history_spacing = 10;
    images = mepnav::test::write_synthetic_dataset(dir, o).images;
  }
  ~Fixture() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

mepnav::train::DatasetOptions options(int threads) {
  mepnav::train::DatasetOptions o;
  o.horizon = 20;
  o.history_frames = 2;
  o.rows = 96;
  o.cols = 128;
  o.threads = threads;
  o.cache = false;
  return o;
}

// Images decoded and resized per second (240 x 320 PNG -> 96 x 128 uint8 RGB planes).
void BM_DatasetLoad(benchmark::State& state) {
  Fixture& f = fixture();
  const auto o = options(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    auto d = mepnav::train::Dataset::load({f.dir.string()}, o);
    benchmark::DoNotOptimize(d.frame(0, 0));
  }
  state.counters["images/s"] =
      benchmark::Counter(static_cast<double>(f.images * state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_DatasetLoad)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same dataset read back from its on-disk cache (written once before timing).
void BM_DatasetLoadCached(benchmark::State& state) {
  Fixture& f = fixture();
  auto o = options(1);
  o.cache = true;
  mepnav::train::Dataset::load({f.dir.string()}, o);  // writes the cache
  for (auto _ : state) {
    auto d = mepnav::train::Dataset::load({f.dir.string()}, o);
    if (d.load_report().cache_hits != f.images) state.SkipWithError("cache not used");
    benchmark::DoNotOptimize(d.frame(0, 0));
  }
  state.counters["images/s"] =
      benchmark::Counter(static_cast<double>(f.images * state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_DatasetLoadCached)->Unit(benchmark::kMillisecond)->UseRealTime();

// fill_batch of 32 samples at 6 x 96 x 128, H = 20, one thread.
void BM_FillBatch(benchmark::State& state) {
  static const auto d = mepnav::train::Dataset::load({fixture().dir.string()}, options(0));
  std::vector<std::size_t> idx(32);
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = (i * 37) % d.size();
  mepnav::train::Batch batch;
  for (auto _ : state) {
    d.fill_batch(idx.data(), 32, batch);
    benchmark::DoNotOptimize(batch.images.data());
  }
  state.counters["samples/s"] = benchmark::Counter(32.0 * state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_FillBatch)->Unit(benchmark::kMicrosecond);

}  // namespace
