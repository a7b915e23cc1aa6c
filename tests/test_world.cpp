#include "mepnav/sim/world.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <string>

#include "mepnav/error.hpp"
#include "test_support.hpp"

namespace mepnav::sim {
namespace {

const char* kBase = "bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\n";

/// Parses text expecting an error; returns what() so that tests can check file:line:col and key.
std::string error_of(const std::string& text) {
  return test::error_of([&] { World::parse(text, "w.yaml"); });
}

#define EXPECT_ERROR(text, expected_substring)                      \
  do {                                                              \
    const std::string msg = error_of(text);                         \
    EXPECT_NE(msg.find(expected_substring), std::string::npos) << msg; \
  } while (0)

TEST(World, ParsesTheIssueSchema) {
  const std::string text = std::string(kBase) +
                           "terrain:\n"
                           "  - {type: tall_grass, circle: {center: [3, 0], radius: 1.5}}\n"
                           "  - {type: mud, polygon: [[-3, -3], [-1, -3], [-1, -1]]}\n"
                           "  - {type: ground, circle: {center: [3, 0], radius: 0.5}}\n"
                           "obstacles:\n"
                           "  - {type: shrub, center: [5, 5], radius: 0.6, height: 1.0}\n"
                           "  - {type: tree, center: [-5, 5], radius: 0.2}\n"
                           "regions: {train: [-9, -9, 0, 9], test: [0, -9, 9, 9]}\n"
                           "waypoints: [[1, 2], [3, -4]]\n"
                           "terrain_types:\n"
                           "  tall_grass: {rigid: false, speed_factor: 0.8, yaw_noise: 0.05, height: 0.7}\n";
  const World w = World::parse(text, "w.yaml");
  EXPECT_EQ(w.patches().size(), 3u);
  ASSERT_EQ(w.obstacles().size(), 2u);
  EXPECT_DOUBLE_EQ(w.obstacles()[1].height, 4.0);  // the type's default height
  EXPECT_EQ(w.regions().size(), 2u);
  EXPECT_DOUBLE_EQ(w.region("test").xmax, 9);
  const TerrainType& grass = w.types()[static_cast<std::size_t>(w.type_index("tall_grass"))];
  EXPECT_DOUBLE_EQ(grass.speed_factor, 0.8);
  EXPECT_DOUBLE_EQ(grass.yaw_noise, 0.05);
  EXPECT_DOUBLE_EQ(grass.height, 0.7);
  // Later patches lie on top: the ground disc inside the grass disc.
  EXPECT_EQ(w.terrain_at(3.0, 1.2), w.type_index("tall_grass"));
  EXPECT_EQ(w.terrain_at(3.1, 0.1), 0);
  EXPECT_EQ(w.terrain_at(-1.2, -2.5), w.type_index("mud"));
  EXPECT_EQ(w.terrain_at(-2.8, -1.2), 0);  // outside the triangle
  EXPECT_EQ(w.terrain_at(50, 50), 0);      // outside the bounds
  EXPECT_EQ(w.terrain_at_exact(3.0, 1.2), w.type_index("tall_grass"));
}

TEST(World, WaypointsAreRelativeToTheStart) {
  const World w = World::parse("bounds: [-10, -10, 10, 10]\nstart: [2, 3, 1.0]\nwaypoints: [[1, -1]]\n", "w.yaml");
  ASSERT_EQ(w.waypoints().size(), 1u);
  EXPECT_DOUBLE_EQ(w.waypoints()[0].x(), 3);
  EXPECT_DOUBLE_EQ(w.waypoints()[0].y(), 2);
  EXPECT_DOUBLE_EQ(w.waypoints_relative()[0].x(), 1);
}

TEST(World, GenerateIsSeeded) {
  const std::string text = std::string(kBase) + "regions: {train: [-9, -9, 9, 9]}\n"
                           "waypoints: [[5, 0]]\n"
                           "generate:\n  - {region: train, seed: 3, tall_grass: 5, shrubs: 8, trees: 2, mud: 1, rocks: 2}\n";
  const World a = World::parse(text, "a"), b = World::parse(text, "b");
  ASSERT_EQ(a.obstacles().size(), b.obstacles().size());
  EXPECT_EQ(a.patches().size(), 6u);
  EXPECT_EQ(a.obstacles().size(), 12u);
  for (std::size_t i = 0; i < a.obstacles().size(); ++i) {
    EXPECT_EQ(a.obstacles()[i].center, b.obstacles()[i].center);
    // Generated obstacles keep clear of the start and the waypoints.
    EXPECT_GT((a.obstacles()[i].center - Eigen::Vector2d(0, 0)).norm(), 2.5);
    EXPECT_GT((a.obstacles()[i].center - Eigen::Vector2d(5, 0)).norm(), 1.5);
  }
  std::string other = text;
  other.replace(other.find("seed: 3"), 7, "seed: 4");
  const World c = World::parse(other, "c");
  EXPECT_NE(a.obstacles()[0].center, c.obstacles()[0].center);
}

TEST(World, ShippedWorldsLoad) {
  for (const char* name : {"tiny", "trees", "grassland"}) {
    const World w = World::load((test::source_dir() / "worlds" / (std::string(name) + ".yaml")).string());
    EXPECT_GT(w.obstacles().size(), 0u) << name;
  }
  const World g = World::load((test::source_dir() / "worlds/grassland.yaml").string());
  ASSERT_EQ(g.waypoints().size(), 5u);
  EXPECT_TRUE(g.region("train").contains(g.waypoints()[0]));
  for (int i = 1; i < 5; ++i) EXPECT_TRUE(g.region("test").contains(g.waypoints()[static_cast<std::size_t>(i)])) << i;
}

TEST(World, BoxCollision) {
  const World w = World::parse(std::string(kBase) + "obstacles:\n  - {type: rock, center: [3, 0], radius: 0.5}\n", "w.yaml");
  // Box 0.99 x 0.67 centred at x: front face at x + 0.495 touches the rock's face at 2.5.
  EXPECT_EQ(w.box_hits_obstacle({1.9, 0, 0}, 0.99, 0.67), -1);
  EXPECT_EQ(w.box_hits_obstacle({2.1, 0, 0}, 0.99, 0.67), 0);
  // Sideways, the half width 0.335 counts.
  EXPECT_EQ(w.box_hits_obstacle({3, -0.9, 0}, 0.99, 0.67), -1);
  EXPECT_EQ(w.box_hits_obstacle({3, -0.8, 0}, 0.99, 0.67), 0);
  EXPECT_EQ(w.box_hits_obstacle({1.9, 0, 0}, 0.99, 0.67, 0.2), 0);  // margin inflates
  // Only flagged obstacles count when flags are given (the view-limited oracle).
  const std::uint8_t unknown[] = {0}, known[] = {1};
  EXPECT_EQ(w.box_hits_obstacle({2.1, 0, 0}, 0.99, 0.67, 0.0, unknown), -1);
  EXPECT_EQ(w.box_hits_obstacle({2.1, 0, 0}, 0.99, 0.67, 0.0, known), 0);
  EXPECT_TRUE(w.box_inside_bounds({0, 0, 0.3}, 0.99, 0.67));
  EXPECT_FALSE(w.box_inside_bounds({9.8, 0, 0}, 0.99, 0.67));
}

// ---- every kind of error names the file, line, column and key ----

TEST(WorldErrors, MissingFile) {
  try {
    World::load("/nonexistent/world.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/world.yaml: cannot open world file"), std::string::npos) << e.what();
  }
}

TEST(WorldErrors, Syntax) { EXPECT_ERROR("bounds: [0, 0\nstart: [", "w.yaml:"); EXPECT_ERROR("bounds: [0, 0\nstart: [", "YAML syntax error"); }
TEST(WorldErrors, NotAMapping) { EXPECT_ERROR("- 1\n- 2\n", "w.yaml:1:1: a world file must be a mapping"); }
TEST(WorldErrors, UnknownTopLevelKey) { EXPECT_ERROR(std::string(kBase) + "obstacle: []\n", "w.yaml:3:1: field 'obstacle': unknown key"); }
TEST(WorldErrors, MissingBounds) { EXPECT_ERROR("start: [0, 0, 0]\n", "field 'bounds': missing required key"); }
TEST(WorldErrors, MissingStart) { EXPECT_ERROR("bounds: [0, 0, 1, 1]\n", "field 'start': missing required key"); }
TEST(WorldErrors, BoundsWrongLength) { EXPECT_ERROR("bounds: [0, 0, 1]\nstart: [0, 0, 0]\n", "w.yaml:1:9: field 'bounds': expected a list of 4 numbers"); }
TEST(WorldErrors, BoundsNotNumbers) { EXPECT_ERROR("bounds: [0, a, 1, 1]\nstart: [0, 0, 0]\n", "field 'bounds': expected a finite number, got 'a'"); }
TEST(WorldErrors, BoundsEmpty) { EXPECT_ERROR("bounds: [1, 0, 0, 1]\nstart: [0, 0, 0]\n", "field 'bounds': expected [xmin, ymin, xmax, ymax] with xmin < xmax"); }
TEST(WorldErrors, StartOutside) { EXPECT_ERROR("bounds: [0, 0, 1, 1]\nstart: [5, 0, 0]\n", "w.yaml:2:8: field 'start': the start lies outside the bounds"); }
TEST(WorldErrors, UnknownTerrainType) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: lava, circle: {center: [1, 1], radius: 1}}\n",
               "w.yaml:4:12: field 'terrain[0].type': unknown terrain type 'lava' (known: ground, tall_grass, mud, shrub, tree, rock)");
}
TEST(WorldErrors, RigidTypeAsPatch) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: shrub, circle: {center: [1, 1], radius: 1}}\n",
               "field 'terrain[0].type': 'shrub' is rigid: list it under obstacles:");
}
TEST(WorldErrors, DrivableTypeAsObstacle) {
  EXPECT_ERROR(std::string(kBase) + "obstacles:\n  - {type: tall_grass, center: [3, 3], radius: 1, height: 1}\n",
               "field 'obstacles[0].type': 'tall_grass' is not rigid: list it under terrain:");
}
TEST(WorldErrors, PatchWithoutShape) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: mud}\n", "w.yaml:4:5: field 'terrain[0]': missing required key circle: or polygon:");
}
TEST(WorldErrors, PatchWithBothShapes) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: mud, circle: {center: [1, 1], radius: 1}, polygon: [[0, 0], [1, 0], [1, 1]]}\n",
               "field 'terrain[0]': give either circle: or polygon:, not both");
}
TEST(WorldErrors, NegativeRadius) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: mud, circle: {center: [1, 1], radius: -1}}\n",
               "field 'terrain[0].circle.radius': must be > 0");
}
TEST(WorldErrors, ShortPolygon) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: mud, polygon: [[0, 0], [1, 0]]}\n",
               "field 'terrain[0].polygon': expected a list of at least 3 [x, y] points");
}
TEST(WorldErrors, PolygonPointWrongLength) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: mud, polygon: [[0, 0], [1, 0, 2], [1, 1]]}\n",
               "field 'terrain[0].polygon[1]': expected a list of 2 numbers");
}
TEST(WorldErrors, UnknownPatchKey) {
  EXPECT_ERROR(std::string(kBase) + "terrain:\n  - {type: mud, circle: {center: [1, 1], radius: 1}, colour: red}\n",
               "field 'terrain[0].colour': unknown key (expected circle, polygon, type)");
}
TEST(WorldErrors, ObstacleMissingRadius) {
  EXPECT_ERROR(std::string(kBase) + "obstacles:\n  - {type: tree, center: [3, 3]}\n", "field 'obstacles[0].radius': missing required key");
}
TEST(WorldErrors, ObstacleMissingType) {
  EXPECT_ERROR(std::string(kBase) + "obstacles:\n  - {center: [3, 3], radius: 1}\n", "field 'obstacles[0].type': missing required key");
}
TEST(WorldErrors, ObstacleBadHeight) {
  EXPECT_ERROR(std::string(kBase) + "obstacles:\n  - {type: tree, center: [3, 3], radius: 0.2, height: 0}\n",
               "w.yaml:4:55: field 'obstacles[0].height': must be in (0, 100] m");
}
TEST(WorldErrors, ObstacleOnTheStart) {
  EXPECT_ERROR(std::string(kBase) + "obstacles:\n  - {type: rock, center: [0.3, 0], radius: 0.3}\n",
               "w.yaml:4:5: field 'obstacles[0]': this obstacle overlaps the robot at the start pose");
}
TEST(WorldErrors, ObstaclesNotAList) {
  EXPECT_ERROR(std::string(kBase) + "obstacles: {type: tree}\n", "field 'obstacles': expected a list, got a mapping");
}
TEST(WorldErrors, RegionWrongLength) {
  EXPECT_ERROR(std::string(kBase) + "regions: {train: [0, 0, 1]}\n", "w.yaml:3:18: field 'regions.train': expected a list of 4 numbers");
}
TEST(WorldErrors, RegionsNotAMapping) {
  EXPECT_ERROR(std::string(kBase) + "regions: [0, 0, 1, 1]\n", "field 'regions': expected a mapping of name");
}
TEST(WorldErrors, UnknownRegionLookup) {
  const World w = World::parse(std::string(kBase) + "regions: {train: [0, 0, 1, 1]}\n", "w.yaml");
  try {
    w.region("test");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("field 'regions.test': no such region in the world (regions: train)"), std::string::npos) << e.what();
  }
}
TEST(WorldErrors, WaypointWrongLength) {
  EXPECT_ERROR(std::string(kBase) + "waypoints: [[1, 2], [3]]\n", "field 'waypoints[1]': expected a list of 2 numbers");
}
TEST(WorldErrors, GenerateUnknownKey) {
  EXPECT_ERROR(std::string(kBase) + "generate:\n  - {region: [0, 0, 5, 5], seed: 1, bushes: 3}\n",
               "field 'generate[0].bushes': unknown key");
}
TEST(WorldErrors, GenerateMissingSeed) {
  EXPECT_ERROR(std::string(kBase) + "generate:\n  - {region: [0, 0, 5, 5], shrubs: 3}\n", "field 'generate[0].seed': missing required key");
}
TEST(WorldErrors, GenerateBadCount) {
  EXPECT_ERROR(std::string(kBase) + "generate:\n  - {region: [0, 0, 5, 5], seed: 1, shrubs: -2}\n",
               "field 'generate[0].shrubs': expected a count");
}
TEST(WorldErrors, GenerateUnknownRegionName) {
  EXPECT_ERROR(std::string(kBase) + "generate:\n  - {region: north, seed: 1, shrubs: 2}\n", "field 'generate[0].region': unknown region 'north'");
}
TEST(WorldErrors, TerrainTypesUnknownType) {
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  sand: {speed_factor: 0.5}\n", "w.yaml:4:3: field 'terrain_types.sand': unknown terrain type");
}
TEST(WorldErrors, TerrainTypesUnknownKey) {
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  mud: {friction: 0.5}\n", "field 'terrain_types.mud.friction': unknown key");
}
TEST(WorldErrors, TerrainTypesBadValue) {
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  mud: {speed_factor: 0}\n", "field 'terrain_types.mud.speed_factor': must be in (0, 2]");
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  mud: {slip: 1}\n", "field 'terrain_types.mud.slip': must be in [0, 1)");
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  mud: {rigid: maybe}\n", "field 'terrain_types.mud.rigid': expected true or false");
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  mud: {color: [1, 2]}\n", "field 'terrain_types.mud.color': expected a list of 3 numbers");
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  ground: {rigid: true}\n", "field 'terrain_types.ground.rigid': ground cannot be rigid");
}
TEST(WorldErrors, OverrideMakesATypeRigid) {
  // Overrides apply before the lists are read: a mud made rigid is no longer a ground patch.
  EXPECT_ERROR(std::string(kBase) + "terrain_types:\n  mud: {rigid: true}\nterrain:\n  - {type: mud, circle: {center: [1, 1], radius: 1}}\n",
               "'mud' is rigid");
}

}  // namespace
}  // namespace mepnav::sim
