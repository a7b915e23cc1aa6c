// Regression tests for the defects of issue 14 found by fuzzing and by the sanitizer build: one
// test (or a few) per defect number of the table, each asserting the clear one-line error
// (or the safe behaviour) that replaced a crash, a hang, an unbounded allocation or a silent accept.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/image_file.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/safetensors.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/sim/renderer.hpp"
#include "mepnav/sim/world.hpp"
#include "mepnav/train/dataset.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

using test::error_of;

void write(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary);
  out << text;
}

// ---------------------------------------------------------------- 1, 2, 4, 13: world limits

std::string world_error(const std::string& text) { return error_of([&] { sim::World::parse(text, "w.yaml"); }); }

TEST(WorldLimits, HugeBoundsAreRejectedNotAWildRead) {  // defect 1
  const std::string e = world_error("bounds: [-1e15, -1, 1e15, 1]\nstart: [0, 0, 0]\n");
  EXPECT_CONTAINS(e, "w.yaml:1:");
  EXPECT_CONTAINS(e, "field 'bounds'");
  EXPECT_CONTAINS(e, "beyond the limit of +-1e6 m");
}

TEST(WorldLimits, LongThinWorldAtTheLimitKeepsTheRasterBounded) {  // defect 1: int overflow of one axis
  const sim::World w = sim::World::parse("bounds: [-1e6, -0.001, 1e6, 0.001]\nstart: [0, 0, 0]\n"
                                         "terrain:\n  - {type: mud, circle: {center: [5e5, 0], radius: 3}}\n");
  EXPECT_LE(static_cast<double>(w.grid_rows()) * w.grid_cols(), sim::WorldLimits::kMaxRasterCells);
  EXPECT_EQ(w.terrain_at(5e5, 0.0), 2);
  EXPECT_EQ(w.terrain_at(-9.9e5, 0.0), 0);
  EXPECT_EQ(w.terrain_at(1e6 - 1e-3, 0.0), 0);
}

TEST(WorldLimits, BoundsPastFloatRangeAreRejected) {  // defect 2 (the renderer compared NaN)
  const std::string e = world_error("bounds: [-1e308, -1e308, 1e308, 1e308]\nstart: [0, 0, 0]\n");
  EXPECT_CONTAINS(e, "beyond the limit of +-1e6 m");
}

TEST(WorldLimits, RendererGivesBlackForANonFinitePose) {  // defect 2: no NaN texture coordinates
  const sim::World w = sim::World::parse("bounds: [-1e6, -1e6, 1e6, 1e6]\nstart: [0, 0, 0]\n"
                                         "terrain:\n  - {type: tall_grass, circle: {center: [3, 0], radius: 2}}\n"
                                         "obstacles:\n  - {type: tree, center: [8, 1], radius: 0.3}\n");
  CameraOptions camera = Config{}.camera;
  camera.image_width = 32;
  camera.image_height = 24;
  sim::Renderer renderer(w, camera, 3);
  cv::Mat image;
  renderer.render({0, 0, 0}, image);
  EXPECT_GT(cv::sum(image)[0], 0.0);  // an ordinary frame at the world's far corner scale
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const Eigen::Vector3d pose : {Eigen::Vector3d(nan, 0, 0), Eigen::Vector3d(0, 0, nan),
                                     Eigen::Vector3d(std::numeric_limits<double>::infinity(), 0, 0)}) {
    renderer.render(pose, image);
    EXPECT_EQ(cv::countNonZero(image.reshape(1)), 0);
  }
}

TEST(WorldLimits, LargeWorldLoadsWithABoundedBucketGrid) {  // defect 4: was std::bad_alloc (240 GB)
  const sim::World w = sim::World::parse("bounds: [-1e5, -1e5, 1e5, 1e5]\nstart: [0, 0, 0]\n"
                                         "obstacles:\n  - {type: rock, center: [5e4, -3e4], radius: 1}\n"
                                         "  - {type: rock, center: [-9.99e4, 9.99e4], radius: 1}\n");
  EXPECT_EQ(w.box_hits_obstacle({5e4, -3e4 + 1.2, 0}, 0.99, 0.67), 0);
  EXPECT_EQ(w.box_hits_obstacle({-9.99e4, 9.99e4 - 1.2, 0}, 0.99, 0.67), 1);
  EXPECT_EQ(w.box_hits_obstacle({5e4, -3e4 + 3, 0}, 0.99, 0.67), -1);
}

TEST(WorldLimits, ObstacleAndPatchCountsAreBounded) {  // defect 13
  std::string listed = "bounds: [-1000, -1000, 1000, 1000]\nstart: [0, 0, 0]\nobstacles:\n";
  for (int i = 0; i <= 10000; ++i) listed += "  - {type: rock, center: [" + std::to_string(10 + i % 900) + ", " +
                                             std::to_string(i / 900 * 3) + "], radius: 0.2}\n";
  EXPECT_CONTAINS(world_error(listed), "10001 obstacles exceed the limit of 10000");
  const std::string generated = "bounds: [-1000, -1000, 1000, 1000]\nstart: [0, 0, 0]\n"
                                "generate:\n  - {region: [-900, -900, 900, 900], seed: 1, shrubs: 50000}\n";
  const std::string e = world_error(generated);
  EXPECT_CONTAINS(e, "field 'generate[0]'");
  EXPECT_CONTAINS(e, "exceed the limit of 10000");
}

TEST(WorldLimits, PolygonVerticesAreBounded) {  // defect 13: a 100k-vertex polygon took minutes
  std::ostringstream text;
  text << "bounds: [-100, -100, 100, 100]\nstart: [0, 0, 0]\nterrain:\n  - type: mud\n    polygon: [";
  const int n = 100000;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * 3.14159265358979323846 * i / n;
    text << (i ? ", " : "") << "[" << 50 * std::cos(a) << ", " << 50 * std::sin(a) << "]";
  }
  text << "]\n";
  EXPECT_CONTAINS(world_error(text.str()), "100000 vertices exceed the limit of 10000");
}

TEST(WorldLimits, RasterWorkIsBounded) {  // defect 13: many patches over a large raster
  std::string text = "bounds: [-1e4, -1e4, 1e4, 1e4]\nstart: [0, 0, 0]\nterrain:\n";
  for (int i = 0; i < 30; ++i) text += "  - {type: mud, circle: {center: [0, 0], radius: 1e4}}\n";
  EXPECT_CONTAINS(world_error(text), "raster cell visits, beyond the limit of 2e8");
}

TEST(WorldLimits, ScanlineRasterEqualsTheExactTest) {  // the polygon fill that replaced cells x vertices
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-9.0, 9.0);
  std::string text = "bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\nterrain:\n";
  for (int p = 0; p < 6; ++p) {
    text += "  - {type: " + std::string(p % 2 ? "mud" : "tall_grass") + ", polygon: [";
    for (int i = 0; i < 9; ++i) text += (i ? ", [" : "[") + std::to_string(u(rng)) + ", " + std::to_string(u(rng)) + "]";
    text += "]}\n";
  }
  text += "  - {type: mud, circle: {center: [2, 3], radius: 2.5}}\n";
  const sim::World w = sim::World::parse(text);
  int differences = 0, inside = 0;
  for (int r = 0; r < w.grid_rows(); ++r)
    for (int c = 0; c < w.grid_cols(); ++c) {
      const double x = w.bounds().xmin + (c + 0.5) * w.cell(), y = w.bounds().ymin + (r + 0.5) * w.cell();
      const int exact = w.terrain_at_exact(x, y);
      differences += exact != w.terrain_grid()[static_cast<std::size_t>(r) * w.grid_cols() + c];
      inside += exact != 0;
    }
  EXPECT_EQ(differences, 0);
  EXPECT_GT(inside, 1000);  // the polygons do cover something
}

// ---------------------------------------------------------------- 3, 7, 8: safetensors

std::string safetensors_error(const std::string& bytes) {
  return error_of([&] { nn::parse_safetensors(bytes, "w.safetensors"); });
}

TEST(SafetensorsLimits, DeepNestingIsRejectedWithoutStackOverflow) {  // defect 3
  const int depth = 100000;
  const std::string shape = std::string(depth, '[') + std::string(depth, ']');
  const std::string e =
      safetensors_error(test::safetensors_file_bytes("{\"a\": {\"dtype\": \"F32\", \"shape\": " + shape + ", \"data_offsets\": [0, 0]}}", ""));
  EXPECT_CONTAINS(e, "w.safetensors: ");
  EXPECT_CONTAINS(e, "nests deeper than the limit of 64");
  // Brackets inside strings do not count.
  const std::string name(200, '[');
  EXPECT_NO_THROW(nn::parse_safetensors(
      test::safetensors_file_bytes("{\"" + name + "\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4]}}", test::float_bytes({1})), "ok"));
}

TEST(SafetensorsLimits, HeaderLengthIsBounded) {
  std::string bytes = test::safetensors_file_bytes("{}", "");
  const std::uint64_t n = nn::kSafetensorsMaxHeaderBytes + 1;
  for (int i = 0; i < 8; ++i) bytes[i] = static_cast<char>((n >> (8 * i)) & 0xff);
  EXPECT_CONTAINS(safetensors_error(bytes), "exceeds the limit of 100000000 bytes");
}

TEST(SafetensorsLimits, NonFiniteWeightsAreRejectedNamingTheTensor) {  // defect 7
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  const std::string header = "{\"fc.weight\": {\"dtype\": \"F32\", \"shape\": [3], \"data_offsets\": [0, 12]}}";
  std::string e = safetensors_error(test::safetensors_file_bytes(header, test::float_bytes({1, nan, 2})));
  EXPECT_CONTAINS(e, "field 'fc.weight': element 1 is NaN");
  e = safetensors_error(test::safetensors_file_bytes(header, test::float_bytes({1, 2, -inf})));
  EXPECT_CONTAINS(e, "field 'fc.weight': element 2 is infinite");
}

TEST(SafetensorsLimits, ShapeProductOverflowIsRejected) {  // defect 8: 2^32 x 2^32 wrapped to 0
  const std::string e = safetensors_error(
      test::safetensors_file_bytes("{\"a\": {\"dtype\": \"F32\", \"shape\": [4294967296, 4294967296], \"data_offsets\": [0, 0]}}", ""));
  EXPECT_CONTAINS(e, "field 'a': shape [4294967296,4294967296] has more than the limit of 2^40 elements");
}

TEST(SafetensorsLimits, DimensionBeyondInt64IsRejected) {  // defect 8: stored negative
  const std::string e = safetensors_error(
      test::safetensors_file_bytes("{\"a\": {\"dtype\": \"F32\", \"shape\": [9223372036854775808, 0], \"data_offsets\": [0, 0]}}", ""));
  EXPECT_CONTAINS(e, "field 'a': shape");
  EXPECT_CONTAINS(e, "limit of 2^40");
}

TEST(SafetensorsLimits, OverlapAroundAnEmptyTensorIsFound) {  // defect 8
  const std::string header =
      "{\"a\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8]},"
      " \"e\": {\"dtype\": \"F32\", \"shape\": [0], \"data_offsets\": [4, 4]},"
      " \"b\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [4, 12]}}";
  EXPECT_CONTAINS(safetensors_error(test::safetensors_file_bytes(header, test::float_bytes({1, 2, 3}))), "field 'b': data overlaps tensor 'a'");
  // An empty tensor inside another one's bytes overlaps nothing.
  const std::string fine =
      "{\"a\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8]},"
      " \"e\": {\"dtype\": \"F32\", \"shape\": [0], \"data_offsets\": [4, 4]},"
      " \"b\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [8, 12]}}";
  EXPECT_NO_THROW(nn::parse_safetensors(test::safetensors_file_bytes(fine, test::float_bytes({1, 2, 3})), "fine"));
}

TEST(SafetensorsLimits, LongShapeInAMessageIsShortened) {
  std::string shape = "[";
  for (int i = 0; i < 100000; ++i) shape += (i ? ",1" : "1");
  shape += ",-1]";
  const std::string e =
      safetensors_error(test::safetensors_file_bytes("{\"a\": {\"dtype\": \"F32\", \"shape\": " + shape + ", \"data_offsets\": [0, 0]}}", ""));
  EXPECT_LT(e.size(), 400u) << e.substr(0, 400);
}

// ---------------------------------------------------------------- 9: YAML duplicates, documents

TEST(YamlStrictness, DuplicateKeyInConfigIsRejected) {
  const std::string e = error_of([] { parse_config("model:\n  dt: 0.1\n  dt: 5\n", "m.yaml"); });
  EXPECT_CONTAINS(e, "m.yaml:3:3: field 'dt': duplicate key");
  const std::string top = error_of([] { parse_config("model:\n  dt: 0.1\nmodel:\n  dt: 5\n", "m.yaml"); });
  EXPECT_CONTAINS(top, "m.yaml:3:1: field 'model': duplicate key");
}

TEST(YamlStrictness, SecondDocumentIsRejected) {
  const std::string e = error_of([] { parse_config("model:\n  dt: 0.1\n---\nmodel:\n  dt: 5\n", "m.yaml"); });
  EXPECT_CONTAINS(e, "m.yaml:");
  EXPECT_CONTAINS(e, "a second YAML document");
  // One document with an explicit start marker is fine.
  EXPECT_NO_THROW(parse_config("---\nmodel:\n  dt: 0.1\n", "m.yaml"));
  EXPECT_NO_THROW(parse_config("", "empty.yaml"));
}

TEST(YamlStrictness, MalformedFlowMappingDoesNotHang) {
  // Found by fuzz_config: yaml-cpp 0.7's LoadAll never returned on this (the ctest timeout catches it).
  // What matters is that it returns: yaml-cpp's Load reads it as it reads it, or reports an error.
  try {
    parse_config(", delay_Zounds: [0, 0,5]}\nnavigator: {ta\n", "h.yaml");
  } catch (const Error&) {
  }
  EXPECT_CONTAINS(world_error(", delay_Zounds: [0, 0,5]}\nnavigator: {ta\n"), "w.yaml:");
}

TEST(YamlStrictness, DuplicateKeyInWorldIsRejected) {
  const std::string e = world_error("bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\nstart: [1, 1, 0]\n");
  EXPECT_CONTAINS(e, "w.yaml:3:1: field 'start': duplicate key");
  const std::string nested = world_error(
      "bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\nobstacles:\n  - {type: rock, center: [5, 5], radius: 1, radius: 2}\n");
  EXPECT_CONTAINS(nested, "field 'radius': duplicate key");
}

TEST(YamlStrictness, DuplicateKeyInRunYamlIsRejected) {
  test::TempDir dir;
  RunLog log;
  log.odometry.push_back(0.0, 0, 0, 0);
  log.commands.push_back(0.0, 0, 0);
  log.images.push_back(0.0, "a.png");
  log.run_yaml = "robot: husky\nrobot: anymal\n";
  write_run_log(log, dir.path());
  RunLogReadOptions options;
  options.image_check = ImageCheck::kNone;
  const std::string e = error_of([&] { read_run_log(dir.path(), options); });
  EXPECT_CONTAINS(e, "run.yaml:2:1: field 'robot': duplicate key");
}

TEST(YamlStrictness, AliasExpansionIsBounded) {
  // "Billion laughs": each level doubles the number of nodes the key check would walk.
  std::string text = "a0: &a0 [x, x]\n";
  for (int i = 1; i <= 30; ++i)
    text += "a" + std::to_string(i) + ": &a" + std::to_string(i) + " [*a" + std::to_string(i - 1) + ", *a" +
            std::to_string(i - 1) + "]\n";
  text += "model: {}\n";
  const std::string e = error_of([&] { parse_config(text, "laughs.yaml"); });
  EXPECT_CONTAINS(e, "laughs.yaml:");
  EXPECT_CONTAINS(e, "YAML nodes");
}

// ---------------------------------------------------------------- 11: labels.csv, actions.csv

class LabelsFile : public ::testing::Test {
 protected:
  void SetUp() override {
    const cv::Mat image(8, 8, CV_8UC3, cv::Scalar(10, 20, 30));
    cv::imwrite((dir_ / "a.png").string(), image);
    cv::imwrite((dir_ / "b.png").string(), image);
  }
  std::string load_error(const std::string& rows, const std::string& extra_header = "") {
    write(dir_ / "labels.csv",
          "run,segment,t,tau,x0,y0,yaw0,v_0,omega_0,v_1,omega_1,image_0,image_1" + extra_header + "\n" + rows);
    return error_of([&] { train::Dataset::load({dir_.path().string()}, options()); });
  }
  train::Dataset load(const std::string& rows, const std::string& extra_header = "") {
    write(dir_ / "labels.csv",
          "run,segment,t,tau,x0,y0,yaw0,v_0,omega_0,v_1,omega_1,image_0,image_1" + extra_header + "\n" + rows);
    return train::Dataset::load({dir_.path().string()}, options());
  }
  static train::DatasetOptions options() {
    train::DatasetOptions o;
    o.horizon = 2;
    o.history_frames = 2;
    o.rows = 8;
    o.cols = 8;
    o.threads = 1;
    o.cache = false;
    return o;
  }
  test::TempDir dir_;
};

TEST_F(LabelsFile, NanOrJunkStartStateIsRejected) {
  EXPECT_CONTAINS(load_error("r,0,0.1,0.2,nan,0,0,1,0,1,0,a.png,b.png\n"), "labels.csv:2:5: field 'x0'");
  EXPECT_CONTAINS(load_error("r,0,0.1,0.2,0,zero,0,1,0,1,0,a.png,b.png\n"), "labels.csv:2:6: field 'y0'");
  EXPECT_CONTAINS(load_error("r,0,0.1,0.2,0,0,inf,1,0,1,0,a.png,b.png\n"), "labels.csv:2:7: field 'yaw0'");
  EXPECT_EQ(load("r,0,0.1,0.2,0,0,0.5,1,0,1,0,a.png,b.png\n").size(), 1u);
}

TEST_F(LabelsFile, DuplicateExecutedSampleIsRejected) {
  const std::string e = load_error(
      "r,0,0.1,0.2,0,0,0,1,0,1,0,a.png,b.png\n"
      "r,0,0.2,0.2,0,0,0,1,0,1,0,a.png,b.png\n"
      "r,0,0.1,0.3,0,0,0,1,0,1,0,a.png,b.png\n");
  EXPECT_CONTAINS(e, "labels.csv:4:3: field 't': duplicate sample: run 'r' at t = 0.1 already on line 2");
  // The same t in another run is a different sample.
  EXPECT_EQ(load("r,0,0.1,0.2,0,0,0,1,0,1,0,a.png,b.png\nq,0,0.1,0.2,0,0,0,1,0,1,0,a.png,b.png\n").size(), 2u);
}

TEST_F(LabelsFile, TimesBeyondTheRunLogLimitAreRejected) {
  // fuzz_labels (session 5): t = 3.3e49 loaded, then the split's block index floor(t / val_block)
  // overflowed long long (undefined behaviour; UBSan: float-cast-overflow in Dataset::split).
  EXPECT_CONTAINS(load_error("r,0,0.1,0.2,0,0,0,1,0,1,0,a.png,b.png\n"
                             "r,0,33333333333333333333333333333333333333333333333333.4,0.2,0,0,0,1,0,1,0,a.png,b.png\n"),
                  "labels.csv:3:3: field 't': t = 33333333333333333333333333333333333333333333333333.4 s is not below the limit of 1e11 s");
  EXPECT_CONTAINS(load_error("r,0,-2e11,0.2,0,0,0,1,0,1,0,a.png,b.png\n"), "labels.csv:2:3: field 't'");
  // The limit is the run logs' (kMaxTimestampSeconds): exactly 1e11 s is rejected as there, just
  // below it loads and splits (two blocks almost 1e11 s apart).
  EXPECT_CONTAINS(load_error("r,0,1e11,0.2,0,0,0,1,0,1,0,a.png,b.png\n"), "labels.csv:2:3: field 't': t = 1e11 s is not below the limit");
  const train::Dataset d = load("r,0,0,0.2,0,0,0,1,0,1,0,a.png,b.png\nr,0,99999999999,0.2,0,0,0,1,0,1,0,a.png,b.png\n");
  EXPECT_EQ(d.split(0.5, 1, 10.0).blocks, 2u);
}

TEST_F(LabelsFile, CounterfactualRowsShareTheirExecutedSiblingsTime) {
  const std::string rows =
      "r,0,0.1,0.2,0,0,0,1,0,1,0,a.png,b.png,executed\n"
      "r,0,0.1,0.5,0,0,0,0,1,0,1,a.png,b.png,counterfactual\n"
      "r,0,0.1,0.6,0,0,0,0,-1,0,-1,a.png,b.png,counterfactual\n";
  EXPECT_EQ(load(rows, ",source").size(), 3u);
  EXPECT_CONTAINS(load_error(rows + "r,0,0.1,0.2,0,0,0,1,0,1,0,a.png,b.png,executed\n", ",source"),
                  "duplicate sample: run 'r' at t = 0.1 already on line 2");
}

TEST(ActionsFile, HeaderOnlyIsRejected) {
  test::TempDir dir;
  write(dir / "a.csv", "v_0,omega_0,v_1,omega_1\n");
  Eigen::ArrayXXf v, omega;
  const std::string e = error_of([&] { nn::read_action_sequences((dir / "a.csv").string(), 2, v, omega); });
  EXPECT_CONTAINS(e, "a.csv: no action sequences");
}

TEST(ActionsFile, ValueOutsideFloatIsRejected) {
  test::TempDir dir;
  write(dir / "a.csv", "v_0,omega_0,v_1,omega_1\n0.5,0,0.5,0\n0.5,1e300,0.5,0\n");
  Eigen::ArrayXXf v, omega;
  const std::string e = error_of([&] { nn::read_action_sequences((dir / "a.csv").string(), 2, v, omega); });
  EXPECT_CONTAINS(e, "a.csv:3:2: field 'omega_0': value 1e300 is outside the range of float");
}

// ---------------------------------------------------------------- 12, 13: configs

std::string config_error(const std::string& text) { return error_of([&] { parse_config(text, "c.yaml"); }); }

TEST(PlannerConfig, ValuesThatBreakThePlannerAreRejectedWithAReason) {  // defect 12
  EXPECT_CONTAINS(config_error("model:\n  omega_max: 1e-300\n"), "c.yaml:2:14: field 'model.omega_max': must be in [0.001, 100]");
  EXPECT_CONTAINS(config_error("planner:\n  noise_std: [1e39, 0.5]\n"), "field 'planner.noise_std': entries must be in (0, 1000]");
  const std::string zero_noise = config_error("planner:\n  noise_std: [0, 0]\n");
  EXPECT_CONTAINS(zero_noise, "field 'planner.noise_std'");
  EXPECT_CONTAINS(zero_noise, "never explores");
  const std::string zero_smoothing = config_error("planner:\n  smoothing: 0\n");
  EXPECT_CONTAINS(zero_smoothing, "field 'planner.smoothing': must be in (0, 1]");
  EXPECT_CONTAINS(zero_smoothing, "keeps the previous command forever");
  EXPECT_NO_THROW(parse_config("planner:\n  smoothing: 1\n  noise_std: [0.01, 0.01]\n", "c.yaml"));
}

TEST(NetworkConfig, HugeIntegerInAListIsRejectedBeforeTheCast) {  // defect 13
  EXPECT_CONTAINS(config_error("network:\n  conv_channels: [1e10, 64, 64]\n"),
                  "field 'network.conv_channels': expected an integer, got '1e10'");
  EXPECT_CONTAINS(config_error("network:\n  conv_channels: [100000, 64, 64]\n"),
                  "field 'network.conv_channels': entries must be in [1, 4096]");
}

TEST(Messages, NoThreeHundredDigitNumbers) {  // defect 13
  const std::string e = config_error("navigator:\n  max_image_age: -1e300\n");
  EXPECT_CONTAINS(e, "-1e+300");
  EXPECT_LT(e.size(), 200u) << e;
  Config c;
  Navigator nav(c, nullptr);
  // A stale-image message with an absurd age (a predictor is needed for images to matter).
  class Zero : public ErrorPredictor {
   public:
    int horizon() const override { return 20; }
    int history_frames() const override { return 2; }
    void set_image_history(const std::vector<cv::Mat>&) override {}
    void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
      tau.setConstant(v.rows(), 0.0f);
    }
  };
  Navigator with_images(c, std::make_unique<Zero>());
  with_images.push_image(0.0, cv::Mat(24, 32, CV_8UC3, cv::Scalar::all(5)));
  const NavCommand cmd = with_images.command(1e300, {0, 0, 0}, {5, 0});
  EXPECT_EQ(cmd.status, NavStatus::kStaleImages);
  EXPECT_LT(cmd.message.size(), 200u) << cmd.message;
}

// ---------------------------------------------------------------- 13: libpng's second line

std::string corrupt_png() {
  std::vector<unsigned char> bytes;
  cv::imencode(".png", cv::Mat(16, 16, CV_8UC3, cv::Scalar(1, 2, 3)), bytes);
  // Flip a byte inside the IDAT data (after the 8-byte signature and 25-byte IHDR chunk + 8 of IDAT).
  bytes[8 + 25 + 8 + 2] ^= 0x5A;
  return std::string(bytes.begin(), bytes.end());
}

TEST(ImageFiles, CorruptPngGivesOneLineAndNothingOnStderr) {
  test::TempDir dir;
  RunLog log;
  log.odometry.push_back(0.0, 0, 0, 0);
  log.commands.push_back(0.0, 0, 0);
  log.images.push_back(0.0, "a.png");
  write_run_log(log, dir.path());
  write(dir / "a.png", corrupt_png());
  ::testing::internal::CaptureStderr();
  const std::string e = error_of([&] { read_run_log(dir.path()); });
  const std::string printed = ::testing::internal::GetCapturedStderr();
  EXPECT_CONTAINS(e, "images.csv:2:2: field 'file': image file 'a.png' cannot be decoded");
  EXPECT_CONTAINS(e, "CRC mismatch");
  EXPECT_EQ(printed, "");
  EXPECT_EQ(e.find('\n'), std::string::npos);
}

TEST(ImageFiles, PngStructureCheck) {
  std::vector<unsigned char> good;
  cv::imencode(".png", cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)), good);
  const std::string ok(good.begin(), good.end());
  EXPECT_EQ(io::png_structure_problem(ok), "");
  EXPECT_EQ(io::png_structure_problem("not a png"), "");  // not ours to judge
  EXPECT_CONTAINS(io::png_structure_problem(ok.substr(0, ok.size() - 5)), "truncated");
  EXPECT_CONTAINS(io::png_structure_problem(corrupt_png()), "'IDAT'): CRC mismatch");
}

}  // namespace
}  // namespace mepnav
