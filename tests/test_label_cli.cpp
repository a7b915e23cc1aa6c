// mepnav-label as a user runs it: success on a small run, and one-line errors with a non-zero exit
// for bad configs (unknown key, wrong type, out-of-range value) and bad runs.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <opencv2/core.hpp>

#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

/// 5 s at 10 Hz of a robot that drives at 80 % of the commanded 0.5 m/s, with 8 x 6 PNG images.
void write_small_run(const fs::path& dir) {
  RunLog log;
  for (int i = 0; i <= 50; ++i) {
    const double t = 0.1 * i;
    log.odometry.push_back(t, 0.4 * t, 0.0, 0.0);
    log.commands.push_back(t, 0.5, 0.0);
    const std::string file = "images/" + std::to_string(i) + ".png";
    io::write_image_atomically(dir / file, cv::Mat(6, 8, CV_8UC3, cv::Scalar(i, 100, 200)));
    log.images.push_back(t, file);
  }
  write_run_log(log, dir);
}

std::string label_command(const std::string& args) {
  return (test::tools_dir() / "mepnav-label").string() + " " + args;
}

TEST(LabelCli, LabelsARunAndPrintsTheSummaryLine) {
  test::TempDir temp;
  write_small_run(temp / "run");
  std::string output;
  const int status = test::run_command(
      label_command("--log " + (temp / "run").string() + " --out " + (temp / "ds").string() + " --trajectories " +
                    (temp / "traj.csv").string() + " 2>/dev/null"),
      &output);
  ASSERT_EQ(status, 0) << output;
  // 51 grid times - 10 (history) - 20 (horizon) = 21 samples.
  EXPECT_NE(output.find("labeled 21 samples from 1 run(s)"), std::string::npos) << output;
  const io::CsvTable labels = io::CsvTable::read((temp / "ds/labels.csv").string());
  ASSERT_EQ(labels.rows(), 21u);
  // The robot covers 0.4 of the commanded 0.5 m/s: after 2 s it is 0.2 m behind the canonical model.
  EXPECT_NEAR(labels.number(0, labels.column("tau")), 0.2, 1e-9);
  EXPECT_TRUE(fs::exists(temp / "ds/summary.json"));
  EXPECT_TRUE(fs::exists(temp / "traj.csv"));
  // Image paths are relative to the dataset directory and point at the real files.
  const std::string image = labels.text(0, labels.column("image_0"));
  EXPECT_EQ(image, "../run/images/10.png");
  EXPECT_TRUE(fs::exists(temp / "ds" / image));
}

// The README's main job writes --trajectories into the --out directory itself: that must work when the
// directory does not exist yet and when it is re-run over an existing dataset (it failed with
// "cannot rename the new directory into place: Directory not empty" before the file went into the
// new directory).
TEST(LabelCli, TrajectoriesInsideTheOutputDirectory) {
  test::TempDir temp;
  write_small_run(temp / "run");
  for (int pass = 0; pass < 2; ++pass) {
    std::string output;
    const int status = test::run_command(
        label_command("--log " + (temp / "run").string() + " --out " + (temp / "ds").string() + " --trajectories " +
                      (temp / "ds/trajectories.csv").string() + " 2>&1"),
        &output);
    ASSERT_EQ(status, 0) << "pass " << pass << ": " << output;
    EXPECT_TRUE(fs::exists(temp / "ds/labels.csv"));
    ASSERT_TRUE(fs::exists(temp / "ds/trajectories.csv")) << pass;
    std::ifstream in(temp / "ds/summary.json");
    std::stringstream text;
    text << in.rdbuf();
    EXPECT_NE(text.str().find("\"trajectories\": \"trajectories.csv\""), std::string::npos) << text.str();
  }
}

TEST(LabelCli, SeveralRunsAndAConfig) {
  test::TempDir temp;
  write_small_run(temp / "a");
  write_small_run(temp / "b");
  std::ofstream(temp / "mepnav.yaml") << "label:\n  horizon: 10\n  history_frames: 1\n";
  std::string output;
  const int status = test::run_command(label_command("--log " + (temp / "a").string() + " --log " +
                                                     (temp / "b").string() + " --out " + (temp / "ds").string() +
                                                     " --config " + (temp / "mepnav.yaml").string()),
                                       &output);
  ASSERT_EQ(status, 0) << output;
  const io::CsvTable labels = io::CsvTable::read((temp / "ds/labels.csv").string());
  EXPECT_EQ(labels.rows(), 2u * (51u - 10u));
  EXPECT_TRUE(labels.has_column("v_9"));
  EXPECT_FALSE(labels.has_column("v_10"));
  EXPECT_FALSE(labels.has_column("image_1"));
  EXPECT_EQ(labels.text(0, 0), (temp / "a").string());
  EXPECT_EQ(labels.text(labels.rows() - 1, 0), (temp / "b").string());
}

/// Runs mepnav-label with a config and returns (status, the output with the temp dir replaced).
std::pair<int, std::string> run_with_config(const std::string& yaml) {
  test::TempDir temp;
  write_small_run(temp / "run");
  std::ofstream(temp / "mepnav.yaml") << yaml;
  std::string output;
  const int status = test::run_command(label_command("--log " + (temp / "run").string() + " --out " +
                                                     (temp / "ds").string() + " --config " +
                                                     (temp / "mepnav.yaml").string()),
                                       &output);
  const std::string prefix = temp.path().string();
  for (std::size_t at; (at = output.find(prefix)) != std::string::npos;) output.replace(at, prefix.size(), "TMP");
  EXPECT_FALSE(fs::exists(temp / "ds/labels.csv")) << "no output on error";
  return {status, output};
}

TEST(LabelCli, UnknownConfigKey) {
  const auto [status, output] = run_with_config("label:\n  horizon: 20\n  horizn: 20\n");
  EXPECT_NE(status, 0);
  EXPECT_EQ(output, "mepnav-label: error: TMP/mepnav.yaml:3:3: field 'label.horizn': unknown key\n");
}

TEST(LabelCli, WrongTypeInConfig) {
  const auto [status, output] = run_with_config("label:\n  horizon: twenty\n");
  EXPECT_NE(status, 0);
  EXPECT_EQ(output.rfind("mepnav-label: error: TMP/mepnav.yaml:2:12: field 'label.horizon': expected", 0), 0u)
      << output;
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1) << output;
}

TEST(LabelCli, OutOfRangeConfigValue) {
  const auto [status, output] = run_with_config("model:\n  dt: 0.1\nlabel:\n  max_gap: -1\n");
  EXPECT_NE(status, 0);
  EXPECT_EQ(output, "mepnav-label: error: TMP/mepnav.yaml:4:12: field 'label.max_gap': must be in [1e-06, 1e+06], got -1\n");
}

TEST(LabelCli, BadRunGivesOneLineAndNonZeroExit) {
  test::TempDir temp;
  write_small_run(temp / "run");
  fs::remove(temp / "run/images/7.png");
  std::string output;
  const int status =
      test::run_command(label_command("--log " + (temp / "run").string() + " --out " + (temp / "ds").string() +
                                      " 2>&1 >/dev/null | grep error"),
                        &output);
  EXPECT_EQ(status, 0) << "grep found the error line";
  EXPECT_EQ(output, "mepnav-label: error: " + (temp / "run/images.csv").string() +
                        ":9:2: field 'file': image file 'images/7.png' not found (looked for " +
                        (temp / "run/images/7.png").string() + ")\n");
  EXPECT_NE(test::run_command(label_command("--log " + (temp / "run").string() + " --out " + (temp / "ds").string())),
            0);
  EXPECT_FALSE(fs::exists(temp / "ds/labels.csv"));
}

TEST(LabelCli, MissingRequiredFlag) {
  std::string output;
  EXPECT_NE(test::run_command(label_command("--out /tmp/nowhere"), &output), 0);
  EXPECT_NE(output.find("--log is required"), std::string::npos) << output;
}

}  // namespace
}  // namespace mepnav
