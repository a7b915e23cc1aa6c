// A dataset directory is replaced as a unit (issue 14, defect 10): io::replace_directory_atomically
// directly, and mepnav-label killed with SIGKILL at spread-out moments, after which the dataset is
// the previous complete one or the new complete one (never a new labels.csv beside an old
// summary.json), and a later run leaves no temporary siblings behind.
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_directory.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

std::string read(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<std::string> siblings(const fs::path& parent) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(parent)) out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

TEST(ReplaceDirectory, NewDirectoryAppears) {
  test::TempDir temp;
  io::replace_directory_atomically(temp / "ds", [](const fs::path& d) { std::ofstream(d / "a.txt") << "new"; });
  EXPECT_EQ(read(temp / "ds/a.txt"), "new");
  EXPECT_EQ(siblings(temp.path()), std::vector<std::string>{"ds"});
}

TEST(ReplaceDirectory, ReplacesAndCarriesOverOtherFiles) {
  test::TempDir temp;
  fs::create_directories(temp / "ds");
  std::ofstream(temp / "ds/a.txt") << "old a";
  std::ofstream(temp / "ds/cache.bin") << "cache";
  io::replace_directory_atomically(temp / "ds/", [](const fs::path& d) {
    std::ofstream(d / "a.txt") << "new a";
    std::ofstream(d / "b.txt") << "new b";
  });
  EXPECT_EQ(read(temp / "ds/a.txt"), "new a");
  EXPECT_EQ(read(temp / "ds/b.txt"), "new b");
  EXPECT_EQ(read(temp / "ds/cache.bin"), "cache");  // not written by this run: kept
  EXPECT_EQ(siblings(temp.path()), std::vector<std::string>{"ds"});
}

TEST(ReplaceDirectory, FailureLeavesTheOldDirectoryAndNoTemporary) {
  test::TempDir temp;
  fs::create_directories(temp / "ds");
  std::ofstream(temp / "ds/a.txt") << "old";
  EXPECT_THROW(io::replace_directory_atomically(temp / "ds",
                                                [](const fs::path& d) {
                                                  std::ofstream(d / "a.txt") << "half";
                                                  throw Error("disk full");
                                                }),
               Error);
  EXPECT_EQ(read(temp / "ds/a.txt"), "old");
  EXPECT_EQ(siblings(temp.path()), std::vector<std::string>{"ds"});
}

TEST(ReplaceDirectory, RefusesWhatItCannotReplaceAsAUnit) {
  test::TempDir temp;
  std::ofstream(temp / "file") << "x";
  EXPECT_THROW(io::replace_directory_atomically(temp / "file", [](const fs::path&) {}), Error);
  fs::create_directories(temp / "ds/runs");
  try {
    io::replace_directory_atomically(temp / "ds", [](const fs::path&) {});
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("subdirectory"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(fs::is_directory(temp / "ds/runs"));
}

TEST(ReplaceDirectory, StaleSiblingsOfDeadProcessesAreRemoved) {
  test::TempDir temp;
  // pid 2^22 + 1 is above Linux's pid_max limit: no such process.
  fs::create_directories(temp / ".ds.tmp.4194305.0");
  std::ofstream(temp / ".ds.tmp.4194305.0/labels.csv") << "orphan";
  fs::create_directories(temp / ".other.tmp.4194305.0");  // another directory's: left alone
  io::replace_directory_atomically(temp / "ds", [](const fs::path& d) { std::ofstream(d / "a.txt") << "new"; });
  EXPECT_EQ(siblings(temp.path()), (std::vector<std::string>{".other.tmp.4194305.0", "ds"}));
}

// ---- mepnav-label under SIGKILL ----

/// 20 s at 50 Hz, commands at 20 Hz and 32 x 24 images at 10 Hz.
void write_run(const fs::path& dir) {
  RunLog log;
  for (int i = 0; i <= 1000; ++i) {
    const double t = 0.02 * i;
    log.odometry.push_back(t, 0.4 * t, 0.01 * std::sin(t), 0.0);
  }
  for (int i = 0; i <= 400; ++i) log.commands.push_back(0.05 * i, 0.5, 0.1 * std::sin(0.05 * i));
  for (int i = 0; i <= 200; ++i) {
    const std::string file = "images/" + std::to_string(i) + ".png";
    io::write_image_atomically(dir / file, cv::Mat(24, 32, CV_8UC3, cv::Scalar(i, 100, 200)));
    log.images.push_back(0.1 * i, file);
  }
  write_run_log(log, dir);
}

/// The dataset's horizon by labels.csv (its v_k columns) and by summary.json; -1 when absent.
std::pair<int, int> horizons(const fs::path& ds) {
  if (!fs::exists(ds / "labels.csv") || !fs::exists(ds / "summary.json")) return {-1, -1};
  const io::CsvTable t = io::CsvTable::read((ds / "labels.csv").string());
  int h = 0;
  while (t.has_column("v_" + std::to_string(h))) ++h;
  const auto summary = nlohmann::json::parse(read(ds / "summary.json"));
  EXPECT_EQ(summary.at("samples").get<std::size_t>(), t.rows());
  return {h, summary.at("horizon").get<int>()};
}

TEST(LabelKill, DatasetIsOldOrNewNeverMixedAndNoOrphansRemain) {
  test::TempDir temp;
  write_run(temp / "run");
  std::ofstream(temp / "h10.yaml") << "label:\n  horizon: 10\n";
  std::ofstream(temp / "h20.yaml") << "label:\n  horizon: 20\n";
  const std::string tool = (test::tools_dir() / "mepnav-label").string();
  auto label = [&](const std::string& config, const std::string& prefix = "") {
    return test::run_command(prefix + tool + " --log " + (temp / "run").string() + " --out " +
                             (temp / "ds").string() + " --config " + (temp / config).string() + " >/dev/null");
  };
  const auto start = std::chrono::steady_clock::now();
  ASSERT_EQ(label("h20.yaml"), 0);
  const double duration = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(horizons(temp / "ds"), std::make_pair(20, 20));
  int old_seen = 0, new_seen = 0;
  auto kill_after = [&](int k, double seconds) {
    // Alternate the horizon so that "old" and "new" differ.
    const bool to_ten = k % 2 == 0;
    const std::pair<int, int> before = horizons(temp / "ds");
    // --foreground: timeout signals only the tool and waits for it (without it, timeout KILLs its
    // own process group, itself included, and returns while the tool may still be dying).
    label(to_ten ? "h10.yaml" : "h20.yaml", "timeout --foreground -s KILL " + std::to_string(seconds) + " ");
    const std::pair<int, int> after = horizons(temp / "ds");
    ASSERT_EQ(after.first, after.second) << "labels.csv and summary.json from different runs, kill " << k;
    ASSERT_TRUE(after == before || after.first == (to_ten ? 10 : 20)) << k;
    (after == before ? old_seen : new_seen)++;
  };
  // Kills from 5 ms to 1.3 x an uninterrupted run's duration, so that they land while reading,
  // labeling, writing and after completion.
  for (int k = 0; k < 20; ++k) kill_after(k, 0.005 + 1.3 * duration * k / 19.0);
  // On a loaded machine the later runs can be slower than the first, so that every kill interrupts
  // one: then allow longer (2, 4, ... 16 x the first run's duration) until one run completes, so that
  // the completed case is always exercised (it used to flake here under load).
  for (int k = 20; new_seen == 0 && k < 24; ++k) kill_after(k, duration * double(2 << (k - 20)));
  // A completed run afterwards cleans up whatever the kills left.
  ASSERT_EQ(label("h10.yaml"), 0);
  EXPECT_EQ(horizons(temp / "ds"), std::make_pair(10, 10));
  std::vector<std::string> names = siblings(temp.path());
  EXPECT_EQ(names, (std::vector<std::string>{"ds", "h10.yaml", "h20.yaml", "run"}));
  for (const auto& e : fs::directory_iterator(temp / "ds"))
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
  // Both outcomes happened, so the checks above saw interrupted and completed runs.
  EXPECT_GE(old_seen, 1);
  EXPECT_GE(new_seen, 1);
  std::cout << "kills: " << old_seen << " left the previous dataset, " << new_seen << " the new one\n";
}

}  // namespace
}  // namespace mepnav
