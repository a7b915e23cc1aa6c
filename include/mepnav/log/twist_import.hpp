// Building a run log from twist recordings: a commanded-twist CSV and a measured-twist CSV in the
// ROS-export format of ../shared/data/anymal-twist (header "#sec,nsec,vx [m/s],vy [m/s],vz [m/s],
// wx [rad/s],wy [rad/s],wz [rad/s]", body frame, ~400 Hz). Such recordings have no pose and no
// images, so the pose is integrated from the measured planar twist and the images are synthetic.
// docs/data-format.md, "Importing twist recordings".
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "mepnav/log/run_log.hpp"

namespace cv { class Mat; }

namespace mepnav {

/// The planar part of a twist recording. Element i of every vector is data row i, in time order.
struct TwistSeries {
  std::vector<double> t;   ///< s: sec + 1e-9 nsec, minus TwistImportOptions::time_origin
  std::vector<double> vx;  ///< m/s, body frame forward
  std::vector<double> vy;  ///< m/s, body frame left
  std::vector<double> wz;  ///< rad/s, yaw rate (counter-clockwise positive)
  std::size_t size() const { return t.size(); }
};

/// Reads a twist CSV. Columns are found by name: `sec`, `nsec` (the header's leading '#' is
/// ignored), and `vx`, `vy`, `wz`, each either exactly so or followed by a unit in brackets
/// ("vx [m/s]"); other columns are ignored. Throws mepnav::Error naming file, line and column for
/// a missing file or column, a non-numeric or non-finite value, nsec outside [0, 1e9), an empty
/// file, or a timestamp that does not strictly increase. `time_origin` (whole seconds) is
/// subtracted from sec before the nanoseconds are added, so no precision is lost.
TwistSeries read_twist_csv(const std::string& path, double time_origin = 0.0);

/// Integrates a body-frame planar twist into world-frame poses starting at (x0, y0, yaw0) at
/// twist.t[0]. Between samples i and i+1 the twist is taken as the mean of the two samples
/// (trapezoidal rule) and applied exactly as a constant twist on SE(2) (the group exponential:
/// translation V(theta) (vx, vy) dt rotated by the heading at sample i, theta = wz dt). Returns one
/// pose per twist sample, yaw continuous (not wrapped).
OdometryStream integrate_body_twist(const TwistSeries& twist, double x0 = 0.0, double y0 = 0.0,
                                    double yaw0 = 0.0);

/// Makes the synthetic image for frame `index` at time `t` (BGR, CV_8UC3).
using ImageGenerator = std::function<cv::Mat(double t, std::size_t index)>;

struct TwistImportOptions {
  /// Subtract the earliest whole second of the two files from every timestamp (t starts near 0).
  bool relative_time = true;
  /// s between synthetic images; <= 0 writes no images (images.csv is then not writable: the
  /// import returns the log without writing it, see write_log).
  double image_period = 0.1;
  int image_width = 32;
  int image_height = 24;
  /// Empty: a plain image whose colour changes with the frame index (deterministic).
  ImageGenerator image_generator;
  /// Folder for the images, relative to the run directory.
  std::string image_folder = "images";
  /// Write odometry.csv, commands.csv and images.csv with write_run_log.
  bool write_log = true;
};

/// Turns the two twist files into the run directory run_dir:
///   commands  = commanded (vx, wz) at the commanded file's timestamps (vy of the command is not
///               representable in the Dubins model and is ignored);
///   odometry  = integrate_body_twist(measured) from the origin at the first measured time;
///   images    = one synthetic PNG every image_period seconds over the time range covered by both
///               files, written to run_dir/image_folder/NNNNNN.png.
/// Returns the RunLog (dir = run_dir) and, with write_log, writes it there with write_run_log.
RunLog import_twist_run(const std::string& commanded_csv, const std::string& measured_csv,
                        const std::filesystem::path& run_dir, const TwistImportOptions& options = {});

}  // namespace mepnav
