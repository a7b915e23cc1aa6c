// Our own writer (tests/bag_test_writer.hpp) turns the shipped example run (a robot driving a known
// path, with its real PNG frames) into a bag of each format and compression; importing it and
// labeling must give the labels.csv of the CSV run itself: every numeric field within 1e-6 (the
// bag's nanosecond stamps round the CSV's times by < 0.5 ns) and the same frames (pixel-equal).
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "bag_test_writer.hpp"
#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/bag/import.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav::bag {
namespace {

namespace w = test::bagw;
constexpr std::int64_t kBase = std::int64_t{1700000000} * 1000000000;

std::filesystem::path example_run() { return test::source_dir() / "examples" / "data" / "example_run"; }

struct Case {
  const char* name;
  const char* format;       ///< sqlite, mcap, ros1
  const char* compression;  ///< per format
  const char* image;        ///< Image encoding or "png" (CompressedImage)
  bool stamped = true;      ///< TwistStamped (else Twist)
  int variant = 0;          ///< sqlite: schema 3 + split; mcap: no summary / top-level channels; ros1: unindexed
};
std::ostream& operator<<(std::ostream& o, const Case& c) { return o << c.name; }

/// Writes the example run as a bag; returns what to give --bag.
std::filesystem::path write_bag(const Case& c, const std::filesystem::path& dir) {
  const RunLog log = read_run_log(example_run());
  const std::string f = c.format;
  const auto bag = w::run_to_bag(log, f == "ros1" ? w::Ser::kRos1 : w::Ser::kCdr, kBase, c.stamped, c.image);
  if (f == "sqlite") {
    w::SqliteOptions o;
    o.zstd_messages = std::string(c.compression) == "zstd";
    if (c.variant == 1) { o.schema = 3; o.split_every = 300; }
    w::write_rosbag2_sqlite(dir / "bag", bag.topics, bag.messages, o);
    return dir / "bag";
  }
  if (f == "mcap") {
    w::McapOptions o;
    o.compression = c.compression;
    o.chunk_bytes = 20000;
    if (c.variant == 1) o.summary = false;
    if (c.variant == 2) o.channels_in_chunks = false;
    w::write_mcap(dir / "run.mcap", bag.topics, bag.messages, o);
    return dir / "run.mcap";
  }
  w::Ros1Options o;
  o.compression = c.compression;
  o.chunk_bytes = 20000;
  o.index = c.variant != 1;
  w::write_ros1(dir / "run.bag", bag.topics, bag.messages, o);
  return dir / "run.bag";
}

std::vector<std::vector<std::string>> read_csv(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::vector<std::vector<std::string>> rows;
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream s(line);
    std::string x;
    while (std::getline(s, x, ',')) f.push_back(x);
    rows.push_back(f);
  }
  return rows;
}

/// The frame number at the end of an image path ("../r/images/000012.png" -> 12).
long frame_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  return std::stol(path.substr(slash + 1));
}

void expect_same_labels(const std::filesystem::path& a, const std::filesystem::path& b) {
  const auto x = read_csv(a), y = read_csv(b);
  ASSERT_EQ(x.size(), y.size());
  ASSERT_GT(x.size(), 50u);
  ASSERT_EQ(x[0], y[0]);
  for (std::size_t r = 1; r < x.size(); ++r) {
    ASSERT_EQ(x[r].size(), y[r].size());
    for (std::size_t c = 1; c < x[r].size(); ++c) {  // column 0 is the run name
      if (x[0][c].rfind("image_", 0) == 0) {
        EXPECT_EQ(frame_of(x[r][c]), frame_of(y[r][c])) << "row " << r << " " << x[0][c];
      } else if (x[0][c] == "source") {  // executed | counterfactual
        EXPECT_EQ(x[r][c], y[r][c]) << "row " << r;
      } else {
        EXPECT_NEAR(std::stod(x[r][c]), std::stod(y[r][c]), 1e-6) << "row " << r << " " << x[0][c];
      }
    }
  }
}

class BagFormats : public ::testing::TestWithParam<Case> {};

TEST_P(BagFormats, ImportThenLabelGivesTheCsvRunsLabels) {
  const Case& c = GetParam();
  test::TempDir dir;
  const auto bag = write_bag(c, dir.path());
  const auto report = import_bag(bag, ImportOptions{}, dir / "imported");
  const RunLog original = read_run_log(example_run());
  const RunLog imported = read_run_log(dir / "imported");
  ASSERT_EQ(imported.odometry.size(), original.odometry.size());
  ASSERT_EQ(imported.commands.size(), original.commands.size());
  ASSERT_EQ(imported.images.size(), original.images.size());
  EXPECT_EQ(report.messages_read, original.odometry.size() + original.commands.size() + original.images.size() + 1);
  for (std::size_t i = 0; i < original.odometry.size(); ++i) {
    EXPECT_NEAR(imported.odometry.t[i], original.odometry.t[i], 1e-9);
    EXPECT_EQ(imported.odometry.x[i], original.odometry.x[i]);
    EXPECT_EQ(imported.odometry.y[i], original.odometry.y[i]);
    EXPECT_NEAR(std::remainder(imported.odometry.yaw[i] - original.odometry.yaw[i], 2 * M_PI), 0.0, 1e-12);
  }
  for (std::size_t i = 0; i < original.commands.size(); ++i) {
    EXPECT_NEAR(imported.commands.t[i], original.commands.t[i], 1e-9);
    EXPECT_EQ(imported.commands.v[i], original.commands.v[i]);
    EXPECT_EQ(imported.commands.omega[i], original.commands.omega[i]);
  }
  for (std::size_t i = 0; i < original.images.size(); ++i) {
    EXPECT_NEAR(imported.images.t[i], original.images.t[i], 1e-9);
    if (std::string(c.image) == "mono8") continue;  // grey by design
    const cv::Mat a = cv::imread((example_run() / original.images.file[i]).string(), cv::IMREAD_COLOR);
    const cv::Mat b = cv::imread((dir / "imported" / imported.images.file[i]).string(), cv::IMREAD_COLOR);
    ASSERT_EQ(a.size(), b.size());
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << imported.images.file[i];
  }

  const Config config;
  const ModelErrorLabeler labeler(config.model, config.label);
  write_dataset(dir / "ds_csv", {labeler.label(original, "run")}, config);
  write_dataset(dir / "ds_bag", {labeler.label(imported, "run")}, config);
  expect_same_labels(dir / "ds_csv" / "labels.csv", dir / "ds_bag" / "labels.csv");
}

INSTANTIATE_TEST_SUITE_P(
    All, BagFormats,
    ::testing::Values(Case{"sqlite_schema4", "sqlite", "", "rgb8"},
                      Case{"sqlite_schema3_split_zstd_twist", "sqlite", "zstd", "bgr8", false, 1},
                      Case{"sqlite_png", "sqlite", "", "png"},
                      Case{"mcap_none", "mcap", "", "rgba8"},
                      Case{"mcap_zstd_no_summary", "mcap", "zstd", "png", true, 1},
                      Case{"mcap_lz4_top_level_channels", "mcap", "lz4", "bgra8", true, 2},
                      Case{"ros1_none", "ros1", "none", "mono8"},
                      Case{"ros1_bz2", "ros1", "bz2", "rgb8", false},
                      Case{"ros1_lz4_unindexed", "ros1", "lz4", "png", true, 1}),
    [](const auto& info) { return std::string(info.param.name); });

TEST(BagImport, RunYamlRecordsTopicsAndTimeSources) {
  test::TempDir dir;
  const auto bag = write_bag(Case{"t", "sqlite", "", "rgb8", false}, dir.path());
  import_bag(bag, ImportOptions{}, dir / "run");
  std::ifstream in(dir / "run" / "run.yaml");
  const std::string yaml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(yaml.find("topic: /odom"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("time: header"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("time: log (geometry_msgs/msg/Twist has no header)"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("format: rosbag2 sqlite3"), std::string::npos) << yaml;
}

TEST(BagImport, WindowRateAndSizeAreAppliedAndCounted) {
  test::TempDir dir;
  const auto bag = write_bag(Case{"t", "mcap", "zstd", "rgb8"}, dir.path());
  ImportOptions o;
  o.start = 2.0;
  o.end = 8.0;
  o.image_rate = 5.0;
  o.image_width = 16;
  o.image_height = 12;
  const auto r = import_bag(bag, o, dir / "run");
  const RunLog original = read_run_log(example_run());
  EXPECT_EQ(r.odometry.messages, original.odometry.size());
  EXPECT_EQ(r.odometry.rows + r.odometry.outside_window, r.odometry.messages);
  EXPECT_NEAR(static_cast<double>(r.odometry.rows), 6.0 * 50, 3);  // 6 s of 50 Hz odometry
  EXPECT_EQ(r.images.rows + r.images.outside_window + r.images.skipped_by_rate, r.images.messages);
  EXPECT_NEAR(static_cast<double>(r.images.rows), 6.0 * 5, 2);     // thinned from 10 Hz to 5 Hz
  EXPECT_GT(r.images.skipped_by_rate, 25u);
  const RunLog run = read_run_log(dir / "run");
  const cv::Mat frame = cv::imread((dir / "run" / run.images.file[0]).string());
  EXPECT_EQ(frame.cols, 16);
  EXPECT_EQ(frame.rows, 12);
  EXPECT_GE(run.odometry.t.front(), 2.0 - 1e-9);
  EXPECT_LE(run.odometry.t.back(), 8.0 + 0.01);
}

TEST(BagImport, CliImportThenLabelAndCalibrateAcceptTheRun) {
  test::TempDir dir;
  for (const Case& c : {Case{"s", "sqlite", "", "rgb8"}, Case{"m", "mcap", "lz4", "png"}, Case{"r", "ros1", "bz2", "rgb8"}}) {
    const auto sub = dir / c.format;
    std::filesystem::create_directories(sub);
    const auto bag = write_bag(c, sub);
    std::string out;
    ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-import").string() + " --bag " + bag.string() + " --out " +
                                    (sub / "run").string(), &out), 0) << out;
    EXPECT_NE(out.find("imported 600 odometry, 241 command and 120 image rows"), std::string::npos) << out;
    ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-label").string() + " --log " + (sub / "run").string() +
                                    " --out " + (sub / "ds").string(), &out), 0) << out;
    EXPECT_TRUE(std::filesystem::exists(sub / "ds" / "labels.csv"));
    ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-calibrate").string() + " --quiet --log " +
                                    (sub / "run").string() + " --out " + (sub / "model.yaml").string(), &out), 0) << out;
    EXPECT_TRUE(std::filesystem::exists(sub / "model.yaml"));
    std::string list;
    ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-import").string() + " --list --bag " + bag.string(), &list), 0);
    EXPECT_NE(list.find("/camera"), std::string::npos) << list;
  }
}

TEST(ImportConfig, ReadsTheSectionAndRejectsBadValues) {
  const Config c = parse_config(
      "import:\n  odometry_topic: /odometry/filtered\n  image_topic: /cam/image_raw\n  command_time: log\n"
      "  image_rate: 5\n  image_width: 128\n  image_height: 96\n  start: 1.5\n  end: 60\n");
  EXPECT_EQ(c.import.odometry_topic, "/odometry/filtered");
  EXPECT_EQ(c.import.command_topic, "/cmd_vel");
  EXPECT_EQ(c.import.image_topic, "/cam/image_raw");
  EXPECT_EQ(c.import.command_time, TimeSource::kLog);
  EXPECT_EQ(c.import.odometry_time, TimeSource::kHeader);
  EXPECT_EQ(c.import.image_width, 128);
  EXPECT_EQ(c.import.end, 60.0);
  // Round trip through to_yaml, strings included.
  EXPECT_EQ(parse_config(to_yaml(c)).import.image_topic, "/cam/image_raw");
  auto error = [](const std::string& yaml) {
    try {
      parse_config(yaml, "m.yaml");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  EXPECT_EQ(error("import:\n  image_time: camera\n"),
            "m.yaml:2:15: field 'import.image_time': expected one of header, log, got 'camera'");
  EXPECT_EQ(error("import:\n  image_width: 64\n"),
            "m.yaml:2:16: field 'import.image_width': image_width and image_height must both be 0 or both be > 0");
  EXPECT_EQ(error("import:\n  start: 10\n  end: 5\n"),
            "m.yaml:3:8: field 'import.end': must be 0 (to the end) or > start (10), got 5");
  EXPECT_EQ(error("import:\n  odometry_topic: [a, b]\n"),
            "m.yaml:2:19: field 'import.odometry_topic': expected a text value, got a list");
}

}  // namespace
}  // namespace mepnav::bag
