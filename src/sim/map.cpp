#include "mepnav/sim/map.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>

namespace mepnav::sim {

int MapFrame::width() const { return static_cast<int>(std::ceil(bounds.width() * scale)) + 2 * margin; }
int MapFrame::height() const { return static_cast<int>(std::ceil(bounds.height() * scale)) + 2 * margin; }

cv::Point MapFrame::to_pixel(const Eigen::Vector2d& p) const {
  return {static_cast<int>(std::lround(margin + (p.x() - bounds.xmin) * scale)),
          static_cast<int>(std::lround(margin + (bounds.ymax - p.y()) * scale))};
}

namespace {
cv::Scalar bgr(const std::array<double, 3>& rgb, double f = 1.0) {
  return cv::Scalar(std::min(255.0, rgb[2] * f), std::min(255.0, rgb[1] * f), std::min(255.0, rgb[0] * f));
}
}  // namespace

cv::Mat render_map(const World& world, double scale, MapFrame* frame_out) {
  MapFrame frame;
  frame.bounds = world.bounds();
  // Keep pictures of big worlds to a sensible size.
  frame.scale = std::min(scale, 4000.0 / std::max(world.bounds().width(), world.bounds().height()));
  cv::Mat map(frame.height(), frame.width(), CV_8UC3, cv::Scalar(255, 255, 255));
  const auto& types = world.types();
  cv::rectangle(map, frame.to_pixel({frame.bounds.xmin, frame.bounds.ymax}), frame.to_pixel({frame.bounds.xmax, frame.bounds.ymin}),
                bgr(types[0].color), cv::FILLED);
  for (const auto& p : world.patches()) {
    const cv::Scalar colour = bgr(types[static_cast<std::size_t>(p.type)].color);
    if (p.is_circle) {
      cv::circle(map, frame.to_pixel(p.center), static_cast<int>(std::lround(p.radius * frame.scale)), colour, cv::FILLED, cv::LINE_AA);
    } else {
      std::vector<cv::Point> pts;
      for (const auto& v : p.polygon) pts.push_back(frame.to_pixel(v));
      cv::fillPoly(map, std::vector<std::vector<cv::Point>>{pts}, colour, cv::LINE_AA);
    }
  }
  for (const auto& o : world.obstacles()) {
    const int r = std::max(1, static_cast<int>(std::lround(o.radius * frame.scale)));
    cv::circle(map, frame.to_pixel(o.center), r, bgr(types[static_cast<std::size_t>(o.type)].color, 0.8), cv::FILLED, cv::LINE_AA);
    cv::circle(map, frame.to_pixel(o.center), r, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
  }
  const cv::Scalar region_colours[] = {{200, 80, 0}, {0, 0, 200}, {160, 0, 160}, {0, 140, 140}};
  int k = 0;
  for (const auto& [name, r] : world.regions()) {
    const cv::Scalar c = region_colours[k++ % 4];
    cv::rectangle(map, frame.to_pixel({r.xmin, r.ymax}), frame.to_pixel({r.xmax, r.ymin}), c, 2, cv::LINE_AA);
    cv::putText(map, name, frame.to_pixel({r.xmin, r.ymax}) + cv::Point(4, 16), cv::FONT_HERSHEY_SIMPLEX, 0.5, c, 1, cv::LINE_AA);
  }
  // Start pose: a triangle pointing along the start yaw.
  const Eigen::Vector3d s = world.start();
  const Eigen::Vector2d dir(std::cos(s(2)), std::sin(s(2))), left(-dir.y(), dir.x());
  const Eigen::Vector2d c = s.head<2>();
  std::vector<cv::Point> tri{frame.to_pixel(c + 0.9 * dir), frame.to_pixel(c - 0.5 * dir + 0.45 * left),
                             frame.to_pixel(c - 0.5 * dir - 0.45 * left)};
  cv::fillPoly(map, std::vector<std::vector<cv::Point>>{tri}, cv::Scalar(0, 0, 0), cv::LINE_AA);
  const auto waypoints = world.waypoints();
  std::vector<Eigen::Vector2d> course{c};
  course.insert(course.end(), waypoints.begin(), waypoints.end());
  if (waypoints.size()) draw_path(map, frame, course, cv::Scalar(60, 60, 60), 1);
  for (std::size_t i = 0; i < waypoints.size(); ++i) {
    const cv::Point p = frame.to_pixel(waypoints[i]);
    cv::circle(map, p, 6, cv::Scalar(0, 200, 255), cv::FILLED, cv::LINE_AA);
    cv::circle(map, p, 6, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    cv::putText(map, std::to_string(i + 1), p + cv::Point(8, -6), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  if (frame_out) *frame_out = frame;
  return map;
}

void draw_path(cv::Mat& map, const MapFrame& frame, const std::vector<Eigen::Vector2d>& points, const cv::Scalar& colour,
               int thickness) {
  for (std::size_t i = 1; i < points.size(); ++i)
    cv::line(map, frame.to_pixel(points[i - 1]), frame.to_pixel(points[i]), colour, thickness, cv::LINE_AA);
}

}  // namespace mepnav::sim
