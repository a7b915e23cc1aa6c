// mepnav-train --resume continues only on the data the checkpoint was trained on (issue 14, defect 6):
// the run identity holds a fingerprint of the dataset's contents, not just its sample count.
#include <gtest/gtest.h>

#include <algorithm>

#include <fstream>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/train/dataset.hpp"
#include "mepnav/train/dataset_fingerprint.hpp"
#include "mepnav/train/trainer.hpp"
#include "synthetic_dataset.hpp"
#include "test_support.hpp"

namespace mepnav::train {
namespace {

Config small_config() {
  Config c;
  c.network.image_rows = 24;
  c.network.image_cols = 32;
  c.network.conv_channels = {4, 4};
  c.network.conv_kernels = {3, 3};
  c.network.conv_strides = {2, 2};
  c.network.image_fc = 8;
  c.network.image_embedding = 6;
  c.network.init_hidden = 6;
  c.network.action_hidden = 5;
  c.network.action_embedding = 4;
  c.network.lstm_hidden = 4;
  c.network.head_hidden = {6};
  c.label.horizon = 5;
  c.label.history_frames = 2;
  c.train.val_block = 2.0;
  c.train.val_fraction = 0.2;
  c.train.epochs = 3;
  c.train.batch = 16;
  c.train.threads = 1;
  c.train.image_cache = false;
  return c;
}

/// Rewrites every tau of DIR/labels.csv (column 4) as 2 tau + 0.01, and every e_j likewise (tau stays
/// their maximum, as the reader checks): same count, other data.
void change_every_tau(const std::filesystem::path& dir) {
  std::ifstream in(dir / "labels.csv");
  std::string line, out;
  std::getline(in, line);
  out = line + "\n";
  std::vector<std::size_t> e_columns;
  {
    std::stringstream hs(line);
    std::size_t c = 0;
    for (std::string x; std::getline(hs, x, ','); ++c)
      if (x.rfind("e_", 0) == 0) e_columns.push_back(c);
  }
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
    f[3] = std::to_string(2 * std::stod(f[3]) + 0.01);
    if (!e_columns.empty()) {
      double largest = 0;
      for (std::size_t c : e_columns) {
        f[c] = std::to_string(2 * std::stod(f[c]) + 0.01);
        largest = std::max(largest, std::stod(f[c]));
      }
      f[3] = f[e_columns.front()];
      for (std::size_t c : e_columns)
        if (std::stod(f[c]) == largest) f[3] = f[c];
    }
    for (std::size_t i = 0; i < f.size(); ++i) out += (i ? "," : "") + f[i];
    out += "\n";
  }
  in.close();
  std::ofstream(dir / "labels.csv") << out;
}

TEST(ResumeIdentity, ChangedDataWithTheSameCountIsRefused) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.runs = 2;
  o.samples_per_run = 30;
  test::write_synthetic_dataset(dir / "data", o);
  const Config c = small_config();
  const Dataset data = Dataset::load({(dir / "data").string()}, c);

  TrainRequest part;
  part.out = (dir / "out" / "w.safetensors").string();
  part.after_epoch = [](const EpochRecord& r) { return r.epoch < 1; };  // "killed" after epoch 1
  ASSERT_TRUE(Trainer(c).train(data, part).interrupted);

  change_every_tau(dir / "data");
  const Dataset changed = Dataset::load({(dir / "data").string()}, c);
  ASSERT_EQ(changed.size(), data.size());
  EXPECT_NE(dataset_fingerprint(changed), dataset_fingerprint(data));
  TrainRequest resume;
  resume.out = part.out;
  resume.resume = true;
  try {
    Trainer(c).train(changed, resume);
    FAIL() << "resumed on changed data";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("another run"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("\"data\""), std::string::npos) << e.what();
  }
  // The original data still resumes.
  EXPECT_EQ(Trainer(c).train(data, resume).log.size(), 3u);
}

TEST(ResumeIdentity, FingerprintIsDeterministicAndSeesEveryField) {
  test::TempDir dir;
  test::SyntheticDatasetOptions o;
  o.runs = 1;
  o.samples_per_run = 10;
  test::write_synthetic_dataset(dir / "data", o);
  const Config c = small_config();
  const Dataset a = Dataset::load({(dir / "data").string()}, c);
  const Dataset b = Dataset::load({(dir / "data").string()}, c);
  EXPECT_EQ(dataset_fingerprint(a), dataset_fingerprint(b));
  EXPECT_EQ(dataset_fingerprint(a).size(), 16u);
  // One pixel of one image changed: another fingerprint.
  const std::string image = a.image_paths().front();
  cv::Mat m = cv::imread(image);
  m.at<cv::Vec3b>(0, 0)[0] ^= 0x40;
  cv::imwrite(image, m);
  const Dataset pixel = Dataset::load({(dir / "data").string()}, c);
  EXPECT_NE(dataset_fingerprint(pixel), dataset_fingerprint(a));
}

}  // namespace
}  // namespace mepnav::train
