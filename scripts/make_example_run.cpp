// Writes the small example run the repo ships in examples/data/example_run (docs/data-format.md):
//   make_example_run OUT_DIR
// 12 s of a robot driving through a patch of "tall grass" that halves its speed, with odometry at
// 50 Hz, commands at 20 Hz and 32 x 24 PNG images at 10 Hz, on clocks that are offset from each
// other (as real sensors are), so that labeling it exercises resampling and image association.
// Deterministic: no random numbers, only closed-form signals; same output on every run.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/log/run_log.hpp"

namespace {

constexpr double kDuration = 12.0;                       // s
constexpr double kPatchX = 4.0, kPatchY = 0.8, kPatchR = 1.2;  // m, the slow patch (a disc)

struct Command {
  double v, omega;
};
Command command_at(double t) { return {0.6 + 0.2 * std::sin(0.5 * t), 0.3 * std::sin(0.4 * t)}; }

bool in_patch(double x, double y) { return std::hypot(x - kPatchX, y - kPatchY) < kPatchR; }

/// A tiny camera picture: sky over green ground, with the patch drawn as a dark blob whose size
/// and position follow its bearing and distance from the robot.
cv::Mat render(double x, double y, double yaw) {
  cv::Mat image(24, 32, CV_8UC3, cv::Scalar(60, 150, 60));                  // ground (BGR)
  cv::rectangle(image, cv::Point(0, 0), cv::Point(31, 9), cv::Scalar(220, 180, 120), cv::FILLED);  // sky
  const double dx = kPatchX - x, dy = kPatchY - y;
  const double c = std::cos(yaw), s = std::sin(yaw);
  const double forward = c * dx + s * dy, left = -s * dx + c * dy;
  if (forward > 0.2) {
    const double u = 16.0 - 16.0 * (left / forward) / std::tan(0.6);  // ~69 degree field of view
    const int radius = static_cast<int>(std::lround(std::min(10.0, 2.0 + 12.0 / forward)));
    cv::circle(image, cv::Point(static_cast<int>(std::lround(u)), 16), radius, cv::Scalar(20, 60, 30), cv::FILLED);
  }
  return image;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: make_example_run OUT_DIR\n";
    return 2;
  }
  const std::filesystem::path out = argv[1];
  try {
    mepnav::RunLog log;
    log.run_yaml =
        "# Synthetic example run written by scripts/make_example_run.cpp (deterministic).\n"
        "robot: example differential-drive robot\n"
        "notes: >-\n"
        "  12 s; odometry 50 Hz, commands 20 Hz, images 10 Hz (32 x 24 PNG) on offset clocks; a disc of\n"
        "  radius 1.2 m at (4.0, 0.8) halves the realized speed and adds yaw wobble.\n"
        "camera: {width: 32, height: 24, hfov_deg: 69}\n";

    // Commands at 20 Hz from t = 0.
    for (int i = 0; 0.05 * i <= kDuration + 1e-9; ++i) {
      const double t = 0.05 * i;
      const Command u = command_at(t);
      log.commands.push_back(t, u.v, u.omega);
    }
    // The "real" robot, integrated at 1 ms with the last command held (zero-order hold, as a
    // motor controller does); odometry sampled at 50 Hz starting 5 ms after the first command.
    double x = 0.0, y = 0.0, yaw = 0.0;
    const double step = 0.001;
    int next_odometry = 0, next_image = 0;
    for (int i = 0; i * step <= kDuration + 1e-9; ++i) {
      const double t = i * step;
      const double odometry_time = 0.005 + 0.02 * next_odometry;
      if (t + 1e-9 >= odometry_time && odometry_time <= kDuration) {
        log.odometry.push_back(odometry_time, x, y, yaw);
        ++next_odometry;
      }
      const double image_time = 0.02 + 0.1 * next_image;
      if (t + 1e-9 >= image_time && image_time <= kDuration) {
        char name[32];
        std::snprintf(name, sizeof name, "images/%04d.png", next_image);
        mepnav::io::write_image_atomically(out / name, render(x, y, yaw));
        log.images.push_back(image_time, name);
        ++next_image;
      }
      const Command u = command_at(0.05 * std::floor(t / 0.05 + 1e-9));
      const bool slow = in_patch(x, y);
      const double v = u.v * (slow ? 0.5 : 1.0);
      const double omega = u.omega + (slow ? 0.25 * std::sin(9.0 * t) : 0.0);
      x += step * v * std::cos(yaw);
      y += step * v * std::sin(yaw);
      yaw += step * omega;
    }
    mepnav::write_run_log(log, out);
    std::cerr << "make_example_run: wrote " << log.odometry.size() << " odometry rows, " << log.commands.size()
              << " commands, " << log.images.size() << " images to " << out.string() << "\n";
  } catch (const mepnav::Error& e) {
    std::cerr << "make_example_run: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
