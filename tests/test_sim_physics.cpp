#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <string>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/sim/robot.hpp"
#include "mepnav/sim/explore_driver.hpp"
#include "mepnav/sim/navigate_driver.hpp"
#include "mepnav/sim/simulation.hpp"
#include "mepnav/sim/world.hpp"
#include "test_support.hpp"

namespace mepnav::sim {
namespace {

// Noise-free terrain so that motion has closed forms.
const char* kQuietTypes =
    "terrain_types:\n"
    "  tall_grass: {yaw_noise: 0}\n"
    "  mud: {yaw_noise: 0}\n";

World make_world(const std::string& body) {
  return World::parse("bounds: [-20, -20, 20, 20]\nstart: [0, 0, 0]\n" + std::string(kQuietTypes) + body, "test.yaml");
}

SimOptions quiet() {
  SimOptions o;
  o.actuation_noise_v = 0;
  o.actuation_noise_omega = 0;
  return o;
}

/// Drives for `seconds` with a constant command; returns the events' OR.
StepEvents drive(SimRobot& robot, double v, double omega, double seconds) {
  StepEvents all;
  const int steps = static_cast<int>(std::lround(seconds / 0.1));
  for (int k = 0; k < steps; ++k) {
    const StepEvents e = robot.step(v, omega);
    all.blocked |= e.blocked;
    all.new_collision |= e.new_collision;
    all.reset |= e.reset;
    all.boundary |= e.boundary;
  }
  return all;
}

TEST(SimPhysics, OpenGroundIsTheCanonicalModel) {
  const World w = make_world("");
  SimRobot robot(w, ModelOptions{}, quiet(), 1);
  drive(robot, 0.8, 0.0, 2.0);
  EXPECT_NEAR(robot.pose()(0), 1.6, 1e-9);
  EXPECT_NEAR(robot.pose()(1), 0.0, 1e-12);
  // Turning on the spot: omega t exactly.
  drive(robot, 0.0, 0.5, 2.0);
  EXPECT_NEAR(robot.pose()(2), 1.0, 1e-9);
}

TEST(SimPhysics, RigidObstacleStopsTheRobotAtContact) {
  const World w = make_world("obstacles:\n  - {type: rock, center: [3, 0], radius: 0.5}\n");
  SimRobot robot(w, ModelOptions{}, quiet(), 1);
  const StepEvents e = drive(robot, 0.8, 0.0, 2.5);  // would reach x = 2.0 freely; contact at 2.005
  EXPECT_FALSE(e.blocked);
  EXPECT_NEAR(robot.pose()(0), 2.0, 1e-9);
  const StepEvents e2 = drive(robot, 0.8, 0.0, 2.0);
  EXPECT_TRUE(e2.blocked);
  EXPECT_TRUE(e2.new_collision);
  // The front face (x + 0.495) stops at the rock's face (2.5), within the 6-step bisection of a substep.
  EXPECT_NEAR(robot.pose()(0), 2.5 - 0.495, 0.005);
  EXPECT_LT(robot.pose()(0), 2.5 - 0.495);
  EXPECT_TRUE(robot.in_contact());
  EXPECT_EQ(robot.collisions(), 1);
}

TEST(SimPhysics, ACollisionCountsOncePerContact) {
  const World w = make_world("obstacles:\n  - {type: shrub, center: [3, 0], radius: 0.6, height: 1.0}\n");
  SimOptions o = quiet();
  o.stuck_time = 100;  // no reset in this test
  SimRobot robot(w, ModelOptions{}, o, 1);
  drive(robot, 0.8, 0.0, 5.0);  // hits and keeps pushing for ~2.5 s
  EXPECT_EQ(robot.collisions(), 1);
  drive(robot, 0.8, 0.3, 1.0);  // grinding while turning: same contact
  EXPECT_EQ(robot.collisions(), 1);
  drive(robot, -0.5, 0.0, 1.0);  // back off 0.5 m
  EXPECT_FALSE(robot.in_contact());
  drive(robot, 0.8, 0.0, 2.0);  // and hit it again
  EXPECT_EQ(robot.collisions(), 2);
}

TEST(SimPhysics, TallGrassSlowsTheRobot) {
  const World w = make_world("terrain:\n  - {type: tall_grass, circle: {center: [0, 0], radius: 10}}\n");
  SimRobot robot(w, ModelOptions{}, quiet(), 1);
  drive(robot, 0.8, 0.0, 2.0);
  const double factor = w.types()[static_cast<std::size_t>(w.type_index("tall_grass"))].speed_factor;
  EXPECT_LT(factor, 1.0);
  EXPECT_NEAR(robot.pose()(0), factor * 1.6, 1e-9);
  EXPECT_EQ(robot.collisions(), 0);  // deformable: no collision
}

TEST(SimPhysics, GrassYawNoiseIsSeeded) {
  const World w = World::parse("bounds: [-20, -20, 20, 20]\nstart: [0, 0, 0]\n"
                               "terrain:\n  - {type: tall_grass, circle: {center: [0, 0], radius: 15}}\n", "t.yaml");
  SimRobot a(w, ModelOptions{}, quiet(), 5), b(w, ModelOptions{}, quiet(), 5), c(w, ModelOptions{}, quiet(), 6);
  drive(a, 0.8, 0.0, 5.0);
  drive(b, 0.8, 0.0, 5.0);
  drive(c, 0.8, 0.0, 5.0);
  EXPECT_EQ(a.pose(), b.pose());
  EXPECT_NE(a.pose(), c.pose());
  EXPECT_GT(std::fabs(a.pose()(2)), 1e-4);  // the yaw noise acted
}

TEST(SimPhysics, MudSlipsTheYawRate) {
  const World w = make_world("terrain:\n  - {type: mud, circle: {center: [0, 0], radius: 10}}\n");
  SimRobot robot(w, ModelOptions{}, quiet(), 1);
  drive(robot, 0.0, 1.0, 1.0);
  const double slip = w.types()[static_cast<std::size_t>(w.type_index("mud"))].slip;
  EXPECT_GT(slip, 0.0);
  EXPECT_NEAR(robot.pose()(2), 1.0 - slip, 1e-9);
}

TEST(SimPhysics, ModelGainsAndDelayDriveTheRobot) {
  const World w = make_world("");
  ModelOptions m;
  m.speed_gain = 0.5;
  m.delay = 0.3;
  SimRobot robot(w, m, quiet(), 1);
  drive(robot, 0.8, 0.0, 2.0);
  // 3 steps of delay, then 17 steps at 0.4 m/s.
  EXPECT_NEAR(robot.pose()(0), 17 * 0.1 * 0.4, 1e-9);
}

TEST(SimPhysics, AStuckRobotIsResetToAFreePoseNearby) {
  const World w = make_world("obstacles:\n  - {type: tree, center: [1.2, 0], radius: 0.3, height: 4}\n");
  SimOptions o = quiet();
  SimRobot robot(w, ModelOptions{}, o, 3);
  StepEvents e;
  int steps = 0;
  while (!e.reset && steps < 200) {
    e = robot.step(0.8, 0.0);
    ++steps;
  }
  ASSERT_TRUE(e.reset);
  EXPECT_EQ(robot.resets(), 1);
  EXPECT_EQ(robot.collisions(), 1);
  // Stuck from contact (~0.5 s) for stuck_time (3 s): the reset comes after ~3.5 s.
  EXPECT_GE(steps, 30);
  EXPECT_LE(steps, 45);
  EXPECT_LT(w.box_hits_obstacle(robot.pose(), o.robot_length, o.robot_width, o.reset_clearance), 0);
  const double moved = robot.pose().head<2>().norm();
  EXPECT_GT(moved, 1.0);
  EXPECT_LT(moved, 10.0);
  EXPECT_FALSE(robot.in_contact());
}

// "Moved" is the farthest from where the window began, not the net displacement: driving 0.3 m out
// and back to the start within stuck_time is not stuck; pushing at a tree without moving is.
TEST(SimPhysics, ARobotThatDrivesOutAndBackIsNotStuck) {
  const World w = make_world("");
  SimRobot robot(w, ModelOptions{}, quiet(), 3);
  bool reset = false;
  for (int k = 0; k < 10; ++k) reset = reset || robot.step(0.3, 0.0).reset;   // 1 s forward
  for (int k = 0; k < 10; ++k) reset = reset || robot.step(-0.3, 0.0).reset;  // 1 s back
  for (int k = 0; k < 10; ++k) reset = reset || robot.step(0.0, 0.0).reset;   // 1 s still
  // 3 s window: mean |v| 0.2 m/s > 0.1, net displacement about 0.
  EXPECT_LT(robot.pose().head<2>().norm(), 0.1);
  EXPECT_FALSE(reset);
  EXPECT_EQ(robot.resets(), 0);
}

TEST(SimPhysics, TheBoundsAreAWallButNotACollision) {
  const World w = World::parse("bounds: [-3, -3, 3, 3]\nstart: [0, 0, 0]\n", "b.yaml");
  SimOptions o = quiet();
  o.stuck_time = 100;
  SimRobot robot(w, ModelOptions{}, o, 1);
  drive(robot, 0.8, 0.0, 6.0);
  EXPECT_NEAR(robot.pose()(0), 3 - 0.495, 0.005);
  EXPECT_EQ(robot.collisions(), 0);
  EXPECT_EQ(robot.boundary_contacts(), 1);
}

class ConstantDriver : public Driver {
 public:
  ConstantDriver(double v, double omega) : u_(v, omega) {}
  std::string name() const override { return "constant"; }
  Eigen::Vector2d command(const Observation&) override { return u_; }
  void on_image(double, const cv::Mat&) override { ++images; }
  int images = 0;

 private:
  Eigen::Vector2d u_;
};

TEST(SimLoop, AResetLeavesAGapLongerThanMaxGap) {
  const World w = make_world("obstacles:\n  - {type: tree, center: [1.2, 0], radius: 0.3, height: 4}\n");
  Config config;
  config.sim = quiet();
  Simulation sim(w, config, 1);
  test::TempDir dir;
  sim.start_log(dir / "run");
  ConstantDriver driver(0.8, 0.0);
  const RunSummary s = sim.run(driver, 0.1);  // 6 s: one reset at ~3.5 s
  sim.finish_log(s);
  EXPECT_EQ(s.resets, 1);
  EXPECT_EQ(s.collisions, 1);
  const RunLog log = read_run_log(dir / "run");
  int gaps = 0;
  for (std::size_t i = 1; i < log.odometry.size(); ++i) {
    const double gap = log.odometry.t[i] - log.odometry.t[i - 1];
    if (gap > config.label.max_gap) {
      ++gaps;
      EXPECT_NEAR(gap, config.model.dt + config.sim.reset_gap, 1e-9);
    } else {
      EXPECT_NEAR(gap, config.model.dt, 1e-9);
    }
  }
  EXPECT_EQ(gaps, 1);
  // Every stream has one row per step (camera at 10 Hz = every step), time-aligned.
  EXPECT_EQ(log.odometry.size(), s.steps);
  EXPECT_EQ(log.commands.size(), s.steps);
  EXPECT_EQ(log.images.size(), s.frames);
  EXPECT_EQ(log.images.size(), log.odometry.size());
  EXPECT_EQ(driver.images, static_cast<int>(s.frames));
  EXPECT_NE(log.run_yaml.find("seed: 1"), std::string::npos);
  EXPECT_NE(log.run_yaml.find("world: test.yaml"), std::string::npos);
}

TEST(SimLoop, OdometryIsTheRealizedPosePlusConfiguredNoise) {
  const World w = make_world("");
  Config config;
  config.sim = quiet();
  config.sim.odometry_noise = 0.02;
  Simulation sim(w, config, 9);
  ConstantDriver driver(0.0, 0.0);  // standing still: the realized pose stays at the start
  double sum = 0, sum2 = 0;
  const int n = 1500;
  for (int k = 0; k < n; ++k) {
    sim.step(driver);
    sum += sim.odometry()(0);
    sum2 += sim.odometry()(0) * sim.odometry()(0);
    EXPECT_EQ(sim.pose()(0), 0.0);
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 0.0, 0.002);
  EXPECT_NEAR(sd, 0.02, 0.002);
}

TEST(SimLoop, SameSeedSameRun) {
  const World w = World::load((test::source_dir() / "worlds/tiny.yaml").string());
  Config config;
  auto run = [&](std::uint64_t seed) {
    Simulation sim(w, config, seed);
    ExploreDriver driver(w, driver_region(w, "train"), config.model, seed);
    sim.run(driver, 0.5);
    return sim.pose();
  };
  EXPECT_EQ(run(4), run(4));
  EXPECT_NE(run(4), run(5));
}

TEST(SimLoop, RefusesToReplaceANonRunDirectory) {
  const World w = make_world("");
  Simulation sim(w, Config{}, 1);
  test::TempDir dir;
  std::filesystem::create_directories(dir / "precious");
  io::write_file_atomically(dir / "precious" / "notes.txt", std::string("keep me"));
  EXPECT_THROW(sim.start_log(dir / "precious"), Error);
  EXPECT_TRUE(std::filesystem::exists(dir / "precious" / "notes.txt"));
}

}  // namespace
}  // namespace mepnav::sim

namespace mepnav::sim {
namespace {

/// Predicts a constant tau and records what the Navigator hands it.
class StubPredictor : public ErrorPredictor {
 public:
  explicit StubPredictor(int* histories) : histories_(histories) {}
  int horizon() const override { return 20; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>& frames) override {
    ASSERT_EQ(frames.size(), 2u);
    ASSERT_EQ(frames[0].type(), CV_8UC3);
    ASSERT_EQ(frames[0].rows, 96);
    ++*histories_;
  }
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
    tau.setConstant(v.rows(), 0.1f);
  }

 private:
  int* histories_;
};

TEST(SimLoop, NavigateFeedsRenderedFramesToTheNavigator) {
  const World w = World::load((test::source_dir() / "worlds/tiny.yaml").string());
  Config config;
  Simulation sim(w, config, 3);
  int histories = 0;
  NavigateDriver driver(w, driver_region(w, "train"), config, std::make_unique<StubPredictor>(&histories), 3);
  const RunSummary s = sim.run(driver, 0.25);  // 15 s
  // The history needs an image 1 s old: the Navigator stops for the first ~10 steps, then plans
  // every step with a fresh pair of frames.
  EXPECT_GE(s.planner_stops, 5);
  EXPECT_LE(s.planner_stops, 12);
  EXPECT_EQ(histories, static_cast<int>(s.steps) - s.planner_stops);
  EXPECT_GE(s.goals_given, 1);
  EXPECT_GT(s.distance_m, 3.0);
}

}  // namespace
}  // namespace mepnav::sim

namespace mepnav::sim {
namespace {

TEST(SimLoop, ExploreDrivesIntoObstaclesAndThroughGrass) {
  // The teleoperation stand-in must produce the data the network needs: contacts with obstacles,
  // time in tall grass and on open ground.
  const World w = World::load((test::source_dir() / "worlds/grassland.yaml").string());
  Config config;
  Simulation sim(w, config, 21);
  ExploreDriver driver(w, driver_region(w, "train"), config.model, 21);
  const int grass = w.type_index("tall_grass");
  int on_grass = 0, on_ground = 0, steps = 0;
  while (sim.time() < 180.0) {
    const StepEvents e = sim.step(driver);
    on_grass += e.terrain == grass ? 1 : 0;
    on_ground += e.terrain == 0 ? 1 : 0;
    ++steps;
  }
  std::cout << "explore 3 min: collisions " << sim.robot().collisions() << ", resets " << sim.robot().resets()
            << ", grass " << on_grass << ", ground " << on_ground << " of " << steps << " steps\n";
  EXPECT_GE(sim.robot().collisions(), 2);
  EXPECT_GT(on_grass, steps / 10);
  EXPECT_GT(on_ground, steps / 4);
  EXPECT_GT(sim.robot().distance_travelled(), 40.0);
}

TEST(SimLoop, ExploreSwervesAwayFromObstaclesItAimsAt) {
  // One shrub in a small region: the obstacle runs all aim at it. When every one of them swerves,
  // the robot touches the shrub far less often than when none does (same seeds, 3 minutes each).
  const World w = World::parse("bounds: [-10, -10, 10, 10]\nstart: [-4, 0, 0]\n"
                               "regions:\n  r: [-6, -6, 6, 6]\n"
                               "obstacles:\n  - {type: shrub, center: [0, 0], radius: 0.7, height: 1.1}\n",
                               "one_shrub.yaml");
  Config config;
  auto collisions = [&](double swerve_fraction) {
    int total = 0;
    for (std::uint64_t seed : {31, 32, 33}) {
      Simulation sim(w, config, seed);
      ExploreDriver driver(w, w.region("r"), config.model, seed, swerve_fraction);
      while (sim.time() < 180.0) sim.step(driver);
      total += sim.robot().collisions();
    }
    return total;
  };
  const int never = collisions(0.0), always = collisions(1.0);
  std::cout << "explore 3 x 3 min at one shrub: collisions without swerves " << never << ", with swerves " << always << "\n";
  EXPECT_LT(3 * always, 2 * never);  // at most two thirds as many
}

}  // namespace
}  // namespace mepnav::sim
