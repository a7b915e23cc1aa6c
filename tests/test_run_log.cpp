// Run-log reader and writer: a round trip, and one test per kind of bad input (issue 2, section 3),
// each asserting the whole one-line message.
#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/core.hpp>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

void write_text(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

/// A valid three-row run with two real PNG images.
struct RunFixture {
  test::TempDir temp;
  fs::path dir = temp / "run";
  RunFixture() {
    write_text(dir / "odometry.csv", "t,x,y,yaw\n0,0,0,0\n0.1,0.08,0,0\n0.2,0.16,0,0\n");
    write_text(dir / "commands.csv", "t,v,omega\n0,0.8,0\n0.1,0.8,0\n0.2,0.8,0\n");
    write_text(dir / "images.csv", "t,file\n0,images/a.png\n0.2,images/b.png\n");
    const cv::Mat image(4, 6, CV_8UC3, cv::Scalar(10, 20, 30));
    io::write_image_atomically(dir / "images/a.png", image);
    io::write_image_atomically(dir / "images/b.png", image);
  }
  /// The message of read_run_log's error, with the run directory replaced by "RUN".
  std::string error(const RunLogReadOptions& options = {}) const {
    try {
      read_run_log(dir, options);
    } catch (const Error& e) {
      std::string what = e.what();
      const std::string prefix = dir.string();
      for (std::size_t at; (at = what.find(prefix)) != std::string::npos;) what.replace(at, prefix.size(), "RUN");
      return what;
    }
    return "no error";
  }
};

TEST(RunLog, ReadsValidRunWithExtraColumnsInAnyOrder) {
  RunFixture f;
  write_text(f.dir / "odometry.csv", "yaw,extra,t,y,x\n0,a,0,0,0\n0.5,b,0.1,1,2\n");
  write_text(f.dir / "run.yaml", "robot: husky\n");
  const RunLog log = read_run_log(f.dir);
  ASSERT_EQ(log.odometry.size(), 2u);
  EXPECT_DOUBLE_EQ(log.odometry.x[1], 2.0);
  EXPECT_DOUBLE_EQ(log.odometry.y[1], 1.0);
  EXPECT_DOUBLE_EQ(log.odometry.yaw[1], 0.5);
  EXPECT_EQ(log.commands.size(), 3u);
  ASSERT_EQ(log.images.size(), 2u);
  EXPECT_EQ(log.images.file[1], "images/b.png");
  EXPECT_EQ(log.run_yaml, "robot: husky\n");
  EXPECT_EQ(log.drops.total(), 0u);
}

TEST(RunLog, WriteReadRoundTripIsExact) {
  test::TempDir temp;
  RunLog log;
  log.odometry.push_back(1648045178.0012345, 0.1 + 0.2, -1e-300, 3.141592653589793);
  log.odometry.push_back(1648045178.1012345, 1.0 / 3.0, 2.0, -3.0);
  log.commands.push_back(1648045178.0, 0.8, -0.123456789012345678);
  log.images.push_back(1648045178.05, "images/x.png");
  log.run_yaml = "notes: round trip\n";
  io::write_image_atomically(temp / "run/images/x.png", cv::Mat(2, 2, CV_8UC1, cv::Scalar(7)));
  write_run_log(log, temp / "run");
  const RunLog back = read_run_log(temp / "run");
  // Epoch seconds come back as seconds since the whole-second offset (docs/data-format.md,
  // "Timestamps"): the offset added back gives the written times.
  ASSERT_EQ(back.time.offset_s, 1648045178);
  ASSERT_EQ(back.odometry.size(), log.odometry.size());
  for (std::size_t i = 0; i < back.odometry.size(); ++i)
    EXPECT_EQ(back.odometry.t[i] + 1648045178.0, log.odometry.t[i]) << i;
  // A log read with an offset writes back the same text times and reads back bit for bit.
  write_run_log(back, temp / "run2");
  const RunLog again = read_run_log(temp / "run2", {DuplicateTimestamps::kReject, ImageCheck::kNone});
  EXPECT_EQ(again.time.offset_s, back.time.offset_s);
  EXPECT_EQ(again.odometry.t, back.odometry.t);
  EXPECT_EQ(again.commands.t, back.commands.t);
  EXPECT_EQ(again.images.t, back.images.t);
  EXPECT_EQ(back.odometry.x, log.odometry.x);
  EXPECT_EQ(back.odometry.y, log.odometry.y);
  EXPECT_EQ(back.odometry.yaw, log.odometry.yaw);
  EXPECT_EQ(back.commands.omega, log.commands.omega);
  EXPECT_EQ(back.images.file, log.images.file);
  EXPECT_EQ(back.run_yaml, log.run_yaml);
  // No temporaries left behind.
  for (const auto& entry : fs::directory_iterator(temp / "run")) {
    EXPECT_EQ(entry.path().string().find(".tmp."), std::string::npos) << entry.path();
  }
}

TEST(RunLog, WriterRejectsInvalidLog) {
  test::TempDir temp;
  RunLog log;
  log.odometry.push_back(0, 0, 0, 0);
  log.odometry.push_back(0, 0, 0, 0);
  log.commands.push_back(0, 0, 0);
  log.images.push_back(0, "a.png");
  try {
    write_run_log(log, temp / "run");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.where().line, 3);
    EXPECT_NE(std::string(e.what()).find("duplicate timestamp 0"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(temp / "run/odometry.csv"));
  log.odometry.t[1] = 0.1;
  log.images.file[0] = "a,b.png";
  EXPECT_THROW(write_run_log(log, temp / "run"), Error);
}

TEST(RunLogErrors, MissingDirectory) {
  RunFixture f;
  fs::remove_all(f.dir);
  EXPECT_EQ(f.error(), "RUN: run directory not found (or not a directory)");
}

TEST(RunLogErrors, MissingFile) {
  RunFixture f;
  fs::remove(f.dir / "commands.csv");
  EXPECT_EQ(f.error(), "RUN/commands.csv: missing file: every run directory needs commands.csv");
}

TEST(RunLogErrors, MissingColumn) {
  RunFixture f;
  write_text(f.dir / "odometry.csv", "t,x,heading,y\n0,0,0,0\n");
  EXPECT_EQ(f.error(), "RUN/odometry.csv:1: field 'yaw': missing column");
}

TEST(RunLogErrors, NonNumericField) {
  RunFixture f;
  write_text(f.dir / "commands.csv", "t,v,omega\n0,0.8,0\n0.1,fast,0\n");
  EXPECT_EQ(f.error(), "RUN/commands.csv:3:2: field 'v': expected a finite number, got 'fast'");
}

TEST(RunLogErrors, EmptyField) {
  RunFixture f;
  write_text(f.dir / "commands.csv", "t,v,omega\n0,0.8,\n");
  EXPECT_EQ(f.error(), "RUN/commands.csv:2:3: field 'omega': empty value, expected a number");
}

TEST(RunLogErrors, NaN) {
  RunFixture f;
  write_text(f.dir / "odometry.csv", "t,x,y,yaw\n0,0,0,0\n0.1,0,NaN,0\n");
  EXPECT_EQ(f.error(), "RUN/odometry.csv:3:3: field 'y': expected a finite number, got 'NaN'");
}

TEST(RunLogErrors, Inf) {
  RunFixture f;
  write_text(f.dir / "odometry.csv", "t,x,y,yaw\n0,0,0,0\n0.1,0,0,-inf\n");
  EXPECT_EQ(f.error(), "RUN/odometry.csv:3:4: field 'yaw': expected a finite number, got '-inf'");
}

TEST(RunLogErrors, DecreasingTimestamp) {
  RunFixture f;
  write_text(f.dir / "odometry.csv", "x,y,yaw,t\n0,0,0,0\n0,0,0,0.2\n0,0,0,0.1\n");
  EXPECT_EQ(f.error(),
            "RUN/odometry.csv:4:4: field 't': timestamp 0.1 is before the previous row's 0.2 (line 3); "
            "timestamps must increase");
}

TEST(RunLogErrors, DuplicateTimestampRejectedByDefault) {
  RunFixture f;
  write_text(f.dir / "commands.csv", "t,v,omega\n0,0.8,0\n0.1,0.8,0\n0.1,0.7,0\n");
  EXPECT_EQ(f.error(),
            "RUN/commands.csv:4:1: field 't': duplicate timestamp 0.1 (same as line 3); timestamps must be "
            "strictly increasing (duplicates are rejected unless dropping is requested)");
}

TEST(RunLogErrors, DuplicateTimestampDroppedAndCountedWhenAsked) {
  RunFixture f;
  write_text(f.dir / "commands.csv", "t,v,omega\n0,0.8,0\n0.1,0.8,0\n0.1,0.7,0\n0.1,0.6,0\n0.2,0.5,0\n");
  RunLogReadOptions options;
  options.duplicates = DuplicateTimestamps::kDropAndCount;
  const RunLog log = read_run_log(f.dir, options);
  EXPECT_EQ(log.drops.command_duplicates, 2u);
  EXPECT_EQ(log.drops.total(), 2u);
  EXPECT_EQ(log.commands.v, (std::vector<double>{0.8, 0.8, 0.5}));  // the first row of each time is kept
}

TEST(RunLogErrors, EmptyStream) {
  RunFixture f;
  write_text(f.dir / "images.csv", "t,file\n");
  EXPECT_EQ(f.error(), "RUN/images.csv: empty stream: no data rows after the header");
}

TEST(RunLogErrors, EmptyFile) {
  RunFixture f;
  write_text(f.dir / "odometry.csv", "");
  EXPECT_EQ(f.error(), "RUN/odometry.csv: empty file: expected a header line");
}

TEST(RunLogErrors, ImageFileMissing) {
  RunFixture f;
  fs::remove(f.dir / "images/b.png");
  EXPECT_EQ(f.error(), "RUN/images.csv:3:2: field 'file': image file 'images/b.png' not found (looked for "
                       "RUN/images/b.png)");
}

TEST(RunLogErrors, ImageFileNotDecodable) {
  RunFixture f;
  write_text(f.dir / "images/a.png", "this is not a png");
  const std::string expected =
      "RUN/images.csv:2:2: field 'file': image file 'images/a.png' cannot be decoded (not a PNG or JPEG that "
      "OpenCV can read, or truncated)";
  EXPECT_EQ(f.error(), expected);
  RunLogReadOptions signature_only;
  signature_only.image_check = ImageCheck::kSignature;
  EXPECT_EQ(f.error(signature_only), expected);
  RunLogReadOptions none;
  none.image_check = ImageCheck::kNone;
  EXPECT_EQ(f.error(none), "no error");
}

TEST(RunLogErrors, TruncatedImageCaughtByDecoding) {
  RunFixture f;
  std::ifstream in(f.dir / "images/a.png", std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  write_text(f.dir / "images/a.png", bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(f.error().find("image file 'images/a.png' cannot be decoded"), std::string::npos) << f.error();
}

TEST(RunLogErrors, RaggedRow) {
  RunFixture f;
  write_text(f.dir / "images.csv", "t,file\n0,images/a.png,extra\n");
  EXPECT_EQ(f.error(), "RUN/images.csv:2: expected 2 fields as in the header, found 3");
}

TEST(RunLogErrors, BadRunYaml) {
  RunFixture f;
  write_text(f.dir / "run.yaml", "robot: [husky\n");
  EXPECT_EQ(f.error().rfind("RUN/run.yaml:", 0), 0u) << f.error();
  EXPECT_NE(f.error().find("YAML syntax error"), std::string::npos) << f.error();
}

}  // namespace
}  // namespace mepnav
