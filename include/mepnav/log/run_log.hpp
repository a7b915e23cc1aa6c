// One recorded run of a robot (or of the simulator): odometry, commands and camera images, each a
// time-stamped stream in its own CSV file inside one run directory (docs/data-format.md).
//
//   RUN_DIR/odometry.csv   t,x,y,yaw    s; m; m; rad, world frame (REP-103: yaw counter-clockwise)
//   RUN_DIR/commands.csv   t,v,omega    s; commanded forward speed m/s; commanded yaw rate rad/s
//   RUN_DIR/images.csv     t,file       s; image path relative to RUN_DIR (PNG or JPEG)
//   RUN_DIR/run.yaml       optional: robot, camera intrinsics and mounting, notes (free YAML);
//                          time_unit: s|ms|us|ns, the unit of every t column (else detected)
//
// t may be seconds, milliseconds, microseconds or nanoseconds, relative or since 1970 (epoch times
// as ROS exports them): read_run_log converts it to seconds and subtracts a whole-second offset from
// epoch times (RunLogTime), so every stream in memory is in seconds since that offset.
//
// The streams are stored as structures of arrays (one std::vector per column, index i = row i of
// the file, in time order) because the labeler sweeps them column by column.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace mepnav {

/// odometry.csv: the realized pose x-hat (paper Eq. 1). Element i of every vector is one row.
struct OdometryStream {
  std::vector<double> t;    ///< s, strictly increasing
  std::vector<double> x;    ///< m, world frame
  std::vector<double> y;    ///< m, world frame
  std::vector<double> yaw;  ///< rad, counter-clockwise; any branch (the labeler unwraps it)

  std::size_t size() const { return t.size(); }
  void push_back(double t_, double x_, double y_, double yaw_) {
    t.push_back(t_); x.push_back(x_); y.push_back(y_); yaw.push_back(yaw_);
  }
};

/// commands.csv: the commanded actions u = (v, omega) as sent to the robot.
struct CommandStream {
  std::vector<double> t;      ///< s, strictly increasing
  std::vector<double> v;      ///< m/s, commanded forward speed
  std::vector<double> omega;  ///< rad/s, commanded yaw rate (counter-clockwise positive)

  std::size_t size() const { return t.size(); }
  void push_back(double t_, double v_, double omega_) {
    t.push_back(t_); v.push_back(v_); omega.push_back(omega_);
  }
};

/// images.csv: camera frames. Files are NOT loaded into memory; read_run_log checks them.
struct ImageStream {
  std::vector<double> t;          ///< s, strictly increasing
  std::vector<std::string> file;  ///< path relative to the run directory, e.g. "images/000123.png"

  std::size_t size() const { return t.size(); }
  void push_back(double t_, std::string file_) {
    t.push_back(t_); file.push_back(std::move(file_));
  }
};

/// Rows that read_run_log dropped (only with DuplicateTimestamps::kDropAndCount). Never silent:
/// the labeler copies these counts into summary.json.
struct RunLogDrops {
  std::size_t odometry_duplicates = 0;
  std::size_t command_duplicates = 0;
  std::size_t image_duplicates = 0;
  std::size_t total() const { return odometry_duplicates + command_duplicates + image_duplicates; }
};

/// The unit of the t column of odometry.csv, commands.csv and images.csv (one unit for all three).
enum class TimeUnit { kSeconds, kMilliseconds, kMicroseconds, kNanoseconds };
/// "s", "ms", "us", "ns": the words of run.yaml's time_unit.
const char* to_string(TimeUnit unit);

/// Timestamps in the files are converted to seconds and at most this far apart (earliest to latest
/// row over the three streams): 27.8 hours. A longer span is rejected before anything is resampled;
/// it is almost always a log in ms, us or ns read as seconds (docs/data-format.md, "Timestamps").
inline constexpr double kMaxRunSpanSeconds = 1e5;
/// |t| in seconds (after the time unit) from which on a timestamp is rejected, in a run log and in a
/// dataset's labels.csv alike: 1e11 s from 1970 is the year 5138. It is also where the unit detection
/// switches from seconds to milliseconds (read_run_log).
inline constexpr double kMaxTimestampSeconds = 1e11;
/// An earliest timestamp (in seconds) at least this large is taken as an absolute (epoch) time and
/// a whole-second offset is subtracted (11.6 days: no relative log starts that late).
inline constexpr double kTimeOffsetThresholdSeconds = 1e6;

/// How read_run_log turned the files' t into the seconds of the streams. The time in the files is
/// (offset_s + t) seconds for every in-memory t; the labeler writes this into summary.json.
struct RunLogTime {
  TimeUnit unit = TimeUnit::kSeconds;
  bool unit_declared = false;  ///< true: from run.yaml's time_unit; false: detected from the magnitude
  /// Whole seconds subtracted from every timestamp: floor of the earliest timestamp (in seconds)
  /// when it is >= kTimeOffsetThresholdSeconds, else 0. Whole seconds keep the sub-second phase of
  /// every stamp, and integer ms/us/ns stamps convert exactly before the subtraction.
  std::int64_t offset_s = 0;
};

/// One run, in memory.
struct RunLog {
  std::filesystem::path dir;  ///< the run directory; image files are relative to it
  OdometryStream odometry;
  CommandStream commands;
  ImageStream images;
  std::string run_yaml;       ///< the text of run.yaml, empty when the run has none
  RunLogDrops drops;          ///< what the reader dropped (all zero by default)
  RunLogTime time;            ///< the files' time unit and the offset subtracted (none by default)
};

/// What to do with a row whose timestamp equals the previous row's.
enum class DuplicateTimestamps {
  kReject,        ///< throw mepnav::Error naming the row (the default: nothing is guessed)
  kDropAndCount,  ///< keep the first row, drop the later ones, count them in RunLog::drops
};

/// How thoroughly read_run_log checks the image files listed in images.csv.
enum class ImageCheck {
  kDecode,     ///< decode every image with OpenCV (the default; catches truncated files)
  kSignature,  ///< only check that the file exists and OpenCV has a decoder for its signature
  kNone,       ///< do not touch the files (for tools that never look at images)
};

struct RunLogReadOptions {
  DuplicateTimestamps duplicates = DuplicateTimestamps::kReject;
  ImageCheck image_check = ImageCheck::kDecode;
};

/// Reads and validates RUN_DIR. Throws one mepnav::Error, naming file, line, column and field, for:
/// a missing file or column; an empty, non-numeric, NaN or Inf value; a decreasing timestamp; a
/// duplicate timestamp (unless options.duplicates says drop); a stream with no rows; an image file
/// that is missing or cannot be decoded; a run.yaml that is not valid YAML or whose time_unit is not
/// s, ms, us or ns; streams whose first timestamps read as different units; timestamps beyond
/// nanoseconds since 1970 (>= 1e20); timestamps spanning more than kMaxRunSpanSeconds. Extra columns
/// are ignored and column order is free.
///
/// Time unit: run.yaml's time_unit when present, else detected from the magnitude of each stream's
/// first timestamp |t|: < 1e11 seconds (1e11 s is the year 5138), < 1e14 ms, < 1e17 us, < 1e20 ns
/// (each is an epoch time since 1973 or later in the larger unit). A log in ms, us or ns relative
/// to its start looks like seconds and needs time_unit (it is then usually caught by the span limit).
/// Integer or plain decimal stamps (no exponent) are converted exactly to whole seconds plus a
/// fraction before the offset is subtracted: nanoseconds survive in the double.
RunLog read_run_log(const std::filesystem::path& dir, const RunLogReadOptions& options = {});

/// Checks an in-memory log the way read_run_log checks files (equal column lengths, finite values,
/// strictly increasing timestamps, non-empty streams, non-empty image names without ',' or
/// newline). Errors name the file the stream would be written to, with line = row + 2 (the header
/// is line 1), so they read like file errors. Does not look at image files.
void validate_run_log(const RunLog& log);

/// Validates log (validate_run_log) and writes odometry.csv, commands.csv, images.csv and, when
/// log.run_yaml is not empty, run.yaml into dir, each atomically (io::write_file_atomically).
/// Numbers are written in the shortest form that reads back to the same double, so a write/read
/// round trip is exact. The streams are written in seconds, with log.time.offset_s added back (t as
/// whole seconds + its fraction, so a log read with an offset writes and reads back exactly); a
/// run_yaml that declares a time_unit other than s is therefore rejected. Image files themselves are the caller's (e.g. io::write_image_atomically
/// into dir / "images" / "000123.png", listed as "images/000123.png"). Creates dir if needed.
void write_run_log(const RunLog& log, const std::filesystem::path& dir);

}  // namespace mepnav
