// The control loop against bad input (issue 14, "The control loop"): the Navigator with the real
// network (a tiny configuration, weights saved and loaded through the file path a robot uses) is fed
// NaN and Inf states and times, empty, black, tiny, huge and wrong-type images, a goal at the robot
// and goals 1e9 m away. Every call must return (command() is noexcept: a throw would terminate this
// test), with finite v and omega, a named status, and for every stop a zero command and a message.
// Weights files that cannot be used fail at load time with mepnav::Error naming the file.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <limits>

#include <opencv2/core.hpp>

#include "mepnav/error.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/safetensors.hpp"
#include "mepnav/plan/navigator.hpp"
#include "nn_test_config.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();
const double kInf = std::numeric_limits<double>::infinity();

class NavigatorRobustness : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = test::tiny_network_config();
    nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(config_));
    weights_ = (dir_ / "weights.safetensors").string();
    nn::save_weights(net, weights_);
  }
  std::unique_ptr<Navigator> make() {
    return std::make_unique<Navigator>(config_, load_error_predictor(weights_, config_));
  }
  /// Frames at 10 Hz over [t0, t1] so that a full history exists at t1.
  static void feed(Navigator& nav, double t0, double t1, const cv::Mat& image) {
    for (double t = t0; t <= t1 + 1e-9; t += 0.1) nav.push_image(t, image);
  }
  /// The contract of every command.
  static void expect_sane(const NavCommand& c, const std::string& what) {
    SCOPED_TRACE(what);
    EXPECT_TRUE(std::isfinite(c.v)) << c.v;
    EXPECT_TRUE(std::isfinite(c.omega)) << c.omega;
    EXPECT_NE(to_string(c.status), "unknown");
    if (c.status != NavStatus::kOk) {
      EXPECT_EQ(c.v, 0.0);
      EXPECT_EQ(c.omega, 0.0);
      EXPECT_FALSE(c.message.empty());
    }
  }

  test::TempDir dir_;
  Config config_;
  std::string weights_;
};

TEST_F(NavigatorRobustness, NonFiniteStatesAndTimes) {
  auto nav = make();
  const cv::Mat image(24, 32, CV_8UC3, cv::Scalar(90, 120, 60));
  feed(*nav, 0.0, 2.0, image);
  ASSERT_EQ(nav->command(2.0, {0, 0, 0}, {5, 0}).status, NavStatus::kOk);
  for (const Eigen::Vector3d state : {Eigen::Vector3d(kNaN, 0, 0), Eigen::Vector3d(0, kNaN, 0), Eigen::Vector3d(0, 0, kNaN),
                                      Eigen::Vector3d(kInf, 0, 0), Eigen::Vector3d(0, -kInf, 0), Eigen::Vector3d(0, 0, kInf)}) {
    const NavCommand c = nav->command(2.0, state, {5, 0});
    expect_sane(c, "state");
    EXPECT_EQ(c.status, NavStatus::kInvalidState);
  }
  for (const double t : {kNaN, kInf, -kInf}) {
    const NavCommand c = nav->command(t, {0, 0, 0}, {5, 0});
    expect_sane(c, "time");
    EXPECT_EQ(c.status, NavStatus::kInvalidState);
  }
  for (const Eigen::Vector2d goal : {Eigen::Vector2d(kNaN, 0), Eigen::Vector2d(0, kInf)}) {
    const NavCommand c = nav->command(2.0, {0, 0, 0}, goal);
    expect_sane(c, "goal");
    EXPECT_EQ(c.status, NavStatus::kInvalidGoal);
  }
  // A huge but finite state: the planner's float rollouts lose it; whatever the status, it is sane.
  expect_sane(nav->command(2.0, {1e300, -1e300, 1e10}, {5, 0}), "huge state");
  // And the loop recovers once the input is good again.
  EXPECT_EQ(nav->command(2.0, {0, 0, 0}, {5, 0}).status, NavStatus::kOk);
}

TEST_F(NavigatorRobustness, BadImages) {
  auto nav = make();
  // No image at all.
  NavCommand c = nav->command(0.0, {0, 0, 0}, {5, 0});
  expect_sane(c, "no images");
  EXPECT_EQ(c.status, NavStatus::kNoImages);
  // Rejected on push: empty, 16-bit, 2 channels, float; none reaches the predictor.
  EXPECT_FALSE(nav->push_image(0.0, cv::Mat()));
  EXPECT_FALSE(nav->push_image(0.0, cv::Mat(24, 32, CV_16UC3, cv::Scalar::all(1000))));
  EXPECT_FALSE(nav->push_image(0.0, cv::Mat(24, 32, CV_8UC2, cv::Scalar::all(1))));
  EXPECT_FALSE(nav->push_image(0.0, cv::Mat(24, 32, CV_32FC3, cv::Scalar::all(0.5))));
  EXPECT_FALSE(nav->push_image(kNaN, cv::Mat(24, 32, CV_8UC3)));
  EXPECT_EQ(nav->rejected_images(), 5u);
  c = nav->command(0.0, {0, 0, 0}, {5, 0});
  expect_sane(c, "only rejected images");
  EXPECT_EQ(c.status, NavStatus::kNoImages);
  // Accepted and resized by the network: black, 1 x 1, grey, BGRA, much larger than the network's input.
  const std::vector<cv::Mat> images{cv::Mat(24, 32, CV_8UC3, cv::Scalar::all(0)), cv::Mat(1, 1, CV_8UC3, cv::Scalar::all(7)),
                                    cv::Mat(3, 500, CV_8UC1, cv::Scalar::all(200)),
                                    cv::Mat(48, 64, CV_8UC4, cv::Scalar(1, 2, 3, 4)),
                                    cv::Mat(720, 1280, CV_8UC3, cv::Scalar(255, 255, 255))};
  double t = 1.0;
  for (const cv::Mat& image : images) {
    auto fresh = make();
    feed(*fresh, t - 1.0, t, image);
    c = fresh->command(t, {0, 0, 0}, {5, 0});
    expect_sane(c, "image " + std::to_string(image.rows) + "x" + std::to_string(image.cols));
    EXPECT_EQ(c.status, NavStatus::kOk) << c.message;
    t += 1.0;
  }
  // Stale: the newest image is long gone; incomplete: only one frame of a two-frame history.
  c = nav->command(100.0, {0, 0, 0}, {5, 0});
  auto single = make();
  single->push_image(10.0, images[0]);
  const NavCommand incomplete = single->command(10.0, {0, 0, 0}, {5, 0});
  expect_sane(incomplete, "incomplete");
  EXPECT_EQ(incomplete.status, NavStatus::kIncompleteHistory);
  const NavCommand stale = single->command(1e9, {0, 0, 0}, {5, 0});
  expect_sane(stale, "stale");
  EXPECT_EQ(stale.status, NavStatus::kStaleImages);
}

TEST_F(NavigatorRobustness, GoalAtTheRobotAndFarAway) {
  auto nav = make();
  feed(*nav, 0.0, 2.0, cv::Mat(24, 32, CV_8UC3, cv::Scalar(90, 120, 60)));
  NavCommand c = nav->command(2.0, {3, 4, 0.5}, {3, 4});
  expect_sane(c, "goal at the robot");
  EXPECT_EQ(c.status, NavStatus::kGoalReached);
  for (const Eigen::Vector2d goal : {Eigen::Vector2d(1e9, 0), Eigen::Vector2d(-1e9, 1e9), Eigen::Vector2d(0, -1e9),
                                     Eigen::Vector2d(1e300, 1e300)}) {
    c = nav->command(2.0, {0, 0, 0}, goal);
    expect_sane(c, "far goal");
    EXPECT_NE(c.status, NavStatus::kInvalidGoal);
  }
  // 1e9 m straight ahead: drive forward.
  c = nav->command(2.0, {0, 0, 0}, {1e9, 0});
  EXPECT_EQ(c.status, NavStatus::kOk) << c.message;
  EXPECT_GT(c.v, 0.0);
}

TEST_F(NavigatorRobustness, WeightsThatFailToLoadAreReportedAtLoad) {
  const std::string bytes = [&] {
    std::ifstream in(weights_, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }();
  auto error_for = [&](const std::string& name, const std::string& contents) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path, std::ios::binary) << contents;
    try {
      load_error_predictor(path, config_);
    } catch (const Error& e) {
      EXPECT_EQ(e.where().file, path);
      return std::string(e.what());
    }
    ADD_FAILURE() << name << " loaded";
    return std::string();
  };
  EXPECT_NE(error_for("missing-dir/none.safetensors", "").find("none.safetensors"), std::string::npos);
  EXPECT_NE(error_for("truncated.safetensors", bytes.substr(0, bytes.size() / 2)).find("past the end"), std::string::npos);
  EXPECT_NE(error_for("empty.safetensors", "").find("fewer than the 8-byte"), std::string::npos);
  // One NaN weight: before issue 14 it loaded, predictions were NaN and the Navigator stopped forever.
  nn::SafetensorsFile f = nn::parse_safetensors(bytes, "w");
  f.tensors.begin()->second.data[0] = std::numeric_limits<float>::quiet_NaN();
  const std::string nan_error = error_for("nan.safetensors", nn::serialize_safetensors(f));
  EXPECT_NE(nan_error.find("field '" + f.tensors.begin()->first + "': element 0 is NaN"), std::string::npos) << nan_error;
  // A predictor that throws or returns NaN in the loop is a status, not an exception.
  class Failing : public ErrorPredictor {
   public:
    explicit Failing(bool nan) : nan_(nan) {}
    int horizon() const override { return 4; }
    int history_frames() const override { return 2; }
    void set_image_history(const std::vector<cv::Mat>&) override {}
    void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
      if (!nan_) throw Error("weights went away");
      tau.setConstant(v.rows(), std::numeric_limits<float>::quiet_NaN());
    }
    bool nan_;
  };
  for (const bool nan : {false, true}) {
    Navigator nav(config_, std::make_unique<Failing>(nan));
    feed(nav, 0.0, 2.0, cv::Mat(24, 32, CV_8UC3, cv::Scalar::all(50)));
    const NavCommand c = nav.command(2.0, {0, 0, 0}, {5, 0});
    expect_sane(c, nan ? "NaN predictor" : "throwing predictor");
    EXPECT_EQ(c.status, nan ? NavStatus::kPlannerFailed : NavStatus::kPredictorFailed);
  }
}

}  // namespace
}  // namespace mepnav
