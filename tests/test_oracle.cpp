// The oracle predictor (sim/oracle.hpp): the simulator's own noise-free model error of each
// candidate sequence, against closed forms of the physics.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/sim/oracle.hpp"
#include "mepnav/sim/robot.hpp"
#include "mepnav/sim/simulation.hpp"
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

// The view-limited oracle (sim.oracle_view): the shrub ahead stops the straight candidate only
// while the oracle knows it, from the frames the network's history would hold (frames) or from
// any frame so far (seen).
struct ViewLimitedOracle {
  explicit ViewLimitedOracle(OracleView view)
      : config(with_view(view)),
        world(test::oracle_world("obstacles:\n  - {type: shrub, center: [2.2, -0.3], radius: 0.7, height: 1.1}\n")),
        robot(world, config.model, config.sim, 3),
        oracle(config) {
    oracle.attach(&robot, [this] { return now; });
    test::oracle_candidates(v, omega);
  }
  static Config with_view(OracleView view) {
    Config c;
    c.sim.oracle_view = view;
    return c;
  }
  // The straight candidate's tau after setting the history at time t.
  float straight_tau(double t) {
    now = t;
    oracle.set_image_history(std::vector<cv::Mat>(2));
    oracle.predict(v, omega, tau);
    return tau[0];
  }
  const Config config;
  const World world;
  SimRobot robot;
  OraclePredictor oracle;
  Eigen::ArrayXXf v, omega;
  Eigen::ArrayXf tau;
  double now = 0;
};

TEST(Oracle, TheFramesViewKnowsOnlyWhatTheHistorysFramesShowed) {
  ViewLimitedOracle o(OracleView::kFrames);
  const double spacing = o.config.label.history_spacing * o.config.model.dt;  // 1 s
  EXPECT_LT(o.straight_tau(0.0), 0.08f);  // no frame yet: nothing known, the shrub is driven through
  // Frames every 0.1 s as the clock runs; only the one at t = 0 shows the shrub.
  int frame = 0;
  const auto frames_until = [&](double t) {
    for (; 0.1 * frame <= t + 1e-9; ++frame)
      o.oracle.observe_frame(0.1 * frame, frame == 0 ? std::vector<int>{0} : std::vector<int>{});
  };
  const OracleAtStart exact("obstacles:\n  - {type: shrub, center: [2.2, -0.3], radius: 0.7, height: 1.1}\n");
  // At t = 0.3 the frame at 0 is 0.7 s from t - spacing, beyond navigator.max_image_age (0.5 s):
  // not a history frame, and the current one (0.3) does not show the shrub.
  frames_until(0.3);
  EXPECT_LT(o.straight_tau(0.3), 0.08f);
  // The history at t = spacing holds the frames at spacing and 0: the shrub is known, tau as the exact oracle's.
  frames_until(spacing);
  EXPECT_FLOAT_EQ(o.straight_tau(spacing), exact.tau[0]);
  EXPECT_EQ(o.oracle.known_obstacles(), (std::vector<std::uint8_t>{1}));
  // The frame at 0 stays in the history while it is the nearest one to t - spacing.
  frames_until(spacing + 0.04);
  EXPECT_FLOAT_EQ(o.straight_tau(spacing + 0.04), exact.tau[0]);
  frames_until(spacing + 0.1);
  EXPECT_LT(o.straight_tau(spacing + 0.1), 0.08f);
  frames_until(3.0);
  EXPECT_LT(o.straight_tau(3.0), 0.08f);
  EXPECT_EQ(o.oracle.known_obstacles(), (std::vector<std::uint8_t>{0}));
  // Indices outside the world are ignored, not written.
  o.oracle.observe_frame(3.1, {7, -1});
  EXPECT_LT(o.straight_tau(3.1), 0.08f);
}

TEST(Oracle, TheSeenViewRemembersEveryFrameAndTheExactViewIgnoresThem) {
  ViewLimitedOracle seen(OracleView::kSeen);
  EXPECT_LT(seen.straight_tau(0.0), 0.08f);
  seen.oracle.observe_frame(0.0, {0});
  for (int k = 1; k <= 100; ++k) seen.oracle.observe_frame(0.1 * k, {});
  EXPECT_GT(seen.straight_tau(10.0), 0.45f);  // seen 10 s ago, still known
  ViewLimitedOracle exact(OracleView::kExact);
  exact.oracle.observe_frame(0.0, {});
  EXPECT_GT(exact.straight_tau(0.0), 0.45f);
  EXPECT_TRUE(exact.oracle.known_obstacles().empty());
}

TEST(Oracle, TheSimulationTellsTheOracleWhatEachFrameDrew) {
  // Through Simulation::set_frame_observer, as run_course wires it: the robot faces the shrub, so
  // the first frame draws it and the frames oracle charges the straight candidate.
  Config config;
  config.sim.oracle_view = OracleView::kFrames;
  config.camera.image_width = 32;
  config.camera.image_height = 24;
  const World world = test::oracle_world(
      "obstacles:\n  - {type: shrub, center: [2.2, -0.3], radius: 0.7, height: 1.1}\n"
      "  - {type: shrub, center: [-3, 0], radius: 0.7, height: 1.1}\n");
  Simulation sim(world, config, 5);
  OraclePredictor oracle(config);
  oracle.attach(&sim.robot(), [&sim] { return sim.time(); });
  sim.set_frame_observer([&oracle](double t, const std::vector<int>& drawn) { oracle.observe_frame(t, drawn); });
  struct Still : Driver {
    std::string name() const override { return "still"; }
    Eigen::Vector2d command(const Observation&) override { return {0, 0}; }
  } still;
  sim.step(still);
  oracle.set_image_history(std::vector<cv::Mat>(2));
  EXPECT_EQ(oracle.known_obstacles(), (std::vector<std::uint8_t>{1, 0}));  // the one behind is not shown
  Eigen::ArrayXXf v, omega;
  Eigen::ArrayXf tau;
  test::oracle_candidates(v, omega);
  oracle.predict(v, omega, tau);
  EXPECT_GT(tau[0], 0.45f);
}

}  // namespace
}  // namespace mepnav::sim
