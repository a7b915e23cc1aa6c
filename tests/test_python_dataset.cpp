// mepnav_torch's Dataset (python/mepnav_torch/data.py) against mepnav's: for the same files, its
// tensors equal Dataset::fill_batch's bit for bit (resize, RGB order, frame order, x / 127.5 - 1, raw
// actions, tau) and its split equals Dataset::split. Runs python/tests/dump_dataset.py; skips when
// python3 has no torch (scripts/install-deps.sh --with-python installs it).
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <sys/wait.h>

#include "mepnav/train/dataset.hpp"
#include "synthetic_dataset.hpp"

#ifndef MEPNAV_PYTHON
#define MEPNAV_PYTHON "python3"
#endif

namespace fs = std::filesystem;

namespace {

std::vector<float> read_floats(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::vector<float> out(bytes.size() / sizeof(float));
  std::memcpy(out.data(), bytes.data(), out.size() * sizeof(float));
  return out;
}

// Index of the first element that differs bit for bit, or -1.
long first_difference(const std::vector<float>& a, const std::vector<float>& b) {
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::memcmp(&a[i], &b[i], sizeof(float)) != 0) return static_cast<long>(i);
  return -1;
}

class PythonDataset : public ::testing::TestWithParam<std::pair<int, int>> {};

TEST_P(PythonDataset, TensorsAndSplitEqualMepnavs) {
  const auto [rows, cols] = GetParam();
  const fs::path dir = fs::temp_directory_path() /
                       ("mepnav-python-dataset-" + std::to_string(rows) + "x" + std::to_string(cols) + "-" +
                        std::to_string(::testing::UnitTest::GetInstance()->random_seed()));
  fs::remove_all(dir);
  mepnav::test::SyntheticDatasetOptions so;
  so.runs = 3;
  so.samples_per_run = 40;  // 4 s per run: 12 blocks of 1 s
  so.rows = 24;
  so.cols = 32;
  so.horizon = 5;
  so.seed = 7;
  mepnav::test::write_synthetic_dataset(dir / "ds", so);

  mepnav::train::DatasetOptions o;
  o.horizon = so.horizon;
  o.history_frames = so.history_frames;
  o.rows = rows;  // 12 x 16: both sides resize with INTER_AREA; 24 x 32: neither does
  o.cols = cols;
  o.cache = false;
  o.threads = 1;
  const auto data = mepnav::train::Dataset::load({(dir / "ds").string()}, o);
  std::vector<std::size_t> all(data.size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = i;
  mepnav::train::Batch batch;
  data.fill_batch(all.data(), static_cast<int>(all.size()), batch);
  const auto split = data.split(0.2, 3, 1.0);

  {
    std::ofstream cfg(dir / "mepnav.yaml");
    cfg << "label: {horizon: " << so.horizon << ", history_frames: " << so.history_frames << "}\n"
        << "network: {image_rows: " << rows << ", image_cols: " << cols << "}\n"
        << "train: {val_fraction: 0.2, seed: 3, val_block: 1.0}\n";
  }
  const std::string cmd = std::string(MEPNAV_PYTHON) + " " + MEPNAV_SOURCE_DIR + "/python/tests/dump_dataset.py " +
                          (dir / "ds").string() + " " + (dir / "mepnav.yaml").string() + " " + (dir / "py").string() +
                          " > " + (dir / "log.txt").string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  std::string log;
  {
    std::ifstream in(dir / "log.txt");
    log.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 77) {
    fs::remove_all(dir);
    GTEST_SKIP() << "python3 without torch: " << log;
  }
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd << "\n" << log;

  const auto images = read_floats(dir / "py" / "images.f32");
  const auto actions = read_floats(dir / "py" / "actions.f32");
  const auto tau = read_floats(dir / "py" / "tau.f32");
  ASSERT_EQ(images.size(), batch.images.size());
  ASSERT_EQ(actions.size(), batch.actions.size());
  ASSERT_EQ(tau.size(), batch.tau.size());
  EXPECT_EQ(first_difference(images, batch.images), -1) << "images differ";
  EXPECT_EQ(first_difference(actions, batch.actions), -1) << "actions differ";
  EXPECT_EQ(first_difference(tau, batch.tau), -1) << "tau differs";

  nlohmann::json py;
  std::ifstream(dir / "py" / "split.json") >> py;
  EXPECT_EQ(py["train"].get<std::vector<std::size_t>>(), split.train);
  EXPECT_EQ(py["validation"].get<std::vector<std::size_t>>(), split.validation);
  EXPECT_GT(split.validation.size(), 0u);
  EXPECT_GT(split.validation_blocks, 1u);  // several blocks: the shuffle order matters
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Sizes, PythonDataset, ::testing::Values(std::make_pair(12, 16), std::make_pair(24, 32)));

}  // namespace
