// mepnav-train and mepnav-predict end to end on a small synthetic dataset.
#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "mepnav/config.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "synthetic_dataset.hpp"
#include "test_support.hpp"

namespace {

using namespace mepnav;

Config cli_config() {
  Config c;
  c.network.image_rows = 24;
  c.network.image_cols = 32;
  c.network.conv_channels = {4, 4};
  c.network.conv_kernels = {3, 3};
  c.network.conv_strides = {2, 2};
  c.network.image_fc = 16;
  c.network.image_embedding = 8;
  c.network.init_hidden = 8;
  c.network.action_hidden = 4;
  c.network.action_embedding = 4;
  c.network.lstm_hidden = 4;
  c.network.head_hidden = {8};
  c.label.horizon = 5;
  c.train.epochs = 2;
  c.train.val_block = 2.0;
  c.train.threads = 2;
  return c;
}

struct CliFixture {
  test::TempDir dir;
  std::string config_path = (dir / "mepnav.yaml").string();
  std::string data = (dir / "data").string();
  CliFixture() {
    test::SyntheticDatasetOptions o;
    o.runs = 2;
    o.samples_per_run = 30;
    test::write_synthetic_dataset(dir / "data", o);
    std::ofstream(config_path) << to_yaml(cli_config());
  }
  std::string tool(const std::string& name) const { return (test::tools_dir() / name).string(); }
};

TEST(TrainCli, TrainsThenPredictsThroughTheBatchedPath) {
  CliFixture f;
  const std::string weights = (f.dir / "out" / "w.safetensors").string();
  std::string out;
  ASSERT_EQ(test::run_command(f.tool("mepnav-train") + " --data " + f.data + " --out " + weights + " --config " +
                                  f.config_path,
                              &out),
            0)
      << out;
  EXPECT_NE(out.find("epoch 2/2 batch"), std::string::npos) << out;
  EXPECT_NE(out.find("samples/s ETA"), std::string::npos) << out;
  EXPECT_NE(out.find("trained 2 epoch(s)"), std::string::npos) << out;
  EXPECT_TRUE(std::filesystem::exists(f.dir / "out" / "train_log.csv"));
  EXPECT_TRUE(std::filesystem::exists(f.dir / "out" / "loss_curve.png"));

  // --resume of a finished run rewrites the same weights.
  ASSERT_EQ(test::run_command(f.tool("mepnav-train") + " --data " + f.data + " --out " + weights + " --config " +
                                  f.config_path + " --resume",
                              &out),
            0)
      << out;

  const std::string img0 = (f.dir / "data" / "images" / "run_0" / "frame_00010.png").string();
  const std::string img1 = (f.dir / "data" / "images" / "run_0" / "frame_00008.png").string();
  const std::string actions = (f.dir / "actions.csv").string();
  {
    std::ofstream a(actions);
    a << "v_0,omega_0,v_1,omega_1,v_2,omega_2,v_3,omega_3,v_4,omega_4\n";
    a << "0.1,0,0.1,0,0.1,0,0.1,0,0.1,0\n";
    a << "0.8,1,0.8,1,0.8,1,0.8,1,0.8,1\n";
    a << "0.4,-0.5,0.4,-0.5,0.4,-0.5,0.4,-0.5,0.4,-0.5\n";
  }
  const std::string predict =
      f.tool("mepnav-predict") + " --weights " + weights + " --config " + f.config_path + " --images " + img0 + " " + img1;
  ASSERT_EQ(test::run_command(predict + " --actions " + actions, &out), 0) << out;
  std::istringstream lines(out);
  std::vector<double> tau;
  for (double x; lines >> x;) tau.push_back(x);
  ASSERT_EQ(tau.size(), 3u) << out;

  // Same numbers as the library's ErrorPredictor.
  auto p = load_error_predictor(weights, cli_config());
  p->set_image_history({cv::imread(img0), cv::imread(img1)});
  Eigen::ArrayXXf v(3, 5), w(3, 5);
  v.row(0).setConstant(0.1f);
  w.row(0).setConstant(0.0f);
  v.row(1).setConstant(0.8f);
  w.row(1).setConstant(1.0f);
  v.row(2).setConstant(0.4f);
  w.row(2).setConstant(-0.5f);
  Eigen::ArrayXf expect;
  p->predict(v, w, expect);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(tau[i], expect[i], 1e-6 * std::max(1.0, std::abs(double(expect[i]))));

  // Errors: one line, exit 1.
  ASSERT_EQ(test::run_command(f.tool("mepnav-predict") + " --weights " + weights + " --config " + f.config_path +
                                  " --images " + img0 + " --actions " + actions,
                              &out),
            1);
  EXPECT_NE(out.find("expected 2 images"), std::string::npos) << out;
  {
    std::ofstream a(actions);
    a << "v_0,omega_0,v_1,omega_1,v_2,omega_2,v_3,omega_3,v_4,omega_4\n";
    a << "0.1,0,0.1,x,0.1,0,0.1,0,0.1,0\n";
  }
  ASSERT_EQ(test::run_command(predict + " --actions " + actions, &out), 1);
  EXPECT_NE(out.find(actions + ":2:4: field 'omega_1': expected a finite number, got 'x'"), std::string::npos) << out;
  ASSERT_EQ(test::run_command(f.tool("mepnav-predict") + " --weights " + weights + " --images " + img0 + " " + img1 +
                                  " --actions " + actions,
                              &out),
            1);
  EXPECT_NE(out.find(weights), std::string::npos) << out;  // default config: the weights do not fit
}

TEST(TrainCli, ClearErrors) {
  CliFixture f;
  std::string out;
  EXPECT_EQ(test::run_command(f.tool("mepnav-train") + " --data " + (f.dir / "nope").string() + " --out " +
                                  (f.dir / "w.safetensors").string() + " --config " + f.config_path,
                              &out),
            1);
  EXPECT_NE(out.find("mepnav-train: error: "), std::string::npos) << out;
  EXPECT_NE(out.find("nope"), std::string::npos) << out;
  // Horizon of the data (5) differs from the configuration's default (20).
  EXPECT_EQ(test::run_command(f.tool("mepnav-train") + " --data " + f.data + " --out " +
                                  (f.dir / "w.safetensors").string(),
                              &out),
            1);
  EXPECT_NE(out.find("horizon differs"), std::string::npos) << out;
  EXPECT_EQ(test::run_command(f.tool("mepnav-train") + " --data " + f.data + " --out " +
                                  (f.dir / "w.safetensors").string() + " --config " + f.config_path + " --resume",
                              &out),
            1);
  EXPECT_NE(out.find("no checkpoint"), std::string::npos) << out;
}

}  // namespace
