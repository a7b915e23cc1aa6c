#include "mepnav/log/run_log.hpp"

#include "mepnav/io/yaml.hpp"

#include <charconv>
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

/// Reads the timestamps of a table and decides which rows to keep: every timestamp must be finite
/// and strictly larger than the previous kept one; an equal one is a duplicate (rejected, or
/// dropped and counted). Returns the kept row indices.
std::vector<std::size_t> check_times(const io::CsvTable& table, std::size_t t_col, DuplicateTimestamps policy,
                                     std::size_t& duplicates, std::vector<double>& times) {
  std::vector<std::size_t> keep;
  keep.reserve(table.rows());
  times.clear();
  times.reserve(table.rows());
  double previous = 0.0;
  int previous_line = 0;
  for (std::size_t r = 0; r < table.rows(); ++r) {
    const double t = table.number(r, t_col);
    if (!times.empty()) {
      const SourceLocation where{table.path(), table.line(r), static_cast<int>(t_col + 1), table.header()[t_col]};
      if (t < previous) {
        throw Error(where, "timestamp " + io::format_double(t) + " is before the previous row's " +
                               io::format_double(previous) + " (line " + std::to_string(previous_line) +
                               "); timestamps must increase");
      }
      if (t == previous) {
        if (policy == DuplicateTimestamps::kReject) {
          throw Error(where, "duplicate timestamp " + io::format_double(t) + " (same as line " +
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

RunLog read_run_log(const fs::path& dir, const RunLogReadOptions& options) {
  RunLog log;
  log.dir = dir;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error({dir.string()}, "run directory not found (or not a directory)");

  {
    const io::CsvTable table = read_table(dir, kOdometryFile);
    const std::size_t ct = table.column("t"), cx = table.column("x"), cy = table.column("y"),
                      cyaw = table.column("yaw");
    require_rows(table);
    const auto rows = check_times(table, ct, options.duplicates, log.drops.odometry_duplicates, log.odometry.t);
    log.odometry.x = column_at(table, cx, rows);
    log.odometry.y = column_at(table, cy, rows);
    log.odometry.yaw = column_at(table, cyaw, rows);
  }
  {
    const io::CsvTable table = read_table(dir, kCommandsFile);
    const std::size_t ct = table.column("t"), cv_ = table.column("v"), cw = table.column("omega");
    require_rows(table);
    const auto rows = check_times(table, ct, options.duplicates, log.drops.command_duplicates, log.commands.t);
    log.commands.v = column_at(table, cv_, rows);
    log.commands.omega = column_at(table, cw, rows);
  }
  {
    const io::CsvTable table = read_table(dir, kImagesFile);
    const std::size_t ct = table.column("t"), cf = table.column("file");
    require_rows(table);
    const auto rows = check_times(table, ct, options.duplicates, log.drops.image_duplicates, log.images.t);
    log.images.file.reserve(rows.size());
    for (std::size_t r : rows) {
      check_image(dir, table, r, cf, options.image_check);
      log.images.file.push_back(table.text(r, cf));
    }
  }

  const fs::path yaml_path = dir / kRunYamlFile;
  if (fs::exists(yaml_path, ec)) {
    std::ifstream in(yaml_path, std::ios::binary);
    if (!in) throw Error({yaml_path.string()}, "cannot open file (unreadable)");
    std::ostringstream text;
    text << in.rdbuf();
    log.run_yaml = text.str();
    (void)io::load_yaml(log.run_yaml, yaml_path.string());  // syntax check only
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

  io::write_file_atomically(dir / kOdometryFile, [&](std::ostream& out) {
    out << "t,x,y,yaw\n";
    const auto& s = log.odometry;
    for (std::size_t i = 0; i < s.size(); ++i) {
      out << io::format_double(s.t[i]) << ',' << io::format_double(s.x[i]) << ',' << io::format_double(s.y[i]) << ','
          << io::format_double(s.yaw[i]) << '\n';
    }
  });
  io::write_file_atomically(dir / kCommandsFile, [&](std::ostream& out) {
    out << "t,v,omega\n";
    const auto& s = log.commands;
    for (std::size_t i = 0; i < s.size(); ++i) {
      out << io::format_double(s.t[i]) << ',' << io::format_double(s.v[i]) << ',' << io::format_double(s.omega[i]) << '\n';
    }
  });
  io::write_file_atomically(dir / kImagesFile, [&](std::ostream& out) {
    out << "t,file\n";
    const auto& s = log.images;
    for (std::size_t i = 0; i < s.size(); ++i) out << io::format_double(s.t[i]) << ',' << s.file[i] << '\n';
  });
  if (!log.run_yaml.empty()) io::write_file_atomically(dir / kRunYamlFile, log.run_yaml);
}

}  // namespace mepnav
