// The shadow oracle (experiment/shadow.hpp): Spearman's rank correlation, and a shadowed predictor
// that answers like the network and records how the oracle disagreed.
#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "mepnav/config.hpp"
#include "mepnav/experiment/shadow.hpp"
#include "mepnav/sim/robot.hpp"
#include "mepnav/sim/world.hpp"
#include "oracle_test_support.hpp"

namespace mepnav::experiment {
namespace {

using sim::SimRobot;
using sim::World;


TEST(Shadow, RankCorrelationIsSpearmans) {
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

TEST(Shadow, TheShadowAnswersLikeTheNetworkAndRecordsHowWrongItWas) {
  // Shrub ahead: the oracle ranks straight (0) worst, the arc (1) and standing (2) low. A network
  // that ranks straight best is anti-correlated and its favourite has a large oracle regret.
  const World w = test::oracle_world("obstacles:\n  - {type: shrub, center: [2.2, -0.3], radius: 0.7, height: 1.1}\n");
  const Config config;
  SimRobot robot(w, config.model, config.sim, 3);
  Eigen::ArrayXf wrong(3);
  wrong << 0.05f, 0.9f, 0.5f;
  ShadowedPredictor shadow(std::make_unique<FixedPredictor>(wrong), config);
  shadow.attach(&robot, [] { return 12.5; });
  Eigen::ArrayXXf v, omega;
  Eigen::ArrayXf tau;
  test::oracle_candidates(v, omega);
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
}  // namespace mepnav::experiment
