// Trainer: learning on the synthetic dataset (validation MSE below a third of the constant-mean
// predictor's), determinism with 1 and 2 threads, exact resume, outputs, errors.
#include <gtest/gtest.h>

#include <fstream>
#include <iostream>
#include <opencv2/imgcodecs.hpp>

#include "mepnav/error.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/train/dataset.hpp"
#include "mepnav/train/trainer.hpp"
#include "synthetic_dataset.hpp"
#include "test_support.hpp"

namespace {

using namespace mepnav;
using namespace mepnav::train;

/// A small network for the synthetic 24 x 32 images, horizon 5.
Config learning_config() {
  Config c;
  c.network.image_rows = 24;
  c.network.image_cols = 32;
  c.network.conv_channels = {8, 8};
  c.network.conv_kernels = {3, 3};
  c.network.conv_strides = {2, 2};
  c.network.image_fc = 32;
  c.network.image_embedding = 16;
  c.network.init_hidden = 16;
  c.network.action_hidden = 8;
  c.network.action_embedding = 8;
  c.network.lstm_hidden = 16;
  c.network.head_hidden = {16, 8};
  c.label.horizon = 5;
  c.label.history_frames = 2;
  c.train.val_block = 2.0;
  c.train.val_fraction = 0.2;
  return c;
}

std::vector<float> load_params(const Config& c, const std::filesystem::path& p) {
  nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(c));
  nn::load_weights(net, p.string());
  return net.parameters();
}

TEST(Trainer, LearnsTheSyntheticDatasetBetterThanAThirdOfTheMeanPredictor) {
  test::TempDir dir;
  test::write_synthetic_dataset(dir / "data");
  Config c = learning_config();
  c.train.lr = 3e-3;  // a tiny network on 480 samples: the paper's 1e-4 would need hundreds of epochs
  c.train.epochs = 40;
  c.train.patience = 40;
  c.train.threads = 2;
  const Dataset data = Dataset::load({(dir / "data").string()}, c);
  TrainRequest req;
  req.out = (dir / "out" / "w.safetensors").string();
  const TrainResult r = Trainer(c).train(data, req);
  ASSERT_GT(r.validation_samples, 50u);
  ASSERT_GT(r.constant_mean_validation_mse, 0.0);
  std::cout << "best validation MSE " << r.best_validation_loss << " at epoch " << r.best_epoch << " of "
            << r.log.size() << "; constant-mean MSE " << r.constant_mean_validation_mse << " (ratio "
            << r.best_validation_loss / r.constant_mean_validation_mse << ")\n";
  EXPECT_LT(r.best_validation_loss, r.constant_mean_validation_mse / 3)
      << "best epoch " << r.best_epoch << " of " << r.log.size();
  // The file holds the best-validation weights: evaluating them reproduces the best validation MSE.
  nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(c));
  const auto meta = nn::load_weights(net, req.out);
  EXPECT_NE(meta.at("training").find("\"best_epoch\":" + std::to_string(r.best_epoch)), std::string::npos);
  const Split split = data.split(c.train.val_fraction, c.train.seed);
  nn::ModelErrorNet<float>::Workspace ws;
  Batch b;
  double sse = 0;
  for (std::size_t i = 0; i < split.validation.size(); ++i) {
    data.fill_batch(&split.validation[i], 1, b);
    float pred = 0;
    net.forward(b.images.data(), b.actions.data(), 1, ws, &pred);
    sse += (pred - b.tau[0]) * double(pred - b.tau[0]);
  }
  EXPECT_NEAR(sse / split.validation.size(), r.best_validation_loss, 1e-4 * r.constant_mean_validation_mse);

  // Outputs beside the weights.
  std::ifstream log(dir / "out" / "train_log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_EQ(header, "epoch,train_loss,validation_loss,seconds");
  int lines = 0;
  for (std::string line; std::getline(log, line);) ++lines;
  EXPECT_EQ(lines, static_cast<int>(r.log.size()));
  const cv::Mat png = cv::imread((dir / "out" / "loss_curve.png").string());
  EXPECT_EQ(png.cols, 640);
  EXPECT_TRUE(std::filesystem::exists(Trainer::checkpoint_path(req.out)));
}

struct SmallRun {
  test::TempDir dir;
  Config config = learning_config();
  Dataset data;
  SmallRun() {
    test::SyntheticDatasetOptions o;
    o.runs = 2;
    o.samples_per_run = 40;
    test::write_synthetic_dataset(dir / "data", o);
    config.train.epochs = 3;
    config.train.patience = 10;
    config.train.batch = 20;  // 64 train samples: batches of 20, 20, 20, 4; chunks of 16 and 4
    config.train.lr = 1e-3;
    data = Dataset::load({(dir / "data").string()}, config);
  }
};

TEST(Trainer, SameSeedSameWeightsWithOneAndTwoThreads) {
  SmallRun s;
  TrainRequest req;
  s.config.train.threads = 1;
  req.out = (s.dir / "t1" / "w.safetensors").string();
  Trainer(s.config).train(s.data, req);
  s.config.train.threads = 2;
  req.out = (s.dir / "t2" / "w.safetensors").string();
  const auto r2 = Trainer(s.config).train(s.data, req);
  EXPECT_EQ(r2.threads, 2);
  const auto w1 = load_params(s.config, s.dir / "t1" / "w.safetensors");
  const auto w2 = load_params(s.config, s.dir / "t2" / "w.safetensors");
  EXPECT_EQ(w1, w2);  // bit-identical
  // and training changed them
  nn::ModelErrorNet<float> init(nn::NetworkShape::from_config(s.config));
  init.initialize(s.config.train.seed);
  EXPECT_NE(w1, init.parameters());
  // A different seed gives different weights.
  s.config.train.seed = 1;
  req.out = (s.dir / "t3" / "w.safetensors").string();
  Trainer(s.config).train(s.data, req);
  EXPECT_NE(load_params(s.config, s.dir / "t3" / "w.safetensors"), w1);
}

TEST(Trainer, ResumeEqualsAnUninterruptedRun) {
  SmallRun s;
  s.config.train.threads = 2;
  TrainRequest full;
  full.out = (s.dir / "full" / "w.safetensors").string();
  const auto rf = Trainer(s.config).train(s.data, full);
  ASSERT_EQ(rf.log.size(), 3u);

  TrainRequest part;
  part.out = (s.dir / "part" / "w.safetensors").string();
  part.after_epoch = [](const EpochRecord& r) { return r.epoch < 1; };  // "killed" after epoch 1
  const auto rp = Trainer(s.config).train(s.data, part);
  EXPECT_TRUE(rp.interrupted);
  EXPECT_EQ(rp.log.size(), 1u);
  EXPECT_FALSE(std::filesystem::exists(part.out));

  TrainRequest resume;
  resume.out = part.out;
  resume.resume = true;
  const auto rr = Trainer(s.config).train(s.data, resume);
  ASSERT_EQ(rr.log.size(), 3u);
  for (int e = 0; e < 3; ++e) {
    EXPECT_EQ(rr.log[e].train_loss, rf.log[e].train_loss) << e;
    EXPECT_EQ(rr.log[e].validation_loss, rf.log[e].validation_loss) << e;
  }
  EXPECT_EQ(rr.best_epoch, rf.best_epoch);
  EXPECT_EQ(load_params(s.config, part.out), load_params(s.config, full.out));

  // A checkpoint of another run is refused.
  Config other = s.config;
  other.train.lr = 2e-3;
  try {
    Trainer(other).train(s.data, resume);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("another run"), std::string::npos) << e.what();
  }
}

TEST(Trainer, PlateauStopsEarlyAndKeepsBest) {
  SmallRun s;
  s.config.train.epochs = 20;
  s.config.train.patience = 2;
  s.config.train.min_delta = 1e3;  // every change counts as a plateau
  TrainRequest req;
  req.out = (s.dir / "p" / "w.safetensors").string();
  const auto r = Trainer(s.config).train(s.data, req);
  EXPECT_TRUE(r.plateau_stop);
  EXPECT_EQ(r.log.size(), 3u);  // epoch 1 sets the reference, epochs 2 and 3 are the 2 plateau epochs
  double best = 1e300;
  for (const auto& e : r.log) best = std::min(best, e.validation_loss);
  EXPECT_EQ(r.best_validation_loss, best);
}

TEST(Trainer, Errors) {
  SmallRun s;
  TrainRequest req;
  req.out = (s.dir / "e" / "w.safetensors").string();
  auto expect_error = [&](const Config& c, const Dataset& d, const TrainRequest& r, const std::string& needle) {
    try {
      Trainer(c).train(d, r);
      FAIL() << "expected " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_error(s.config, Dataset{}, req, "empty dataset");
  Config c = s.config;
  c.label.horizon = 4;
  expect_error(c, s.data, req, "horizon differs: the dataset has 5 action steps per sample but the configuration's label.horizon is 4");
  c = s.config;
  c.label.history_frames = 3;
  expect_error(c, s.data, req, "history differs");
  // --init weights for another horizon
  Config h4 = s.config;
  h4.label.horizon = 4;
  nn::ModelErrorNet<float> net4(nn::NetworkShape::from_config(h4));
  const std::string init = (s.dir / "h4.safetensors").string();
  nn::save_weights(net4, init);
  TrainRequest with_init = req;
  with_init.init = init;
  expect_error(s.config, s.data, with_init, init + ": field '__metadata__.horizon': the weights were trained with horizon 4 but label.horizon is 5");
  TrainRequest resume = req;
  resume.resume = true;
  expect_error(s.config, s.data, resume, "--resume: no checkpoint");
}

TEST(Trainer, InitStartsFromGivenWeights) {
  SmallRun s;
  s.config.train.epochs = 1;
  s.config.train.lr = 1e-12;  // (almost) no movement: the result stays at the init weights
  nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(s.config));
  net.initialize(77);
  const std::string init = (s.dir / "init.safetensors").string();
  nn::save_weights(net, init);
  TrainRequest req;
  req.out = (s.dir / "o" / "w.safetensors").string();
  req.init = init;
  Trainer(s.config).train(s.data, req);
  const auto w = load_params(s.config, req.out);
  double max_diff = 0;
  for (std::size_t i = 0; i < w.size(); ++i) max_diff = std::max(max_diff, std::abs(double(w[i]) - net.parameters()[i]));
  EXPECT_LT(max_diff, 1e-6);
  nn::ModelErrorNet<float> seeded(nn::NetworkShape::from_config(s.config));
  seeded.initialize(s.config.train.seed);
  EXPECT_NE(w, seeded.parameters());
}

}  // namespace
