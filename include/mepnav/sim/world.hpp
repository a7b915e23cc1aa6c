// A simulated world: a rectangle of ground with terrain patches (tall grass, mud), vertical cylinder
// obstacles (shrubs, trees, rocks), named regions and a course of waypoints, read from a YAML world
// file (schema in docs/simulator.md). The world also answers the physics' and the renderer's
// questions: which terrain is under a point, does the robot's box touch an obstacle.
//
// Frames: the world frame of the run logs (REP-103: x, y on the ground, z up, yaw counter-clockwise).
// All lengths in metres.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace mepnav::sim {

/// One row of the terrain table: how a kind of terrain moves the robot and how it looks.
struct TerrainType {
  std::string name;
  bool rigid = false;         ///< rigid: stops the robot at contact (obstacles only); else drivable ground
  double speed_factor = 1.0;  ///< realized speed = factor * (model speed); deformable terrain slows
  double yaw_noise = 0.0;     ///< rad/s, std of extra Gaussian yaw-rate noise while on this terrain
  double slip = 0.0;          ///< [0, 1): fraction of the yaw rate lost, and lateral drift std = slip * |v| * 0.5
  double height = 0.0;        ///< m, how tall it is drawn (tall grass volume; default obstacle height)
  std::array<double, 3> color{0, 0, 0};  ///< base colour, RGB in [0, 255] (the renderer varies it)
};

/// Limits of a world file, checked while it is read and before anything is allocated for it, so that
/// a hand-edited or fuzzed file gets one clear mepnav::Error instead of a crash, a bad_alloc or a
/// minutes-long load (docs/simulator.md, "Limits of a world file").
struct WorldLimits {
  /// m: every coordinate (bounds, start, centres, vertices, regions, waypoints) and every radius.
  /// Keeps the world inside float's exact-to-centimetres range for the renderer.
  static constexpr double kMaxCoordinate = 1e6;
  static constexpr std::size_t kMaxObstacles = 10000;        ///< listed + generated
  static constexpr std::size_t kMaxPatches = 10000;          ///< listed + generated
  static constexpr std::size_t kMaxPolygonVertices = 10000;  ///< per polygon
  static constexpr std::size_t kMaxTotalVertices = 200000;   ///< over all polygons
  /// The terrain raster: cells double in size until the grid has at most this many.
  static constexpr double kMaxRasterCells = 16e6;
  /// Cell visits to rasterise all patches (each patch's bounding box in raster cells, plus rows x
  /// vertices for a polygon's scanlines): a few seconds of work at most (2e9 took 50 s).
  static constexpr double kMaxRasterWork = 2e8;
  /// The obstacle bucket grid: buckets double in size (from 2 m) until there are at most this many.
  static constexpr double kMaxBuckets = 262144;
  /// Clearance tests (against the start, the waypoints and every earlier obstacle) that one
  /// generate: entry may spend placing its obstacles by rejection.
  static constexpr double kMaxPlacementTests = 2e8;
};

/// The built-in table (docs/simulator.md): ground, tall_grass, mud (drivable), shrub, tree, rock
/// (rigid). Index order is fixed; World::types() starts as a copy with the file's overrides applied.
const std::vector<TerrainType>& builtin_terrain_types();

/// A ground patch: a circle or a polygon of one drivable terrain type. Later patches lie on top.
struct TerrainPatch {
  int type = 0;                        ///< index into World::types()
  bool is_circle = true;
  Eigen::Vector2d center{0, 0};        ///< circle
  double radius = 0;                   ///< circle
  std::vector<Eigen::Vector2d> polygon;  ///< polygon vertices in order (either winding)
  bool contains(const Eigen::Vector2d& p) const;
  /// The axis-aligned box around the circle or the polygon's vertices.
  void bounding_box(double& x0, double& y0, double& x1, double& y1) const;
};

/// A vertical cylinder of a rigid terrain type standing on the ground.
struct Obstacle {
  int type = 0;  ///< index into World::types()
  Eigen::Vector2d center{0, 0};
  double radius = 0;
  double height = 0;
};

/// An axis-aligned rectangle [xmin, ymin, xmax, ymax].
struct Rect {
  double xmin = 0, ymin = 0, xmax = 0, ymax = 0;
  bool contains(const Eigen::Vector2d& p) const { return p.x() >= xmin && p.x() <= xmax && p.y() >= ymin && p.y() <= ymax; }
  double width() const { return xmax - xmin; }
  double height() const { return ymax - ymin; }
};

class World {
 public:
  /// Reads a world file. Throws mepnav::Error naming file, line, column and key for YAML syntax
  /// errors, unknown or missing keys, wrong types or lengths, bad values (radius <= 0, xmin >= xmax,
  /// a start outside the bounds or inside an obstacle, an unknown terrain type or region, a rigid
  /// type used as a ground patch or a drivable type as an obstacle).
  static World load(const std::string& path);
  /// Same, from text; `name` is used in error messages.
  static World parse(const std::string& yaml_text, const std::string& name = "<world>");

  const std::string& source() const { return source_; }  ///< the file name it was read from
  const Rect& bounds() const { return bounds_; }
  const Eigen::Vector3d& start() const { return start_; }  ///< (x, y, yaw)
  const std::vector<TerrainType>& types() const { return types_; }
  const std::vector<TerrainPatch>& patches() const { return patches_; }  ///< listed and generated
  const std::vector<Obstacle>& obstacles() const { return obstacles_; }  ///< listed and generated
  const std::map<std::string, Rect>& regions() const { return regions_; }
  /// Throws mepnav::Error listing the known regions if name is not one of them.
  const Rect& region(const std::string& name) const;
  /// Waypoints as written: offsets from the start position in world axes (not rotated by the start yaw).
  const std::vector<Eigen::Vector2d>& waypoints_relative() const { return waypoints_; }
  /// Waypoints in the world frame: start position + offset.
  std::vector<Eigen::Vector2d> waypoints() const;
  /// Index of a terrain type by name, -1 if unknown.
  int type_index(const std::string& name) const;

  /// The terrain type under a point: the topmost patch containing it, else ground (index 0). O(1),
  /// from a raster of resolution cell() built at load time; outside the bounds it is ground.
  int terrain_at(double x, double y) const {
    if (!(x >= bounds_.xmin && y >= bounds_.ymin && x < bounds_.xmax && y < bounds_.ymax)) return 0;
    const int cx = std::min(static_cast<int>((x - bounds_.xmin) * inv_cell_), grid_cols_ - 1);
    const int cy = std::min(static_cast<int>((y - bounds_.ymin) * inv_cell_), grid_rows_ - 1);
    return terrain_grid_[static_cast<std::size_t>(cy) * grid_cols_ + cx];
  }
  /// Exact (vector) lookup, slower; the raster agrees with it except within one cell of an edge.
  int terrain_at_exact(double x, double y) const;
  double cell() const { return cell_; }
  int grid_rows() const { return grid_rows_; }
  int grid_cols() const { return grid_cols_; }
  /// Row-major (grid_rows x grid_cols): type index of cell (r, c) covering
  /// x in [xmin + c cell, xmin + (c+1) cell), y in [ymin + r cell, ...).
  const std::vector<std::uint8_t>& terrain_grid() const { return terrain_grid_; }
  /// Same layout: distance (m) from the cell to the nearest cell of a tall (height > 0) drivable
  /// patch, 0 inside one; the renderer uses it to step through open ground in large strides.
  const std::vector<float>& tall_distance() const { return tall_distance_; }
  /// Height of the tallest drivable type (0 if none is tall), the top of the grass volume.
  double max_patch_height() const { return max_patch_height_; }

  /// Does a box of length x width (centred on the pose, long side along the heading), inflated by
  /// margin, touch a rigid obstacle? Returns the first obstacle's index, or -1.
  /// known: null (all obstacles count), or one flag per obstacles() entry: only obstacles whose flag
  /// is non-zero count (the view-limited oracle, sim.oracle_view).
  int box_hits_obstacle(const Eigen::Vector3d& pose, double length, double width, double margin = 0.0,
                        const std::uint8_t* known = nullptr) const;
  /// Is the box entirely inside the bounds?
  bool box_inside_bounds(const Eigen::Vector3d& pose, double length, double width) const;

 private:
  void build_grid();

  std::string source_;
  Rect bounds_;
  Eigen::Vector3d start_{0, 0, 0};
  std::vector<TerrainType> types_;
  std::vector<TerrainPatch> patches_;
  std::vector<Obstacle> obstacles_;
  std::map<std::string, Rect> regions_;
  std::vector<Eigen::Vector2d> waypoints_;
  double cell_ = 0.05, inv_cell_ = 20.0;
  int grid_rows_ = 0, grid_cols_ = 0;
  std::vector<std::uint8_t> terrain_grid_;
  std::vector<float> tall_distance_;
  double max_patch_height_ = 0;
  // Obstacles bucketed on a coarse grid for the collision test.
  double bucket_ = 2.0;
  int bucket_rows_ = 0, bucket_cols_ = 0;
  std::vector<std::vector<int>> buckets_;

  friend class WorldParser;
};

}  // namespace mepnav::sim
