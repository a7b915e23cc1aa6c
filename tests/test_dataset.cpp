// Tests for train::Dataset (include/mepnav/train/dataset.hpp): loading labels.csv + images, every bad
// input's message, the contiguous-block split, the Batch layout and thread-count independence.
#include "mepnav/train/dataset.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/nn/image_input.hpp"
#include "synthetic_dataset.hpp"
#include "test_support.hpp"

namespace {

namespace fs = std::filesystem;
using mepnav::train::Batch;
using mepnav::train::Dataset;
using mepnav::train::DatasetOptions;

DatasetOptions small_options(int horizon = 5, int frames = 2, int rows = 24, int cols = 32) {
  DatasetOptions o;
  o.horizon = horizon;
  o.history_frames = frames;
  o.rows = rows;
  o.cols = cols;
  o.threads = 2;
  o.cache = false;  // the cache has its own tests; elsewhere every load must decode
  return o;
}

void write_text(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary);
  out << text;
}

// A 4 x 6 BGR image with a distinct value per pixel and channel.
cv::Mat tiny_image(int salt) {
  cv::Mat m(4, 6, CV_8UC3);
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 6; ++x)
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>(salt + y * 6 + x), static_cast<uchar>(100 + salt + x),
                                        static_cast<uchar>(200 + y + salt % 7));
  return m;
}

// labels.csv header for horizon H and F frames.
std::string header(int H, int F) {
  std::string h = "run,segment,t,tau,x0,y0,yaw0";
  for (int k = 0; k < H; ++k) h += ",v_" + std::to_string(k) + ",omega_" + std::to_string(k);
  for (int f = 0; f < F; ++f) h += ",image_" + std::to_string(f);
  return h + "\n";
}

// A one-row dataset (H = 2, F = 1) with a valid image; the row text can be overridden for error tests.
struct TinyDataset {
  mepnav::test::TempDir dir;
  TinyDataset() { cv::imwrite((dir / "a.png").string(), tiny_image(0)); }
  std::string labels() const { return (dir / "labels.csv").string(); }
  void write(const std::string& text) { write_text(dir / "labels.csv", text); }
  std::string good_row() const { return "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,a.png\n"; }
};

std::string load_error(const std::vector<std::string>& dirs, const DatasetOptions& o) {
  try {
    Dataset::load(dirs, o);
  } catch (const mepnav::Error& e) {
    return e.what();
  }
  return "(no error)";
}


// ---------------------------------------------------------------- loading

TEST(DatasetLoad, LoadsSyntheticDataset) {
  mepnav::test::TempDir dir;
  mepnav::test::SyntheticDatasetOptions so;
  so.runs = 2;
  so.samples_per_run = 30;
  const auto info = mepnav::test::write_synthetic_dataset(dir.path(), so);
  std::size_t progress_calls = 0, last_done = 0, last_total = 0;
  const Dataset d = Dataset::load({dir.path().string()}, small_options(), [&](std::size_t done, std::size_t total) {
    ++progress_calls;
    last_done = done;
    last_total = total;
  });
  ASSERT_EQ(d.size(), 60u);
  EXPECT_EQ(d.horizon(), 5);
  EXPECT_EQ(d.history_frames(), 2);
  EXPECT_EQ(d.channels(), 6);
  // Each frame file is decoded once: 2 runs x (30 samples + 2 warm-up frames), not 60 x 2.
  EXPECT_EQ(d.image_count(), info.images);
  EXPECT_EQ(d.image_count(), 64u);
  EXPECT_GE(progress_calls, 1u);
  EXPECT_EQ(last_done, d.image_count());
  EXPECT_EQ(last_total, d.image_count());
  for (std::size_t i = 0; i < d.size(); ++i) {
    EXPECT_FLOAT_EQ(d.tau(i), static_cast<float>(info.tau[i]));
    EXPECT_EQ(d.run(i), i < 30 ? "run_0" : "run_1");
    EXPECT_EQ(d.segment(i), 0);
    EXPECT_EQ(d.source(i), 0);
    EXPECT_EQ(d.line(i), static_cast<int>(i) + 2);
  }
  EXPECT_NEAR(d.t(0), 0.2, 1e-9);  // first sample after the warm-up of 2 frames
  // History sharing: sample k's older frame is sample (k - spacing)'s current frame.
  EXPECT_EQ(d.image_index(5, 1), d.image_index(3, 0));
  // Pixels equal preprocess_frame of the file.
  const cv::Mat png = cv::imread(d.image_paths()[d.image_index(7, 0)], cv::IMREAD_COLOR);
  std::vector<std::uint8_t> expected(3 * 24 * 32);
  mepnav::nn::preprocess_frame(png, 24, 32, expected.data());
  EXPECT_TRUE(std::equal(expected.begin(), expected.end(), d.frame(7, 0)));
}

TEST(DatasetLoad, ReadsWhatTheLabelerWrites) {
  // A 12 s run at 10 Hz with real PNGs in the run directory, labeled by ModelErrorLabeler and written
  // by write_dataset (image paths relative to the dataset directory, "../run/images/..").
  mepnav::test::TempDir temp;
  mepnav::RunLog log;
  log.dir = temp / "run";
  fs::create_directories(log.dir / "images");
  double x = 0, y = 0, yaw = 0;
  for (int i = 0; i <= 120; ++i) {
    const double t = 0.1 * i, v = 0.4 + 0.2 * std::sin(t), w = 0.5 * std::cos(0.5 * t);
    log.commands.push_back(t, v, w);
    const std::string name = "images/" + std::to_string(i) + ".png";
    cv::imwrite((log.dir / name).string(), tiny_image(i));
    log.images.push_back(t, name);
    log.odometry.push_back(t, x, y, yaw);
    x += 0.1 * 0.9 * v * std::cos(yaw);  // a robot slower than commanded: tau > 0
    y += 0.1 * 0.9 * v * std::sin(yaw);
    yaw += 0.1 * w;
  }
  mepnav::Config config;
  config.label.horizon = 5;
  config.network.image_rows = 4;
  config.network.image_cols = 6;
  const mepnav::ModelErrorLabeler labeler(config.model, config.label);
  const std::vector<mepnav::LabeledRun> runs{labeler.label(log, "run")};
  mepnav::write_dataset(temp / "ds", runs, config);

  const Dataset d = Dataset::load({(temp / "ds").string()}, config);
  const auto& samples = runs[0].samples;
  ASSERT_GT(samples.size(), 50u);
  ASSERT_EQ(d.size(), samples.size());
  for (std::size_t i = 0; i < d.size(); ++i) {
    EXPECT_FLOAT_EQ(d.tau(i), static_cast<float>(samples.tau[i]));
    EXPECT_EQ(d.segment(i), samples.segment[i]);
    EXPECT_DOUBLE_EQ(d.t(i), samples.t[i]);
    for (int k = 0; k < 5; ++k) EXPECT_FLOAT_EQ(d.actions(i)[2 * k + 1], static_cast<float>(runs[0].omega_window(i)[k]));
    for (int f = 0; f < 2; ++f) {
      const std::string file(runs[0].image_files[samples.images[i * 2 + f]]);
      EXPECT_EQ(fs::path(d.image_paths()[d.image_index(i, f)]), fs::absolute(log.dir / file).lexically_normal());
    }
  }
  EXPECT_GT(d.mean_tau({0, 1, 2}), 0.0);
  // Pixels: the current frame of sample 0 is image 10 (the first with a 1 s history), no resize.
  std::vector<std::uint8_t> expected(3 * 4 * 6);
  mepnav::nn::preprocess_frame(tiny_image(10), 4, 6, expected.data());
  EXPECT_TRUE(std::equal(expected.begin(), expected.end(), d.frame(0, 0)));
}

TEST(DatasetLoad, LoadsTheShippedExampleRunLabeledByTheCli) {
  const fs::path run = mepnav::test::source_dir() / "examples/data/example_run";
  const fs::path tool = mepnav::test::tools_dir() / "mepnav-label";
  if (!fs::exists(run / "images.csv") || !fs::exists(tool)) GTEST_SKIP() << "example run or mepnav-label missing";
  mepnav::test::TempDir temp;
  std::string output;
  ASSERT_EQ(mepnav::test::run_command(tool.string() + " --log " + run.string() + " --out " + (temp / "ds").string(),
                                      &output),
            0)
      << output;
  const mepnav::Config config;  // the defaults the CLI used: H = 20, two frames, 96 x 128
  const Dataset d = Dataset::load({(temp / "ds").string()}, config);
  const mepnav::io::CsvTable labels = mepnav::io::CsvTable::read((temp / "ds/labels.csv").string());
  ASSERT_GT(d.size(), 0u);
  EXPECT_EQ(d.size(), labels.rows());
  EXPECT_EQ(d.horizon(), 20);
  EXPECT_LE(d.image_count(), d.size() + 10);  // shared between samples, not 2 per sample
  for (std::size_t i = 0; i < d.size(); ++i) {
    ASSERT_TRUE(std::isfinite(d.tau(i)) && d.tau(i) >= 0.0f);
  }
  const auto s = d.split(0.1, 0);
  EXPECT_EQ(s.train.size() + s.validation.size(), d.size());
  Batch batch;
  std::vector<std::size_t> all(d.size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = i;
  d.fill_batch(all.data(), static_cast<int>(all.size()), batch);
  EXPECT_EQ(batch.images.size(), d.size() * 6 * 96 * 128);
  EXPECT_GE(*std::min_element(batch.images.begin(), batch.images.end()), -1.0f);
  EXPECT_LE(*std::max_element(batch.images.begin(), batch.images.end()), 1.0f);
}

TEST(DatasetLoad, ResizesToTheNetworkSize) {
  mepnav::test::TempDir dir;
  mepnav::test::SyntheticDatasetOptions so;
  so.runs = 1;
  so.samples_per_run = 3;
  mepnav::test::write_synthetic_dataset(dir.path(), so);
  const Dataset d = Dataset::load({dir.path().string()}, small_options(5, 2, 12, 16));
  EXPECT_EQ(d.rows(), 12);
  EXPECT_EQ(d.cols(), 16);
  const cv::Mat png = cv::imread(d.image_paths()[d.image_index(1, 1)], cv::IMREAD_COLOR);
  ASSERT_EQ(png.rows, 24);
  std::vector<std::uint8_t> expected(3 * 12 * 16);
  mepnav::nn::preprocess_frame(png, 12, 16, expected.data());
  EXPECT_TRUE(std::equal(expected.begin(), expected.end(), d.frame(1, 1)));
}

TEST(DatasetLoad, FromConfigAndSeveralDirectories) {
  mepnav::test::TempDir a, b;
  mepnav::test::SyntheticDatasetOptions so;
  so.runs = 1;
  so.samples_per_run = 4;
  mepnav::test::write_synthetic_dataset(a.path(), so);
  so.seed = 1;
  so.samples_per_run = 3;
  mepnav::test::write_synthetic_dataset(b.path(), so);
  mepnav::Config config;
  config.label.horizon = 5;
  config.label.history_frames = 2;
  config.network.image_rows = 24;
  config.network.image_cols = 32;
  config.train.threads = 1;
  const Dataset d = Dataset::load({a.path().string(), b.path().string()}, config);
  ASSERT_EQ(d.size(), 7u);
  EXPECT_EQ(d.source(3), 0);
  EXPECT_EQ(d.source(4), 1);
  EXPECT_EQ(d.line(4), 2);
  EXPECT_EQ(d.image_count(), 6u + 5u);
}

TEST(DatasetLoad, SameFileSpelledDifferentlyIsDecodedOnce) {
  TinyDataset t;
  const std::string absolute = fs::absolute(t.dir / "a.png").string();
  t.write(header(2, 1) + t.good_row() + "r,0,1.1,0.5,0,0,0,0.1,0.2,0.3,0.4,./a.png\n" +
          "r,0,1.2,0.5,0,0,0,0.1,0.2,0.3,0.4," + absolute + "\n");
  const Dataset d = Dataset::load({t.dir.path().string()}, small_options(2, 1, 4, 6));
  EXPECT_EQ(d.size(), 3u);
  EXPECT_EQ(d.image_count(), 1u);
}

TEST(DatasetLoad, GreyPngAndJpegAreRead) {
  TinyDataset t;
  cv::Mat grey(4, 6, CV_8UC1);
  for (int i = 0; i < 24; ++i) grey.data[i] = static_cast<uchar>(9 * i);
  cv::imwrite((t.dir / "g.png").string(), grey);
  cv::imwrite((t.dir / "c.jpg").string(), cv::Mat(4, 6, CV_8UC3, cv::Scalar(20, 120, 220)));
  t.write(header(2, 1) + "r,0,1.0,0.5,0,0,0,0,0,0,0,g.png\nr,0,1.1,0.5,0,0,0,0,0,0,0,c.jpg\n");
  const Dataset d = Dataset::load({t.dir.path().string()}, small_options(2, 1, 4, 6));
  for (int c = 0; c < 3; ++c) {
    for (int i = 0; i < 24; ++i) ASSERT_EQ(d.frame(0, 0)[c * 24 + i], 9 * i);
  }
  // JPEG is lossy: a flat colour comes back within a few levels, in RGB order.
  EXPECT_NEAR(d.frame(1, 0)[0], 220, 4);
  EXPECT_NEAR(d.frame(1, 0)[24], 120, 4);
  EXPECT_NEAR(d.frame(1, 0)[48], 20, 4);
}

TEST(DatasetLoad, ExtraColumnsAndColumnOrderAreFree) {
  TinyDataset t;
  t.write("image_0,extra,omega_1,v_1,omega_0,v_0,tau,t,segment,run\na.png,zzz,0.4,0.3,0.2,0.1,0.5,1.0,3,r\n");
  const Dataset d = Dataset::load({t.dir.path().string()}, small_options(2, 1, 4, 6));
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d.segment(0), 3);
  EXPECT_FLOAT_EQ(d.actions(0)[0], 0.1f);
  EXPECT_FLOAT_EQ(d.actions(0)[1], 0.2f);
  EXPECT_FLOAT_EQ(d.actions(0)[2], 0.3f);
  EXPECT_FLOAT_EQ(d.actions(0)[3], 0.4f);
}

// ---------------------------------------------------------------- bad inputs

TEST(DatasetErrors, MissingDirectoryAndLabels) {
  mepnav::test::TempDir dir;
  const auto o = small_options(2, 1, 4, 6);
  EXPECT_CONTAINS(load_error({(dir / "nope").string()}, o), "nope: dataset directory not found");
  EXPECT_CONTAINS(load_error({dir.path().string()}, o), "labels.csv: missing labels.csv");
  EXPECT_CONTAINS(load_error({}, o), "no dataset directory given");
}

TEST(DatasetErrors, EmptyDataset) {
  TinyDataset t;
  t.write(header(2, 1));
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, small_options(2, 1, 4, 6)),
                  t.labels() + ": empty dataset: labels.csv has a header but no samples");
  t.write("");
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, small_options(2, 1, 4, 6)), "empty file");
}

TEST(DatasetErrors, MissingColumns) {
  TinyDataset t;
  const auto o = small_options(2, 1, 4, 6);
  t.write("run,segment,t,v_0,omega_0,v_1,omega_1,image_0\nr,0,1,0,0,0,0,a.png\n");
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, o), t.labels() + ":1: field 'tau': missing column");
  t.write("run,segment,t,tau,v_0,omega_0,v_1,image_0\nr,0,1,0,0,0,0,a.png\n");
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, o), t.labels() + ":1: field 'omega_1': missing column");
  t.write("run,segment,t,tau,image_0\nr,0,1,0,a.png\n");
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, o), "field 'v_0': missing column");
  t.write("run,segment,t,tau,v_0,omega_0,v_1,omega_1\nr,0,1,0,0,0,0,0\n");
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, o), "field 'image_0': missing column");
  t.write("segment,t,tau,v_0,omega_0,v_1,omega_1,image_0\n0,1,0,0,0,0,0,a.png\n");
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, o), "field 'run': missing column");
}

TEST(DatasetErrors, BadFields) {
  TinyDataset t;
  const auto o = small_options(2, 1, 4, 6);
  const std::string dir = t.dir.path().string();
  t.write(header(2, 1) + t.good_row() + "r,0,1.1,abc,0,0,0,0.1,0.2,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), t.labels() + ":3:4: field 'tau': expected a finite number, got 'abc'");
  t.write(header(2, 1) + "r,0,1.1,0.5,0,0,0,0.1,,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), t.labels() + ":2:9: field 'omega_0': empty value, expected a number");
  t.write(header(2, 1) + "r,0,nan,0.5,0,0,0,0.1,0.2,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), ":2:3: field 't': expected a finite number, got 'nan'");
  t.write(header(2, 1) + "r,0,1.0,-0.5,0,0,0,0.1,0.2,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), ":2:4: field 'tau': tau is a norm and must be >= 0, got -0.5");
  t.write(header(2, 1) + "r,1.5,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), ":2:2: field 'segment': expected a non-negative integer, got '1.5'");
  t.write(header(2, 1) + "r,-1,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), "field 'segment': expected a non-negative integer, got '-1'");
  t.write(header(2, 1) + "r,0,1.0,0.5,0,0,0,1e300,0.2,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), ":2:8: field 'v_0': value 1e300 is outside the range of float");
  t.write(header(2, 1) + ",0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), ":2:1: field 'run': empty run id");
  t.write(header(2, 1) + "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,\n");
  EXPECT_CONTAINS(load_error({dir}, o), ":2:12: field 'image_0': empty image path");
  t.write(header(2, 1) + "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3\n");
  EXPECT_CONTAINS(load_error({dir}, o), ":2: expected 12 fields as in the header, found 10");
}

// ---------------------------------------------------------------- per-step deviations and source (S1)

// header(2, 1) with e_1, e_2 (after omega_1, before image_0) and, optionally, source at the end.
std::string header_with_deviations(bool source) {
  return std::string("run,segment,t,tau,x0,y0,yaw0,v_0,omega_0,v_1,omega_1,e_1,e_2,image_0") +
         (source ? ",source" : "") + "\n";
}

TEST(DatasetDeviations, ReadsPerStepDeviationsAndSource) {
  TinyDataset t;
  t.write(header_with_deviations(true) + "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,0.25,0.5,a.png,executed\n" +
          "r,0,1.0,0.7,0,0,0,0.1,0.2,0.3,0.4,0.7,0.3,a.png,counterfactual\n");
  const Dataset d = Dataset::load({t.dir.path().string()}, small_options(2, 1, 4, 6));
  ASSERT_EQ(d.size(), 2u);
  EXPECT_TRUE(d.has_deviations());
  EXPECT_EQ(d.labels_without_deviations(), "");
  EXPECT_FLOAT_EQ(d.deviations(0)[0], 0.25f);
  EXPECT_FLOAT_EQ(d.deviations(0)[1], 0.5f);
  EXPECT_FLOAT_EQ(d.deviations(1)[0], 0.7f);  // the largest deviation need not be the last
  EXPECT_FALSE(d.counterfactual(0));
  EXPECT_TRUE(d.counterfactual(1));
  EXPECT_EQ(d.counterfactual_count(), 1u);
  // The counterfactual shares its executed sibling's (run, segment, t): one block, one side of the split.
  const auto split = d.split(0.5, 0, 10.0);
  EXPECT_TRUE(split.train.size() == 2 || split.validation.size() == 2);
  // Batch layout: deviations[b * H + j] = e_{j+1}.
  Batch b;
  const std::size_t idx[] = {1, 0};
  d.fill_batch(idx, 2, b);
  ASSERT_EQ(b.deviations.size(), 4u);
  EXPECT_FLOAT_EQ(b.deviations[0], 0.7f);
  EXPECT_FLOAT_EQ(b.deviations[1], 0.3f);
  EXPECT_FLOAT_EQ(b.deviations[2], 0.25f);
  EXPECT_FLOAT_EQ(b.deviations[3], 0.5f);
  const auto means = d.mean_deviations({0, 1});
  EXPECT_NEAR(means[0], 0.475, 1e-7);
  EXPECT_NEAR(means[1], 0.4, 1e-7);
  EXPECT_NEAR(d.mse_of_constant_deviations({0, 1}, {0.0, 0.0}), (0.25 * 0.25 + 0.5 * 0.5 + 0.49 + 0.09) / 4, 1e-7);
}

TEST(DatasetDeviations, OlderLabelsWithoutThemStillLoad) {
  TinyDataset t;
  t.write(header(2, 1) + t.good_row());
  const Dataset d = Dataset::load({t.dir.path().string()}, small_options(2, 1, 4, 6));
  EXPECT_FALSE(d.has_deviations());
  EXPECT_EQ(d.labels_without_deviations(), t.labels());
  EXPECT_FALSE(d.counterfactual(0));  // no source column: executed
  Batch b;
  const std::size_t idx[] = {0};
  d.fill_batch(idx, 1, b);
  EXPECT_TRUE(b.deviations.empty());
  // ... unless they are required (network.output: per_step).
  auto o = small_options(2, 1, 4, 6);
  o.require_deviations = true;
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, o),
                  t.labels() + ":1: field 'e_1': missing column: network.output per_step trains on the per-step "
                               "deviations e_1..e_2");
  mepnav::Config c;
  c.network.output = mepnav::NetworkOutput::kPerStep;
  EXPECT_TRUE(DatasetOptions::from_config(c).require_deviations);
  EXPECT_FALSE(DatasetOptions::from_config(mepnav::Config{}).require_deviations);
}

TEST(DatasetDeviations, BadValuesNameLineAndColumn) {
  TinyDataset t;
  const auto o = small_options(2, 1, 4, 6);
  const std::string dir = t.dir.path().string();
  t.write(header_with_deviations(false) + "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,-0.1,0.5,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), t.labels() + ":2:12: field 'e_1': a deviation is a norm and must be >= 0, got -0.1");
  t.write(header_with_deviations(false) + "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,0.1,abc,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), t.labels() + ":2:13: field 'e_2': expected a finite number, got 'abc'");
  t.write(header_with_deviations(false) + "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,0.1,0.4,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o), t.labels() + ":2:4: field 'tau': tau 0.5 is not the largest of e_1..e_2 (e_2 = 0.4)");
  t.write(header_with_deviations(true) + "r,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,0.1,0.5,a.png,simulated\n");
  EXPECT_CONTAINS(load_error({dir}, o),
                  t.labels() + ":2:15: field 'source': expected 'executed' or 'counterfactual', got 'simulated'");
  // e_1..e_k with k != H
  t.write("run,segment,t,tau,x0,y0,yaw0,v_0,omega_0,v_1,omega_1,e_1,image_0\nr,0,1.0,0.5,0,0,0,0.1,0.2,0.3,0.4,0.5,a.png\n");
  EXPECT_CONTAINS(load_error({dir}, o),
                  t.labels() + ":1: horizon differs: labels.csv has 1 per-step deviations (e_1..e_1) but the "
                               "configuration's label.horizon is 2");
}

TEST(DatasetErrors, HorizonAndHistoryMismatch) {
  TinyDataset t;
  t.write(header(2, 1) + t.good_row());
  const std::string dir = t.dir.path().string();
  EXPECT_CONTAINS(load_error({dir}, small_options(20, 1, 4, 6)),
                  t.labels() + ":1: horizon differs: labels.csv has 2 action steps (v_0..v_1) but the "
                               "configuration's label.horizon is 20");
  EXPECT_CONTAINS(load_error({dir}, small_options(2, 2, 4, 6)),
                  t.labels() + ":1: history differs: labels.csv has 1 images per sample (image_0..image_0) but "
                               "the configuration's label.history_frames is 2");
}

TEST(DatasetErrors, MissingImageNamesPathAndLine) {
  TinyDataset t;
  t.write(header(2, 1) + t.good_row() + "r,0,1.1,0.5,0,0,0,0.1,0.2,0.3,0.4,images/gone.png\n");
  const std::string e = load_error({t.dir.path().string()}, small_options(2, 1, 4, 6));
  EXPECT_CONTAINS(e, t.labels() + ":3:12: field 'image_0': image 'images/gone.png' (");
  EXPECT_CONTAINS(e, "gone.png): file not found");
}

TEST(DatasetErrors, UndecodableImage) {
  TinyDataset t;
  write_text(t.dir / "bad.png", "this is not a png");
  t.write(header(2, 1) + t.good_row() + "r,0,1.1,0.5,0,0,0,0.1,0.2,0.3,0.4,bad.png\n");
  const std::string e = load_error({t.dir.path().string()}, small_options(2, 1, 4, 6));
  EXPECT_CONTAINS(e, t.labels() + ":3:12: field 'image_0': image 'bad.png' (");
  EXPECT_CONTAINS(e, "cannot decode image");
}

TEST(DatasetErrors, FirstBadImageIsReportedWhateverTheThreadCount) {
  TinyDataset t;
  std::string text = header(2, 1);
  for (int i = 0; i < 40; ++i) {
    const std::string name = "f" + std::to_string(i) + ".png";
    if (i != 17 && i != 31) cv::imwrite((t.dir / name).string(), tiny_image(i));
    text += "r,0," + std::to_string(i) + ",0.5,0,0,0,0.1,0.2,0.3,0.4," + name + "\n";
  }
  t.write(text);
  for (int threads : {1, 2, 4}) {
    auto o = small_options(2, 1, 4, 6);
    o.threads = threads;
    const std::string e = load_error({t.dir.path().string()}, o);
    EXPECT_CONTAINS(e, ":19:12: field 'image_0': image 'f17.png'");
  }
}

TEST(DatasetErrors, BadOptions) {
  TinyDataset t;
  t.write(header(2, 1) + t.good_row());
  auto o = small_options(2, 1, 4, 6);
  o.rows = 0;
  EXPECT_CONTAINS(load_error({t.dir.path().string()}, o), "image size must be positive");
}

// ---------------------------------------------------------------- split

// A labels.csv with the given (run, segment, duration in s) groups at 10 Hz, all on one image.
std::string write_runs(const mepnav::test::TempDir& dir, const std::vector<std::tuple<std::string, int, double>>& runs) {
  cv::imwrite((dir / "a.png").string(), tiny_image(3));
  std::ostringstream csv;
  csv << header(2, 1);
  int line = 0;
  for (const auto& [run, segment, seconds] : runs) {
    const int n = static_cast<int>(std::lround(seconds * 10));
    for (int k = 0; k < n; ++k) {
      csv << run << "," << segment << "," << (100.0 * segment + 0.1 * k) << "," << (0.01 * (++line % 97))
          << ",0,0,0,0.1,0.2,0.3,0.4,a.png\n";
    }
  }
  write_text(dir / "labels.csv", csv.str());
  return dir.path().string();
}

// Checks the split's invariants against the documented rule and returns the validation fraction.
double check_split(const Dataset& d, const mepnav::train::Split& s, double block) {
  std::vector<int> side(d.size(), -1);
  for (std::size_t i : s.train) {
    EXPECT_EQ(side[i], -1);
    side[i] = 0;
  }
  for (std::size_t i : s.validation) {
    EXPECT_EQ(side[i], -1) << "sample " << i << " in both sets";
    side[i] = 1;
  }
  for (std::size_t i = 0; i < d.size(); ++i) EXPECT_NE(side[i], -1) << "sample " << i << " in neither set";
  EXPECT_TRUE(std::is_sorted(s.train.begin(), s.train.end()));
  EXPECT_TRUE(std::is_sorted(s.validation.begin(), s.validation.end()));
  // Every block [t_first + j B, t_first + (j + 1) B) of a (run, segment) lies wholly on one side.
  std::map<std::pair<std::string, int>, double> t_first;
  for (std::size_t i = 0; i < d.size(); ++i) {
    auto key = std::make_pair(d.run(i), d.segment(i));
    auto it = t_first.find(key);
    if (it == t_first.end()) t_first[key] = d.t(i);
    else it->second = std::min(it->second, d.t(i));
  }
  std::map<std::tuple<std::string, int, long long>, int> block_side;
  std::set<std::tuple<std::string, int, long long>> all_blocks;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const long long j = static_cast<long long>(std::floor((d.t(i) - t_first[{d.run(i), d.segment(i)}]) / block + 1e-9));
    const auto key = std::make_tuple(d.run(i), d.segment(i), j);
    all_blocks.insert(key);
    auto [it, inserted] = block_side.emplace(key, side[i]);
    EXPECT_EQ(it->second, side[i]) << "block " << std::get<0>(key) << "/" << std::get<1>(key) << "/" << j << " is split";
  }
  EXPECT_EQ(s.blocks, all_blocks.size());
  return static_cast<double>(s.validation.size()) / static_cast<double>(d.size());
}

TEST(DatasetSplit, RealisticRunsGiveTheTargetFraction) {
  // 12 runs of 40 s .. 7 min, some with two segments: ~1,000 s, ~10,000 samples, ~110 blocks.
  mepnav::test::TempDir dir;
  std::vector<std::tuple<std::string, int, double>> runs;
  for (int r = 0; r < 12; ++r) {
    runs.emplace_back("run_" + std::to_string(r), 0, 40.0 + 37.0 * r);
    if (r % 3 == 0) runs.emplace_back("run_" + std::to_string(r), 1, 25.0 + 3.0 * r);
  }
  const Dataset d = Dataset::load({write_runs(dir, runs)}, small_options(2, 1, 4, 6));
  ASSERT_GT(d.size(), 9000u);
  for (std::uint64_t seed : {0u, 1u, 2u, 3u, 4u}) {
    const auto s = d.split(0.1, seed);
    const double fraction = check_split(d, s, 10.0);
    EXPECT_NEAR(fraction, 0.1, 0.01) << "seed " << seed;
    EXPECT_GT(s.validation_blocks, 5u);
  }
  // The same with 20% and 30 s blocks.
  const auto s = d.split(0.2, 7, 30.0);
  EXPECT_NEAR(check_split(d, s, 30.0), 0.2, 0.02);
}

TEST(DatasetSplit, DeterministicAndSeedDependent) {
  mepnav::test::TempDir dir;
  const Dataset d = Dataset::load({write_runs(dir, {{"a", 0, 120.0}, {"b", 0, 95.0}, {"c", 2, 60.0}})},
                                  small_options(2, 1, 4, 6));
  const auto s1 = d.split(0.1, 42);
  const auto s2 = d.split(0.1, 42);
  EXPECT_EQ(s1.train, s2.train);
  EXPECT_EQ(s1.validation, s2.validation);
  bool any_differs = false;
  for (std::uint64_t seed = 0; seed < 5; ++seed) any_differs |= d.split(0.1, seed).validation != s1.validation;
  EXPECT_TRUE(any_differs);
  check_split(d, s1, 10.0);
}

TEST(DatasetSplit, EdgeCases) {
  mepnav::test::TempDir dir;
  const Dataset d = Dataset::load({write_runs(dir, {{"a", 0, 8.0}})}, small_options(2, 1, 4, 6));
  // One block only: it cannot be split without leaking, so everything trains.
  auto s = d.split(0.1, 0);
  EXPECT_EQ(s.blocks, 1u);
  EXPECT_TRUE(s.validation.empty());
  EXPECT_EQ(s.train.size(), d.size());
  // Two blocks (4 s blocks of 40 samples each), 10% wanted: the rule falls back to one whole block.
  s = d.split(0.1, 0, 4.0);
  EXPECT_EQ(s.blocks, 2u);
  EXPECT_EQ(s.validation.size(), 40u);
  check_split(d, s, 4.0);
  // val_fraction 0: no validation.
  s = d.split(0.0, 0, 1.0);
  EXPECT_TRUE(s.validation.empty());
  EXPECT_THROW(d.split(1.0, 0), mepnav::Error);
  EXPECT_THROW(d.split(0.1, 0, 0.0), mepnav::Error);
}

TEST(DatasetSplit, RowOrderInTheFileDoesNotMatter) {
  // Blocks are cut on time within (run, segment), not on file order.
  mepnav::test::TempDir dir;
  cv::imwrite((dir / "a.png").string(), tiny_image(3));
  std::string text = header(2, 1);
  for (int k = 299; k >= 0; --k) {
    text += std::string(k % 2 ? "a" : "b") + ",0," + std::to_string(0.1 * (k / 2)) + ",0.1,0,0,0,0,0,0,0,a.png\n";
  }
  write_text(dir / "labels.csv", text);
  const Dataset d = Dataset::load({dir.path().string()}, small_options(2, 1, 4, 6));
  const auto s = d.split(0.1, 3, 2.0);
  check_split(d, s, 2.0);
  EXPECT_FALSE(s.validation.empty());
}

// ---------------------------------------------------------------- batches

TEST(DatasetBatch, LayoutAgainstHandMadeValues) {
  // Two 4 x 6 images, three samples, H = 2, F = 2, no resizing (rows 4, cols 6).
  mepnav::test::TempDir dir;
  const cv::Mat img_a = tiny_image(10), img_b = tiny_image(50);
  cv::imwrite((dir / "a.png").string(), img_a);
  cv::imwrite((dir / "b.png").string(), img_b);
  write_text(dir / "labels.csv", header(2, 2) +
                                     "r,0,0.0,0.25,0,0,0,0.1,-0.2,0.3,-0.4,a.png,b.png\n"
                                     "r,0,0.1,0.50,0,0,0,0.5,0.6,0.7,0.8,b.png,a.png\n"
                                     "r,0,0.2,0.75,0,0,0,0.0,1.0,0.8,-1.0,a.png,a.png\n");
  const Dataset d = Dataset::load({dir.path().string()}, small_options(2, 2, 4, 6));
  const std::size_t indices[] = {1, 0};
  Batch batch;
  d.fill_batch(indices, 2, batch);
  ASSERT_EQ(batch.size, 2);
  const int C = 6, R = 4, W = 6, H = 2;
  ASSERT_EQ(batch.images.size(), static_cast<std::size_t>(2 * C * R * W));
  ASSERT_EQ(batch.actions.size(), static_cast<std::size_t>(2 * H * 2));
  ASSERT_EQ(batch.tau.size(), 2u);
  // Sample b = 0 is row 1: current b.png, previous a.png. Sample b = 1 is row 0: current a.png, previous b.png.
  const cv::Mat* frames[2][2] = {{&img_b, &img_a}, {&img_a, &img_b}};
  for (int b = 0; b < 2; ++b) {
    for (int f = 0; f < 2; ++f) {
      for (int k = 0; k < 3; ++k) {
        for (int y = 0; y < R; ++y) {
          for (int x = 0; x < W; ++x) {
            const int bgr_channel = 2 - k;  // k = 0 is R, stored third by OpenCV
            const float expected = frames[b][f]->at<cv::Vec3b>(y, x)[bgr_channel] / 127.5f - 1.0f;
            ASSERT_FLOAT_EQ(batch.images[((b * C + 3 * f + k) * R + y) * W + x], expected)
                << "b " << b << " f " << f << " k " << k << " y " << y << " x " << x;
          }
        }
      }
    }
  }
  const std::vector<float> actions{0.5f, 0.6f, 0.7f, 0.8f, 0.1f, -0.2f, 0.3f, -0.4f};
  for (std::size_t i = 0; i < actions.size(); ++i) EXPECT_FLOAT_EQ(batch.actions[i], actions[i]) << i;
  EXPECT_FLOAT_EQ(batch.tau[0], 0.5f);
  EXPECT_FLOAT_EQ(batch.tau[1], 0.25f);

  // No reallocation when capacity suffices: a smaller, then the same size batch keeps the buffers.
  const float* images = batch.images.data();
  const float* acts = batch.actions.data();
  const float* taus = batch.tau.data();
  const std::size_t one[] = {2};
  d.fill_batch(one, 1, batch);
  EXPECT_EQ(batch.size, 1);
  EXPECT_EQ(batch.images.size(), static_cast<std::size_t>(C * R * W));
  EXPECT_FLOAT_EQ(batch.tau[0], 0.75f);
  d.fill_batch(indices, 2, batch);
  EXPECT_EQ(batch.images.data(), images);
  EXPECT_EQ(batch.actions.data(), acts);
  EXPECT_EQ(batch.tau.data(), taus);

  // The constant-mean baseline.
  EXPECT_DOUBLE_EQ(d.mean_tau({0, 1, 2}), 0.5);
  EXPECT_DOUBLE_EQ(d.mean_tau({2}), 0.75);
  EXPECT_NEAR(d.mse_of_constant({0, 1, 2}, 0.5), (0.0625 + 0 + 0.0625) / 3, 1e-12);
  EXPECT_THROW(d.fill_batch(std::vector<std::size_t>{3}.data(), 1, batch), std::out_of_range);
}

TEST(DatasetBatch, MirrorFlipsColumnsAndNegatesOmegaOnly) {
  // train.mirror: a mirrored sample is the plain one with every frame's columns reversed and every
  // omega_t negated; v_t, tau and the deviations stay; an unflagged sample in the same batch is untouched.
  mepnav::test::TempDir dir;
  cv::imwrite((dir / "a.png").string(), tiny_image(10));
  cv::imwrite((dir / "b.png").string(), tiny_image(50));
  write_text(dir / "labels.csv", header(2, 2) +
                                     "r,0,0.0,0.25,0,0,0,0.1,-0.2,0.3,-0.4,a.png,b.png\n"
                                     "r,0,0.1,0.50,0,0,0,0.5,0.6,0.7,0.8,b.png,a.png\n");
  const Dataset d = Dataset::load({dir.path().string()}, small_options(2, 2, 4, 6));
  const std::size_t indices[] = {0, 1};
  const std::uint8_t flags[] = {1, 0};
  Batch plain, mirrored;
  d.fill_batch(indices, 2, plain);
  d.fill_batch(indices, 2, mirrored, flags);
  const int C = 6, R = 4, W = 6, H = 2;
  for (int c = 0; c < C; ++c)
    for (int y = 0; y < R; ++y)
      for (int x = 0; x < W; ++x) {
        ASSERT_EQ(mirrored.images[(c * R + y) * W + x], plain.images[(c * R + y) * W + (W - 1 - x)]) << c << " " << y << " " << x;
        ASSERT_EQ(mirrored.images[((C + c) * R + y) * W + x], plain.images[((C + c) * R + y) * W + x]);
      }
  for (int t = 0; t < H; ++t) {
    EXPECT_EQ(mirrored.actions[2 * t], plain.actions[2 * t]);
    EXPECT_EQ(mirrored.actions[2 * t + 1], -plain.actions[2 * t + 1]);
    EXPECT_EQ(mirrored.actions[2 * H + 2 * t + 1], plain.actions[2 * H + 2 * t + 1]);
  }
  EXPECT_FLOAT_EQ(mirrored.actions[1], 0.2f);
  EXPECT_EQ(mirrored.tau, plain.tau);
  // The test images are not left-right symmetric, so the flip is visible.
  EXPECT_NE(mirrored.images, plain.images);
}

TEST(DatasetBatch, SharedHistoriesAreStoredOncePerFramesAndFlip) {
  // train.state_group: samples whose every frame is the same image file and whose mirror flag agrees
  // share one history (first appearance first), whatever their times; the actions, tau and the
  // histories are what fill_batch without sharing writes. Rows 0 and 2 have the same frames; row 1 has frame 0
  // of row 0 but another frame 1, so it does not share; row 3 is row 0 again but mirrored.
  mepnav::test::TempDir dir;
  cv::imwrite((dir / "a.png").string(), tiny_image(10));
  cv::imwrite((dir / "b.png").string(), tiny_image(50));
  write_text(dir / "labels.csv", header(2, 2) +
                                     "r,0,0.0,0.25,0,0,0,0.1,-0.2,0.3,-0.4,a.png,b.png\n"
                                     "r,0,0.1,0.50,0,0,0,0.5,0.6,0.7,0.8,a.png,a.png\n"
                                     "r,0,0.2,0.75,0,0,0,0.2,0.1,0.2,0.1,a.png,b.png\n"
                                     "r,0,0.3,0.10,0,0,0,0.4,0.3,0.2,0.1,a.png,b.png\n");
  const Dataset d = Dataset::load({dir.path().string()}, small_options(2, 2, 4, 6));
  const std::size_t indices[] = {0, 1, 2, 3};
  const std::uint8_t flags[] = {0, 0, 0, 1};
  Batch own, shared;
  d.fill_batch(indices, 4, own, flags);
  d.fill_batch(indices, 4, shared, flags, /*share_images=*/true);
  EXPECT_EQ(own.image_count, 4);
  EXPECT_EQ(own.image_of_sample, (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(shared.image_count, 3);
  EXPECT_EQ(shared.image_of_sample, (std::vector<int>{0, 1, 0, 2}));
  const std::size_t per = 6 * 4 * 6;
  for (int b = 0; b < 4; ++b) {
    const auto u = static_cast<std::size_t>(shared.image_of_sample[static_cast<std::size_t>(b)]);
    EXPECT_TRUE(std::equal(own.images.begin() + static_cast<std::ptrdiff_t>(b * per),
                           own.images.begin() + static_cast<std::ptrdiff_t>((b + 1) * per),
                           shared.images.begin() + static_cast<std::ptrdiff_t>(u * per)))
        << "sample " << b;
  }
  EXPECT_EQ(shared.actions, own.actions);
  EXPECT_EQ(shared.tau, own.tau);
  EXPECT_EQ(shared.deviations, own.deviations);
}

TEST(DatasetBatch, ConcurrentFillsAgree) {
  mepnav::test::TempDir dir;
  mepnav::test::SyntheticDatasetOptions so;
  so.runs = 1;
  so.samples_per_run = 40;
  mepnav::test::write_synthetic_dataset(dir.path(), so);
  const Dataset d = Dataset::load({dir.path().string()}, small_options());
  std::vector<std::size_t> idx(32);
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = (i * 7) % d.size();
  Batch reference;
  d.fill_batch(idx.data(), 32, reference);
  std::vector<Batch> out(4);
  std::vector<std::thread> pool;
  for (int k = 0; k < 4; ++k) pool.emplace_back([&, k] { d.fill_batch(idx.data(), 32, out[k]); });
  for (auto& t : pool) t.join();
  for (const auto& b : out) {
    EXPECT_EQ(b.images, reference.images);
    EXPECT_EQ(b.actions, reference.actions);
    EXPECT_EQ(b.tau, reference.tau);
  }
}

// ---------------------------------------------------------------- on-disk cache

struct CachedDataset {
  mepnav::test::TempDir temp;
  fs::path dir = temp / "ds";
  mepnav::test::SyntheticDatasetOptions so;
  CachedDataset() {
    so.runs = 2;
    so.samples_per_run = 20;
    mepnav::test::write_synthetic_dataset(dir, so);
  }
  static DatasetOptions options(int threads = 2, int rows = 24, int cols = 32) {
    auto o = small_options(5, 2, rows, cols);
    o.cache = true;
    o.threads = threads;
    return o;
  }
};

void expect_same_pixels(const Dataset& a, const Dataset& b) {
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.image_count(), b.image_count());
  const std::size_t bytes = 3 * static_cast<std::size_t>(a.rows()) * a.cols();
  for (std::size_t i = 0; i < a.size(); ++i) {
    for (int f = 0; f < a.history_frames(); ++f) {
      ASSERT_TRUE(std::equal(a.frame(i, f), a.frame(i, f) + bytes, b.frame(i, f))) << "sample " << i;
    }
  }
}

TEST(DatasetCache, SecondLoadReadsTheCacheAndGivesTheSamePixels) {
  CachedDataset c;
  const Dataset fresh = Dataset::load({c.dir.string()}, small_options());  // cache off: decodes
  EXPECT_FALSE(fs::exists(c.dir / "image_cache_24x32.bin"));
  EXPECT_EQ(fresh.load_report().decoded, fresh.image_count());

  const Dataset first = Dataset::load({c.dir.string()}, CachedDataset::options(1));
  EXPECT_EQ(first.load_report().cache_hits, 0u);
  EXPECT_EQ(first.load_report().decoded, first.image_count());
  EXPECT_EQ(first.load_report().cache_files_written, 1u);
  EXPECT_TRUE(first.load_report().warnings.empty());
  ASSERT_TRUE(fs::exists(c.dir / "image_cache_24x32.bin"));
  EXPECT_EQ(fs::file_size(c.dir / "image_cache_24x32.bin") > first.image_count() * 3 * 24 * 32, true);

  std::size_t last_done = 0;
  const Dataset second = Dataset::load({c.dir.string()}, CachedDataset::options(2),
                                       [&](std::size_t done, std::size_t) { last_done = done; });
  EXPECT_EQ(second.load_report().cache_hits, second.image_count());
  EXPECT_EQ(second.load_report().decoded, 0u);
  EXPECT_EQ(second.load_report().cache_files_written, 0u);
  EXPECT_EQ(last_done, second.image_count());
  expect_same_pixels(fresh, first);
  expect_same_pixels(fresh, second);

  // Another network size is another cache file.
  const Dataset small = Dataset::load({c.dir.string()}, CachedDataset::options(2, 12, 16));
  EXPECT_EQ(small.load_report().cache_hits, 0u);
  EXPECT_TRUE(fs::exists(c.dir / "image_cache_12x16.bin"));
}

TEST(DatasetCache, ChangedImageIsDecodedAgain) {
  CachedDataset c;
  const Dataset first = Dataset::load({c.dir.string()}, CachedDataset::options());
  const std::string changed = first.image_paths()[first.image_index(4, 0)];
  cv::imwrite(changed, cv::Mat(24, 32, CV_8UC3, cv::Scalar(1, 2, 3)));
  fs::last_write_time(changed, fs::last_write_time(changed) + std::chrono::seconds(2));
  const Dataset second = Dataset::load({c.dir.string()}, CachedDataset::options());
  EXPECT_EQ(second.load_report().cache_hits, second.image_count() - 1);
  EXPECT_EQ(second.load_report().decoded, 1u);
  EXPECT_EQ(second.load_report().cache_files_written, 1u);
  EXPECT_EQ(second.frame(4, 0)[0], 3);  // R of the new flat image
  EXPECT_EQ(second.frame(4, 0)[2 * 24 * 32], 1);
  const Dataset third = Dataset::load({c.dir.string()}, CachedDataset::options());
  EXPECT_EQ(third.load_report().cache_hits, third.image_count());
  expect_same_pixels(second, third);
}

TEST(DatasetCache, MovedDatasetKeepsItsCache) {
  CachedDataset c;
  Dataset::load({c.dir.string()}, CachedDataset::options());
  fs::rename(c.dir, c.temp / "moved");
  const Dataset moved = Dataset::load({(c.temp / "moved").string()}, CachedDataset::options());
  EXPECT_EQ(moved.load_report().cache_hits, moved.image_count());
}

TEST(DatasetCache, BadCacheFilesAreReportedAndReplaced) {
  CachedDataset c;
  const fs::path file = c.dir / "image_cache_24x32.bin";
  const Dataset reference = Dataset::load({c.dir.string()}, small_options());

  write_text(file, "garbage");
  const Dataset a = Dataset::load({c.dir.string()}, CachedDataset::options());
  ASSERT_EQ(a.load_report().warnings.size(), 1u);
  EXPECT_CONTAINS(a.load_report().warnings[0], "image_cache_24x32.bin: not an image cache; ignored");
  EXPECT_EQ(a.load_report().decoded, a.image_count());
  EXPECT_EQ(a.load_report().cache_files_written, 1u);
  expect_same_pixels(reference, a);

  fs::resize_file(file, fs::file_size(file) - 100);
  const Dataset b = Dataset::load({c.dir.string()}, CachedDataset::options());
  ASSERT_EQ(b.load_report().warnings.size(), 1u);
  EXPECT_CONTAINS(b.load_report().warnings[0], "truncated; ignored");
  expect_same_pixels(reference, b);
  EXPECT_EQ(Dataset::load({c.dir.string()}, CachedDataset::options()).load_report().cache_hits, b.image_count());

  // A cache that cannot be written (a directory in its place) is a warning, not an error.
  fs::remove(file);
  fs::create_directories(file / "x");
  const Dataset d = Dataset::load({c.dir.string()}, CachedDataset::options());
  EXPECT_EQ(d.load_report().cache_files_written, 0u);
  bool write_warning = false;
  for (const auto& w : d.load_report().warnings) write_warning |= w.find("cannot write the image cache") != std::string::npos;
  EXPECT_TRUE(write_warning);
  expect_same_pixels(reference, d);
}

// ---------------------------------------------------------------- determinism

TEST(DatasetLoad, ThreadCountDoesNotChangeTheResult) {
  mepnav::test::TempDir dir;
  mepnav::test::SyntheticDatasetOptions so;
  so.runs = 3;
  so.samples_per_run = 40;
  mepnav::test::write_synthetic_dataset(dir.path(), so);
  auto o = small_options(5, 2, 20, 28);  // a resize, so INTER_AREA runs in every thread
  o.threads = 1;
  const Dataset one = Dataset::load({dir.path().string()}, o);
  o.threads = 3;
  const Dataset three = Dataset::load({dir.path().string()}, o);
  ASSERT_EQ(one.size(), three.size());
  ASSERT_EQ(one.image_paths(), three.image_paths());
  for (std::size_t i = 0; i < one.size(); ++i) {
    for (int f = 0; f < 2; ++f) {
      ASSERT_TRUE(std::equal(one.frame(i, f), one.frame(i, f) + 3 * 20 * 28, three.frame(i, f))) << i;
    }
  }
  EXPECT_EQ(one.split(0.1, 5, 2.0).validation, three.split(0.1, 5, 2.0).validation);
}

TEST(SyntheticDataset, SameSeedSameDataAndTauNeedsBothInputs) {
  mepnav::test::TempDir a, b;
  mepnav::test::SyntheticDatasetOptions so;
  so.runs = 2;
  so.samples_per_run = 200;
  const auto ia = mepnav::test::write_synthetic_dataset(a.path(), so);
  const auto ib = mepnav::test::write_synthetic_dataset(b.path(), so);
  EXPECT_EQ(ia.tau, ib.tau);
  std::ifstream fa(a / "labels.csv"), fb(b / "labels.csv");
  std::stringstream sa, sb;
  sa << fa.rdbuf();
  sb << fb.rdbuf();
  EXPECT_EQ(sa.str(), sb.str());
  // All three hazard classes occur, and tau varies within a class (the actions matter).
  std::map<double, std::vector<double>> by_hazard;
  for (std::size_t i = 0; i < ia.tau.size(); ++i) by_hazard[ia.hazard[i]].push_back(ia.tau[i]);
  ASSERT_EQ(by_hazard.size(), 3u);
  double within = 0.0, total = 0.0;
  double mean = 0.0;
  for (double t : ia.tau) mean += t / ia.tau.size();
  for (double t : ia.tau) total += (t - mean) * (t - mean);
  for (const auto& [h, taus] : by_hazard) {
    EXPECT_GT(taus.size(), 80u);
    double m = 0.0;
    for (double t : taus) m += t / taus.size();
    for (double t : taus) within += (t - m) * (t - m);
  }
  // The image explains part of the variance, not all (see synthetic_dataset.hpp: about 0.53 remains).
  EXPECT_GT(within / total, 0.35);
  EXPECT_LT(within / total, 0.7);
  // The red block is visible in the PNG: the current frame of a red sample has saturated red pixels.
  const Dataset d = Dataset::load({a.path().string()}, small_options());
  for (std::size_t i = 0; i < d.size(); ++i) {
    const std::uint8_t* f = d.frame(i, 0);
    int red = 0;
    for (int p = 0; p < 24 * 32; ++p) red += f[p] > 200 && f[2 * 24 * 32 + p] < 60;
    EXPECT_EQ(red > 0, ia.hazard[i] == 1.0) << i;
  }
}

}  // namespace
