#include "mepnav/experiment/statistics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "mepnav/random.hpp"

namespace mepnav::experiment {

Interval wilson_interval(int k, int n, double z) {
  if (n < 0 || k < 0 || k > n)
    throw std::invalid_argument("wilson_interval: need 0 <= k <= n, got k = " + std::to_string(k) +
                                ", n = " + std::to_string(n));
  if (n == 0) return {0.0, 1.0};
  const double nn = n, p = k / nn, z2 = z * z;
  const double denominator = 1.0 + z2 / nn;
  const double centre = (p + z2 / (2.0 * nn)) / denominator;
  const double half = z / denominator * std::sqrt(p * (1.0 - p) / nn + z2 / (4.0 * nn * nn));
  // At k = 0 (k = n) the lower (upper) bound is exactly 0 (1) algebraically; clamp the rounding.
  return {k == 0 ? 0.0 : std::max(0.0, centre - half), k == n ? 1.0 : std::min(1.0, centre + half)};
}

double mean(const std::vector<double>& values) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0;
  for (double v : values) s += v;
  return s / static_cast<double>(values.size());
}

namespace {
// Quantile q of sorted x, linear interpolation between order statistics (Hyndman-Fan type 7).
double quantile_sorted(const std::vector<double>& x, double q) {
  const double h = (static_cast<double>(x.size()) - 1.0) * q;
  const auto lo = static_cast<std::size_t>(std::floor(h));
  const std::size_t hi = std::min(lo + 1, x.size() - 1);
  return x[lo] + (h - static_cast<double>(lo)) * (x[hi] - x[lo]);
}
}  // namespace

double median(std::vector<double> values) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(values.begin(), values.end());
  return quantile_sorted(values, 0.5);
}

Interval bootstrap_mean_interval(const std::vector<double>& values, std::uint64_t seed, int resamples, double level) {
  if (resamples < 1) throw std::invalid_argument("bootstrap_mean_interval: resamples must be >= 1");
  if (!(level > 0 && level < 1)) throw std::invalid_argument("bootstrap_mean_interval: level must be in (0, 1)");
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (values.empty()) return {nan, nan};
  const int n = static_cast<int>(values.size());
  Rng rng(seed);
  std::vector<double> means(static_cast<std::size_t>(resamples));
  for (double& m : means) {
    double s = 0;
    for (int i = 0; i < n; ++i) s += values[static_cast<std::size_t>(rng.index(n))];
    m = s / n;
  }
  std::sort(means.begin(), means.end());
  const double tail = 0.5 * (1.0 - level);
  return {quantile_sorted(means, tail), quantile_sorted(means, 1.0 - tail)};
}

PairedCounts paired_counts(const std::vector<bool>& a, const std::vector<bool>& b) {
  if (a.size() != b.size())
    throw std::invalid_argument("paired_counts: " + std::to_string(a.size()) + " outcomes against " +
                                std::to_string(b.size()));
  PairedCounts c;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a[i] && b[i]) ++c.both;
    else if (a[i]) ++c.only_a;
    else if (b[i]) ++c.only_b;
    else ++c.neither;
  }
  return c;
}

double mcnemar_exact(int only_a, int only_b) {
  if (only_a < 0 || only_b < 0) throw std::invalid_argument("mcnemar_exact: counts must be >= 0");
  const int n = only_a + only_b;
  if (n == 0) return 1.0;
  const int m = std::min(only_a, only_b);
  // log of C(n, i) 2^-n for i = 0..m, summed with the largest term factored out (log-sum-exp).
  std::vector<double> logs;
  logs.reserve(static_cast<std::size_t>(m) + 1);
  // log C(n, i) by the recurrence C(n, i) = C(n, i-1) (n - i + 1) / i (no lgamma: glibc's writes the
  // global signgam, a data race when called from several threads).
  double log_choose = 0;
  for (int i = 0; i <= m; ++i) {
    if (i > 0) log_choose += std::log(static_cast<double>(n - i + 1)) - std::log(static_cast<double>(i));
    logs.push_back(log_choose - n * std::log(2.0));
  }
  const double top = *std::max_element(logs.begin(), logs.end());
  double s = 0;
  for (double l : logs) s += std::exp(l - top);
  return std::min(1.0, 2.0 * std::exp(top) * s);
}

}  // namespace mepnav::experiment
