#include "mepnav/log/run_log.hpp"

#include "mepnav/io/yaml.hpp"

#include <charconv>
#include <cstdint>
#include <cstdlib>
#include <string_view>
#include <cmath>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <ostream>
#include <sstream>
#include <system_error>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/io/image_file.hpp"

namespace mepnav {

namespace fs = std::filesystem;

namespace {

constexpr const char* kOdometryFile = "odometry.csv";
constexpr const char* kCommandsFile = "commands.csv";
constexpr const char* kImagesFile = "images.csv";
constexpr const char* kRunYamlFile = "run.yaml";

std::string file_in(const fs::path& dir, const char* name) {
  return dir.empty() ? std::string(name) : (dir / name).string();
}

/// The files' t converted to seconds since the log's offset (RunLogTime). Plain seconds without an
/// offset are the CSV number unchanged, so such logs read exactly as they always did.
class TimeConverter {
 public:
  TimeConverter(TimeUnit unit, std::int64_t offset_s) : per_second_(ticks_per_second(unit)), offset_s_(offset_s) {}

  static std::int64_t ticks_per_second(TimeUnit unit) {
    switch (unit) {
      case TimeUnit::kMilliseconds: return 1000;
      case TimeUnit::kMicroseconds: return 1000000;
      case TimeUnit::kNanoseconds: return 1000000000;
      case TimeUnit::kSeconds: break;
    }
    return 1;
  }

  /// The whole seconds (floor) of a stamp, for the offset.
  std::int64_t whole_seconds(const std::string& text, double value) const {
    std::int64_t ticks = 0;
    double fraction = 0.0;
    if (split(text, ticks, fraction)) return floor_div(ticks, per_second_) - (fraction < 0 && ticks % per_second_ == 0 ? 1 : 0);
    return static_cast<std::int64_t>(std::floor(value / static_cast<double>(per_second_)));
  }

  double seconds(const std::string& text, double value) const {
    if (per_second_ == 1 && offset_s_ == 0) return value;
    std::int64_t ticks = 0;
    double fraction = 0.0;
    if (split(text, ticks, fraction)) {
      // Exact integer arithmetic down to the tick, so 1.7e18 ns keeps its last nanosecond.
      const std::int64_t whole = floor_div(ticks, per_second_);
      const std::int64_t rest = ticks - whole * per_second_;
      return static_cast<double>(whole - offset_s_) + (static_cast<double>(rest) + fraction) / static_cast<double>(per_second_);
    }
    return value / static_cast<double>(per_second_) - static_cast<double>(offset_s_);
  }

 private:
  static std::int64_t floor_div(std::int64_t a, std::int64_t b) {
    const std::int64_t q = a / b;
    return (a % b != 0 && a < 0) ? q - 1 : q;
  }
  /// "[+-]digits[.digits]" whose integer part fits int64 (epoch ns have 19 digits) -> integer ticks
  /// and the fraction of a tick (same sign); false for anything else (exponents, 20+ digits), which
  /// goes through the double.
  static bool split(const std::string& raw, std::int64_t& ticks, double& fraction) {
    std::string_view text(raw);
    while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
    while (!text.empty() && (text.back() == ' ' || text.back() == '\t')) text.remove_suffix(1);
    bool negative = false;
    if (!text.empty() && (text.front() == '+' || text.front() == '-')) {
      negative = text.front() == '-';
      text.remove_prefix(1);
    }
    const auto dot = text.find('.');
    const std::string_view integer = text.substr(0, dot);
    const std::string_view decimals = dot == std::string_view::npos ? std::string_view() : text.substr(dot + 1);
    if (integer.empty() || integer.size() > 19) return false;
    for (char c : integer) if (c < '0' || c > '9') return false;
    for (char c : decimals) if (c < '0' || c > '9') return false;
    std::uint64_t magnitude = 0;  // 19 digits fit in uint64 without overflow
    for (char c : integer) magnitude = magnitude * 10 + static_cast<std::uint64_t>(c - '0');
    if (magnitude > static_cast<std::uint64_t>(INT64_MAX)) return false;
    ticks = static_cast<std::int64_t>(magnitude);
    fraction = 0.0;
    if (!decimals.empty()) fraction = std::strtod(("0." + std::string(decimals.substr(0, 40))).c_str(), nullptr);
    if (negative) {
      ticks = -ticks;
      fraction = -fraction;
    }
    return true;
  }

  std::int64_t per_second_;
  std::int64_t offset_s_;
};

/// Reads the timestamps of a table and decides which rows to keep: every timestamp must be finite
/// and strictly larger than the previous kept one; an equal one is a duplicate (rejected, or
/// dropped and counted). Returns the kept row indices. Times are compared after conversion to
/// seconds (two ns stamps 100 ns apart stay apart: the conversion is exact).
std::vector<std::size_t> check_times(const io::CsvTable& table, std::size_t t_col, DuplicateTimestamps policy,
                                     const TimeConverter& convert, std::size_t& duplicates, std::vector<double>& times) {
  std::vector<std::size_t> keep;
  keep.reserve(table.rows());
  times.clear();
  times.reserve(table.rows());
  double previous = 0.0;
  int previous_line = 0;
  std::string previous_text;
  for (std::size_t r = 0; r < table.rows(); ++r) {
    const double t = convert.seconds(table.text(r, t_col), table.number(r, t_col));
    if (!times.empty()) {
      const SourceLocation where{table.path(), table.line(r), static_cast<int>(t_col + 1), table.header()[t_col]};
      if (t < previous) {
        throw Error(where, "timestamp " + table.text(r, t_col) + " is before the previous row's " + previous_text +
                               " (line " + std::to_string(previous_line) + "); timestamps must increase");
      }
      if (t == previous) {
        if (policy == DuplicateTimestamps::kReject) {
          throw Error(where, "duplicate timestamp " + table.text(r, t_col) + " (same as line " +
                                 std::to_string(previous_line) +
                                 "); timestamps must be strictly increasing (duplicates are rejected"
                                 " unless dropping is requested)");
        }
        ++duplicates;
        continue;
      }
    }
    keep.push_back(r);
    times.push_back(t);
    previous = t;
    previous_line = table.line(r);
    previous_text = table.text(r, t_col);
  }
  return keep;
}

io::CsvTable read_table(const fs::path& dir, const char* name) {
  const std::string path = file_in(dir, name);
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error({path}, std::string("missing file: every run directory needs ") + name);
  io::CsvTable table = io::CsvTable::read(path);
  return table;
}

void require_rows(const io::CsvTable& table) {
  if (table.rows() == 0) throw Error({table.path()}, "empty stream: no data rows after the header");
}

std::vector<double> column_at(const io::CsvTable& table, std::size_t c, const std::vector<std::size_t>& rows) {
  std::vector<double> out;
  out.reserve(rows.size());
  for (std::size_t r : rows) out.push_back(table.number(r, c));
  return out;
}

/// A file name that our CSV writer and reader can carry unchanged.
const char* bad_file_name_reason(const std::string& name) {
  if (name.empty()) return "empty image file name";
  if (name.find_first_of(",\"\n\r") != std::string::npos) return "image file name contains ',', '\"' or a line break";
  if (name.front() == ' ' || name.front() == '\t' || name.back() == ' ' || name.back() == '\t')
    return "image file name starts or ends with white space";
  return nullptr;
}

void check_image(const fs::path& dir, const io::CsvTable& table, std::size_t r, std::size_t c, ImageCheck check) {
  const std::string& name = table.text(r, c);
  const SourceLocation where{table.path(), table.line(r), static_cast<int>(c + 1), table.header()[c]};
  if (const char* reason = bad_file_name_reason(name)) throw Error(where, reason);
  if (check == ImageCheck::kNone) return;
  const fs::path path = dir / name;
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    throw Error(where, "image file '" + name + "' not found (looked for " + path.string() + ")");
  }
  bool ok = false;
  std::string problem;
  try {
    if (check == ImageCheck::kSignature) {
      ok = cv::haveImageReader(path.string());
    } else {
      // Through io::read_image_file: a corrupt PNG is caught before libpng prints to stderr.
      ok = !io::read_image_file(path.string(), cv::IMREAD_UNCHANGED, problem).empty();
      if (problem.rfind("PNG", 0) != 0) problem.clear();  // only the structural finding adds anything
    }
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok) {
    throw Error(where, "image file '" + name + "' cannot be decoded (not a PNG or JPEG that OpenCV can read, or truncated)" +
                           (problem.empty() ? "" : ": " + problem));
  }
}

template <class T>
void check_length(const std::string& file, const char* field, const std::vector<T>& column, std::size_t n) {
  if (column.size() != n) {
    throw Error({file, 0, 0, field}, "column has " + std::to_string(column.size()) + " values but 't' has " +
                                         std::to_string(n));
  }
}

void check_stream_times(const std::string& file, const std::vector<double>& t) {
  if (t.empty()) throw Error({file}, "empty stream: no rows");
  for (std::size_t i = 0; i < t.size(); ++i) {
    const SourceLocation where{file, static_cast<int>(i + 2), 1, "t"};
    if (!std::isfinite(t[i])) throw Error(where, "timestamp is not finite");
    if (i > 0 && t[i] <= t[i - 1]) {
      throw Error(where, std::string(t[i] == t[i - 1] ? "duplicate timestamp " : "timestamp ") + io::format_double(t[i]) +
                             (t[i] == t[i - 1] ? "" : " is before the previous row's " + io::format_double(t[i - 1])) +
                             "; timestamps must be strictly increasing");
    }
  }
}

void check_finite(const std::string& file, const char* field, int column, const std::vector<double>& values) {
  for (std::size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) throw Error({file, static_cast<int>(i + 2), column, field}, "value is not finite");
  }
}

}  // namespace

namespace {

struct UnitWord {
  const char* word;
  TimeUnit unit;
};
constexpr UnitWord kUnitWords[] = {{"s", TimeUnit::kSeconds},
                                   {"ms", TimeUnit::kMilliseconds},
                                   {"us", TimeUnit::kMicroseconds},
                                   {"ns", TimeUnit::kNanoseconds}};

const char* unit_name(TimeUnit unit) {
  switch (unit) {
    case TimeUnit::kMilliseconds: return "milliseconds";
    case TimeUnit::kMicroseconds: return "microseconds";
    case TimeUnit::kNanoseconds: return "nanoseconds";
    case TimeUnit::kSeconds: break;
  }
  return "seconds";
}

/// run.yaml's time_unit, when the file is a mapping that has one. Throws naming its line for any
/// other value than s, ms, us, ns.
bool declared_time_unit(const YAML::Node& root, const std::string& file, TimeUnit& unit) {
  if (!root.IsMap()) return false;
  const YAML::Node node = root["time_unit"];
  if (!node) return false;
  if (node.IsScalar()) {
    for (const UnitWord& w : kUnitWords) {
      if (node.Scalar() == w.word) {
        unit = w.unit;
        return true;
      }
    }
  }
  throw Error(io::yaml_location(file, node, "time_unit"),
              "expected s, ms, us or ns, got '" + (node.IsScalar() ? node.Scalar() : std::string("a non-scalar")) + "'");
}

/// The unit a first timestamp's magnitude implies (read_run_log's header has the thresholds: each
/// unit covers epoch times from 1973 on, seconds every relative time).
bool detect_unit(double t, TimeUnit& unit) {
  const double m = std::abs(t);
  if (m < kMaxTimestampSeconds) unit = TimeUnit::kSeconds;
  else if (m < 1e14) unit = TimeUnit::kMilliseconds;
  else if (m < 1e17) unit = TimeUnit::kMicroseconds;
  else if (m < 1e20) unit = TimeUnit::kNanoseconds;
  else return false;
  return true;
}

SourceLocation t_location(const io::CsvTable& table, std::size_t r, std::size_t c) {
  return {table.path(), table.line(r), static_cast<int>(c + 1), table.header()[c]};
}

}  // namespace

const char* to_string(TimeUnit unit) {
  for (const UnitWord& w : kUnitWords)
    if (w.unit == unit) return w.word;
  return "s";
}

RunLog read_run_log(const fs::path& dir, const RunLogReadOptions& options) {
  RunLog log;
  log.dir = dir;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error({dir.string()}, "run directory not found (or not a directory)");

  // run.yaml first: its time_unit decides how every t column is read.
  const fs::path yaml_path = dir / kRunYamlFile;
  if (fs::exists(yaml_path, ec)) {
    std::ifstream in(yaml_path, std::ios::binary);
    if (!in) throw Error({yaml_path.string()}, "cannot open file (unreadable)");
    std::ostringstream text;
    text << in.rdbuf();
    log.run_yaml = text.str();
    const YAML::Node root = io::load_yaml(log.run_yaml, yaml_path.string());
    log.time.unit_declared = declared_time_unit(root, yaml_path.string(), log.time.unit);
  }

  const io::CsvTable odometry = read_table(dir, kOdometryFile);
  const std::size_t ot = odometry.column("t"), ox = odometry.column("x"), oy = odometry.column("y"),
                    oyaw = odometry.column("yaw");
  require_rows(odometry);
  const io::CsvTable commands = read_table(dir, kCommandsFile);
  const std::size_t ct = commands.column("t"), cv_ = commands.column("v"), cw = commands.column("omega");
  require_rows(commands);
  const io::CsvTable images = read_table(dir, kImagesFile);
  const std::size_t it = images.column("t"), cf = images.column("file");
  require_rows(images);

  struct Stream {
    const io::CsvTable* table;
    std::size_t t_col;
  };
  const Stream streams[] = {{&odometry, ot}, {&commands, ct}, {&images, it}};

  // The unit: declared, or detected on each stream's first row; the streams must agree, since a
  // mix (odometry in ns, commands in s) can only be an export mistake.
  if (!log.time.unit_declared) {
    for (std::size_t s = 0; s < 3; ++s) {
      const Stream& st = streams[s];
      TimeUnit unit = TimeUnit::kSeconds;
      const std::string& text = st.table->text(0, st.t_col);
      if (!detect_unit(st.table->number(0, st.t_col), unit)) {
        throw Error(t_location(*st.table, 0, st.t_col),
                    "timestamp " + text + " is too large for seconds, ms, us or ns since 1970 (limit 1e20)");
      }
      if (s == 0) {
        log.time.unit = unit;
      } else if (unit != log.time.unit) {
        const Stream& first = streams[0];
        throw Error(t_location(*st.table, 0, st.t_col),
                    "timestamp " + text + " reads as " + unit_name(unit) + " but " + first.table->path() + " line " +
                        std::to_string(first.table->line(0)) + " has " + first.table->text(0, first.t_col) + ", " +
                        unit_name(log.time.unit) + "; all streams need one unit (or set time_unit in run.yaml)");
      }
    }
  }

  // The offset: whole seconds of the earliest first stamp, when that is an absolute time.
  {
    const TimeConverter unshifted(log.time.unit, 0);
    double earliest = 0.0;
    std::int64_t earliest_whole = 0;
    for (std::size_t s = 0; s < 3; ++s) {
      const Stream& st = streams[s];
      const double t = unshifted.seconds(st.table->text(0, st.t_col), st.table->number(0, st.t_col));
      // Beyond this no unit is plausible (and the whole seconds would not fit the offset's int64),
      // e.g. time_unit: s declared for nanosecond stamps.
      if (!(std::abs(t) < kMaxTimestampSeconds)) {
        throw Error(t_location(*st.table, 0, st.t_col),
                    "timestamp " + st.table->text(0, st.t_col) + " read as " + unit_name(log.time.unit) +
                        (log.time.unit_declared ? " (run.yaml time_unit)" : " (detected)") +
                        " is more than 1e11 s from 1970 (the year 5138)");
      }
      if (s == 0 || t < earliest) {
        earliest = t;
        earliest_whole = unshifted.whole_seconds(st.table->text(0, st.t_col), st.table->number(0, st.t_col));
      }
    }
    if (std::abs(earliest) >= kTimeOffsetThresholdSeconds) log.time.offset_s = earliest_whole;
  }
  const TimeConverter convert(log.time.unit, log.time.offset_s);

  // The span, before anything is resampled: a log in ns read as seconds would otherwise ask the
  // labeler for a grid of billions of steps.
  {
    double lo = 0.0, hi = 0.0;
    std::size_t lo_s = 0, hi_s = 0;
    for (std::size_t s = 0; s < 3; ++s) {
      const Stream& st = streams[s];
      const std::size_t last = st.table->rows() - 1;
      const double first_t = convert.seconds(st.table->text(0, st.t_col), st.table->number(0, st.t_col));
      const double last_t = convert.seconds(st.table->text(last, st.t_col), st.table->number(last, st.t_col));
      if (s == 0 || first_t < lo) { lo = first_t; lo_s = s; }
      if (s == 0 || last_t > hi) { hi = last_t; hi_s = s; }
    }
    if (hi - lo > kMaxRunSpanSeconds) {
      const Stream& a = streams[lo_s];
      const Stream& b = streams[hi_s];
      const std::size_t last = b.table->rows() - 1;
      throw Error(t_location(*b.table, last, b.t_col),
                  "timestamp " + b.table->text(last, b.t_col) + " is " + io::format_double(hi - lo) + " s after " +
                      a.table->path() + " line " + std::to_string(a.table->line(0)) + " (" + a.table->text(0, a.t_col) +
                      ") with t read as " + unit_name(log.time.unit) +
                      (log.time.unit_declared ? " (run.yaml time_unit)" : " (detected)") + "; a run may span at most " +
                      std::to_string(static_cast<long long>(kMaxRunSpanSeconds)) + " s (set time_unit: s|ms|us|ns in run.yaml if the unit is wrong)");
    }
  }

  {
    const auto rows = check_times(odometry, ot, options.duplicates, convert, log.drops.odometry_duplicates, log.odometry.t);
    log.odometry.x = column_at(odometry, ox, rows);
    log.odometry.y = column_at(odometry, oy, rows);
    log.odometry.yaw = column_at(odometry, oyaw, rows);
  }
  {
    const auto rows = check_times(commands, ct, options.duplicates, convert, log.drops.command_duplicates, log.commands.t);
    log.commands.v = column_at(commands, cv_, rows);
    log.commands.omega = column_at(commands, cw, rows);
  }
  {
    const auto rows = check_times(images, it, options.duplicates, convert, log.drops.image_duplicates, log.images.t);
    log.images.file.reserve(rows.size());
    for (std::size_t r : rows) {
      check_image(dir, images, r, cf, options.image_check);
      log.images.file.push_back(images.text(r, cf));
    }
  }
  return log;
}

namespace {
void validate_streams(const RunLog& log, const fs::path& dir) {
  const std::string odometry = file_in(dir, kOdometryFile);
  const std::string commands = file_in(dir, kCommandsFile);
  const std::string images = file_in(dir, kImagesFile);

  const std::size_t no = log.odometry.t.size();
  check_length(odometry, "x", log.odometry.x, no);
  check_length(odometry, "y", log.odometry.y, no);
  check_length(odometry, "yaw", log.odometry.yaw, no);
  check_stream_times(odometry, log.odometry.t);
  check_finite(odometry, "x", 2, log.odometry.x);
  check_finite(odometry, "y", 3, log.odometry.y);
  check_finite(odometry, "yaw", 4, log.odometry.yaw);

  const std::size_t nc = log.commands.t.size();
  check_length(commands, "v", log.commands.v, nc);
  check_length(commands, "omega", log.commands.omega, nc);
  check_stream_times(commands, log.commands.t);
  check_finite(commands, "v", 2, log.commands.v);
  check_finite(commands, "omega", 3, log.commands.omega);

  check_length(images, "file", log.images.file, log.images.t.size());
  check_stream_times(images, log.images.t);
  for (std::size_t i = 0; i < log.images.file.size(); ++i) {
    if (const char* reason = bad_file_name_reason(log.images.file[i])) {
      throw Error({images, static_cast<int>(i + 2), 2, "file"}, reason);
    }
  }
}
}  // namespace

void validate_run_log(const RunLog& log) { validate_streams(log, log.dir); }

void write_run_log(const RunLog& log, const fs::path& dir) {
  validate_streams(log, dir);  // errors name the files about to be written
  if (!log.run_yaml.empty()) {
    // The streams are written in seconds; a run.yaml saying otherwise would make the written log
    // read back 1000x (or 1e9x) off. run_yaml is otherwise written verbatim (its syntax is the
    // reader's to check, as before), so text that does not parse is not an error here.
    const std::string yaml_file = file_in(dir, kRunYamlFile);
    TimeUnit unit = TimeUnit::kSeconds;
    bool declared = false;
    try {
      declared = declared_time_unit(io::load_yaml(log.run_yaml, yaml_file), yaml_file, unit);
    } catch (const Error&) {
      declared = false;
    }
    if (declared && unit != TimeUnit::kSeconds) {
      throw Error({yaml_file, 0, 0, "time_unit"}, std::string("the streams are written in seconds but run_yaml declares time_unit: ") +
                                                      to_string(unit));
    }
  }
  // With an offset, t is written as the whole seconds offset + floor(t) and the fraction t - floor(t)
  // (exact in a double) in its shortest fixed form: read_run_log splits such text exactly, so the
  // written log reads back to the same offset and bit-identical t.
  const std::int64_t offset = log.time.offset_s;
  auto time_text = [offset](double t) {
    if (offset == 0) return io::format_double(t);
    const double whole = std::floor(t);
    const double fraction = t - whole;
    std::string text = std::to_string(offset + static_cast<std::int64_t>(whole));
    if (fraction != 0.0) {
      char buffer[64];
      const auto result = std::to_chars(buffer, buffer + sizeof buffer, fraction, std::chars_format::fixed);
      text.append(buffer + 1, result.ptr);  // "0.0012345" -> ".0012345"
    }
    return text;
  };

  io::write_file_atomically(dir / kOdometryFile, [&](std::ostream& out) {
    out << "t,x,y,yaw\n";
    const auto& s = log.odometry;
    for (std::size_t i = 0; i < s.size(); ++i) {
      out << time_text(s.t[i]) << ',' << io::format_double(s.x[i]) << ',' << io::format_double(s.y[i]) << ','
          << io::format_double(s.yaw[i]) << '\n';
    }
  });
  io::write_file_atomically(dir / kCommandsFile, [&](std::ostream& out) {
    out << "t,v,omega\n";
    const auto& s = log.commands;
    for (std::size_t i = 0; i < s.size(); ++i) {
      out << time_text(s.t[i]) << ',' << io::format_double(s.v[i]) << ',' << io::format_double(s.omega[i]) << '\n';
    }
  });
  io::write_file_atomically(dir / kImagesFile, [&](std::ostream& out) {
    out << "t,file\n";
    const auto& s = log.images;
    for (std::size_t i = 0; i < s.size(); ++i) out << time_text(s.t[i]) << ',' << s.file[i] << '\n';
  });
  if (!log.run_yaml.empty()) io::write_file_atomically(dir / kRunYamlFile, log.run_yaml);
}

}  // namespace mepnav
