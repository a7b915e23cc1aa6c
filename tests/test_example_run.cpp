// The example run the repo ships (examples/data/example_run) is exactly what
// scripts/make_example_run.cpp writes, and it labels cleanly.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

std::string slurp(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

const fs::path kShipped = test::source_dir() / "examples/data/example_run";

TEST(ExampleRun, GeneratorReproducesTheCommittedRun) {
  test::TempDir temp;
  std::string output;
  ASSERT_EQ(test::run_command((test::tools_dir() / "make_example_run").string() + " " + (temp / "run").string(),
                              &output),
            0)
      << output;
  for (const char* name : {"odometry.csv", "commands.csv", "images.csv", "run.yaml"}) {
    EXPECT_EQ(slurp(temp / "run" / name), slurp(kShipped / name)) << name << " differs from the generator's";
  }
  // PNG bytes may differ between zlib versions; the pixels must not.
  const RunLog log = read_run_log(kShipped);
  ASSERT_EQ(log.images.size(), 120u);
  for (const std::string& file : log.images.file) {
    const cv::Mat shipped = cv::imread((kShipped / file).string(), cv::IMREAD_UNCHANGED);
    const cv::Mat fresh = cv::imread((temp / "run" / file).string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(fresh.empty()) << file;
    ASSERT_EQ(shipped.size(), fresh.size()) << file;
    EXPECT_EQ(cv::norm(shipped, fresh, cv::NORM_INF), 0.0) << file;
  }
}

TEST(ExampleRun, LabelsCleanly) {
  test::TempDir temp;
  std::string output;
  ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-label").string() + " --log " + kShipped.string() +
                                  " --out " + (temp / "ds").string(),
                              &output),
            0)
      << output;
  std::ifstream in(temp / "ds/summary.json");
  const auto summary = nlohmann::json::parse(in);
  EXPECT_EQ(summary["samples"].get<int>(), 90);
  EXPECT_EQ(summary["grid_times"].get<int>(), 120);
  EXPECT_EQ(summary["dropped"]["in_gap"].get<int>(), 0);
  EXPECT_EQ(summary["dropped"]["no_image"].get<int>(), 0);
  EXPECT_EQ(summary["dropped"]["no_history_image"].get<int>(), 0);
  // The slow patch shows: the largest errors are many times the baseline.
  EXPECT_GT(summary["tau"]["max"].get<double>(), 5.0 * summary["tau"]["p50"].get<double>());
  EXPECT_GT(summary["tau"]["min"].get<double>(), 0.0);
}

}  // namespace
}  // namespace mepnav
