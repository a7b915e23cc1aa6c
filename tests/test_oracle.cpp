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

namespace mepnav::sim {
namespace {

World make_world(const std::string& body) {
  return World::parse("bounds: [-20, -20, 20, 20]\nstart: [0, 0, 0]\n" + body, "oracle.yaml");
}

// Three sequences of H = 20: straight at v_max, a left arc, standing still.
void candidates(Eigen::ArrayXXf& v, Eigen::ArrayXXf& omega) {
  v.resize(3, 20);
  omega.resize(3, 20);
  v.row(0).setConstant(0.8f);
  omega.row(0).setZero();
  v.row(1).setConstant(0.8f);
  omega.row(1).setConstant(1.0f);
  v.row(2).setZero();
  omega.row(2).setZero();
}

// A robot at the world's start (default config: actuation noise on, which the probe must ignore)
// and the oracle's tau of the three candidates from there.
struct OracleAtStart {
  explicit OracleAtStart(const std::string& world_body)
      : world(make_world(world_body)), robot(world, config.model, config.sim, 3), oracle(config, &robot) {
    Eigen::ArrayXXf v, omega;
    candidates(v, omega);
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
  const World w = make_world("terrain:\n  - {type: tall_grass, circle: {center: [0, 0], radius: 10}}\n");
  const Config config;
  SimRobot probed(w, config.model, config.sim, 9), plain(w, config.model, config.sim, 9);
  OraclePredictor oracle(config, &probed);
  Eigen::ArrayXXf v, omega;
  Eigen::ArrayXf tau;
  candidates(v, omega);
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
  candidates(v, omega);
  oracle.predict(v, omega, tau);
  ASSERT_EQ(tau.size(), 3);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(std::isnan(tau[i]));
  EXPECT_EQ(oracle.horizon(), config.planner.horizon);
  EXPECT_THROW(oracle.set_image_history(std::vector<cv::Mat>(1)), Error);
  EXPECT_NO_THROW(oracle.set_image_history(std::vector<cv::Mat>(2)));
}

TEST(Oracle, RankCorrelationIsSpearmans) {
  Eigen::ArrayXf a(5), b(5), c(5), flat(5);
  a << 1, 2, 3, 4, 5;
  b << 10, 20, 30, 40, 50;
  c << 5, 4, 3, 2, 1;
  flat.setConstant(0.3f);
  EXPECT_NEAR(rank_correlation(a, b), 1.0, 1e-12);
  EXPECT_NEAR(rank_correlation(a, c), -1.0, 1e-12);
  EXPECT_EQ(rank_correlation(a, flat), 0.0);
  // Ties share their average rank: ranks of t are (0.5, 0.5, 2, 3, 4) -> hand-computed 0.9747.
  Eigen::ArrayXf t(5);
  t << 7, 7, 8, 9, 10;
  EXPECT_NEAR(rank_correlation(a, t), 0.974679, 1e-6);
}

// Answers a fixed tau~ per candidate, as a network would.
class FixedPredictor : public ErrorPredictor {
 public:
  explicit FixedPredictor(Eigen::ArrayXf tau) : tau_(std::move(tau)) {}
  int horizon() const override { return 20; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>&) override {}
  void predict(const Eigen::ArrayXXf&, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override { tau = tau_; }

 private:
  Eigen::ArrayXf tau_;
};

TEST(Oracle, TheShadowAnswersLikeTheNetworkAndRecordsHowWrongItWas) {
  // Shrub ahead: the oracle ranks straight (0) worst, the arc (1) and standing (2) low. A network
  // that ranks straight best is anti-correlated and its favourite has a large oracle regret.
  const World w = make_world("obstacles:\n  - {type: shrub, center: [2.2, -0.3], radius: 0.7, height: 1.1}\n");
  const Config config;
  SimRobot robot(w, config.model, config.sim, 3);
  Eigen::ArrayXf wrong(3);
  wrong << 0.05f, 0.9f, 0.5f;
  ShadowedPredictor shadow(std::make_unique<FixedPredictor>(wrong), config);
  shadow.attach(&robot, [] { return 12.5; });
  Eigen::ArrayXXf v, omega;
  Eigen::ArrayXf tau;
  candidates(v, omega);
  shadow.predict(v, omega, tau);
  ASSERT_EQ(tau.size(), 3);
  EXPECT_TRUE((tau == wrong).all());
  ASSERT_EQ(shadow.records().size(), 1u);
  const OracleAgreement& a = shadow.records()[0];
  EXPECT_EQ(a.t, 12.5);
  EXPECT_LT(a.rank_correlation, -0.4);
  EXPECT_FLOAT_EQ(float(a.favourite_tau), 0.05f);
  EXPECT_GT(a.favourite_oracle_tau, 0.45);  // the straight sequence into the shrub
  EXPECT_EQ(a.best_oracle_tau, 0.0);        // standing still
}

}  // namespace
}  // namespace mepnav::sim
