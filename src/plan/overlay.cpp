#include "mepnav/plan/overlay.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "mepnav/error.hpp"

namespace mepnav {

namespace {

const cv::Scalar kChosen(255, 60, 0);   // BGR blue
const cv::Scalar kGoal(0, 190, 0);      // green
const cv::Scalar kGrid(70, 70, 70);
const cv::Scalar kText(235, 235, 235);
constexpr int kShift = 4;  // sub-pixel bits for cv::line
constexpr double kOne = 1 << kShift;

cv::Point fixed_point(double u, double v) {
  // Far-off points (a ground point near the horizon) are clamped so that the int conversion is safe;
  // cv::line clips to the image anyway.
  auto c = [](double a) { return int(std::lround(std::clamp(a, -1e5, 1e5) * kOne)); };
  return {c(u), c(v)};
}

void segment(cv::Mat& img, const cv::Point2d& a, const cv::Point2d& b, const cv::Scalar& color, int thickness) {
  cv::line(img, fixed_point(a.x, a.y), fixed_point(b.x, b.y), color, thickness, cv::LINE_AA, kShift);
}

cv::Mat as_bgr(const cv::Mat& in) {
  if (in.empty()) return {};
  if (in.depth() != CV_8U) throw Error("overlay: the camera image must be 8-bit, got depth " + std::to_string(in.depth()));
  cv::Mat out;
  if (in.channels() == 1) cv::cvtColor(in, out, cv::COLOR_GRAY2BGR);
  else if (in.channels() == 4) cv::cvtColor(in, out, cv::COLOR_BGRA2BGR);
  else if (in.channels() == 3) out = in.clone();
  else throw Error("overlay: the camera image must have 1, 3 or 4 channels, got " + std::to_string(in.channels()));
  return out;
}

/// Sample indices ordered by weight, lightest first, so that heavy samples are drawn on top.
std::vector<int> drawing_order(const PlanPicture& p, int n) {
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  if (p.weights && p.weights->size() == n)
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return (*p.weights)[a] < (*p.weights)[b]; });
  return order;
}

cv::Scalar sample_color(const PlanPicture& p, int i, float max_weight) {
  // Red; heavier samples are brighter (w / max w from 0 to 1 -> 110 .. 255).
  double k = 1.0;
  if (p.weights && max_weight > 0) k = std::sqrt(std::max(0.0f, (*p.weights)[i]) / max_weight);
  return cv::Scalar(30, 30, 110 + 145 * k);
}

void label(cv::Mat& img, const std::string& text, cv::Point at, const cv::Scalar& color = kText) {
  cv::putText(img, text, at + cv::Point(1, 1), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 2, cv::LINE_AA);
  cv::putText(img, text, at, cv::FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv::LINE_AA);
}

}  // namespace

cv::Mat draw_plan_picture(const cv::Mat& camera_image, const PinholeCamera& camera, const PlanPicture& p,
                          int panel_height) {
  if (!p.sample_x || !p.sample_y || !p.chosen_x || !p.chosen_y) throw Error("overlay: rollouts are missing");
  if (panel_height < 64) throw Error("overlay: panel_height must be >= 64");
  const Eigen::ArrayXXf& sx = *p.sample_x;
  const Eigen::ArrayXXf& sy = *p.sample_y;
  const int n = int(sx.rows()), steps = int(sx.cols());
  const float max_weight = p.weights && p.weights->size() == n ? p.weights->maxCoeff() : 0.0f;
  const std::vector<int> order = drawing_order(p, n);
  const Eigen::Vector3d pose = p.start;

  // ---- left: camera image with the rollouts projected onto the ground plane ----
  cv::Mat image = as_bgr(camera_image);
  const int cam_w = camera.width(), cam_h = camera.height();
  const int left_w = image.empty() ? int(std::lround(double(panel_height) * cam_w / cam_h))
                                   : int(std::lround(double(panel_height) * image.cols / image.rows));
  cv::Mat left;
  if (image.empty()) left = cv::Mat(panel_height, left_w, CV_8UC3, cv::Scalar(60, 60, 60));
  else cv::resize(image, left, cv::Size(left_w, panel_height), 0, 0, cv::INTER_NEAREST);
  // Camera pixel (u, v) of a cam_w x cam_h image -> panel pixel (pixel centres at integers both ways).
  const double su = double(left_w) / cam_w, sv = double(panel_height) / cam_h;
  auto to_panel = [&](const Eigen::Vector2d& px) { return cv::Point2d((px.x() + 0.5) * su - 0.5, (px.y() + 0.5) * sv - 0.5); };
  auto project = [&](float lx, float ly, cv::Point2d& out) {
    const Eigen::Vector3d world(pose.x() + lx, pose.y() + ly, 0.0);
    Eigen::Vector2d px;
    if (!camera.project(pose, world, px)) return false;
    out = to_panel(px);
    return true;
  };
  auto draw_projected = [&](const Eigen::ArrayXXf& xs, const Eigen::ArrayXXf& ys, int row, const cv::Scalar& color,
                            int thickness) {
    cv::Point2d a, b;
    bool have_a = project(xs(row, 0), ys(row, 0), a);
    for (int t = 1; t < xs.cols(); ++t) {
      const bool have_b = project(xs(row, t), ys(row, t), b);
      if (have_a && have_b) segment(left, a, b, color, thickness);
      a = b;
      have_a = have_b;
    }
  };
  for (int i : order) draw_projected(sx, sy, i, sample_color(p, i, max_weight), 1);
  draw_projected(*p.chosen_x, *p.chosen_y, 0, kChosen, 3);
  {
    cv::Point2d g;
    const Eigen::Vector2d gl = p.goal - pose.head<2>();
    if (project(float(gl.x()), float(gl.y()), g) && g.x >= 0 && g.y >= 0 && g.x < left_w && g.y < panel_height)
      cv::drawMarker(left, cv::Point(int(g.x), int(g.y)), kGoal, cv::MARKER_CROSS, 14, 2, cv::LINE_AA);
  }
  label(left, "camera: sampled (red), chosen (blue)", {8, 18});

  // ---- right: top-down, robot frame (forward up, left to the left) ----
  const int size = panel_height;
  cv::Mat right(size, size, CV_8UC3, cv::Scalar(25, 25, 25));
  const double c = std::cos(pose.z()), s = std::sin(pose.z());
  auto robot_frame = [&](double lx, double ly) { return Eigen::Vector2d(c * lx + s * ly, -s * lx + c * ly); };
  double fwd = 1.0, lat = 0.5;
  for (int i = 0; i < n; ++i)
    for (int t = 0; t < steps; ++t) {
      const Eigen::Vector2d q = robot_frame(sx(i, t), sy(i, t));
      fwd = std::max(fwd, std::fabs(q.x()));
      lat = std::max(lat, std::fabs(q.y()));
    }
  const double scale = std::min(0.8 * size / (1.1 * fwd), 0.45 * size / (1.1 * lat));  // px per metre
  const cv::Point2d origin(0.5 * size, 0.88 * size);
  auto to_top = [&](const Eigen::Vector2d& q) { return cv::Point2d(origin.x - q.y() * scale, origin.y - q.x() * scale); };
  // Grid every metre (every 0.5 m when the view is small).
  const double step = (size / scale) < 4.0 ? 0.5 : 1.0;
  for (double d = -20; d <= 20; d += step) {
    const double col = origin.x - d * scale, row = origin.y - d * scale;
    if (col >= 0 && col < size) cv::line(right, cv::Point(int(col), 0), cv::Point(int(col), size - 1), kGrid, 1);
    if (row >= 0 && row < size) cv::line(right, cv::Point(0, int(row)), cv::Point(size - 1, int(row)), kGrid, 1);
  }
  // The camera's horizontal field of view.
  const double half = 0.5 * camera.hfov(), reach = 2.0 * size / scale;
  for (double sign : {-1.0, 1.0})
    segment(right, origin, to_top({reach * std::cos(half), sign * reach * std::sin(half)}), cv::Scalar(110, 110, 110), 1);
  auto draw_top = [&](const Eigen::ArrayXXf& xs, const Eigen::ArrayXXf& ys, int row, const cv::Scalar& color,
                      int thickness) {
    for (int t = 1; t < xs.cols(); ++t)
      segment(right, to_top(robot_frame(xs(row, t - 1), ys(row, t - 1))), to_top(robot_frame(xs(row, t), ys(row, t))),
              color, thickness);
  };
  for (int i : order) draw_top(sx, sy, i, sample_color(p, i, max_weight), 1);
  draw_top(*p.chosen_x, *p.chosen_y, 0, kChosen, 3);
  // Robot: a triangle pointing forward, 0.3 m long.
  {
    const double l = std::clamp(0.3 * scale, 6.0, 16.0);
    std::vector<cv::Point> tri{cv::Point(int(origin.x), int(origin.y - l)), cv::Point(int(origin.x - 0.5 * l), int(origin.y + 0.4 * l)),
                               cv::Point(int(origin.x + 0.5 * l), int(origin.y + 0.4 * l))};
    cv::fillConvexPoly(right, tri, cv::Scalar(230, 230, 230), cv::LINE_AA);
  }
  // Goal: inside the panel as a circle; outside, on the border in its direction.
  {
    const Eigen::Vector2d g = robot_frame(p.goal.x() - pose.x(), p.goal.y() - pose.y());
    cv::Point2d gp = to_top(g);
    const bool inside = gp.x >= 4 && gp.y >= 4 && gp.x < size - 4 && gp.y < size - 4;
    if (!inside) {
      const cv::Point2d d = gp - origin;
      double k = 1.0;
      if (d.x > 0) k = std::min(k, (size - 8 - origin.x) / d.x);
      if (d.x < 0) k = std::min(k, (8 - origin.x) / d.x);
      if (d.y > 0) k = std::min(k, (size - 8 - origin.y) / d.y);
      if (d.y < 0) k = std::min(k, (8 - origin.y) / d.y);
      gp = origin + d * k;
    }
    cv::circle(right, cv::Point(int(gp.x), int(gp.y)), inside ? 7 : 5, kGoal, inside ? 2 : -1, cv::LINE_AA);
  }
  label(right, "top-down, robot frame, " + std::string(step < 1.0 ? "0.5 m" : "1 m") + " grid", {8, 18});
  label(right, "goal", {8, size - 10}, kGoal);

  cv::Mat out(panel_height, left_w + 4 + size, CV_8UC3, cv::Scalar(255, 255, 255));
  left.copyTo(out(cv::Rect(0, 0, left_w, panel_height)));
  right.copyTo(out(cv::Rect(left_w + 4, 0, size, panel_height)));
  return out;
}

}  // namespace mepnav
