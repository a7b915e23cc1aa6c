// The simulator's RGB camera: a ray caster over the world (docs/simulator.md, "Camera"). For every
// pixel the ray of PinholeCamera::ray() is intersected with
//   - the ground plane z = 0, coloured and textured by the terrain type under the hit point
//     (procedural hashed noise keyed on world position, so texture sticks to the ground as the robot moves);
//   - the tall-grass volume: drivable patches with a height (tall_grass, 0.6 m) are a textured slab
//     with vertical blade streaks, found by a ray march that strides through open ground using the
//     world's distance-to-grass raster; the first 0.3 m in front of the lens are skipped (the grass
//     the robot is pushing through);
//   - obstacles: vertical cylinders of their height with a top cap, textured by type (blotchy dark
//     shrub foliage, vertical bark, speckled rock) and Lambert-lit;
//   - otherwise sky (a gradient), with distance haze everywhere.
// Speed: obstacles are culled to the view range and field of view once per frame and bucketed per
// image column (by the azimuth range of each column's rays), so a pixel tests only the few
// cylinders that can cover its column; rays are precomputed in the robot frame; nothing is
// allocated per pixel or, after the first frame, per frame.
// Seeded variation: the seed picks the light direction and brightness, a colour jitter per terrain
// type, and the texture hash salt. Same world, pose and seed -> the same image, bit for bit.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

#include "mepnav/camera.hpp"
#include "mepnav/config.hpp"
#include "mepnav/sim/world.hpp"

namespace cv { class Mat; }

namespace mepnav::sim {

class Renderer {
 public:
  /// The world must outlive the renderer. view_range (m): obstacles farther than this are not drawn.
  Renderer(const World& world, const CameraOptions& camera, std::uint64_t seed, double view_range = 40.0);

  /// Renders what the camera sees from the robot pose (x, y, yaw) into out: CV_8UC3, BGR (as
  /// cv::imread returns), camera.image_height rows x image_width columns. out is (re)allocated
  /// only if its size or type differs. A pose with a NaN or Inf gives a black image.
  void render(const Eigen::Vector3d& pose, cv::Mat& out);

  const PinholeCamera& camera() const { return camera_; }
  /// Indices into World::obstacles() of the obstacles the last render() drew in at least one pixel
  /// (the first surface along the pixel's ray: an obstacle behind another, or inside tall grass
  /// below its top, is not drawn), ascending; empty before the first frame. What the frame shows of
  /// the rigid obstacles, for the view-limited oracle (sim.oracle_view).
  const std::vector<int>& drawn_obstacles() const { return drawn_; }

 private:
  struct Candidate {  // one visible obstacle, relative to the camera position
    float cx, cy, r, height;
    int type;
    std::uint32_t salt;
    int index;  // into World::obstacles()
  };
  void shade_ground(float gx, float gy, float t, float* rgb) const;

  const World& world_;
  PinholeCamera camera_;
  double view_range_;
  int width_, height_;
  // Per-pixel unit ray in the robot frame, row-major (row * width + column).
  std::vector<float> ray_x_, ray_y_, ray_z_;
  // Per-column azimuth range (robot frame, radians) of the column's rays.
  std::vector<float> col_az_min_, col_az_max_;
  // Per-frame scratch: candidates, and per column the indices of candidates covering it.
  std::vector<Candidate> candidates_;
  std::vector<std::vector<int>> columns_;
  std::vector<std::uint8_t> candidate_drawn_;  // per candidate: drawn in some pixel of this frame
  std::vector<int> drawn_;                     // drawn_obstacles()
  // Seeded looks.
  std::vector<std::array<float, 3>> type_color_;  // RGB per terrain type
  float light_[3];                                  // unit direction towards the light (world)
  float brightness_;
  float sky_horizon_[3], sky_zenith_[3];
  std::uint32_t salt_;
};

}  // namespace mepnav::sim
