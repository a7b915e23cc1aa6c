// Top-down pictures of a world (`mepnav-sim map`, and the trajectory plots of the experiments):
// terrain patches, obstacles as filled circles, regions as labelled rectangles, the start pose and
// the waypoints (numbered, in order).
#pragma once

#include <Eigen/Core>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "mepnav/sim/world.hpp"

namespace mepnav::sim {

/// Maps world coordinates to map pixels: x to the right, y up (north up), `scale` pixels per metre,
/// a margin of `margin` pixels around the bounds.
struct MapFrame {
  Rect bounds;
  double scale = 20.0;
  int margin = 10;
  int width() const;
  int height() const;
  /// Pixel (column, row) of a world point; rows grow downwards, so y is flipped.
  cv::Point to_pixel(const Eigen::Vector2d& p) const;
};

/// The picture (CV_8UC3, BGR). scale in pixels per metre.
cv::Mat render_map(const World& world, double scale = 20.0, MapFrame* frame = nullptr);

/// Draws a polyline of world points (e.g. a realized trajectory) onto a map made by render_map.
void draw_path(cv::Mat& map, const MapFrame& frame, const std::vector<Eigen::Vector2d>& points,
               const cv::Scalar& bgr, int thickness = 2);

}  // namespace mepnav::sim
