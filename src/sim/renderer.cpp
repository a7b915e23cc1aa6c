#include "mepnav/sim/renderer.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>

#include "mepnav/random.hpp"

namespace mepnav::sim {

namespace {

constexpr float kPi = 3.14159265358979f;
// Built-in type indices (builtin_terrain_types() order); textures follow the built-in look.
constexpr int kGround = 0, kTallGrass = 1, kMud = 2, kShrub = 3, kTree = 4, kRock = 5;
constexpr float kGrassSkip = 0.3f;  // m in front of the lens where grass is not drawn

inline std::uint32_t hash2(std::int32_t x, std::int32_t y, std::uint32_t salt) {
  std::uint32_t h = static_cast<std::uint32_t>(x) * 0x8DA6B343u ^ static_cast<std::uint32_t>(y) * 0xD8163841u ^ salt * 0xCB1AB31Fu;
  h ^= h >> 13;
  h *= 0x5BD1E995u;
  h ^= h >> 15;
  return h;
}
/// Uniform [0, 1) noise of the cell containing (x, y) at the given cells per metre.
inline float cell_noise(float x, float y, float per_m, std::uint32_t salt) {
  const auto h = hash2(static_cast<std::int32_t>(std::floor(x * per_m)), static_cast<std::int32_t>(std::floor(y * per_m)), salt);
  return static_cast<float>(h >> 8) * (1.0f / 16777216.0f);
}
inline float clamp01(float v) { return v < 0 ? 0 : (v > 1 ? 1 : v); }

}  // namespace

Renderer::Renderer(const World& world, const CameraOptions& camera, std::uint64_t seed, double view_range)
    : world_(world), camera_(camera), view_range_(view_range), width_(camera.image_width), height_(camera.image_height) {
  const std::size_t n = static_cast<std::size_t>(width_) * height_;
  ray_x_.resize(n); ray_y_.resize(n); ray_z_.resize(n);
  col_az_min_.assign(width_, 1e9f);
  col_az_max_.assign(width_, -1e9f);
  for (int r = 0; r < height_; ++r)
    for (int c = 0; c < width_; ++c) {
      const Eigen::Vector3d d = camera_.ray_robot(c, r);
      const std::size_t i = static_cast<std::size_t>(r) * width_ + c;
      ray_x_[i] = static_cast<float>(d(0)); ray_y_[i] = static_cast<float>(d(1)); ray_z_[i] = static_cast<float>(d(2));
      const float az = static_cast<float>(std::atan2(d(1), d(0)));
      col_az_min_[c] = std::min(col_az_min_[c], az);
      col_az_max_[c] = std::max(col_az_max_[c], az);
    }
  columns_.resize(width_);
  for (auto& col : columns_) col.reserve(16);
  candidates_.reserve(64);

  Rng rng(mix_seed(seed, 7));
  brightness_ = static_cast<float>(rng.uniform(0.85, 1.15));
  const float light_az = static_cast<float>(rng.uniform(-kPi, kPi));
  const float light_el = static_cast<float>(rng.uniform(0.5, 1.2));
  light_[0] = std::cos(light_el) * std::cos(light_az);
  light_[1] = std::cos(light_el) * std::sin(light_az);
  light_[2] = std::sin(light_el);
  for (const auto& t : world.types()) {
    std::array<float, 3> c;
    for (int k = 0; k < 3; ++k) c[k] = static_cast<float>(t.color[k] * rng.uniform(0.92, 1.08));
    type_color_.push_back(c);
  }
  const float haze = static_cast<float>(rng.uniform(0.9, 1.0));
  const float horizon[3] = {200, 212, 225}, zenith[3] = {95, 140, 205};
  for (int k = 0; k < 3; ++k) {
    sky_horizon_[k] = horizon[k] * haze;
    sky_zenith_[k] = zenith[k] * static_cast<float>(rng.uniform(0.9, 1.1));
  }
  salt_ = static_cast<std::uint32_t>(rng.next_u64());
}

void Renderer::shade_ground(float gx, float gy, float t, float* rgb) const {
  const int type = world_.terrain_at(gx, gy);
  const auto& base = type_color_[static_cast<std::size_t>(type)];
  const float fine = cell_noise(gx, gy, 8.0f, salt_);
  const float coarse = cell_noise(gx + 0.37f, gy - 0.61f, 1.2f, salt_ ^ 0x51u);
  float f;
  switch (type) {
    case kMud: {
      // Dark, wet: large puddles darker and slightly blue, little fine texture.
      const bool wet = coarse > 0.6f;
      f = 0.7f + 0.12f * fine + 0.2f * coarse;
      rgb[0] = base[0] * f * (wet ? 0.7f : 1.0f);
      rgb[1] = base[1] * f * (wet ? 0.72f : 1.0f);
      rgb[2] = base[2] * f * (wet ? 0.9f : 1.0f);
      break;
    }
    case kTallGrass:  // seen only where the volume was skipped: the trampled base
      f = 0.45f + 0.3f * fine;
      rgb[0] = base[0] * f; rgb[1] = base[1] * f; rgb[2] = base[2] * f;
      break;
    default:
      // Short grass and soil: speckle plus larger patches of lighter and darker grass.
      f = 0.78f + 0.25f * fine + 0.15f * coarse;
      rgb[0] = base[0] * f; rgb[1] = base[1] * f; rgb[2] = base[2] * f;
      break;
  }
  const float fog = 1.0f - std::exp(-t * (1.0f / 60.0f));
  for (int k = 0; k < 3; ++k) rgb[k] = (rgb[k] * brightness_) * (1 - fog) + sky_horizon_[k] * fog;
}

void Renderer::render(const Eigen::Vector3d& pose, cv::Mat& out) {
  if (out.rows != height_ || out.cols != width_ || out.type() != CV_8UC3) out.create(height_, width_, CV_8UC3);
  // A pose that is not a number has no view; black, rather than casting NaN texture coordinates.
  if (!pose.allFinite()) {
    out.setTo(cv::Scalar::all(0));
    drawn_.clear();
    return;
  }
  const Eigen::Vector3d origin = camera_.position(pose);
  const float ox = static_cast<float>(origin(0)), oy = static_cast<float>(origin(1)), oz = static_cast<float>(origin(2));
  const float cy = static_cast<float>(std::cos(pose(2))), sy = static_cast<float>(std::sin(pose(2)));

  // Cull obstacles to the view range and field of view, and bucket them by image column.
  candidates_.clear();
  for (auto& col : columns_) col.clear();
  const float range = static_cast<float>(view_range_);
  float half_fov = 0;
  for (int c = 0; c < width_; ++c) half_fov = std::max({half_fov, std::fabs(col_az_min_[c]), std::fabs(col_az_max_[c])});
  const auto& obstacles = world_.obstacles();
  for (std::size_t i = 0; i < obstacles.size(); ++i) {
    const Obstacle& o = obstacles[i];
    const float dx = static_cast<float>(o.center.x()) - ox, dy = static_cast<float>(o.center.y()) - oy;
    const float r = static_cast<float>(o.radius);
    const float dist = std::sqrt(dx * dx + dy * dy);
    if (dist - r > range) continue;
    // Azimuth in the robot frame and the angular half-width of the cylinder.
    const float lx = cy * dx + sy * dy, ly = -sy * dx + cy * dy;
    const float az = std::atan2(ly, lx);
    const float half = dist > r ? std::asin(r / dist) : kPi;
    if (std::fabs(az) - half > half_fov) continue;
    const int id = static_cast<int>(candidates_.size());
    candidates_.push_back({dx, dy, r, static_cast<float>(o.height), o.type, static_cast<std::uint32_t>(i) * 2654435761u,
                           static_cast<int>(i)});
    for (int c = 0; c < width_; ++c) {
      if (half >= kPi || (az + half >= col_az_min_[c] && az - half <= col_az_max_[c])) columns_[c].push_back(id);
    }
  }

  candidate_drawn_.assign(candidates_.size(), 0);
  const auto& types = world_.types();
  const double tall_top_d = world_.max_patch_height();
  const float tall_top = static_cast<float>(tall_top_d);
  const bool any_tall = tall_top > 0 && !world_.patches().empty();
  const float bxmin = static_cast<float>(world_.bounds().xmin), bymin = static_cast<float>(world_.bounds().ymin);
  const float inv_cell = static_cast<float>(1.0 / world_.cell()), cell = static_cast<float>(world_.cell());
  const int gcols = world_.grid_cols(), grows = world_.grid_rows();
  const float* tall_dist = world_.tall_distance().data();
  const std::uint8_t* grid = world_.terrain_grid().data();

  for (int r = 0; r < height_; ++r) {
    auto* row = out.ptr<std::uint8_t>(r);
    for (int c = 0; c < width_; ++c) {
      const std::size_t i = static_cast<std::size_t>(r) * width_ + c;
      // Robot-frame ray to the world frame (rotate by yaw).
      const float dx = cy * ray_x_[i] - sy * ray_y_[i], dy = sy * ray_x_[i] + cy * ray_y_[i], dz = ray_z_[i];
      float rgb[3];
      float t_hit = 1e30f;
      int hit = 0;  // 0 none, 1 ground, 2 obstacle side, 3 obstacle top, 4 grass
      int hit_obstacle = -1;
      if (dz < 0) { t_hit = -oz / dz; hit = 1; }
      // Obstacles covering this column.
      for (int id : columns_[c]) {
        const Candidate& k = candidates_[static_cast<std::size_t>(id)];
        // Horizontal ray-circle intersection: |f + t d| = r with f = camera - centre.
        const float fx = -k.cx, fy = -k.cy;
        const float a = dx * dx + dy * dy, b = fx * dx + fy * dy, q = fx * fx + fy * fy - k.r * k.r;
        if (a < 1e-12f) continue;
        const float disc = b * b - a * q;
        if (disc < 0) continue;
        const float t = (-b - std::sqrt(disc)) / a;
        if (t <= 0 || t >= t_hit) continue;
        const float z = oz + t * dz;
        if (z >= 0 && z <= k.height) {
          t_hit = t; hit = 2; hit_obstacle = id;
        } else if (z > k.height && dz < 0) {
          const float tt = (k.height - oz) / dz;  // top cap, seen from above
          const float px = fx + tt * dx, py = fy + tt * dy;
          if (tt > 0 && tt < t_hit && px * px + py * py <= k.r * k.r) { t_hit = tt; hit = 3; hit_obstacle = id; }
        }
      }
      // Tall grass volume between the lens (minus the skipped part) and the first hit.
      if (any_tall) {
        const float horiz = std::sqrt(dx * dx + dy * dy);
        float t0 = horiz > 1e-6f ? kGrassSkip / horiz : 1e30f;
        float t1 = std::min(t_hit, range / std::max(horiz, 1e-6f));
        if (oz > tall_top) {
          if (dz < 0) t0 = std::max(t0, (tall_top - oz) / dz); else t1 = -1;
        } else if (dz > 0) {
          t1 = std::min(t1, (tall_top - oz) / dz);
        }
        float t = t0;
        for (int it = 0; it < 256 && t < t1; ++it) {
          const float px = ox + t * dx, py = oy + t * dy;
          const float gxf = (px - bxmin) * inv_cell, gyf = (py - bymin) * inv_cell;
          // Written so that NaN fails it too: outside (or not a number) is open ground.
          if (!(gxf >= 0 && gyf >= 0 && gxf < gcols && gyf < grows)) break;
          const std::size_t cell_index = static_cast<std::size_t>(gyf) * gcols + static_cast<std::size_t>(gxf);
          const float d = tall_dist[cell_index];
          if (d <= 0) {
            const int type = grid[cell_index];
            if (oz + t * dz <= static_cast<float>(types[static_cast<std::size_t>(type)].height)) {
              t_hit = t; hit = 4; hit_obstacle = type;
              break;
            }
          }
          t += std::max(d, 0.5f * cell) / horiz;
        }
      }
      const float px = ox + t_hit * dx, py = oy + t_hit * dy, pz = oz + t_hit * dz;
      switch (hit) {
        case 0: {  // sky
          const float s = clamp01(dz * 2.5f);
          for (int k = 0; k < 3; ++k) rgb[k] = sky_horizon_[k] * (1 - s) + sky_zenith_[k] * s;
          break;
        }
        case 1:
          shade_ground(px, py, t_hit, rgb);
          break;
        case 4: {  // grass: vertical blades (noise keyed on the horizontal position only), light tips
          const auto& base = type_color_[static_cast<std::size_t>(hit_obstacle)];
          const float h = static_cast<float>(types[static_cast<std::size_t>(hit_obstacle)].height);
          const float blade = cell_noise(px, py, 30.0f, salt_ ^ 0x9Eu);
          const float clump = cell_noise(px, py, 2.0f, salt_ ^ 0x3Cu);
          const float up = clamp01(pz / std::max(h, 1e-3f));
          const float f = (0.5f + 0.5f * up) * (0.7f + 0.35f * blade) * (0.85f + 0.25f * clump);
          const float tip = up > 0.85f ? 1.18f : 1.0f;
          rgb[0] = base[0] * f * tip; rgb[1] = base[1] * f * tip; rgb[2] = base[2] * f;
          const float fog = 1.0f - std::exp(-t_hit * (1.0f / 60.0f));
          for (int k = 0; k < 3; ++k) rgb[k] = rgb[k] * brightness_ * (1 - fog) + sky_horizon_[k] * fog;
          break;
        }
        default: {  // obstacle side or top
          const Candidate& k = candidates_[static_cast<std::size_t>(hit_obstacle)];
          candidate_drawn_[static_cast<std::size_t>(hit_obstacle)] = 1;
          const auto& base = type_color_[static_cast<std::size_t>(k.type)];
          // Surface normal (world) and the cylinder's own coordinates (arc length, height).
          float nx = 0, ny = 0, nz = 1;
          const float rx = px - ox - k.cx, ry = py - oy - k.cy;
          if (hit == 2) { const float inv = 1.0f / k.r; nx = rx * inv; ny = ry * inv; nz = 0; }
          const float arc = std::atan2(ry, rx) * k.r;
          const float lambert = 0.5f + 0.5f * std::max(0.0f, nx * light_[0] + ny * light_[1] + nz * light_[2]);
          float f;
          switch (k.type) {
            case kShrub: {  // dark blotchy foliage: leaf clusters in both directions
              const float blob = cell_noise(arc, pz, 6.0f, salt_ ^ k.salt);
              const float leaf = cell_noise(arc, pz, 22.0f, salt_ ^ k.salt ^ 0x77u);
              f = (0.55f + 0.45f * blob) * (0.75f + 0.35f * leaf);
              break;
            }
            case kTree:  // bark: narrow vertical stripes
              f = 0.65f + 0.45f * cell_noise(arc, pz * 0.05f, 14.0f, salt_ ^ k.salt);
              break;
            case kRock:
              f = 0.7f + 0.35f * cell_noise(arc, pz, 18.0f, salt_ ^ k.salt);
              break;
            default:
              f = 0.8f + 0.3f * cell_noise(arc, pz, 10.0f, salt_ ^ k.salt);
              break;
          }
          if (hit == 3) f *= 1.1f;
          const float fog = 1.0f - std::exp(-t_hit * (1.0f / 60.0f));
          for (int q = 0; q < 3; ++q) rgb[q] = base[q] * f * lambert * brightness_ * (1 - fog) + sky_horizon_[q] * fog;
          break;
        }
      }
      (void)kGround;
      row[3 * c + 0] = static_cast<std::uint8_t>(std::min(255.0f, std::max(0.0f, rgb[2])));
      row[3 * c + 1] = static_cast<std::uint8_t>(std::min(255.0f, std::max(0.0f, rgb[1])));
      row[3 * c + 2] = static_cast<std::uint8_t>(std::min(255.0f, std::max(0.0f, rgb[0])));
    }
  }
  drawn_.clear();
  for (std::size_t k = 0; k < candidates_.size(); ++k)
    if (candidate_drawn_[k]) drawn_.push_back(candidates_[k].index);  // candidates are in obstacle order
}

}  // namespace mepnav::sim
