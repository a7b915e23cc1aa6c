// Test support (header-only): writes a small synthetic dataset directory in mepnav-label's format
// (labels.csv + tiny PNGs) whose tau depends on BOTH the image and the actions, so that a learning test
// can tell a network that uses both inputs from the constant-mean predictor.
//
// The rule (documented in docs/training.md, "Synthetic dataset for tests"):
//   Every frame is a grey, lightly noisy background with, in most frames, one saturated square block
//   (side ~ rows / 2.5) at a random position. Its colour sets a hazard h:
//     no block -> h = 0.1,  blue block -> h = 0.5,  red block -> h = 1.0.
//   Each sample draws a speed level s ~ U(0, v_max) and a turn level w ~ U(-omega_max, omega_max);
//   v_t = clamp(s + U(-0.1, 0.1), 0, v_max), omega_t = clamp(w + U(-0.2, 0.2), -omega_max, omega_max).
//   tau = h(current frame) * mean_t(v_t) / v_max + 0.2 * |mean_t(omega_t)| / omega_max.
// Per-step deviations (columns e_1..e_H, written unless `deviations` is false): e_j = tau * j / H, so
// that tau = e_H = max_j e_j as Eq. 1 requires. With late_onset = k > 0 the error appears only late
// in the window: e_j = 0 for j <= k and e_j = tau * (j - k) / (H - k) after, and tau uses the actions
// of the late part only (mean over t >= k of v_t and omega_t), the commands that the late steps see.
// Only the current frame (image_0) matters; the older frames are real older frames of the same run
// (sample k's image_f is frame k - f * spacing), so images are shared between samples as in real data.
// With these numbers (H = 5), the best image-only predictor E[tau | h] leaves 0.53 of the constant-mean
// MSE and the best action-only predictor E[tau | actions] leaves 0.63 (Monte Carlo, 1e5 samples), so
// getting below a third of the constant-mean MSE needs both inputs.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace mepnav::test {

struct SyntheticDatasetOptions {
  int runs = 4;               ///< run ids "run_0", "run_1", ...
  int samples_per_run = 150;  ///< consecutive samples per run, dt apart (one segment each)
  int rows = 24;              ///< image height in pixels
  int cols = 32;              ///< image width
  int horizon = 5;            ///< H: columns v_0..v_{H-1}, omega_0..omega_{H-1}
  int history_frames = 2;     ///< m+1: columns image_0..image_m
  int history_spacing = 2;    ///< frames between history images
  double dt = 0.1;            ///< s between samples
  double v_max = 0.8;         ///< m/s, model.v_max
  double omega_max = 1.0;     ///< rad/s, model.omega_max
  std::uint64_t seed = 0;
  bool deviations = true;     ///< write e_1..e_H (labels.csv since issue 11)
  int late_onset = 0;         ///< k: 0 = error grows over the whole window; k > 0: e_1..e_k = 0
  /// > 0: with this probability a sample's tau gets an extra `rare_error` metres that nothing in its
  /// inputs predicts (rare large errors, issue 11 item 4); the draw uses its own generator, so the
  /// rest of the data is the same as without it.
  double rare_fraction = 0.0;
  double rare_error = 1.0;
  /// > 0: after each sample, this many counterfactual rows (labels.csv `source` = counterfactual,
  /// docs/data-format.md) at the same time with the same image history and their own actions drawn
  /// and labeled by the same rule, as the simulator's counterfactual labels are. Drawn from their own
  /// generator, so the executed rows are the same as without them; without them there is no `source`
  /// column (the bytes of the default dataset do not change).
  int counterfactuals = 0;
};

/// What was written, for tests that want the ground truth.
struct SyntheticDatasetInfo {
  std::size_t samples = 0;
  std::size_t images = 0;        ///< distinct PNG files written
  std::vector<double> tau;       ///< per sample, in labels.csv order
  std::vector<double> hazard;    ///< per sample: h of its current frame
  std::vector<char> rare;        ///< per sample: got the rare extra error
  std::vector<std::size_t> state;  ///< per sample: index of its (run, time), shared by its counterfactuals
  std::vector<char> counterfactual;  ///< per sample: a counterfactual row
};

namespace detail {
inline double uniform(std::mt19937_64& rng, double lo, double hi) {
  // Written out (not std::uniform_real_distribution) so the data are the same on every library.
  return lo + (hi - lo) * (static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0));
}
}  // namespace detail

/// Writes dir/labels.csv and dir/images/run_R/frame_NNNNN.png. Creates dir. Same seed, same bytes.
inline SyntheticDatasetInfo write_synthetic_dataset(const std::filesystem::path& dir,
                                                    const SyntheticDatasetOptions& o = {}) {
  namespace fs = std::filesystem;
  using detail::uniform;
  std::mt19937_64 rng(o.seed * 0x9E3779B97F4A7C15ull + 12345u);
  fs::create_directories(dir);
  SyntheticDatasetInfo info;

  std::ostringstream csv;
  csv << std::setprecision(9);
  csv << "run,segment,t,tau,x0,y0,yaw0";
  for (int k = 0; k < o.horizon; ++k) csv << ",v_" << k << ",omega_" << k;
  if (o.deviations)
    for (int j = 1; j <= o.horizon; ++j) csv << ",e_" << j;
  for (int f = 0; f < o.history_frames; ++f) csv << ",image_" << f;
  if (o.counterfactuals > 0) csv << ",source";
  csv << "\n";
  if (o.late_onset < 0 || o.late_onset >= o.horizon)
    throw std::invalid_argument("write_synthetic_dataset: late_onset must be in [0, horizon)");
  std::mt19937_64 rare_rng(o.seed + 777);
  std::mt19937_64 counterfactual_rng(o.seed + 4242);
  std::size_t state = 0;

  const int warmup = (o.history_frames - 1) * o.history_spacing;  // frames before the first sample
  const int block = std::max(2, static_cast<int>(std::lround(o.rows / 2.5)));
  for (int r = 0; r < o.runs; ++r) {
    const std::string run = "run_" + std::to_string(r);
    const fs::path frame_dir = dir / "images" / run;
    fs::create_directories(frame_dir);
    const int frames = warmup + o.samples_per_run;
    std::vector<double> hazard(frames);
    std::vector<std::string> names(frames);
    for (int k = 0; k < frames; ++k) {
      cv::Mat image(o.rows, o.cols, CV_8UC3);
      for (int y = 0; y < o.rows; ++y) {
        for (int x = 0; x < o.cols; ++x) {
          const int g = 110 + static_cast<int>(uniform(rng, 0.0, 36.0));
          image.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<std::uint8_t>(g), static_cast<std::uint8_t>(g),
                                                static_cast<std::uint8_t>(g));
        }
      }
      const double kind = uniform(rng, 0.0, 3.0);
      double h = 0.1;
      if (kind >= 1.0) {
        const bool red = kind >= 2.0;
        h = red ? 1.0 : 0.5;
        const int y0 = static_cast<int>(uniform(rng, 0.0, o.rows - block + 1.0));
        const int x0 = static_cast<int>(uniform(rng, 0.0, o.cols - block + 1.0));
        const cv::Scalar colour = red ? cv::Scalar(30, 30, 230) : cv::Scalar(230, 40, 30);  // BGR
        image(cv::Rect(x0, y0, block, block)).setTo(colour);
      }
      hazard[k] = h;
      std::ostringstream name;
      name << "images/" << run << "/frame_" << std::setw(5) << std::setfill('0') << k << ".png";
      names[k] = name.str();
      if (!cv::imwrite((dir / names[k]).string(), image)) {
        throw std::runtime_error("write_synthetic_dataset: cannot write " + (dir / names[k]).string());
      }
      ++info.images;
    }
    for (int s = 0; s < o.samples_per_run; ++s) {
      const int k = warmup + s;
      for (int row = 0; row <= o.counterfactuals; ++row) {
        std::mt19937_64& draw = row == 0 ? rng : counterfactual_rng;
        const double speed = uniform(draw, 0.0, o.v_max);
        const double turn = uniform(draw, -o.omega_max, o.omega_max);
        std::vector<double> v(o.horizon), omega(o.horizon);
        double mean_v = 0.0, mean_omega = 0.0;
        const int counted = o.horizon - o.late_onset;
        for (int t = 0; t < o.horizon; ++t) {
          v[t] = std::clamp(speed + uniform(draw, -0.1, 0.1), 0.0, o.v_max);
          omega[t] = std::clamp(turn + uniform(draw, -0.2, 0.2), -o.omega_max, o.omega_max);
          if (t >= o.late_onset) {
            mean_v += v[t] / counted;
            mean_omega += omega[t] / counted;
          }
        }
        double tau = hazard[k] * mean_v / o.v_max + 0.2 * std::abs(mean_omega) / o.omega_max;
        const bool rare = row == 0 && o.rare_fraction > 0 && uniform(rare_rng, 0.0, 1.0) < o.rare_fraction;
        if (rare) tau += o.rare_error;
        std::vector<double> e(o.horizon);
        for (int j = 1; j <= o.horizon; ++j)
          e[j - 1] = j <= o.late_onset ? 0.0 : (j == o.horizon ? tau : tau * (j - o.late_onset) / counted);
        info.tau.push_back(tau);
        info.hazard.push_back(hazard[k]);
        info.rare.push_back(rare);
        info.state.push_back(state);
        info.counterfactual.push_back(row > 0);
        ++info.samples;
        csv << run << ",0," << (k * o.dt) << "," << tau << "," << (0.05 * s) << ",0,0";
        for (int t = 0; t < o.horizon; ++t) csv << "," << v[t] << "," << omega[t];
        if (o.deviations)
          for (double x : e) csv << "," << x;
        for (int f = 0; f < o.history_frames; ++f) csv << "," << names[k - f * o.history_spacing];
        if (o.counterfactuals > 0) csv << (row == 0 ? ",executed" : ",counterfactual");
        csv << "\n";
      }
      ++state;
    }
  }
  std::ofstream out(dir / "labels.csv", std::ios::binary);
  out << csv.str();
  if (!out) throw std::runtime_error("write_synthetic_dataset: cannot write " + (dir / "labels.csv").string());
  return info;
}

}  // namespace mepnav::test
