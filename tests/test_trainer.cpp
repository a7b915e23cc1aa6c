// Trainer: learning on the synthetic dataset (validation MSE below a third of the constant-mean
// predictor's), determinism with 1 and 2 threads, exact resume, outputs, errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <map>
#include <random>
#include <iostream>
#include <opencv2/imgcodecs.hpp>

#include "mepnav/error.hpp"
#include "mepnav/nn/loss.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/safetensors.hpp"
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
  // Paper head with MSE: the loss, the per-element MSE and the MSE of tau~ are one number.
  for (const auto& e : r.log) {
    EXPECT_EQ(e.validation_mse, e.validation_loss);
    EXPECT_EQ(e.validation_tau_mse, e.validation_loss);
  }
  EXPECT_EQ(r.constant_mean_validation_tau_mse, r.constant_mean_validation_mse);

  // Outputs beside the weights.
  std::ifstream log(dir / "out" / "train_log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_EQ(header, "epoch,train_loss,validation_loss,seconds,validation_mse,validation_tau_mse");
  int lines = 0;
  for (std::string line; std::getline(log, line);) ++lines;
  EXPECT_EQ(lines, static_cast<int>(r.log.size()));
  const cv::Mat png = cv::imread((dir / "out" / "loss_curve.png").string());
  EXPECT_EQ(png.cols, 640);
  EXPECT_TRUE(std::filesystem::exists(Trainer::checkpoint_path(req.out)));
  // The checkpoint is streamed from the trainer's arrays: the same bytes as the in-memory serialiser
  // writes for the same tensors and metadata.
  std::ifstream in(Trainer::checkpoint_path(req.out), std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const nn::SafetensorsFile f = nn::read_safetensors(Trainer::checkpoint_path(req.out));
  EXPECT_GT(f.tensors.size(), 0u);
  EXPECT_TRUE(bytes == nn::serialize_safetensors(f));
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

TEST(Trainer, MirrorAugmentationIsDeterministicAndChangesTraining) {
  // train.mirror draws its flips from the trainer's seeded generator: the same seed gives the same
  // weights with 1 and 2 threads, and the flips change what is learned (weights differ from plain).
  SmallRun s;
  TrainRequest req;
  req.out = (s.dir / "plain" / "w.safetensors").string();
  Trainer(s.config).train(s.data, req);
  s.config.train.mirror = true;
  s.config.train.threads = 1;
  req.out = (s.dir / "m1" / "w.safetensors").string();
  Trainer(s.config).train(s.data, req);
  s.config.train.threads = 2;
  req.out = (s.dir / "m2" / "w.safetensors").string();
  Trainer(s.config).train(s.data, req);
  const auto m1 = load_params(s.config, s.dir / "m1" / "w.safetensors");
  EXPECT_EQ(m1, load_params(s.config, s.dir / "m2" / "w.safetensors"));
  EXPECT_NE(m1, load_params(s.config, s.dir / "plain" / "w.safetensors"));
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

// train.checkpoint_seconds: the checkpoint and the loss curve are written on a clock (here never
// before the last epoch), always after the last epoch, and always when the run is stopped, so the
// stopped run still resumes to the uninterrupted run's weights; 0 writes them after every epoch.
TEST(Trainer, CheckpointFollowsItsClockAndAStoppedRunIsAlwaysSaved) {
  SmallRun s;
  auto written_after_each_epoch = [&](double seconds, const std::string& name) {
    s.config.train.checkpoint_seconds = seconds;
    TrainRequest req;
    req.out = (s.dir / name / "w.safetensors").string();
    std::vector<bool> seen;
    req.after_epoch = [&](const EpochRecord&) {
      const bool ckpt = std::filesystem::exists(Trainer::checkpoint_path(req.out));
      EXPECT_EQ(ckpt, std::filesystem::exists(s.dir / name / "loss_curve.png"));
      seen.push_back(ckpt);
      return true;
    };
    const auto r = Trainer(s.config).train(s.data, req);
    EXPECT_EQ(r.log.size(), 3u);
    return seen;
  };
  EXPECT_EQ(written_after_each_epoch(1e6, "clock"), (std::vector<bool>{false, false, true}));
  EXPECT_EQ(written_after_each_epoch(0, "every"), (std::vector<bool>{true, true, true}));

  s.config.train.checkpoint_seconds = 1e6;
  TrainRequest full;
  full.out = (s.dir / "full" / "w.safetensors").string();
  Trainer(s.config).train(s.data, full);
  TrainRequest part;
  part.out = (s.dir / "part" / "w.safetensors").string();
  part.after_epoch = [](const EpochRecord& r) { return r.epoch < 2; };  // stopped after epoch 2
  EXPECT_TRUE(Trainer(s.config).train(s.data, part).interrupted);
  ASSERT_TRUE(std::filesystem::exists(Trainer::checkpoint_path(part.out)));
  TrainRequest resume;
  resume.out = part.out;
  resume.resume = true;
  const auto rr = Trainer(s.config).train(s.data, resume);
  EXPECT_EQ(rr.log.size(), 3u);
  EXPECT_EQ(load_params(s.config, part.out), load_params(s.config, full.out));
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

// network.output per_step on data whose error appears only late in the window (e_1..e_3 = 0, e_4 =
// tau / 2, e_5 = tau, tau from the late actions): the per-step head learns every step, and its max
// predicts tau.
TEST(Trainer, PerStepLearnsErrorsThatAppearLateInTheWindow) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.late_onset = 3;
  test::write_synthetic_dataset(dir / "data", o);
  Config c = learning_config();
  c.network.output = NetworkOutput::kPerStep;
  c.train.lr = 3e-3;
  c.train.epochs = 40;
  c.train.patience = 40;
  c.train.threads = 2;
  const Dataset data = Dataset::load({(dir / "data").string()}, c);
  ASSERT_TRUE(data.has_deviations());
  TrainRequest req;
  req.out = (dir / "out" / "w.safetensors").string();
  const TrainResult r = Trainer(c).train(data, req);
  std::cout << "per_step: best validation per-step MSE " << r.best_validation_mse << " (constant-mean "
            << r.constant_mean_validation_mse << "), MSE of max_t e~_t vs tau " << r.best_validation_tau_mse
            << " (constant-mean " << r.constant_mean_validation_tau_mse << "), epoch " << r.best_epoch << "\n";
  EXPECT_EQ(r.best_validation_mse, r.best_validation_loss);  // MSE loss: the same number
  EXPECT_LT(r.best_validation_mse, r.constant_mean_validation_mse / 3);
  EXPECT_LT(r.best_validation_tau_mse, r.constant_mean_validation_tau_mse / 3);

  // The weights file is a per_step network; on validation its early outputs stay near zero while the
  // late ones carry the error, and the reported tau MSE is that of max_t e~_t.
  nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(c));
  nn::load_weights(net, req.out);
  const Split split = data.split(c.train.val_fraction, c.train.seed);
  nn::ModelErrorNet<float>::Workspace ws;
  Batch b;
  double early = 0, late = 0, late_target = 0, tau_se = 0;
  for (std::size_t i = 0; i < split.validation.size(); ++i) {
    data.fill_batch(&split.validation[i], 1, b);
    float tau = 0;
    net.forward(b.images.data(), b.actions.data(), 1, ws, &tau);
    const auto e = net.outputs(ws).col(0);
    for (int t = 0; t < 3; ++t) early += std::abs(e[t]) / 3;
    late += e[4];
    late_target += b.deviations[4];
    tau_se += (tau - b.tau[0]) * double(tau - b.tau[0]);
  }
  const double n = static_cast<double>(split.validation.size());
  std::cout << "mean |e~_1..3| " << early / n << ", mean e~_5 " << late / n << " (labels " << late_target / n << ")\n";
  EXPECT_LT(early / n, 0.1 * late_target / n);
  EXPECT_NEAR(late / n, late_target / n, 0.1 * late_target / n);
  EXPECT_NEAR(tau_se / n, r.best_validation_tau_mse, 1e-4 * r.constant_mean_validation_tau_mse);
  std::ifstream log(dir / "out" / "train_log.csv");
  std::string header, first;
  std::getline(log, header);
  std::getline(log, first);
  EXPECT_EQ(header, "epoch,train_loss,validation_loss,seconds,validation_mse,validation_tau_mse");
  EXPECT_EQ(std::count(first.begin(), first.end(), ','), 5);
}

// train.val_fraction 0: nothing is held out, so the validation figures are the epoch's running ones
// over the training mini-batches (no second forward pass over the training set, which would give the
// end-of-epoch weights' figures instead and differ from the train loss).
TEST(Trainer, WithoutAValidationSplitTheValidationFiguresAreTheRunningTrainFigures) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.late_onset = 3;
  test::write_synthetic_dataset(dir / "data", o);  // 4 x 150 samples: batches of 32 do not divide them
  for (const NetworkOutput output : {NetworkOutput::kPaper, NetworkOutput::kPerStep}) {
    Config c = learning_config();
    c.network.output = output;
    c.train.val_fraction = 0.0;
    c.train.batch = 24;  // 600 = 25 x 24: the mean of the batch means is the mean over the samples
    c.train.lr = 3e-3;
    c.train.epochs = 3;
    c.train.patience = 3;
    c.train.threads = 2;
    const Dataset data = Dataset::load({(dir / "data").string()}, c);
    ASSERT_EQ(data.size(), 600u);
    TrainRequest req;
    req.out = (dir / ("out" + std::to_string(static_cast<int>(output))) / "w.safetensors").string();
    const TrainResult r = Trainer(c).train(data, req);
    ASSERT_EQ(r.validation_samples, 0u);
    ASSERT_EQ(r.log.size(), 3u);
    for (const auto& e : r.log) {
      EXPECT_EQ(e.validation_loss, e.train_loss);
      // MSE loss: the running per-element MSE is the train loss (up to the order of the sums).
      EXPECT_NEAR(e.validation_mse, e.train_loss, 1e-9 * e.train_loss) << "epoch " << e.epoch;
      if (output == NetworkOutput::kPaper) EXPECT_EQ(e.validation_tau_mse, e.validation_mse);
      else EXPECT_GT(e.validation_tau_mse, 0.0);
    }
    // Training moves the weights within an epoch, so a pass at the end-of-epoch weights would not
    // give the running figure: the first epoch's loss falls steeply on this dataset.
    EXPECT_LT(r.log[2].train_loss, r.log[0].train_loss);
  }
}

TEST(Trainer, PerStepNeedsTheDeviationColumns) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.runs = 2;
  o.samples_per_run = 20;
  o.deviations = false;  // a labels.csv from before S1
  test::write_synthetic_dataset(dir / "data", o);
  Config c = learning_config();
  c.network.output = NetworkOutput::kPerStep;
  const std::string labels = (dir / "data" / "labels.csv").string();
  try {
    Dataset::load({(dir / "data").string()}, c);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(labels + ":1: field 'e_1': missing column"), std::string::npos) << e.what();
  }
  // A dataset loaded for the paper head (the columns optional) cannot train a per_step network either.
  Config paper = learning_config();
  const Dataset data = Dataset::load({(dir / "data").string()}, paper);
  EXPECT_FALSE(data.has_deviations());
  TrainRequest req;
  req.out = (dir / "out" / "w.safetensors").string();
  try {
    Trainer(c).train(data, req);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(labels + ":1: field 'e_1': missing column: network.output per_step"),
              std::string::npos)
        << e.what();
  }
}

// Rare large errors (issue 11 item 4): 30% of the samples get an extra 1 m that nothing in the inputs
// predicts. MSE learns the conditional mean (about base + 0.3 m); the weighted loss (scale 0.1 m:
// weights 2 vs 12) and the pinball loss at q = 0.8 (the rare errors are more frequent than 1 - q) both
// put their prediction higher, on the rare samples and on the others alike, since they look the same.
TEST(Trainer, WeightedAndQuantileLossesPredictHigherThanMseWhereLargeErrorsAreRare) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.rare_fraction = 0.3;
  o.rare_error = 1.0;
  const auto info = test::write_synthetic_dataset(dir / "data", o);
  Config c = learning_config();
  c.train.lr = 3e-3;
  c.train.epochs = 15;
  c.train.patience = 15;
  c.train.threads = 2;
  const Dataset data = Dataset::load({(dir / "data").string()}, c);
  const Split split = data.split(c.train.val_fraction, c.train.seed);
  auto mean_prediction_on_rare = [&](TrainLoss loss) {
    Config k = c;
    k.train.loss = loss;
    TrainRequest req;
    req.out = (dir / to_string(loss) / "w.safetensors").string();
    const TrainResult r = Trainer(k).train(data, req);
    nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(k));
    nn::load_weights(net, req.out);
    nn::ModelErrorNet<float>::Workspace ws;
    Batch b;
    double sum = 0, label = 0;
    int n = 0;
    for (std::size_t i : split.validation) {
      if (!info.rare[i]) continue;
      data.fill_batch(&i, 1, b);
      float tau = 0;
      net.forward(b.images.data(), b.actions.data(), 1, ws, &tau);
      sum += tau;
      label += b.tau[0];
      ++n;
    }
    std::cout << to_string(loss) << ": best validation loss " << r.best_validation_loss << ", MSE "
              << r.best_validation_mse << "; mean prediction on the " << n << " rare validation samples "
              << sum / n << " (labels " << label / n << ")\n";
    EXPECT_GT(n, 10);
    return sum / n;
  };
  const double mse = mean_prediction_on_rare(TrainLoss::kMse);
  const double weighted = mean_prediction_on_rare(TrainLoss::kWeighted);
  const double quantile = mean_prediction_on_rare(TrainLoss::kQuantile);
  EXPECT_GT(weighted, mse + 0.1);
  EXPECT_GT(quantile, mse + 0.1);
}

// Each loss form's derivative against central differences in double, away from the pinball kink.
TEST(ElementLoss, GradientsMatchCentralDifferences) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.5);
  for (TrainLoss form : {TrainLoss::kMse, TrainLoss::kWeighted, TrainLoss::kQuantile}) {
    const nn::ElementLoss loss{form, 0.2, 0.8};
    double worst = 0;
    for (int k = 0; k < 200; ++k) {
      const double p = u(rng), y = u(rng);
      if (std::abs(p - y) < 1e-3) continue;
      double g = 0;
      loss.value(p, y, &g);
      const double h = 1e-6;
      const double numeric = (loss.value(p + h, y, nullptr) - loss.value(p - h, y, nullptr)) / (2 * h);
      worst = std::max(worst, std::abs(g - numeric) / std::max(1.0, std::abs(numeric)));
    }
    EXPECT_LT(worst, 1e-8) << to_string(form);
  }
  // The definitions (docs/training.md, "Loss").
  EXPECT_DOUBLE_EQ((nn::ElementLoss{TrainLoss::kMse, 0.2, 0.8}.value(0.5, 0.2, nullptr)), 0.09);
  EXPECT_DOUBLE_EQ((nn::ElementLoss{TrainLoss::kWeighted, 0.2, 0.8}.value(0.5, 0.2, nullptr)), 2.0 * 0.09);
  EXPECT_DOUBLE_EQ((nn::ElementLoss{TrainLoss::kQuantile, 0.2, 0.8}.value(0.5, 0.2, nullptr)), 0.2 * 0.3);
  EXPECT_DOUBLE_EQ((nn::ElementLoss{TrainLoss::kQuantile, 0.2, 0.8}.value(0.2, 0.5, nullptr)), 0.8 * 0.3);
}

// Gradient descent on one constant prediction p against a sample of targets ends where the theory
// says: the mean (mse), E[w y] / E[w] with w = 1 + y / s (weighted), the q-quantile (quantile).
TEST(ElementLoss, ConstantMinimisersAreMeanWeightedMeanAndQuantile) {
  std::vector<double> y;
  for (int i = 0; i < 70; ++i) y.push_back(0.1);
  for (int i = 0; i < 30; ++i) y.push_back(1.1);  // 30% rare large
  auto minimise = [&](const nn::ElementLoss& loss) {
    double p = 0.0;
    for (int it = 0; it < 20000; ++it) {
      double g = 0;
      for (double t : y) {
        double gi = 0;
        loss.value(p, t, &gi);
        g += gi / y.size();
      }
      p -= 0.002 * g;
    }
    return p;
  };
  EXPECT_NEAR(minimise({TrainLoss::kMse, 0.1, 0.8}), 0.4, 1e-6);
  const double w_small = 1 + 0.1 / 0.1, w_large = 1 + 1.1 / 0.1;
  EXPECT_NEAR(minimise({TrainLoss::kWeighted, 0.1, 0.8}), (70 * w_small * 0.1 + 30 * w_large * 1.1) / (70 * w_small + 30 * w_large),
              1e-6);
  EXPECT_NEAR(minimise({TrainLoss::kQuantile, 0.1, 0.8}), 1.1, 0.01);  // P(y <= 0.1) = 0.7 < 0.8
  EXPECT_NEAR(minimise({TrainLoss::kQuantile, 0.1, 0.6}), 0.1, 0.01);  // 0.7 >= 0.6: the small value
}

// The keys of issue 11 items 3 and 4 in mepnav.yaml: read, written back, range-checked.
TEST(ConfigKeys, OutputLossAndEnsembleKappa) {
  const Config c = parse_config(
      "network:\n  output: per_step\ntrain:\n  loss: quantile\n  quantile: 0.9\n  loss_scale: 0.3\n"
      "reward:\n  ensemble_kappa: 2.5\n");
  EXPECT_EQ(c.network.output, NetworkOutput::kPerStep);
  EXPECT_EQ(c.train.loss, TrainLoss::kQuantile);
  EXPECT_EQ(c.train.quantile, 0.9);
  EXPECT_EQ(c.train.loss_scale, 0.3);
  EXPECT_EQ(c.reward.ensemble_kappa, 2.5);
  const Config back = parse_config(to_yaml(c));
  EXPECT_EQ(back.network.output, NetworkOutput::kPerStep);
  EXPECT_EQ(back.train.loss, TrainLoss::kQuantile);
  EXPECT_EQ(back.reward.ensemble_kappa, 2.5);
  const Config d;
  EXPECT_EQ(d.network.output, NetworkOutput::kPaper);
  EXPECT_EQ(d.train.loss, TrainLoss::kMse);
  EXPECT_EQ(d.reward.ensemble_kappa, 1.0);
  auto error = [](const std::string& yaml) { return test::error_of([&] { parse_config(yaml, "m.yaml"); }); };
  EXPECT_NE(error("network:\n  output: max\n").find("network.output': expected one of paper, per_step, got 'max'"),
            std::string::npos);
  EXPECT_NE(error("train:\n  loss: huber\n").find("expected one of mse, quantile, weighted"), std::string::npos);
  EXPECT_NE(error("train:\n  quantile: 1.0\n").find("train.quantile': must be in (0, 1)"), std::string::npos);
  EXPECT_NE(error("train:\n  loss_scale: 0\n").find("train.loss_scale'"), std::string::npos);
  EXPECT_NE(error("reward:\n  ensemble_kappa: -1\n").find("reward.ensemble_kappa'"), std::string::npos);
}

// train.rank_weight / rank_margin / rank_temperature: read, written back, range-checked.
TEST(ConfigKeys, RankingLoss) {
  const Config c = parse_config("train:\n  rank_weight: 2\n  rank_margin: 0.1\n  rank_temperature: 0.02\n");
  const Config back = parse_config(to_yaml(c));
  EXPECT_EQ(back.train.rank_weight, 2.0);
  EXPECT_EQ(back.train.rank_margin, 0.1);
  EXPECT_EQ(back.train.rank_temperature, 0.02);
  EXPECT_EQ(Config{}.train.rank_weight, 0.0);  // off by default: the paper's loss
  auto error = [](const std::string& yaml) { return test::error_of([&] { parse_config(yaml, "m.yaml"); }); };
  EXPECT_NE(error("train:\n  rank_weight: -1\n").find("train.rank_weight'"), std::string::npos);
  EXPECT_NE(error("train:\n  rank_margin: -0.1\n").find("train.rank_margin'"), std::string::npos);
  EXPECT_NE(error("train:\n  rank_temperature: 0\n").find("train.rank_temperature'"), std::string::npos);
}

// The ranking term's slope against central differences, and its defining values.
TEST(RankLoss, SlopeMatchesCentralDifferencesAndValues) {
  const nn::RankLoss rank{1.0, 0.05, 0.05};
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 2.0);
  double worst = 0;
  for (int k = 0; k < 200; ++k) {
    const double hi = u(rng), lo = u(rng), h = 1e-6;
    double slope = 0;
    rank.value(hi, lo, &slope);
    const double d_hi = (rank.value(hi + h, lo, nullptr) - rank.value(hi - h, lo, nullptr)) / (2 * h);
    const double d_lo = (rank.value(hi, lo + h, nullptr) - rank.value(hi, lo - h, nullptr)) / (2 * h);
    worst = std::max({worst, std::abs(-slope - d_hi), std::abs(slope - d_lo)});
    EXPECT_GT(slope, 0.0);
    EXPECT_LE(slope, 1.0);
  }
  EXPECT_LT(worst, 1e-8);
  EXPECT_NEAR(rank.value(0.3, 0.3, nullptr), 0.05 * std::log(2.0), 1e-12);  // a tie: T log 2
  EXPECT_NEAR(rank.value(0.0, 1.0, nullptr), 1.0, 1e-6);                     // wrong way round by 1 m: about 1 m
  EXPECT_LT(rank.value(1.0, 0.0, nullptr), 1e-8);                            // right way round: about 0
  EXPECT_TRUE(std::isfinite(rank.value(0.0, 1e4, nullptr)));                 // no overflow
  EXPECT_TRUE(rank.ranked(0.2, 0.1));
  EXPECT_FALSE(rank.ranked(0.14, 0.1));  // within the margin
  EXPECT_FALSE(rank.ranked(0.1, 0.2));
}

/// Share of the validation states' ranked pairs (labels more than 0.05 m apart) that `weights`
/// orders the right way round.
double within_state_pair_accuracy(const Config& c, const std::string& weights, const Dataset& data,
                                  const std::vector<std::size_t>& indices, const test::SyntheticDatasetInfo& info) {
  nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(c));
  nn::load_weights(net, weights);
  nn::ModelErrorNet<float>::Workspace ws;
  std::map<std::size_t, std::vector<std::pair<double, double>>> by_state;  // state -> (label, prediction)
  Batch b;
  for (std::size_t i : indices) {
    data.fill_batch(&i, 1, b);
    float tau = 0;
    net.forward(b.images.data(), b.actions.data(), 1, ws, &tau);
    by_state[info.state[i]].emplace_back(b.tau[0], tau);
  }
  int right = 0, pairs = 0;
  for (const auto& [state, members] : by_state)
    for (std::size_t i = 0; i < members.size(); ++i)
      for (std::size_t j = 0; j < members.size(); ++j)
        if (members[i].first > members[j].first + 0.05) {
          ++pairs;
          right += members[i].second > members[j].second;
        }
  EXPECT_GT(pairs, 100);
  return pairs ? static_cast<double>(right) / pairs : 0.0;
}

// train.rank_weight: the states stay together in the order and the pairs within a state are ranked.
// With the rule's ordering inside a state learnable from the actions alone, a short training with
// the ranking term orders more of the held-out states' pairs right than the same training without;
// a wrong sign would order them the wrong way round. Deterministic with 1 and 2 threads.
TEST(Trainer, RankingLossOrdersTheCandidatesOfAState) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.runs = 2;
  o.samples_per_run = 60;
  o.counterfactuals = 5;
  const auto info = test::write_synthetic_dataset(dir / "data", o);
  Config c = learning_config();
  c.train.lr = 3e-4;  // a short, slow training: the plain loss has not yet ordered every state's pairs
  c.train.epochs = 2;
  c.train.patience = 10;
  c.train.batch = 32;
  c.train.threads = 2;
  const Dataset data = Dataset::load({(dir / "data").string()}, c);
  ASSERT_EQ(data.size(), 720u);
  ASSERT_EQ(data.counterfactual_count(), 600u);
  const Split split = data.split(c.train.val_fraction, c.train.seed);
  auto train = [&](double weight, int threads, const std::string& name) {
    Config k = c;
    k.train.rank_weight = weight;
    k.train.threads = threads;
    TrainRequest req;
    req.out = (dir / name / "w.safetensors").string();
    Trainer(k).train(data, req);
    return req.out;
  };
  const std::string plain = train(0.0, 2, "plain"), ranked = train(2.0, 2, "ranked"), ranked1 = train(2.0, 1, "ranked1");
  EXPECT_EQ(load_params(c, ranked), load_params(c, ranked1));  // bit-identical with 1 and 2 threads
  EXPECT_NE(load_params(c, ranked), load_params(c, plain));
  const double acc_plain = within_state_pair_accuracy(c, plain, data, split.validation, info);
  const double acc_ranked = within_state_pair_accuracy(c, ranked, data, split.validation, info);
  std::cout << "within-state pair accuracy on validation: plain " << acc_plain << ", ranking loss " << acc_ranked << "\n";
  // Seeds 0-5 gave plain 0.74-0.89 and ranked 0.84-0.95, ranked ahead by 0.004-0.11 on every seed
  // (seed 0, the one tested: 0.89 and 0.95).
  EXPECT_GT(acc_ranked, acc_plain + 0.03);
  EXPECT_GT(acc_ranked, 0.9);
}

// With train.rank_weight the epoch's order shuffles states; an interrupted run resumed from its
// checkpoint still ends with the same weights as an uninterrupted one.
TEST(Trainer, RankingLossResumesExactly) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.runs = 2;
  o.samples_per_run = 30;
  o.counterfactuals = 3;
  test::write_synthetic_dataset(dir / "data", o);
  Config c = learning_config();
  c.train.epochs = 3;
  c.train.patience = 10;
  c.train.batch = 20;
  c.train.lr = 1e-3;
  c.train.threads = 2;
  c.train.rank_weight = 1.0;
  const Dataset data = Dataset::load({(dir / "data").string()}, c);
  TrainRequest full;
  full.out = (dir / "full" / "w.safetensors").string();
  Trainer(c).train(data, full);
  TrainRequest part;
  part.out = (dir / "part" / "w.safetensors").string();
  part.after_epoch = [](const EpochRecord& r) { return r.epoch < 2; };  // "killed" after epoch 2
  EXPECT_TRUE(Trainer(c).train(data, part).interrupted);
  TrainRequest resume;
  resume.out = part.out;
  resume.resume = true;
  Trainer(c).train(data, resume);
  EXPECT_EQ(load_params(c, part.out), load_params(c, full.out));
}

// train.state_group: the epoch's order keeps up to G samples of a state together and a chunk's
// samples of one state share one pass of the image branch. The training still learns (validation
// MSE of tau~ well below the constant-mean predictor's and near the plain shuffle's), is
// bit-identical with 1 and 2 threads, resumes exactly, and a checkpoint of another G is refused.
TEST(Trainer, StateGroupsLearnDeterministicallyAndResumeExactly) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.runs = 2;
  o.samples_per_run = 60;
  o.counterfactuals = 5;
  test::write_synthetic_dataset(dir / "data", o);
  Config c = learning_config();
  c.train.epochs = 12;
  c.train.patience = 12;
  c.train.batch = 32;
  c.train.threads = 2;
  const Dataset data = Dataset::load({(dir / "data").string()}, c);
  auto train = [&](int group, int threads, const std::string& name, TrainRequest req = {}) {
    Config k = c;
    k.train.state_group = group;
    k.train.threads = threads;
    req.out = (dir / name / "w.safetensors").string();
    return Trainer(k).train(data, req);
  };
  const auto plain = train(0, 2, "plain");
  const auto grouped = train(4, 2, "grouped");
  train(4, 1, "grouped1");
  const auto w_grouped = load_params(c, dir / "grouped" / "w.safetensors");
  EXPECT_EQ(w_grouped, load_params(c, dir / "grouped1" / "w.safetensors"));  // bit-identical
  EXPECT_NE(w_grouped, load_params(c, dir / "plain" / "w.safetensors"));
  const double mse_plain = plain.log[static_cast<std::size_t>(plain.best_epoch - 1)].validation_tau_mse;
  const double mse_grouped = grouped.log[static_cast<std::size_t>(grouped.best_epoch - 1)].validation_tau_mse;
  std::cout << "validation tau MSE: constant mean " << grouped.constant_mean_validation_tau_mse << ", plain "
            << mse_plain << ", state groups of 4 " << mse_grouped << "\n";
  EXPECT_LT(mse_grouped, 0.5 * grouped.constant_mean_validation_tau_mse);
  EXPECT_LT(mse_grouped, 1.5 * mse_plain);

  TrainRequest part;
  part.after_epoch = [](const EpochRecord& r) { return r.epoch < 2; };  // "killed" after epoch 2
  EXPECT_TRUE(train(4, 2, "part", part).interrupted);
  TrainRequest resume;
  resume.resume = true;
  train(4, 2, "part", resume);
  EXPECT_EQ(load_params(c, dir / "part" / "w.safetensors"), w_grouped);

  TrainRequest other;
  other.after_epoch = [](const EpochRecord& r) { return r.epoch < 1; };
  EXPECT_TRUE(train(4, 2, "other", other).interrupted);
  const std::string message = test::error_of([&] { train(8, 2, "other", resume); });
  EXPECT_NE(message.find("another run"), std::string::npos) << message;
}

TEST(ConfigKeys, StateGroup) {
  const Config c = parse_config("train:\n  state_group: 6\n");
  EXPECT_EQ(parse_config(to_yaml(c)).train.state_group, 6);
  EXPECT_EQ(Config{}.train.state_group, 0);  // off by default: the plain shuffle
  const std::string message = test::error_of([] { parse_config("train:\n  state_group: -1\n", "m.yaml"); });
  EXPECT_NE(message.find("train.state_group'"), std::string::npos) << message;
}

}  // namespace
