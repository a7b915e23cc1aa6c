// mepnav-plan end to end: JSON output, determinism, the overlay, a real weights file, bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "mepnav/nn/model_error_net.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

using test::TempDir;

std::string plan_cli() { return (test::tools_dir() / "mepnav-plan").string(); }

struct Images {
  std::string current, previous;
};

Images write_images(const TempDir& dir) {
  cv::Mat a(96, 128, CV_8UC3, cv::Scalar(60, 140, 70)), b(96, 128, CV_8UC3, cv::Scalar(70, 130, 80));
  a(cv::Rect(0, 0, 128, 40)).setTo(cv::Scalar(220, 180, 120));
  b(cv::Rect(0, 0, 128, 42)).setTo(cv::Scalar(220, 180, 120));
  Images im{(dir / "current.png").string(), (dir / "previous.png").string()};
  cv::imwrite(im.current, a);
  cv::imwrite(im.previous, b);
  return im;
}

nlohmann::json run_json(const std::string& args, int expected_status = 0) {
  std::string out;
  const int status = test::run_command("(" + plan_cli() + " " + args + " 2>/dev/null)", &out);
  EXPECT_EQ(status, expected_status) << out;
  try {
    return nlohmann::json::parse(out);
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not JSON: " << out;
    return {};
  }
}

TEST(PlanCli, GoalOnlyPrintsOneJsonObject) {
  const auto j = run_json("--weights none --state 1,2,0.3 --goal 6,4");
  for (const char* key : {"v", "omega", "best_reward", "mean_reward", "effective_samples", "dropped_samples", "status"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["status"], "ok");
  EXPECT_GE(j["v"].get<double>(), 0.0);
  EXPECT_LE(j["v"].get<double>(), 0.8);
  EXPECT_LE(std::fabs(j["omega"].get<double>()), 1.0);
  EXPECT_GE(j["effective_samples"].get<double>(), 1.0);
  EXPECT_LE(j["effective_samples"].get<double>(), 128.0);
  EXPECT_GE(j["best_reward"].get<double>(), j["mean_reward"].get<double>());
  EXPECT_EQ(j["dropped_samples"], 0);
}

TEST(PlanCli, SameSeedSameOutputOtherSeedOtherOutput) {
  const auto a = run_json("--weights none --state 0,0,0 --goal 5,2 --seed 3");
  const auto b = run_json("--weights none --state 0,0,0 --goal 5,2 --seed 3");
  const auto c = run_json("--weights none --state 0,0,0 --goal 5,2 --seed 4");
  EXPECT_EQ(a.dump(), b.dump());
  EXPECT_NE(a["v"], c["v"]);
}

TEST(PlanCli, WarmStartedStepsHeadForTheGoal) {
  // Goal to the left: after a few warm-started steps the command turns left (omega > 0) at speed.
  const auto j = run_json("--weights none --state 0,0,0 --goal 3,3 --steps 30");
  EXPECT_GT(j["omega"].get<double>(), 0.1);
  EXPECT_GT(j["v"].get<double>(), 0.3);
}

TEST(PlanCli, GoalReachedIsAStopWithItsStatus) {
  const auto j = run_json("--weights none --state 0,0,0 --goal 0.2,0.1");
  EXPECT_EQ(j["status"], "goal_reached");
  EXPECT_EQ(j["v"], 0.0);
  EXPECT_EQ(j["omega"], 0.0);
}

TEST(PlanCli, OverlayIsWrittenAsAPng) {
  TempDir dir;
  const Images im = write_images(dir);
  const std::string out = (dir / "overlay.png").string();
  run_json("--weights none --images " + im.current + " " + im.previous + " --state 0,0,0 --goal 5,1 --steps 10 --overlay " + out);
  const cv::Mat picture = cv::imread(out);
  ASSERT_FALSE(picture.empty());
  EXPECT_EQ(picture.rows, 384);
  EXPECT_EQ(picture.cols, 512 + 4 + 384);  // camera panel (128 x 96 scaled to 384 rows) + gap + top-down
  // The camera panel has red (sampled) and blue (chosen) pixels drawn over the ground.
  int red = 0, blue = 0;
  for (int r = 0; r < picture.rows; ++r)
    for (int c = 0; c < 512; ++c) {
      const cv::Vec3b p = picture.at<cv::Vec3b>(r, c);
      if (p[2] > 150 && p[1] < 80 && p[0] < 80) ++red;
      if (p[0] > 200 && p[1] < 100 && p[2] < 60) ++blue;
    }
  EXPECT_GT(red, 200);
  EXPECT_GT(blue, 50);
}

TEST(PlanCli, PlansWithARealWeightsFile) {
  TempDir dir;
  const Images im = write_images(dir);
  const Config c;
  nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(c));
  net.initialize(11);
  const std::string weights = (dir / "net.safetensors").string();
  nn::save_weights(net, weights);
  const auto j = run_json("--weights " + weights + " --images " + im.current + " " + im.previous +
                          " --state 0,0,0 --goal 5,0");
  EXPECT_EQ(j["status"], "ok");
  EXPECT_LE(j["v"].get<double>(), 0.8);
  // Two images are required with a network.
  std::string out;
  EXPECT_EQ(test::run_command(plan_cli() + " --weights " + weights + " --images " + im.current +
                                  " --state 0,0,0 --goal 5,0", &out), 1);
  EXPECT_NE(out.find("--images"), std::string::npos) << out;
}

TEST(PlanCli, BadInputIsOneLineAndNonZero) {
  TempDir dir;
  std::string out;
  EXPECT_EQ(test::run_command(plan_cli() + " --weights none --state 0,0 --goal 5,0", &out), 1);
  EXPECT_NE(out.find("--state"), std::string::npos) << out;
  EXPECT_EQ(test::run_command(plan_cli() + " --weights none --state 0,0,zero --goal 5,0", &out), 1);
  EXPECT_NE(out.find("--state"), std::string::npos) << out;
  EXPECT_EQ(test::run_command(plan_cli() + " --weights none --state 0,0,0 --goal 5,nan", &out), 1);
  EXPECT_NE(out.find("--goal"), std::string::npos) << out;
  const std::string missing = (dir / "missing.png").string();
  EXPECT_EQ(test::run_command(plan_cli() + " --weights none --images " + missing + " --state 0,0,0 --goal 5,0", &out), 1);
  EXPECT_NE(out.find(missing), std::string::npos) << out;
  const std::string no_weights = (dir / "none.safetensors").string();
  const Images im = write_images(dir);
  EXPECT_EQ(test::run_command(plan_cli() + " --weights " + no_weights + " --images " + im.current + " " + im.previous +
                                  " --state 0,0,0 --goal 5,0", &out), 1);
  EXPECT_NE(out.find(no_weights), std::string::npos) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
  // A bad config key is reported with file and line.
  const std::string yaml = (dir / "bad.yaml").string();
  {
    std::ofstream f(yaml);
    f << "planner:\n  samples: 0\n";
  }
  EXPECT_EQ(test::run_command(plan_cli() + " --weights none --config " + yaml + " --state 0,0,0 --goal 5,0", &out), 1);
  EXPECT_NE(out.find("bad.yaml:2"), std::string::npos) << out;
  EXPECT_NE(out.find("planner.samples"), std::string::npos) << out;
}

}  // namespace
}  // namespace mepnav
