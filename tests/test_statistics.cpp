// The evaluation protocol's statistics against values computed by hand (the computation is in the
// comment beside each check; z = 1.959964, z^2 = 3.841459).
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

#include "mepnav/experiment/statistics.hpp"

namespace {

using mepnav::experiment::bootstrap_mean_interval;
using mepnav::experiment::mcnemar_exact;
using mepnav::experiment::paired_counts;
using mepnav::experiment::wilson_interval;

TEST(Wilson, NoSuccesses) {
  // k = 0, n = 10: p = 0, so centre = (z^2/20) / (1 + z^2/10) and half = z / (1 + z^2/10) * z/20 = centre:
  // lower = 0, upper = 2 * centre = (z^2/10) / (1 + z^2/10) = z^2 / (10 + z^2) = 3.841459 / 13.841459 = 0.277533.
  const auto w = wilson_interval(0, 10);
  EXPECT_DOUBLE_EQ(w.lower, 0.0);
  EXPECT_NEAR(w.upper, 0.277533, 1e-6);
}

TEST(Wilson, AllSuccessesMirrorNone) {
  // k = n = 10 is the mirror of k = 0: [1 - 0.277533, 1] = [0.722467, 1].
  const auto w = wilson_interval(10, 10);
  EXPECT_NEAR(w.lower, 0.722467, 1e-6);
  EXPECT_DOUBLE_EQ(w.upper, 1.0);
}

TEST(Wilson, HalfOfTen) {
  // k = 5, n = 10: p = 0.5, 1 + z^2/n = 1.384146, centre = (0.5 + 0.192073) / 1.384146 = 0.5;
  // half = 1.959964 / 1.384146 * sqrt(0.25/10 + 3.841459/400) = 1.416009 * sqrt(0.0346036) = 1.416009 * 0.186021
  //      = 0.263407 -> [0.236593, 0.763407].
  const auto w = wilson_interval(5, 10);
  EXPECT_NEAR(w.lower, 0.236593, 1e-6);
  EXPECT_NEAR(w.upper, 0.763407, 1e-6);
}

TEST(Wilson, SixteenOfTwenty) {
  // k = 16, n = 20: p = 0.8, z^2/n = 0.192073, denominator 1.192073;
  // centre = (0.8 + 0.0960365) / 1.192073 = 0.751662;
  // half = 1.959964 / 1.192073 * sqrt(0.16/20 + 3.841459/1600) = 1.644164 * sqrt(0.0104009) = 1.644164 * 0.101985
  //      = 0.167680 -> [0.583983, 0.919342].
  const auto w = wilson_interval(16, 20);
  EXPECT_NEAR(w.lower, 0.583983, 1e-6);
  EXPECT_NEAR(w.upper, 0.919342, 1e-6);
}

TEST(Wilson, EmptyAndBadInput) {
  const auto w = wilson_interval(0, 0);
  EXPECT_EQ(w.lower, 0.0);
  EXPECT_EQ(w.upper, 1.0);
  EXPECT_THROW(wilson_interval(3, 2), std::invalid_argument);
  EXPECT_THROW(wilson_interval(-1, 2), std::invalid_argument);
}

TEST(McNemar, HandValues) {
  // Two-sided p = min(1, 2 sum_{i <= min(b,c)} C(b+c, i) / 2^(b+c)).
  // b = 8, c = 0: 2 * 1/256 = 0.0078125 (the smallest table below 0.01 with 8 discordant pairs).
  EXPECT_NEAR(mcnemar_exact(8, 0), 0.0078125, 1e-15);
  EXPECT_NEAR(mcnemar_exact(0, 8), 0.0078125, 1e-15);  // symmetric
  // b = 7, c = 1: 2 * (1 + 8) / 256 = 0.0703125.
  EXPECT_NEAR(mcnemar_exact(7, 1), 0.0703125, 1e-15);
  // b = 6, c = 2: 2 * (1 + 8 + 28) / 256 = 74/256 = 0.2890625.
  EXPECT_NEAR(mcnemar_exact(6, 2), 0.2890625, 1e-15);
  // b = 12, c = 3: 2 * (1 + 15 + 105 + 455) / 32768 = 1152/32768 = 0.03515625.
  EXPECT_NEAR(mcnemar_exact(12, 3), 0.03515625, 1e-15);
  // b = c = 5: 2 * (1 + 10 + 45 + 120 + 210 + 252) / 1024 = 1276/1024 > 1 -> 1.
  EXPECT_DOUBLE_EQ(mcnemar_exact(5, 5), 1.0);
  // No discordant pairs: no evidence either way.
  EXPECT_DOUBLE_EQ(mcnemar_exact(0, 0), 1.0);
  // b = 20, c = 0: 2 / 2^20 = 1.9073486e-6.
  EXPECT_NEAR(mcnemar_exact(20, 0), 2.0 / 1048576.0, 1e-18);
  // Large n stays finite (2^-2000 underflows a double; the log-space sum does not): b = c = 1000 -> 1,
  // b = 1100, c = 900: 2 sum_{i <= 900} C(2000, i) / 2^2000 = 8.457e-6 (summed with exact integers in
  // Python), about the normal approximation 2 (1 - Phi(200 / sqrt(2000)) = 4.47) = 7.7e-6.
  EXPECT_DOUBLE_EQ(mcnemar_exact(1000, 1000), 1.0);
  const double tail = mcnemar_exact(1100, 900);
  EXPECT_NEAR(tail, 8.457089535e-6, 1e-14);
  EXPECT_THROW(mcnemar_exact(-1, 2), std::invalid_argument);
}

TEST(McNemar, PairedCounts) {
  // Seeds:  0 1 2 3 4 5
  // a:      1 1 0 0 1 1
  // b:      1 0 1 0 0 0   -> both 1, only a 3 (seeds 1, 4, 5), only b 1 (seed 2), neither 1 (seed 3).
  const auto c = paired_counts({true, true, false, false, true, true}, {true, false, true, false, false, false});
  EXPECT_EQ(c.both, 1);
  EXPECT_EQ(c.only_a, 3);
  EXPECT_EQ(c.only_b, 1);
  EXPECT_EQ(c.neither, 1);
  // p = 2 * (1 + 4) / 16 = 0.625.
  EXPECT_NEAR(mcnemar_exact(c), 0.625, 1e-15);
  EXPECT_THROW(paired_counts({true}, {true, false}), std::invalid_argument);
}

TEST(Bootstrap, ConstantValuesGiveAPoint) {
  // Every resample of {2, 2, 2} has mean 2.
  const auto b = bootstrap_mean_interval({2, 2, 2}, 1);
  EXPECT_DOUBLE_EQ(b.lower, 2.0);
  EXPECT_DOUBLE_EQ(b.upper, 2.0);
  const auto one = bootstrap_mean_interval({3.5}, 1);
  EXPECT_DOUBLE_EQ(one.lower, 3.5);
  EXPECT_DOUBLE_EQ(one.upper, 3.5);
  const auto none = bootstrap_mean_interval({}, 1);
  EXPECT_TRUE(std::isnan(none.lower) && std::isnan(none.upper));
}

TEST(Bootstrap, TwoValuesSpanBoth) {
  // A resample of {0, 1} has mean 0, 0.5, 1 with probability 1/4, 1/2, 1/4, so the 2.5% quantile of
  // 4000 means is 0 and the 97.5% is 1 (unless fewer than 100 of the 4000 came out 0 or 1: expected
  // 1000 each, so never for a fixed seed).
  const auto b = bootstrap_mean_interval({0, 1}, 7, 4000);
  EXPECT_DOUBLE_EQ(b.lower, 0.0);
  EXPECT_DOUBLE_EQ(b.upper, 1.0);
}

TEST(Bootstrap, MatchesTheNormalApproximation) {
  // Collisions of 20 attempts: ten 0, six 1, four 2. Mean 14/20 = 0.7; the bootstrap distribution of
  // the mean has variance sigma^2 / n with the plug-in sigma^2 = E[x^2] - mean^2 = (6 + 16)/20 - 0.49
  // = 0.61, sd = sqrt(0.61 / 20) = 0.174642, so the 95% interval is about 0.7 -/+ 1.96 * 0.174642 =
  // [0.358, 1.042]; the percentile bootstrap of a discrete, slightly skewed sample (means in steps
  // of 0.05) lands within a step of that.
  std::vector<double> x(10, 0.0);
  x.insert(x.end(), 6, 1.0);
  x.insert(x.end(), 4, 2.0);
  const auto b = bootstrap_mean_interval(x, 3, 10000);
  EXPECT_NEAR(b.lower, 0.358, 0.05);
  EXPECT_NEAR(b.upper, 1.042, 0.05);
  EXPECT_LT(b.lower, 0.7);
  EXPECT_GT(b.upper, 0.7);
  // The same seed gives the same interval; a narrower level gives a narrower one.
  const auto again = bootstrap_mean_interval(x, 3, 10000);
  EXPECT_EQ(b.lower, again.lower);
  EXPECT_EQ(b.upper, again.upper);
  const auto narrow = bootstrap_mean_interval(x, 3, 10000, 0.5);
  EXPECT_GT(narrow.lower, b.lower);
  EXPECT_LT(narrow.upper, b.upper);
  EXPECT_THROW(bootstrap_mean_interval(x, 3, 0), std::invalid_argument);
  EXPECT_THROW(bootstrap_mean_interval(x, 3, 100, 1.0), std::invalid_argument);
}

}  // namespace

TEST(Median, OddEvenAndEmpty) {
  EXPECT_DOUBLE_EQ(mepnav::experiment::median({3.0, 1.0, 2.0}), 2.0);
  EXPECT_DOUBLE_EQ(mepnav::experiment::median({4.0, 1.0, 3.0, 2.0}), 2.5);
  EXPECT_DOUBLE_EQ(mepnav::experiment::median({7.0}), 7.0);
  EXPECT_TRUE(std::isnan(mepnav::experiment::median({})));
}
