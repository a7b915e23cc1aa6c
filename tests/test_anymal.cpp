// Real data (issue 2, section 5): 46 s of a real ANYmal legged robot's commanded and measured twist
// (../shared/data/anymal-twist). The measured planar twist is integrated into poses, synthetic
// images are added, the run is labeled, and tau must be finite, positive and larger where command
// and measurement disagree more. Skipped when the folder is absent.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/log/twist_import.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

namespace fs = std::filesystem;

const fs::path kData = test::shared_data_dir() / "anymal-twist";

/// Spearman rank correlation of two equally long series.
double spearman(const std::vector<double>& a, const std::vector<double>& b) {
  auto ranks = [](const std::vector<double>& v) {
    std::vector<std::size_t> order(v.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](std::size_t i, std::size_t j) { return v[i] < v[j]; });
    std::vector<double> r(v.size());
    for (std::size_t i = 0; i < order.size(); ++i) r[order[i]] = static_cast<double>(i);
    return r;
  };
  const auto ra = ranks(a), rb = ranks(b);
  const double n = static_cast<double>(a.size()), mean = (n - 1) / 2;
  double sab = 0, saa = 0, sbb = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    sab += (ra[i] - mean) * (rb[i] - mean);
    saa += (ra[i] - mean) * (ra[i] - mean);
    sbb += (rb[i] - mean) * (rb[i] - mean);
  }
  return sab / std::sqrt(saa * sbb);
}

TEST(Anymal, LabelsRealTwistRecording) {
  if (!fs::exists(kData / "desired_robot_twist_short.csv")) GTEST_SKIP() << "no " << kData;
  test::TempDir temp;
  const std::string commanded = (kData / "desired_robot_twist_short.csv").string();
  const std::string measured = (kData / "current_robot_twist_short.csv").string();
  import_twist_run(commanded, measured, temp / "run");
  const RunLog log = read_run_log(temp / "run");  // the written run passes the reader's checks
  ASSERT_EQ(log.commands.size(), 18350u);
  ASSERT_EQ(log.odometry.size(), 18400u);

  const Config config;
  const ModelErrorLabeler labeler(config.model, config.label);
  const LabeledRun run = labeler.label(log, "anymal");
  // Both files cover [0.00187, 45.9977] s; images every 0.1 s from 0.00187 s: 460 grid times in
  // one segment (no gaps at ~400 Hz), all with an image; 10 lost to the history, 20 to the horizon.
  EXPECT_EQ(run.grid.size(), 460u);
  EXPECT_EQ(run.grid.segments, 1);
  EXPECT_EQ(run.dropped.in_gap, 0u);
  EXPECT_EQ(run.dropped.no_image + run.dropped.no_history_image, 0u);
  ASSERT_EQ(run.samples.size(), 460u - 10u - 20u);

  // The disagreement between command and measurement over each sample's horizon: the mean
  // commanded minus the mean measured (vx, wz) over [t_k, t_k + H dt], as a 2-s displacement
  // and heading difference (the two terms of the pose norm).
  const TwistSeries meas = read_twist_csv(measured, 1648045178.0);
  const TwistSeries cmd = read_twist_csv(commanded, 1648045178.0);
  auto window_mean = [](const TwistSeries& s, double t0, double t1, double& vx, double& wz) {
    const auto lo = std::lower_bound(s.t.begin(), s.t.end(), t0) - s.t.begin();
    const auto hi = std::lower_bound(s.t.begin(), s.t.end(), t1) - s.t.begin();
    vx = wz = 0;
    for (auto i = lo; i < hi; ++i) {
      vx += s.vx[static_cast<std::size_t>(i)];
      wz += s.wz[static_cast<std::size_t>(i)];
    }
    vx /= static_cast<double>(hi - lo);
    wz /= static_cast<double>(hi - lo);
  };
  const double window = config.label.horizon * config.model.dt;
  std::vector<double> disagreement, tau;
  for (std::size_t s = 0; s < run.samples.size(); ++s) {
    const double t = run.samples.t[s];
    EXPECT_TRUE(std::isfinite(run.samples.tau[s]));
    EXPECT_GT(run.samples.tau[s], 0.0);
    double cv, cw, mv, mw;
    window_mean(cmd, t, t + window, cv, cw);
    window_mean(meas, t, t + window, mv, mw);
    disagreement.push_back(std::hypot((cv - mv) * window, (cw - mw) * window));
    tau.push_back(run.samples.tau[s]);
  }
  const double rho = spearman(disagreement, tau);
  // Compare the quarter of samples with the most disagreement against the quarter with the least.
  std::vector<std::size_t> order(tau.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return disagreement[a] < disagreement[b]; });
  const std::size_t q = order.size() / 4;
  double low = 0, high = 0;
  for (std::size_t i = 0; i < q; ++i) {
    low += tau[order[i]] / static_cast<double>(q);
    high += tau[order[order.size() - 1 - i]] / static_cast<double>(q);
  }
  const TauStats stats = tau_stats(tau);
  std::cout << "anymal: " << tau.size() << " samples, tau p50 " << stats.p50 << " max " << stats.max
            << "; Spearman(disagreement, tau) = " << rho << "; mean tau, least/most disagreeing quarter: " << low
            << " / " << high << "\n";
  EXPECT_GT(rho, 0.5);
  EXPECT_GT(high, 2.0 * low);
}

}  // namespace
}  // namespace mepnav
