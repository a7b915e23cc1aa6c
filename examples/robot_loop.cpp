// The loop a robot stack runs, against a toy simulated robot: a Dubins car with actuation noise,
// a 10 Hz camera producing synthetic images, and a 10 Hz control loop calling Navigator::command.
// The camera drops out for a second half-way, and the Navigator stops the robot until the image
// history is complete again. Links the installed package and finishes in seconds.
//
//   robot_loop [weights.safetensors]   (default: a randomly initialised network of the default shape,
//                                       which shows the wiring; a trained one comes from mepnav-train)
#include <mepnav/config.hpp>
#include <mepnav/model/dubins.hpp>
#include <mepnav/nn/model_error_net.hpp>
#include <mepnav/plan/navigator.hpp>

#include <opencv2/core.hpp>

#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <random>

namespace {

/// A synthetic camera frame: sky above a horizon that tilts with the yaw rate, ground colour varying
/// with position, so consecutive frames differ as a real camera's would.
cv::Mat render(const Eigen::Vector3d& pose, double yaw_rate) {
  cv::Mat img(96, 128, CV_8UC3);
  const double tilt = 0.15 * yaw_rate;
  const int g = 110 + int(40 * std::sin(0.7 * pose.x())), b = 60 + int(30 * std::cos(0.9 * pose.y()));
  for (int r = 0; r < img.rows; ++r)
    for (int c = 0; c < img.cols; ++c) {
      const bool sky = r < 40 + tilt * (c - 64);
      img.at<cv::Vec3b>(r, c) = sky ? cv::Vec3b(230, 190, 140) : cv::Vec3b(uchar(b), uchar(g), uchar(70));
    }
  return img;
}

}  // namespace

int main(int argc, char** argv) {
  const mepnav::Config config;  // the paper's settings; mepnav::load_config("mepnav.yaml") reads a file

  std::unique_ptr<mepnav::ErrorPredictor> predictor;
  if (argc > 1) {
    predictor = mepnav::load_error_predictor(argv[1], config);
  } else {
    auto net = std::make_shared<mepnav::nn::ModelErrorNet<float>>(mepnav::nn::NetworkShape::from_config(config));
    net->initialize(1);
    predictor = std::make_unique<mepnav::nn::ModelErrorPredictor>(net);
  }
  mepnav::Navigator nav(config, std::move(predictor));

  const mepnav::DubinsModeld robot(config.model);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 0.05);
  Eigen::Vector3d pose(0, 0, 0.3);
  const Eigen::Vector2d goal(6.0, 2.5);
  Eigen::Vector2d applied(0, 0);
  std::map<mepnav::NavStatus, int> statuses;

  const double dt = config.model.dt;
  double t = 0;
  // The camera has been running for a while before the robot starts.
  for (int k = 12; k >= 1; --k) nav.push_image(-k * dt, render(pose, 0));
  int step = 0;
  bool reached = false;
  for (; step < 600 && !reached; ++step, t += dt) {
    const bool camera_out = t > 3.0 && t < 4.0;  // a dropped USB camera
    if (!camera_out) nav.push_image(t, render(pose, applied.y()));
    const mepnav::NavCommand c = nav.command(t, pose, goal);
    ++statuses[c.status];
    if (c.status == mepnav::NavStatus::kGoalReached) reached = true;
    // The toy robot: the canonical model with noisy actuation.
    applied = Eigen::Vector2d(c.v, c.omega);
    Eigen::Vector2d realized = applied;
    if (c.v > 0) realized += Eigen::Vector2d(noise(rng), noise(rng));
    pose = robot.step(pose, realized);
  }
  std::printf("robot_loop: %s after %d steps (%.1f s) at (%.2f, %.2f)\n", reached ? "goal reached" : "goal NOT reached",
              step, t, pose.x(), pose.y());
  for (const auto& [status, count] : statuses) std::printf("  %-20s %d\n", mepnav::to_string(status).c_str(), count);
  // The camera gap must have produced stops, and the robot must have resumed and arrived.
  const bool stopped_for_camera = statuses.count(mepnav::NavStatus::kStaleImages) + statuses.count(mepnav::NavStatus::kIncompleteHistory) > 0;
  return reached && stopped_for_camera ? 0 : 1;
}
