// Timestamps as robots write them (issue 14, defect 5): run logs whose t is in epoch seconds,
// milliseconds, microseconds or nanoseconds. The example run (examples/data/example_run, t from 0 to
// 12 s) is rewritten with t in each unit since 1970 and must label like the original; before the
// unit and the offset were handled, the nanosecond log made the labeler ask for a grid of 1.2e11
// steps (std::bad_alloc) and the calibration run for minutes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "mepnav/calib/calibrate.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

constexpr std::int64_t kEpochSeconds = 1700000000;  // 2023-11-14, a typical ROS-era timestamp

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

/// t (seconds, the example's text) as integer nanoseconds since 1970, then written in the unit with
/// `per_second` ticks per second (1, 1e3, 1e6, 1e9): whole ticks, and a decimal fraction only when
/// the tick count is not whole (the example's times are multiples of 5 ms, so ms, us and ns are
/// integers, seconds have a fraction).
std::string epoch_text(double t, std::int64_t per_second) {
  const std::int64_t ns = kEpochSeconds * 1000000000LL + std::llround(t * 1e9);
  const std::int64_t ns_per_tick = 1000000000LL / per_second;
  const std::int64_t whole = ns / ns_per_tick, rest = ns % ns_per_tick;
  std::string s = std::to_string(whole);
  if (rest != 0) {
    std::string frac = std::to_string(rest);
    frac.insert(0, std::to_string(ns_per_tick).size() - 1 - frac.size(), '0');
    while (frac.back() == '0') frac.pop_back();
    s += "." + frac;
  }
  return s;
}

/// Writes odometry.csv, commands.csv and images.csv of from_dir into to_dir (may be the same) with the
/// first column (t) of every data row replaced by rewrite(t as text); headers and other columns kept.
void rewrite_times(const fs::path& from_dir, const fs::path& to_dir,
                   const std::function<std::string(const std::string&)>& rewrite) {
  for (const char* name : {"odometry.csv", "commands.csv", "images.csv"}) {
    std::istringstream in(read_text(from_dir / name));
    std::string line, out;
    std::getline(in, line);
    out += line + "\n";
    while (std::getline(in, line)) {
      const auto comma = line.find(',');
      out += rewrite(line.substr(0, comma)) + line.substr(comma) + "\n";
    }
    write_text(to_dir / name, out);
  }
}

/// Copies the example run into dir with the first column (t) of every CSV rewritten by epoch_text.
void write_epoch_copy(const fs::path& dir, std::int64_t per_second, const std::string& run_yaml_extra = "") {
  const fs::path src = test::source_dir() / "examples" / "data" / "example_run";
  fs::create_directories(dir);
  fs::copy(src / "images", dir / "images", fs::copy_options::recursive);
  rewrite_times(src, dir, [&](const std::string& t) { return epoch_text(std::stod(t), per_second); });
  write_text(dir / "run.yaml", read_text(src / "run.yaml") + run_yaml_extra);
}

LabeledRun label_dir(const fs::path& dir) {
  const Config config;
  const ModelErrorLabeler labeler(config.model, config.label);
  return labeler.label(read_run_log(dir), "run");
}

/// The epoch log labels as the original: the same samples, t shifted by the offset, tau equal to
/// rounding (the original's text times such as 0.12000000000000001 differ from 0.12 in the last bit).
void expect_same_labels(const LabeledRun& original, const LabeledRun& epoch) {
  ASSERT_GT(original.samples.size(), 50u);
  ASSERT_EQ(epoch.samples.size(), original.samples.size());
  for (std::size_t i = 0; i < original.samples.size(); ++i) {
    EXPECT_NEAR(epoch.samples.t[i], original.samples.t[i], 1e-9) << i;
    EXPECT_NEAR(epoch.samples.tau[i], original.samples.tau[i], 1e-9) << i;
  }
}

fs::path example_dir() { return test::source_dir() / "examples" / "data" / "example_run"; }

using test::error_of;

TEST(TimeUnits, EpochNanosecondsLabelLikeTheOriginal) {
  test::TempDir tmp;
  write_epoch_copy(tmp / "ns", 1000000000);
  const LabeledRun original = label_dir(example_dir());
  const LabeledRun ns = label_dir(tmp / "ns");
  expect_same_labels(original, ns);
  EXPECT_EQ(ns.time.unit, TimeUnit::kNanoseconds);
  EXPECT_FALSE(ns.time.unit_declared);
  EXPECT_EQ(ns.time.offset_s, kEpochSeconds);
}

TEST(TimeUnits, EpochMillisecondsMicrosecondsAndSecondsLabelLikeTheOriginal) {
  const LabeledRun original = label_dir(example_dir());
  const std::pair<std::int64_t, TimeUnit> units[] = {
      {1000, TimeUnit::kMilliseconds}, {1000000, TimeUnit::kMicroseconds}, {1, TimeUnit::kSeconds}};
  for (const auto& [per_second, unit] : units) {
    SCOPED_TRACE(to_string(unit));
    test::TempDir tmp;
    write_epoch_copy(tmp / "run", per_second);
    const LabeledRun run = label_dir(tmp / "run");
    expect_same_labels(original, run);
    EXPECT_EQ(run.time.unit, unit);
    EXPECT_EQ(run.time.offset_s, kEpochSeconds);
  }
}

TEST(TimeUnits, NanosecondsAreExactAfterTheOffset) {
  // Stamps 1 ns apart at 1.7e18 ns are 256 ns apart as doubles; read exactly they stay distinct
  // and their differences are the nanoseconds written.
  test::TempDir tmp;
  write_epoch_copy(tmp / "run", 1000000000);
  const std::string base = std::to_string(kEpochSeconds + 1);
  write_text(tmp / "run" / "odometry.csv", "t,x,y,yaw\n" + base + "000000001,0,0,0\n" + base + "000000002,0,0,0\n" +
                                                base + "000000003,1,0,0\n");
  const RunLog log = read_run_log(tmp / "run", {DuplicateTimestamps::kReject, ImageCheck::kNone});
  ASSERT_EQ(log.odometry.size(), 3u);
  EXPECT_EQ(log.time.offset_s, kEpochSeconds);  // the commands start earlier than the odometry
  EXPECT_NEAR(log.odometry.t[0], 1.000000001, 1e-15);
  EXPECT_NEAR(log.odometry.t[1] - log.odometry.t[0], 1e-9, 1e-15);
  EXPECT_NEAR(log.odometry.t[2] - log.odometry.t[1], 1e-9, 1e-15);
}

TEST(TimeUnits, RunYamlTimeUnitIsUsed) {
  // Relative nanoseconds (0 .. 12e9) look like seconds by magnitude: run.yaml says what they are.
  test::TempDir tmp;
  const fs::path dir = tmp / "run";
  write_epoch_copy(dir, 1000000000, "time_unit: ns\n");
  rewrite_times(dir, dir, [](const std::string& t) { return std::to_string(std::stoll(t) - kEpochSeconds * 1000000000LL); });
  const LabeledRun run = label_dir(dir);
  expect_same_labels(label_dir(example_dir()), run);
  EXPECT_EQ(run.time.unit, TimeUnit::kNanoseconds);
  EXPECT_TRUE(run.time.unit_declared);
  EXPECT_EQ(run.time.offset_s, 0);

  // Without time_unit the same files span 1.2e10 "seconds": rejected, naming the last row.
  write_text(dir / "run.yaml", "robot: r\n");
  const std::string e = error_of([&] { read_run_log(dir); });
  EXPECT_CONTAINS(e, "field 't': timestamp 1200");
  EXPECT_CONTAINS(e, "with t read as seconds (detected); a run may span at most 100000 s");
  EXPECT_CONTAINS(e, "time_unit");
  EXPECT_EQ(e.find('\n'), std::string::npos);
}

TEST(TimeUnits, BadTimeUnitMixedUnitsAndHugeStampsAreNamed) {
  test::TempDir tmp;
  const fs::path dir = tmp / "run";
  write_epoch_copy(dir, 1000000000, "time_unit: nsec\n");
  std::string e = error_of([&] { read_run_log(dir); });
  EXPECT_CONTAINS(e, "run.yaml:");
  EXPECT_CONTAINS(e, "field 'time_unit': expected s, ms, us or ns, got 'nsec'");

  // Odometry in ns, commands still in seconds (an export mistake): named with what was seen.
  write_text(dir / "run.yaml", "robot: r\n");
  fs::copy_file(example_dir() / "commands.csv", dir / "commands.csv", fs::copy_options::overwrite_existing);
  e = error_of([&] { read_run_log(dir); });
  EXPECT_CONTAINS(e, "commands.csv:2:1: field 't': timestamp 0 reads as seconds but");
  EXPECT_CONTAINS(e, "odometry.csv line 2 has 1700000000005000000, nanoseconds");

  // Past 1e20 no unit fits.
  write_text(dir / "commands.csv", "t,v,omega\n1e21,0,0\n");
  write_text(dir / "odometry.csv", "t,x,y,yaw\n1e21,0,0,0\n");
  e = error_of([&] { read_run_log(dir); });
  EXPECT_CONTAINS(e, "odometry.csv:2:1: field 't': timestamp 1e21 is too large for seconds, ms, us or ns");

  // Declared seconds for nanosecond stamps: 1.7e18 s is past any date; rejected before the whole
  // seconds are cast to the offset's int64 (a cast overflow, undefined, from 9.2e18 on).
  write_epoch_copy(tmp / "run3", 1000000000, "time_unit: s\n");
  write_text(tmp / "run3" / "odometry.csv", "t,x,y,yaw\n1e19,0,0,0\n");
  e = error_of([&] { read_run_log(tmp / "run3"); });
  EXPECT_CONTAINS(e, "odometry.csv:2:1: field 't': timestamp 1e19 read as seconds (run.yaml time_unit) is more than 1e11 s");

  // Any wrongly declared unit of epoch stamps lands past that date too: ms declared for ns stamps.
  write_epoch_copy(tmp / "run2", 1000000000, "time_unit: ms\n");
  e = error_of([&] { read_run_log(tmp / "run2"); });
  EXPECT_CONTAINS(e, "timestamp 1700000000005000000 read as milliseconds (run.yaml time_unit) is more than 1e11 s");
}

TEST(TimeUnits, CalibrationWindowsOfTheNanosecondLogAreTheOriginals) {
  // mepnav-calibrate cuts the same windows as the labeler's grid: before the unit was handled, a
  // nanosecond log gave it 1.2e11 grid times to scan (minutes); now the windows are the original's.
  test::TempDir tmp;
  write_epoch_copy(tmp / "ns", 1000000000);
  const RunLogReadOptions no_images{DuplicateTimestamps::kReject, ImageCheck::kNone};
  const Config config;
  const auto original = calib::make_windows({read_run_log(example_dir(), no_images)}, config);
  const auto ns = calib::make_windows({read_run_log(tmp / "ns", no_images)}, config);
  ASSERT_GT(original.size(), 50u);
  ASSERT_EQ(ns.size(), original.size());
  for (std::size_t w = 0; w < ns.size(); ++w) {
    EXPECT_NEAR(ns[w].t0, original[w].t0, 1e-9);
    EXPECT_LT((ns[w].realized - original[w].realized).cwiseAbs().maxCoeff(), 1e-9);
  }
}

TEST(TimeUnits, LabelCliRecordsTheOffsetInSummaryJson) {
  test::TempDir tmp;
  write_epoch_copy(tmp / "ns", 1000000000);
  std::string out;
  ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-label").string() + " --log " + (tmp / "ns").string() +
                                  " --out " + (tmp / "data").string(),
                              &out),
            0)
      << out;
  EXPECT_CONTAINS(out, "t in ns (detected), 1700000000 s subtracted");
  const nlohmann::json summary = nlohmann::json::parse(read_text(tmp / "data" / "summary.json"));
  const auto& run = summary.at("runs").at(0);
  EXPECT_EQ(run.at("time_unit"), "ns");
  EXPECT_EQ(run.at("time_unit_from"), "detected");
  EXPECT_EQ(run.at("time_offset_s").get<std::int64_t>(), kEpochSeconds);
  EXPECT_NEAR(run.at("t_start").get<double>(), 0.02, 1e-12);  // images start at 0.02 s in the example
}

TEST(TimeUnits, WriteRunLogRefusesARunYamlInAnotherUnit) {
  test::TempDir tmp;
  RunLog log = read_run_log(example_dir(), {DuplicateTimestamps::kReject, ImageCheck::kNone});
  log.run_yaml = "time_unit: ns\n";
  const std::string e = error_of([&] { write_run_log(log, tmp / "out"); });
  EXPECT_CONTAINS(e, "field 'time_unit': the streams are written in seconds");
  log.run_yaml = "time_unit: s\n";
  write_run_log(log, tmp / "out");
  EXPECT_EQ(read_run_log(tmp / "out", {DuplicateTimestamps::kReject, ImageCheck::kNone}).odometry.t, log.odometry.t);
}

}  // namespace
}  // namespace mepnav
