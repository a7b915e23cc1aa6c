#include "mepnav/sim/world.hpp"

#include "mepnav/io/yaml.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/random.hpp"

namespace mepnav::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;

// A number in a message: three significant digits, never 300 of them.
std::string short_number(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.3g", v);
  return buffer;
}
}

const std::vector<TerrainType>& builtin_terrain_types() {
  // Colours are RGB. Looks are chosen so that a small CNN tells them apart: tall grass is a tall,
  // light yellow-green volume with vertical blades; shrubs are dark, blotchy green cylinders; trees
  // brown bark; rocks grey; mud dark brown and glossy; ground short green-brown grass.
  static const std::vector<TerrainType> kTypes{
      // name         rigid  speed  yaw_noise slip height color
      {"ground",      false, 1.0,   0.0,      0.0, 0.0,  {96, 120, 60}},
      // Tall grass keeps 0.9 of the speed: the error of pushing through it at full speed for the
      // 2 s horizon, (1 - 0.9) v_max H dt = 0.16 m, is the paper's bias beta = 0.1 of the
      // normalised error (Eq. 5), the baseline error the controller is meant to ignore. At 0.6 every
      // fast sequence through grass cost e^3 (20 goal rewards) and even the oracle crawled and got
      // stuck (docs/simulator.md, "Terrain values").
      {"tall_grass",  false, 0.9,   0.05,     0.0, 0.6,  {176, 182, 92}},
      {"mud",         false, 0.75,  0.1,      0.4, 0.0,  {92, 70, 48}},
      {"shrub",       true,  0.0,   0.0,      0.0, 1.0,  {38, 82, 34}},
      {"tree",        true,  0.0,   0.0,      0.0, 4.0,  {105, 78, 52}},
      {"rock",        true,  0.0,   0.0,      0.0, 0.4,  {128, 128, 124}},
  };
  return kTypes;
}

void TerrainPatch::bounding_box(double& x0, double& y0, double& x1, double& y1) const {
  if (is_circle) {
    x0 = center.x() - radius; x1 = center.x() + radius;
    y0 = center.y() - radius; y1 = center.y() + radius;
    return;
  }
  x0 = y0 = 1e300; x1 = y1 = -1e300;
  for (const auto& v : polygon) {
    x0 = std::min(x0, v.x()); x1 = std::max(x1, v.x());
    y0 = std::min(y0, v.y()); y1 = std::max(y1, v.y());
  }
}

bool TerrainPatch::contains(const Eigen::Vector2d& p) const {
  if (is_circle) return (p - center).squaredNorm() <= radius * radius;
  bool inside = false;  // even-odd rule
  const std::size_t n = polygon.size();
  for (std::size_t i = 0, j = n - 1; i < n; j = i++) {
    const Eigen::Vector2d& a = polygon[i];
    const Eigen::Vector2d& b = polygon[j];
    if ((a.y() > p.y()) != (b.y() > p.y())) {
      const double x = a.x() + (p.y() - a.y()) * (b.x() - a.x()) / (b.y() - a.y());
      if (p.x() < x) inside = !inside;
    }
  }
  return inside;
}

// ---------------------------------------------------------------------------------------------
// Parsing

class WorldParser {
 public:
  WorldParser(std::string file) : file_(std::move(file)) {}

  World parse(const std::string& text) {
    YAML::Node root = io::load_yaml(text, file_);
    if (!root || !root.IsMap()) throw Error({file_, 1, 1}, "a world file must be a mapping (bounds:, start:, ...)");
    static const std::set<std::string> kKeys{"bounds", "start", "terrain", "obstacles", "regions",
                                             "waypoints", "generate", "terrain_types"};
    for (const auto& kv : root) {
      if (!kv.first.IsScalar() || !kKeys.count(kv.first.Scalar()))
        throw Error(at(kv.first, key_text(kv.first)),
                    "unknown key (expected bounds, start, terrain, obstacles, regions, waypoints, generate, terrain_types)");
    }
    World w;
    w.source_ = file_;
    w.types_ = builtin_terrain_types();
    if (root["terrain_types"]) parse_types(root["terrain_types"], w);

    const YAML::Node bounds = required(root, "bounds", root);
    const auto b = coordinates(bounds, "bounds", 4);
    w.bounds_ = rect(bounds, "bounds", b);
    const YAML::Node start = required(root, "start", root);
    const auto s = coordinates(start, "start", 3);
    w.start_ = Eigen::Vector3d(s[0], s[1], s[2]);
    if (!w.bounds_.contains(w.start_.head<2>())) throw Error(at(start, "start"), "the start lies outside the bounds");

    if (const YAML::Node regions = root["regions"]) {
      if (!regions.IsMap()) throw Error(at(regions, "regions"), "expected a mapping of name: [xmin, ymin, xmax, ymax]");
      for (const auto& kv : regions) {
        const std::string name = kv.first.Scalar();
        const std::string key = "regions." + name;
        w.regions_[name] = rect(kv.second, key, coordinates(kv.second, key, 4));
      }
    }
    if (const YAML::Node terrain = root["terrain"]) {
      list(terrain, "terrain");
      check_count(terrain, "terrain", terrain.size(), WorldLimits::kMaxPatches, "terrain patches");
      for (std::size_t i = 0; i < terrain.size(); ++i) w.patches_.push_back(parse_patch(terrain[i], "terrain[" + std::to_string(i) + "]", w));
    }
    if (const YAML::Node obstacles = root["obstacles"]) {
      list(obstacles, "obstacles");
      check_count(obstacles, "obstacles", obstacles.size(), WorldLimits::kMaxObstacles, "obstacles");
      for (std::size_t i = 0; i < obstacles.size(); ++i)
        w.obstacles_.push_back(parse_obstacle(obstacles[i], "obstacles[" + std::to_string(i) + "]", w));
    }
    if (const YAML::Node waypoints = root["waypoints"]) {
      list(waypoints, "waypoints");
      for (std::size_t i = 0; i < waypoints.size(); ++i) {
        const auto p = coordinates(waypoints[i], "waypoints[" + std::to_string(i) + "]", 2);
        w.waypoints_.emplace_back(p[0], p[1]);
      }
    }
    // A listed obstacle on the start pose is an authoring error; generated ones keep clear of it.
    const std::size_t listed_obstacles = w.obstacles_.size();
    if (const YAML::Node generate = root["generate"]) {
      list(generate, "generate");
      for (std::size_t i = 0; i < generate.size(); ++i) parse_generate(generate[i], "generate[" + std::to_string(i) + "]", w);
    }
    check_raster_work(w, root);
    w.build_grid();
    const int hit = w.box_hits_obstacle(w.start_, 0.99, 0.67);
    if (hit >= 0 && static_cast<std::size_t>(hit) < listed_obstacles) {
      const YAML::Node o = root["obstacles"][static_cast<std::size_t>(hit)];
      throw Error(at(o, "obstacles[" + std::to_string(hit) + "]"),
                  "this obstacle overlaps the robot at the start pose");
    }
    return w;
  }

 private:
  SourceLocation at(const YAML::Node& n, const std::string& field) const { return io::yaml_location(file_, n, field); }
  static std::string key_text(const YAML::Node& n) { return n.IsScalar() ? n.Scalar() : "?"; }
  static std::string describe(const YAML::Node& n) {
    if (n.IsScalar()) return "'" + n.Scalar() + "'";
    if (n.IsSequence()) return "a list of " + std::to_string(n.size());
    if (n.IsMap()) return "a mapping";
    return "nothing";
  }
  YAML::Node required(const YAML::Node& map, const std::string& key, const YAML::Node& where,
                      const std::string& prefix = "") const {
    YAML::Node n = map[key];
    if (!n || n.IsNull()) throw Error(at(where, prefix + key), "missing required key");
    return n;
  }
  void list(const YAML::Node& n, const std::string& key) const {
    if (!n.IsSequence()) throw Error(at(n, key), "expected a list, got " + describe(n));
  }
  void only_keys(const YAML::Node& n, const std::string& key, const std::set<std::string>& allowed) const {
    if (!n.IsMap()) throw Error(at(n, key), "expected a mapping, got " + describe(n));
    for (const auto& kv : n) {
      if (!allowed.count(key_text(kv.first))) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        throw Error(at(kv.first, key + "." + key_text(kv.first)), "unknown key (expected " + list + ")");
      }
    }
  }
  double number(const YAML::Node& n, const std::string& key) const {
    if (!n || !n.IsScalar()) throw Error(at(n, key), "expected a number, got " + describe(n));
    const std::string& s = n.Scalar();
    char* end = nullptr;
    const double v = std::strtod(s.c_str(), &end);
    if (s.empty() || end != s.c_str() + s.size() || !std::isfinite(v))
      throw Error(at(n, key), "expected a finite number, got " + describe(n));
    return v;
  }
  int count(const YAML::Node& n, const std::string& key) const {
    const double v = number(n, key);
    if (v != std::floor(v) || v < 0 || v > 100000) throw Error(at(n, key), "expected a count (integer 0..100000), got " + describe(n));
    return static_cast<int>(v);
  }
  // A count of entries against its limit (WorldLimits), before anything is built from them.
  void check_count(const YAML::Node& n, const std::string& key, std::size_t count, std::size_t limit,
                   const std::string& what) const {
    if (count > limit)
      throw Error(at(n, key), std::to_string(count) + " " + what + " exceed the limit of " + std::to_string(limit) +
                                  " per world");
  }
  // Numbers that are positions or lengths: |v| <= WorldLimits::kMaxCoordinate.
  std::vector<double> coordinates(const YAML::Node& n, const std::string& key, std::size_t size) const {
    auto out = numbers(n, key, size);
    for (std::size_t i = 0; i < size; ++i)
      if (!(std::fabs(out[i]) <= WorldLimits::kMaxCoordinate))
        throw Error(at(n[i], key), "coordinate " + describe(n[i]) + " is beyond the limit of +-1e6 m");
    return out;
  }
  double length(const YAML::Node& n, const std::string& key) const {
    const double v = number(n, key);
    if (!(std::fabs(v) <= WorldLimits::kMaxCoordinate)) throw Error(at(n, key), "length " + describe(n) + " is beyond the limit of 1e6 m");
    return v;
  }
  // Rasterising the patches costs, per patch, its bounding box in raster cells (plus rows x vertices
  // for a polygon's scanlines); the sum is bounded so that a load takes about a second at most.
  void check_raster_work(const World& w, const YAML::Node& root) const {
    double cell = 0.05;
    const double width = w.bounds_.width(), height = w.bounds_.height();
    while (std::max(1.0, std::ceil(width / cell)) * std::max(1.0, std::ceil(height / cell)) > WorldLimits::kMaxRasterCells) cell *= 2;
    double work = 0;
    for (const auto& p : w.patches_) {
      double x0, y0, x1, y1;
      p.bounding_box(x0, y0, x1, y1);
      x0 = std::max(x0, w.bounds_.xmin); x1 = std::min(x1, w.bounds_.xmax);
      y0 = std::max(y0, w.bounds_.ymin); y1 = std::min(y1, w.bounds_.ymax);
      if (!(x0 <= x1 && y0 <= y1)) continue;
      const double rows = std::floor((y1 - y0) / cell) + 2, cols = std::floor((x1 - x0) / cell) + 2;
      work += rows * cols + (p.is_circle ? 0.0 : rows * static_cast<double>(p.polygon.size()));
    }
    if (work > WorldLimits::kMaxRasterWork) {
      const YAML::Node terrain = root["terrain"] ? root["terrain"] : root;
      throw Error(at(terrain, "terrain"), "the terrain patches cover about " + short_number(work) +
                                              " raster cell visits, beyond the limit of 2e8 (use fewer or smaller"
                                              " patches, fewer polygon vertices, or smaller bounds)");
    }
  }
  std::vector<double> numbers(const YAML::Node& n, const std::string& key, std::size_t size) const {
    if (!n.IsSequence() || n.size() != size)
      throw Error(at(n, key), "expected a list of " + std::to_string(size) + " numbers, got " + describe(n));
    std::vector<double> out;
    for (std::size_t i = 0; i < size; ++i) out.push_back(number(n[i], key));
    return out;
  }
  Rect rect(const YAML::Node& n, const std::string& key, const std::vector<double>& v) const {
    if (!(v[0] < v[2] && v[1] < v[3])) throw Error(at(n, key), "expected [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax");
    return {v[0], v[1], v[2], v[3]};
  }
  int type_of(const YAML::Node& entry, const std::string& key, const World& w, bool want_rigid) const {
    const YAML::Node t = required(entry, "type", entry, key + ".");
    const std::string name = t.IsScalar() ? t.Scalar() : "";
    const int idx = w.type_index(name);
    if (idx < 0) {
      std::string names;
      for (const auto& ty : w.types_) names += (names.empty() ? "" : ", ") + ty.name;
      throw Error(at(t, key + ".type"), "unknown terrain type " + describe(t) + " (known: " + names + ")");
    }
    if (w.types_[idx].rigid != want_rigid)
      throw Error(at(t, key + ".type"), want_rigid ? "'" + name + "' is not rigid: list it under terrain:, not obstacles:"
                                                   : "'" + name + "' is rigid: list it under obstacles:, not terrain:");
    return idx;
  }

  void parse_types(const YAML::Node& n, World& w) const {
    if (!n.IsMap()) throw Error(at(n, "terrain_types"), "expected a mapping of type name to overrides");
    for (const auto& kv : n) {
      const std::string name = key_text(kv.first);
      const std::string key = "terrain_types." + name;
      const int idx = w.type_index(name);
      if (idx < 0) {
        std::string names;
        for (const auto& ty : w.types_) names += (names.empty() ? "" : ", ") + ty.name;
        throw Error(at(kv.first, key), "unknown terrain type (built-in: " + names + ")");
      }
      only_keys(kv.second, key, {"rigid", "speed_factor", "yaw_noise", "slip", "height", "color"});
      TerrainType& t = w.types_[idx];
      const YAML::Node& o = kv.second;
      if (const YAML::Node r = o["rigid"]) {
        const std::string s = r.IsScalar() ? r.Scalar() : "";
        if (s == "true") t.rigid = true;
        else if (s == "false") t.rigid = false;
        else throw Error(at(r, key + ".rigid"), "expected true or false, got " + describe(r));
        if (idx == 0 && t.rigid) throw Error(at(r, key + ".rigid"), "ground cannot be rigid");
      }
      if (const YAML::Node v = o["speed_factor"]) {
        t.speed_factor = number(v, key + ".speed_factor");
        if (!(t.speed_factor > 0 && t.speed_factor <= 2)) throw Error(at(v, key + ".speed_factor"), "must be in (0, 2]");
      }
      if (const YAML::Node v = o["yaw_noise"]) {
        t.yaw_noise = number(v, key + ".yaw_noise");
        if (!(t.yaw_noise >= 0 && t.yaw_noise <= 10)) throw Error(at(v, key + ".yaw_noise"), "must be in [0, 10] rad/s");
      }
      if (const YAML::Node v = o["slip"]) {
        t.slip = number(v, key + ".slip");
        if (!(t.slip >= 0 && t.slip < 1)) throw Error(at(v, key + ".slip"), "must be in [0, 1)");
      }
      if (const YAML::Node v = o["height"]) {
        t.height = number(v, key + ".height");
        if (!(t.height >= 0 && t.height <= 100)) throw Error(at(v, key + ".height"), "must be in [0, 100] m");
      }
      if (const YAML::Node v = o["color"]) {
        const auto c = numbers(v, key + ".color", 3);
        for (double x : c) if (!(x >= 0 && x <= 255)) throw Error(at(v, key + ".color"), "RGB components must be in [0, 255]");
        t.color = {c[0], c[1], c[2]};
      }
    }
  }

  TerrainPatch parse_patch(const YAML::Node& n, const std::string& key, const World& w) const {
    only_keys(n, key, {"type", "circle", "polygon"});
    TerrainPatch p;
    p.type = type_of(n, key, w, false);
    const YAML::Node circle = n["circle"], polygon = n["polygon"];
    if (circle && polygon) throw Error(at(n, key), "give either circle: or polygon:, not both");
    if (!circle && !polygon) throw Error(at(n, key), "missing required key circle: or polygon:");
    if (circle) {
      only_keys(circle, key + ".circle", {"center", "radius"});
      const auto c = coordinates(required(circle, "center", circle, key + ".circle."), key + ".circle.center", 2);
      const YAML::Node r = required(circle, "radius", circle, key + ".circle.");
      p.is_circle = true;
      p.center = Eigen::Vector2d(c[0], c[1]);
      p.radius = length(r, key + ".circle.radius");
      if (!(p.radius > 0)) throw Error(at(r, key + ".circle.radius"), "must be > 0");
    } else {
      if (!polygon.IsSequence() || polygon.size() < 3)
        throw Error(at(polygon, key + ".polygon"), "expected a list of at least 3 [x, y] points, got " + describe(polygon));
      check_count(polygon, key + ".polygon", polygon.size(), WorldLimits::kMaxPolygonVertices, "vertices");
      total_vertices_ += polygon.size();
      check_count(polygon, key + ".polygon", total_vertices_, WorldLimits::kMaxTotalVertices,
                  "polygon vertices (all polygons so far)");
      p.is_circle = false;
      for (std::size_t i = 0; i < polygon.size(); ++i) {
        const auto v = coordinates(polygon[i], key + ".polygon[" + std::to_string(i) + "]", 2);
        p.polygon.emplace_back(v[0], v[1]);
      }
    }
    return p;
  }

  Obstacle parse_obstacle(const YAML::Node& n, const std::string& key, const World& w) const {
    only_keys(n, key, {"type", "center", "radius", "height"});
    Obstacle o;
    o.type = type_of(n, key, w, true);
    const auto c = coordinates(required(n, "center", n, key + "."), key + ".center", 2);
    o.center = Eigen::Vector2d(c[0], c[1]);
    const YAML::Node r = required(n, "radius", n, key + ".");
    o.radius = number(r, key + ".radius");
    if (!(o.radius > 0 && o.radius <= 100)) throw Error(at(r, key + ".radius"), "must be in (0, 100] m");
    o.height = w.types_[o.type].height;
    if (const YAML::Node h = n["height"]) {
      o.height = number(h, key + ".height");
      if (!(o.height > 0 && o.height <= 100)) throw Error(at(h, key + ".height"), "must be in (0, 100] m");
    }
    if (!(o.height > 0)) throw Error(at(n, key + ".height"), "missing height (the type '" + w.types_[o.type].name + "' has none)");
    return o;
  }

  void parse_generate(const YAML::Node& n, const std::string& key, World& w) const {
    only_keys(n, key, {"region", "seed", "tall_grass", "shrubs", "trees", "mud", "rocks"});
    const YAML::Node region = required(n, "region", n, key + ".");
    Rect r;
    if (region.IsScalar()) {
      auto it = w.regions_.find(region.Scalar());
      if (it == w.regions_.end()) throw Error(at(region, key + ".region"), "unknown region " + describe(region));
      r = it->second;
    } else {
      r = rect(region, key + ".region", coordinates(region, key + ".region", 4));
    }
    const YAML::Node seed = required(n, "seed", n, key + ".");
    const double sv = number(seed, key + ".seed");
    if (sv != std::floor(sv) || sv < 0 || sv > 9.007199254740992e15) throw Error(at(seed, key + ".seed"), "expected a non-negative integer");
    auto get = [&](const char* k) { return n[k] ? count(n[k], key + "." + k) : 0; };
    // The totals are checked before generating: placement tests every earlier obstacle (quadratic).
    const std::size_t patches = w.patches_.size() + static_cast<std::size_t>(get("tall_grass")) + get("mud");
    const std::size_t obstacles = w.obstacles_.size() + static_cast<std::size_t>(get("shrubs")) + get("trees") + get("rocks");
    check_count(n, key, patches, WorldLimits::kMaxPatches, "terrain patches (listed and generated so far)");
    check_count(n, key, obstacles, WorldLimits::kMaxObstacles, "obstacles (listed and generated so far)");
    if (!generate(w, r, static_cast<std::uint64_t>(sv), get("tall_grass"), get("mud"), get("shrubs"), get("trees"),
                  get("rocks")))
      throw Error(at(n, key), "the region is too crowded: placing the obstacles took more than the limit of 2e8 "
                              "clearance tests (use a larger region or fewer obstacles)");
  }

  // Seeded content: patches are irregular blobs (polygons), obstacles keep clear of each other and
  // of the start (2.5 m) so that the robot always starts free, and of the waypoints (1.5 m).
  // Returns false when placement gives up: every attempt tests every earlier obstacle, so a crowded
  // region with thousands of obstacles took minutes (issue 14, defect 13). The budget never binds on
  // a world that places its obstacles in a few attempts each.
  static bool generate(World& w, const Rect& r, std::uint64_t seed, int grass, int mud, int shrubs, int trees, int rocks) {
    double tests = 0;
    Rng rng(mix_seed(seed, 101));
    auto blob = [&](int type, double rmin, double rmax) {
      TerrainPatch p;
      p.type = type;
      p.is_circle = false;
      const Eigen::Vector2d c(rng.uniform(r.xmin, r.xmax), rng.uniform(r.ymin, r.ymax));
      const double radius = rng.uniform(rmin, rmax);
      const double stretch = rng.uniform(0.7, 1.4), angle = rng.uniform(0, kPi);
      const int n = 12;
      for (int i = 0; i < n; ++i) {
        const double a = 2 * kPi * i / n;
        const double rr = radius * rng.uniform(0.75, 1.2);
        const Eigen::Vector2d local(rr * std::cos(a) * stretch, rr * std::sin(a) / stretch);
        const Eigen::Vector2d rot(std::cos(angle) * local.x() - std::sin(angle) * local.y(),
                                  std::sin(angle) * local.x() + std::cos(angle) * local.y());
        p.polygon.push_back(c + rot);
      }
      w.patches_.push_back(p);
    };
    for (int i = 0; i < grass; ++i) blob(1, 1.2, 3.0);
    for (int i = 0; i < mud; ++i) blob(2, 0.8, 2.0);
    auto place = [&](int type, double rmin, double rmax, double hmin, double hmax) {
      for (int attempt = 0; attempt < 100; ++attempt) {
        Obstacle o;
        o.type = type;
        o.center = Eigen::Vector2d(rng.uniform(r.xmin, r.xmax), rng.uniform(r.ymin, r.ymax));
        o.radius = rng.uniform(rmin, rmax);
        o.height = rng.uniform(hmin, hmax);
        tests += 1 + static_cast<double>(w.waypoints_.size() + w.obstacles_.size());
        if (tests > WorldLimits::kMaxPlacementTests) return false;
        if ((o.center - w.start_.head<2>()).norm() < o.radius + 2.5) continue;
        bool clear = true;
        for (const auto& wp : w.waypoints_)  // a course's waypoints stay reachable
          if ((o.center - (w.start_.head<2>() + wp)).norm() < o.radius + 1.5) { clear = false; break; }
        for (const auto& other : w.obstacles_)
          if ((other.center - o.center).norm() < other.radius + o.radius + 0.3) { clear = false; break; }
        if (!clear) continue;
        w.obstacles_.push_back(o);
        return true;
      }
      return true;
    };
    for (int i = 0; i < shrubs; ++i) if (!place(3, 0.4, 0.8, 0.8, 1.3)) return false;
    for (int i = 0; i < trees; ++i) if (!place(4, 0.15, 0.3, 3.0, 6.0)) return false;
    for (int i = 0; i < rocks; ++i) if (!place(5, 0.2, 0.4, 0.25, 0.45)) return false;
    return true;
  }

  std::string file_;
  mutable std::size_t total_vertices_ = 0;
};

World World::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error({path}, "cannot open world file (missing or unreadable)");
  std::ostringstream text;
  text << in.rdbuf();
  return parse(text.str(), path);
}

World World::parse(const std::string& yaml_text, const std::string& name) { return WorldParser(name).parse(yaml_text); }

const Rect& World::region(const std::string& name) const {
  auto it = regions_.find(name);
  if (it == regions_.end()) {
    std::string names;
    for (const auto& kv : regions_) names += (names.empty() ? "" : ", ") + kv.first;
    throw Error({source_, 0, 0, "regions." + name}, "no such region in the world (regions: " + (names.empty() ? "none" : names) + ")");
  }
  return it->second;
}

std::vector<Eigen::Vector2d> World::waypoints() const {
  std::vector<Eigen::Vector2d> out;
  for (const auto& w : waypoints_) out.push_back(start_.head<2>() + w);
  return out;
}

int World::type_index(const std::string& name) const {
  for (std::size_t i = 0; i < types_.size(); ++i) if (types_[i].name == name) return static_cast<int>(i);
  return -1;
}

int World::terrain_at_exact(double x, double y) const {
  const Eigen::Vector2d p(x, y);
  for (std::size_t i = patches_.size(); i-- > 0;) if (patches_[i].contains(p)) return patches_[i].type;
  return 0;
}

void World::build_grid() {
  // 5 cm cells unless the world is huge (cap the raster at 16 M cells).
  // Whole cells are counted (ceil, at least one per axis), so that a long thin world cannot make
  // one axis overflow int (issue 14, defect 1); the coordinate limit keeps the loop short.
  cell_ = 0.05;
  while (std::max(1.0, std::ceil(bounds_.width() / cell_)) * std::max(1.0, std::ceil(bounds_.height() / cell_)) >
         WorldLimits::kMaxRasterCells)
    cell_ *= 2;
  inv_cell_ = 1.0 / cell_;
  grid_cols_ = std::max(1, static_cast<int>(std::ceil(bounds_.width() * inv_cell_)));
  grid_rows_ = std::max(1, static_cast<int>(std::ceil(bounds_.height() * inv_cell_)));
  terrain_grid_.assign(static_cast<std::size_t>(grid_rows_) * grid_cols_, 0);
  std::vector<double> crossings;
  for (const auto& p : patches_) {
    double x0, y0, x1, y1;
    p.bounding_box(x0, y0, x1, y1);
    const int c0 = static_cast<int>(std::clamp(std::floor((x0 - bounds_.xmin) * inv_cell_), 0.0, grid_cols_ - 1.0));
    const int c1 = static_cast<int>(std::clamp(std::floor((x1 - bounds_.xmin) * inv_cell_), -1.0, grid_cols_ - 1.0));
    const int r0 = static_cast<int>(std::clamp(std::floor((y0 - bounds_.ymin) * inv_cell_), 0.0, grid_rows_ - 1.0));
    const int r1 = static_cast<int>(std::clamp(std::floor((y1 - bounds_.ymin) * inv_cell_), -1.0, grid_rows_ - 1.0));
    const auto type = static_cast<std::uint8_t>(p.type);
    for (int r = r0; r <= r1; ++r) {
      std::uint8_t* row = terrain_grid_.data() + static_cast<std::size_t>(r) * grid_cols_;
      const double yc = bounds_.ymin + (r + 0.5) * cell_;
      if (p.is_circle) {
        for (int c = c0; c <= c1; ++c) {
          const Eigen::Vector2d centre(bounds_.xmin + (c + 0.5) * cell_, yc);
          if (p.contains(centre)) row[c] = type;
        }
        continue;
      }
      // Scanline: the even-odd rule of TerrainPatch::contains on this row's cell centres, with the
      // same crossing formula, so the result equals the per-cell test in O(vertices + cells) per row.
      crossings.clear();
      const std::size_t n = p.polygon.size();
      for (std::size_t i = 0, j = n - 1; i < n; j = i++) {
        const Eigen::Vector2d& a = p.polygon[i];
        const Eigen::Vector2d& b = p.polygon[j];
        if ((a.y() > yc) != (b.y() > yc)) crossings.push_back(a.x() + (yc - a.y()) * (b.x() - a.x()) / (b.y() - a.y()));
      }
      if (crossings.empty()) continue;
      std::sort(crossings.begin(), crossings.end());
      // Inside iff an odd number of crossings lie strictly right of the centre.
      std::size_t k = 0;  // crossings <= x so far
      for (int c = c0; c <= c1; ++c) {
        const double xc = bounds_.xmin + (c + 0.5) * cell_;
        while (k < crossings.size() && crossings[k] <= xc) ++k;
        if ((crossings.size() - k) % 2 == 1) row[c] = type;
      }
    }
  }
  // Distance to the nearest tall cell, so that the renderer's ray march strides through open ground.
  max_patch_height_ = 0;
  for (const auto& t : types_) if (!t.rigid) max_patch_height_ = std::max(max_patch_height_, t.height);
  cv::Mat open(grid_rows_, grid_cols_, CV_8U);
  bool any_tall = false;
  for (int r = 0; r < grid_rows_; ++r)
    for (int c = 0; c < grid_cols_; ++c) {
      const bool tall = types_[terrain_grid_[static_cast<std::size_t>(r) * grid_cols_ + c]].height > 0;
      any_tall = any_tall || tall;
      open.at<std::uint8_t>(r, c) = tall ? 0 : 255;
    }
  tall_distance_.assign(terrain_grid_.size(), 1e9f);
  if (any_tall) {
    cv::Mat dist;
    cv::distanceTransform(open, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
    for (int r = 0; r < grid_rows_; ++r)
      for (int c = 0; c < grid_cols_; ++c) {
        // Cell-centre distance minus one cell is a safe lower bound from anywhere in the cell.
        const float d = dist.at<float>(r, c);
        tall_distance_[static_cast<std::size_t>(r) * grid_cols_ + c] = d > 0 ? std::max(0.0f, (d - 1.5f) * float(cell_)) : 0.0f;
      }
  }
  // Obstacle buckets: 2 m, doubled until the grid has at most WorldLimits::kMaxBuckets (a 60 km
  // world asked for 21.6 GB of 2 m buckets before, issue 14 defect 4).
  bucket_ = 2.0;
  while (std::max(1.0, std::ceil(bounds_.width() / bucket_)) * std::max(1.0, std::ceil(bounds_.height() / bucket_)) >
         WorldLimits::kMaxBuckets)
    bucket_ *= 2;
  bucket_cols_ = std::max(1, static_cast<int>(std::ceil(bounds_.width() / bucket_)));
  bucket_rows_ = std::max(1, static_cast<int>(std::ceil(bounds_.height() / bucket_)));
  buckets_.assign(static_cast<std::size_t>(bucket_rows_) * bucket_cols_, {});
  for (std::size_t i = 0; i < obstacles_.size(); ++i) {
    const auto& o = obstacles_[i];
    const int c0 = std::clamp(static_cast<int>(std::floor((o.center.x() - o.radius - bounds_.xmin) / bucket_)), 0, bucket_cols_ - 1);
    const int c1 = std::clamp(static_cast<int>(std::floor((o.center.x() + o.radius - bounds_.xmin) / bucket_)), 0, bucket_cols_ - 1);
    const int r0 = std::clamp(static_cast<int>(std::floor((o.center.y() - o.radius - bounds_.ymin) / bucket_)), 0, bucket_rows_ - 1);
    const int r1 = std::clamp(static_cast<int>(std::floor((o.center.y() + o.radius - bounds_.ymin) / bucket_)), 0, bucket_rows_ - 1);
    for (int r = r0; r <= r1; ++r)
      for (int c = c0; c <= c1; ++c) buckets_[static_cast<std::size_t>(r) * bucket_cols_ + c].push_back(static_cast<int>(i));
  }
}

int World::box_hits_obstacle(const Eigen::Vector3d& pose, double length, double width, double margin,
                             const std::uint8_t* known) const {
  const double hl = 0.5 * length, hw = 0.5 * width;
  const double reach = std::sqrt(hl * hl + hw * hw) + margin;
  const double c = std::cos(pose(2)), s = std::sin(pose(2));
  auto hits = [&](int i) {
    if (known && !known[i]) return false;
    const Obstacle& o = obstacles_[static_cast<std::size_t>(i)];
    const double dx = o.center.x() - pose(0), dy = o.center.y() - pose(1);
    const double lx = c * dx + s * dy, ly = -s * dx + c * dy;  // obstacle centre in the box frame
    const double qx = std::clamp(lx, -hl, hl), qy = std::clamp(ly, -hw, hw);
    const double ex = lx - qx, ey = ly - qy;
    const double r = o.radius + margin;
    return ex * ex + ey * ey < r * r;
  };
  if (buckets_.empty()) {
    for (std::size_t i = 0; i < obstacles_.size(); ++i) if (hits(static_cast<int>(i))) return static_cast<int>(i);
    return -1;
  }
  // Any obstacle touching the box has a bucket within reach of the pose (buckets hold every cell
  // an obstacle's bounding square overlaps).
  const int c0 = std::clamp(static_cast<int>(std::floor((pose(0) - reach - bounds_.xmin) / bucket_)), 0, bucket_cols_ - 1);
  const int c1 = std::clamp(static_cast<int>(std::floor((pose(0) + reach - bounds_.xmin) / bucket_)), 0, bucket_cols_ - 1);
  const int r0 = std::clamp(static_cast<int>(std::floor((pose(1) - reach - bounds_.ymin) / bucket_)), 0, bucket_rows_ - 1);
  const int r1 = std::clamp(static_cast<int>(std::floor((pose(1) + reach - bounds_.ymin) / bucket_)), 0, bucket_rows_ - 1);
  for (int r = r0; r <= r1; ++r)
    for (int cc = c0; cc <= c1; ++cc)
      for (int i : buckets_[static_cast<std::size_t>(r) * bucket_cols_ + cc]) if (hits(i)) return i;
  return -1;
}

bool World::box_inside_bounds(const Eigen::Vector3d& pose, double length, double width) const {
  const double hl = 0.5 * length, hw = 0.5 * width;
  const double c = std::cos(pose(2)), s = std::sin(pose(2));
  for (int sx : {-1, 1})
    for (int sy : {-1, 1}) {
      const Eigen::Vector2d corner(pose(0) + c * sx * hl - s * sy * hw, pose(1) + s * sx * hl + c * sy * hw);
      if (!bounds_.contains(corner)) return false;
    }
  return true;
}

}  // namespace mepnav::sim
