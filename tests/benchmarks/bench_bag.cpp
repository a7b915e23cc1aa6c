// Bag import throughput on a generated 30 s drive (odometry 50 Hz, TwistStamped 20 Hz, 640 x 480
// rgb8 images at 10 Hz: ~277 MB of message data), written once per format with the test writer:
//   BM_ReadBag/FORMAT    the container reader alone (every payload touched once): MB/s of message data
//   BM_DecodeBag/FORMAT  reader + typed decoding of every imported message, images converted to BGR
//                        cv::Mat (everything but image encoding)
//   BM_ImportBag/FORMAT  the whole import_bag into a run directory (PNG encoding of the 300 frames
//                        and the file writes included)
// Run: bench_bag --benchmark_format=json (counters: bytes_per_second = message data, items = messages).
#include <benchmark/benchmark.h>

#include <filesystem>
#include <unistd.h>

#include <opencv2/core.hpp>

#include "../bag_test_writer.hpp"
#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/bag/import.hpp"
#include "mepnav/bag/messages.hpp"

namespace {

namespace fs = std::filesystem;
namespace w = mepnav::test::bagw;
using namespace mepnav::bag;

constexpr std::int64_t kBase = std::int64_t{1700000000} * 1000000000;

w::RunAsBag drive(double seconds, w::Ser s) {
  w::RunAsBag b;
  b.topics = {{"/odom", "nav_msgs/msg/Odometry"}, {"/cmd_vel", "geometry_msgs/msg/TwistStamped"},
              {"/camera", "sensor_msgs/msg/Image"}};
  cv::Mat frame(480, 640, CV_8UC3);
  cv::randu(frame, 0, 255);
  auto ns = [](double t) { return kBase + static_cast<std::int64_t>(t * 1e9); };
  for (int i = 0; i < seconds * 50; ++i)
    b.messages.push_back({"/odom", ns(i * 0.02) + 1000000, w::odometry(s, ns(i * 0.02), 0.5 * i * 0.02, 0, 0)});
  for (int i = 0; i < seconds * 20; ++i)
    b.messages.push_back({"/cmd_vel", ns(i * 0.05) + 1000000, w::twist_stamped(s, ns(i * 0.05), 0.5, 0.1)});
  for (int i = 0; i < seconds * 10; ++i) {
    frame.at<cv::Vec3b>(0, 0)[0] = static_cast<unsigned char>(i);
    b.messages.push_back({"/camera", ns(i * 0.1) + 1000000, w::image(s, ns(i * 0.1), frame, "rgb8")});
  }
  std::stable_sort(b.messages.begin(), b.messages.end(), [](const w::Msg& a, const w::Msg& c) { return a.log_ns < c.log_ns; });
  return b;
}

enum Format { kSqlite, kMcapNone, kMcapZstd, kMcapLz4, kRos1None, kRos1Lz4, kRos1Bz2 };
const char* kNames[] = {"sqlite", "mcap_none", "mcap_zstd", "mcap_lz4", "ros1_none", "ros1_lz4", "ros1_bz2"};

struct Bags {
  fs::path dir = fs::temp_directory_path() / ("mepnav-bench-bag-" + std::to_string(::getpid()));
  fs::path path[7];
  Bags() {
    fs::create_directories(dir);
    const auto cdr = drive(30, w::Ser::kCdr), ros1 = drive(30, w::Ser::kRos1);
    w::write_rosbag2_sqlite(dir / "sqlite", cdr.topics, cdr.messages);
    path[kSqlite] = dir / "sqlite";
    const char* mc[] = {"", "zstd", "lz4"};
    for (int i = 0; i < 3; ++i) {
      w::McapOptions o;
      o.compression = mc[i];
      o.chunk_bytes = 4 << 20;
      path[kMcapNone + i] = dir / (std::string(kNames[kMcapNone + i]) + ".mcap");
      w::write_mcap(path[kMcapNone + i], cdr.topics, cdr.messages, o);
    }
    const char* rc[] = {"none", "lz4", "bz2"};
    for (int i = 0; i < 3; ++i) {
      w::Ros1Options o;
      o.compression = rc[i];
      o.chunk_bytes = 4 << 20;
      path[kRos1None + i] = dir / (std::string(kNames[kRos1None + i]) + ".bag");
      w::write_ros1(path[kRos1None + i], ros1.topics, ros1.messages, o);
    }
  }
  ~Bags() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};
Bags& bags() {
  static Bags b;
  return b;
}

void BM_ReadBag(benchmark::State& state) {
  const fs::path path = bags().path[state.range(0)];
  state.SetLabel(kNames[state.range(0)]);
  std::int64_t bytes = 0, messages = 0;
  for (auto _ : state) {
    auto reader = open_bag(path);
    Message m;
    unsigned sum = 0;
    while (reader->next(m)) {
      // Touch the payload (one byte per cache line) so that a lazy reader cannot look faster.
      for (std::size_t i = 0; i < m.data.size(); i += 64) sum += static_cast<unsigned char>(m.data[i]);
      bytes += static_cast<std::int64_t>(m.data.size());
      ++messages;
    }
    benchmark::DoNotOptimize(sum);
  }
  state.SetBytesProcessed(bytes);
  state.SetItemsProcessed(messages);
}
// ros1_bz2 (6) is left out of the default set: libbz2 decompresses the incompressible frames at ~5 MB/s
// (one pass takes minutes; run it with --benchmark_filter=BM_ReadBag/6 after adding it back).
BENCHMARK(BM_ReadBag)->DenseRange(0, 5)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DecodeBag(benchmark::State& state) {
  const fs::path path = bags().path[state.range(0)];
  state.SetLabel(kNames[state.range(0)]);
  std::int64_t bytes = 0, messages = 0;
  for (auto _ : state) {
    auto reader = open_bag(path);
    Message m;
    double sum = 0;
    while (reader->next(m)) {
      const Topic& t = reader->topics()[m.topic];
      if (t.name == "/odom") sum += decode_odometry(m.data, t.encoding).pose.position.x;
      else if (t.name == "/cmd_vel") sum += decode_twist_stamped(m.data, t.encoding).twist.linear.x;
      else sum += image_to_mat(decode_image(m.data, t.encoding)).at<cv::Vec3b>(0, 0)[0];
      bytes += static_cast<std::int64_t>(m.data.size());
      ++messages;
    }
    benchmark::DoNotOptimize(sum);
  }
  state.SetBytesProcessed(bytes);
  state.SetItemsProcessed(messages);
}
BENCHMARK(BM_DecodeBag)->Arg(kSqlite)->Arg(kMcapNone)->Arg(kMcapZstd)->Arg(kRos1None)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ImportBag(benchmark::State& state) {
  const fs::path path = bags().path[state.range(0)];
  state.SetLabel(kNames[state.range(0)]);
  const mepnav::ImportOptions o;
  std::int64_t bytes = 0, messages = 0;
  for (auto _ : state) {
    const fs::path out = bags().dir / "run";
    const auto r = import_bag(path, o, out);
    bytes += static_cast<std::int64_t>(r.bytes_read);
    messages += static_cast<std::int64_t>(r.messages_read);
    state.PauseTiming();
    fs::remove_all(out);
    state.ResumeTiming();
  }
  state.SetBytesProcessed(bytes);
  state.SetItemsProcessed(messages);
}
BENCHMARK(BM_ImportBag)->Arg(kMcapNone)->Iterations(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
