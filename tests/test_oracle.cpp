// The oracle predictor (sim/oracle.hpp): the simulator's own noise-free model error of each
// candidate sequence, against closed forms of the physics.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/sim/oracle.hpp"
#include "mepnav/sim/robot.hpp"
#include "mepnav/sim/world.hpp"
#include "oracle_test_support.hpp"

namespace mepnav::sim {
namespace {


// A robot at the world's start (default config: actuation noise on, which the probe must ignore)
// and the oracle's tau of the three candidates from there.
struct OracleAtStart {
  explicit OracleAtStart(const std::string& world_body)
      : world(test::oracle_world(world_body)), robot(world, config.model, config.sim, 3), oracle(config, &robot) {
    Eigen::ArrayXXf v, omega;
    test::oracle_candidates(v, omega);
    oracle.predict(v, omega, tau);
  }
  const Config config;
  const World world;
  SimRobot robot;
  OraclePredictor oracle;
  Eigen::ArrayXf tau;
};

TEST(Oracle, OpenGroundHasNoModelErrorAndTheNoiseIsOff) {
  const OracleAtStart o("");
  const Eigen::ArrayXf& tau = o.tau;
  ASSERT_EQ(tau.size(), 3);
  EXPECT_LT(tau[0], 1e-5f);
  // The arc differs only by the physics' 5 substeps against the canonical single Euler step per
  // 0.1 s (about 0.05 m after a 2 s, 1 rad/s arc), well below the bias beta v_max H dt = 0.16 m.
  EXPECT_GT(tau[1], 0.01f);
  EXPECT_LT(tau[1], 0.08f);
  EXPECT_EQ(tau[2], 0.0f);
}

TEST(Oracle, AShrubAheadStopsTheStraightSequenceNotTheTurn) {
  // Shrub edge 1.0 m ahead of the box's front (0.5 m half length): straight at 0.8 m/s for 2 s
  // stops after about 1.0 of its 1.6 m, so tau is about 0.6 m; the left arc passes.
  const OracleAtStart o("obstacles:\n  - {type: shrub, center: [2.2, -0.3], radius: 0.7, height: 1.1}\n");
  const Eigen::ArrayXf& tau = o.tau;
  EXPECT_GT(tau[0], 0.45f);
  EXPECT_LT(tau[0], 0.75f);
  EXPECT_LT(tau[1], 0.08f);  // the open-ground arc's discretisation error, as above
  EXPECT_EQ(tau[2], 0.0f);
  // Predicting moved nothing and counted nothing.
  EXPECT_EQ(o.robot.pose(), Eigen::Vector3d(0, 0, 0));
  EXPECT_EQ(o.robot.collisions(), 0);
}

TEST(Oracle, TallGrassCostsItsSpeedShortfall) {
  // Built-in tall grass keeps 0.9 of the speed: (1 - 0.9) x 0.8 m/s x 2 s = 0.16 m.
  const OracleAtStart o("terrain:\n  - {type: tall_grass, circle: {center: [0, 0], radius: 10}}\n");
  EXPECT_NEAR(o.tau[0], 0.16f, 1e-4f);
}

TEST(Oracle, TheRobotsStateAfterPredictingIsUntouched) {
  // Same seed, same commands: a robot the oracle probed drives exactly like one it did not.
  const World w = test::oracle_world("terrain:\n  - {type: tall_grass, circle: {center: [0, 0], radius: 10}}\n");
  const Config config;
  SimRobot probed(w, config.model, config.sim, 9), plain(w, config.model, config.sim, 9);
  OraclePredictor oracle(config, &probed);
  Eigen::ArrayXXf v, omega;
  Eigen::ArrayXf tau;
  test::oracle_candidates(v, omega);
  for (int k = 0; k < 30; ++k) {
    oracle.predict(v, omega, tau);
    probed.step(0.6, 0.2);
    plain.step(0.6, 0.2);
  }
  EXPECT_EQ(probed.pose(), plain.pose());
}

TEST(Oracle, WithoutARobotEveryPredictionIsNaNAndAWrongHistoryThrows) {
  const Config config;
  OraclePredictor oracle(config);
  Eigen::ArrayXXf v, omega;
  Eigen::ArrayXf tau;
  test::oracle_candidates(v, omega);
  oracle.predict(v, omega, tau);
  ASSERT_EQ(tau.size(), 3);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(std::isnan(tau[i]));
  EXPECT_EQ(oracle.horizon(), config.label.horizon);
  EXPECT_THROW(oracle.set_image_history(std::vector<cv::Mat>(1)), Error);
  EXPECT_NO_THROW(oracle.set_image_history(std::vector<cv::Mat>(2)));
}

}  // namespace
}  // namespace mepnav::sim
