#include "mepnav/log/twist_import.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <yaml-cpp/yaml.h>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"

namespace mepnav {

namespace {

/// "vx" or "vx [m/s]" (any unit in brackets).
std::size_t find_column(const io::CsvTable& table, const std::string& name) {
  for (std::size_t c = 0; c < table.header().size(); ++c) {
    const std::string& h = table.header()[c];
    if (h == name) return c;
    if (h.size() > name.size() && h.compare(0, name.size(), name) == 0) {
      std::size_t i = name.size();
      while (i < h.size() && h[i] == ' ') ++i;
      if (i < h.size() && h[i] == '[' && h.back() == ']') return c;
    }
  }
  throw Error({table.path(), 1, 0, name}, "missing column (expected '" + name + "' or '" + name + " [unit]')");
}

/// The first whole second of a twist file, for a common time origin.
double first_second(const std::string& path) {
  const io::CsvTable table = io::CsvTable::read(path);
  if (table.rows() == 0) throw Error({path}, "empty stream: no data rows after the header");
  return table.number(0, table.column("sec"));
}

cv::Mat default_image(double /*t*/, std::size_t index, int width, int height) {
  // A plain image whose colour walks slowly through BGR space: distinct frames, tiny PNGs.
  const int b = static_cast<int>((index * 7) % 256), g = static_cast<int>((index * 3 + 85) % 256),
            r = static_cast<int>((255 - index * 5 % 256) % 256);
  return cv::Mat(height, width, CV_8UC3, cv::Scalar(b, g, r));
}

}  // namespace

TwistSeries read_twist_csv(const std::string& path, double time_origin) {
  const io::CsvTable table = io::CsvTable::read(path);
  const std::size_t csec = table.column("sec"), cnsec = table.column("nsec");
  const std::size_t cvx = find_column(table, "vx"), cvy = find_column(table, "vy"), cwz = find_column(table, "wz");
  if (table.rows() == 0) throw Error({path}, "empty stream: no data rows after the header");
  TwistSeries out;
  out.t.reserve(table.rows());
  out.vx.reserve(table.rows());
  out.vy.reserve(table.rows());
  out.wz.reserve(table.rows());
  for (std::size_t r = 0; r < table.rows(); ++r) {
    const double sec = table.number(r, csec);
    const double nsec = table.number(r, cnsec);
    if (!(nsec >= 0.0 && nsec < 1e9) || nsec != std::floor(nsec)) {
      throw Error({path, table.line(r), static_cast<int>(cnsec + 1), "nsec"},
                  "expected an integer in [0, 1e9), got '" + table.text(r, cnsec) + "'");
    }
    const double t = (sec - time_origin) + 1e-9 * nsec;
    if (!out.t.empty() && !(t > out.t.back())) {
      throw Error({path, table.line(r), static_cast<int>(csec + 1), "sec"},
                  std::string(t == out.t.back() ? "duplicate timestamp" : "timestamp before the previous row's") +
                      "; timestamps must be strictly increasing");
    }
    out.t.push_back(t);
    out.vx.push_back(table.number(r, cvx));
    out.vy.push_back(table.number(r, cvy));
    out.wz.push_back(table.number(r, cwz));
  }
  return out;
}

OdometryStream integrate_body_twist(const TwistSeries& twist, double x0, double y0, double yaw0) {
  OdometryStream odo;
  const std::size_t n = twist.size();
  odo.t = twist.t;
  odo.x.resize(n);
  odo.y.resize(n);
  odo.yaw.resize(n);
  if (n == 0) return odo;
  double x = x0, y = y0, yaw = yaw0;
  odo.x[0] = x;
  odo.y[0] = y;
  odo.yaw[0] = yaw;
  for (std::size_t i = 0; i + 1 < n; ++i) {
    const double dt = twist.t[i + 1] - twist.t[i];
    const double vx = 0.5 * (twist.vx[i] + twist.vx[i + 1]);
    const double vy = 0.5 * (twist.vy[i] + twist.vy[i + 1]);
    const double wz = 0.5 * (twist.wz[i] + twist.wz[i + 1]);
    const double theta = wz * dt;
    // V(theta) = [[sin t / t, -(1 - cos t) / t], [(1 - cos t) / t, sin t / t]]; series near 0.
    double a, b;  // a = sin(t)/t, b = (1 - cos t)/t
    if (std::abs(theta) < 1e-6) {
      a = 1.0 - theta * theta / 6.0;
      b = 0.5 * theta;
    } else {
      a = std::sin(theta) / theta;
      b = (1.0 - std::cos(theta)) / theta;
    }
    const double bx = (a * vx - b * vy) * dt;  // body-frame displacement
    const double by = (b * vx + a * vy) * dt;
    const double c = std::cos(yaw), s = std::sin(yaw);
    x += c * bx - s * by;
    y += s * bx + c * by;
    yaw += theta;
    odo.x[i + 1] = x;
    odo.y[i + 1] = y;
    odo.yaw[i + 1] = yaw;
  }
  return odo;
}

RunLog import_twist_run(const std::string& commanded_csv, const std::string& measured_csv,
                        const std::filesystem::path& run_dir, const TwistImportOptions& options) {
  const double origin =
      options.relative_time ? std::min(first_second(commanded_csv), first_second(measured_csv)) : 0.0;
  const TwistSeries commanded = read_twist_csv(commanded_csv, origin);
  const TwistSeries measured = read_twist_csv(measured_csv, origin);

  RunLog log;
  log.dir = run_dir;
  log.commands.t = commanded.t;
  log.commands.v = commanded.vx;
  log.commands.omega = commanded.wz;
  log.odometry = integrate_body_twist(measured);

  if (options.image_period > 0.0) {
    if (options.image_width < 1 || options.image_height < 1) {
      throw Error("twist import: image_width and image_height must be >= 1");
    }
    const double t0 = std::max(commanded.t.front(), measured.t.front());
    const double t1 = std::min(commanded.t.back(), measured.t.back());
    for (std::size_t i = 0;; ++i) {
      const double t = t0 + static_cast<double>(i) * options.image_period;
      if (t > t1) break;
      char name[32];
      std::snprintf(name, sizeof name, "%06zu.png", i);
      const std::string file = options.image_folder.empty() ? std::string(name) : options.image_folder + "/" + name;
      const cv::Mat image = options.image_generator
                                ? options.image_generator(t, i)
                                : default_image(t, i, options.image_width, options.image_height);
      io::write_image_atomically(run_dir / file, image);
      log.images.push_back(t, file);
    }
  }
  {
    YAML::Emitter yaml;
    yaml << YAML::Comment("Imported by mepnav::import_twist_run: odometry integrated from the measured body "
                          "twist (trapezoidal twist, SE(2) exponential), commands = commanded (vx, wz), "
                          "synthetic images.")
         << YAML::BeginMap << YAML::Key << "source" << YAML::Value << YAML::BeginMap << YAML::Key << "commanded"
         << YAML::Value << commanded_csv << YAML::Key << "measured" << YAML::Value << measured_csv << YAML::EndMap
         << YAML::Key << "time_origin" << YAML::Value << io::format_double(origin) << YAML::EndMap;
    log.run_yaml = std::string(yaml.c_str()) + "\n";
  }
  if (options.write_log && !log.images.t.empty()) write_run_log(log, run_dir);
  return log;
}

}  // namespace mepnav
