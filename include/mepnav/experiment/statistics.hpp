// Small-sample statistics for the evaluation protocol (issue 11 item 1; docs/experiment.md,
// "Evaluation protocol"): every claim about navigation rests on many seeds, and these say how sure a
// k/n or a mean is and whether two arms differ on the same seeds.
//
//   wilson_interval       95% interval of a success rate k/n (Wilson 1927, the score interval):
//                         p~ = (p + z^2/2n) / (1 + z^2/n),  half = z / (1 + z^2/n) sqrt(p(1-p)/n + z^2/4n^2),
//                         p = k/n, z = 1.959964; it stays inside [0, 1] and is not degenerate at k = 0 or n.
//   bootstrap_mean_interval  percentile bootstrap of a mean (Efron): resample n values with
//                         replacement B times from a seeded splitmix64 stream (mepnav::Rng, the same
//                         sequence on every machine), take the 2.5% and 97.5% quantiles of the B means
//                         (linear interpolation between order statistics, "type 7").
//   mcnemar_exact         the exact McNemar test for paired binary outcomes: only the discordant pairs
//                         matter, b = (A yes, B no), c = (A no, B yes); under H0 b ~ Binomial(b + c, 1/2),
//                         two-sided p = min(1, 2 sum_{i <= min(b,c)} C(b+c, i) 2^-(b+c)); p = 1 when b + c = 0.
#pragma once

#include <cstdint>
#include <vector>

namespace mepnav::experiment {

/// z of a two-sided 95% normal interval (the 97.5% quantile of N(0, 1)).
inline constexpr double kZ95 = 1.959963984540054;

struct Interval {
  double lower = 0, upper = 0;
};

/// Wilson score interval of the proportion k/n at the given z (default 95%). n = 0 gives [0, 1]
/// (nothing known). Throws std::invalid_argument for k < 0, n < 0 or k > n.
Interval wilson_interval(int k, int n, double z = kZ95);

/// Mean of values; NaN for none.
double mean(const std::vector<double>& values);

/// Median of values (the mean of the two middle ones for an even count); NaN for none.
double median(std::vector<double> values);

/// Percentile bootstrap interval of the mean of `values` at the given two-sided level (0.95: the
/// 2.5% and 97.5% quantiles of `resamples` bootstrap means). Deterministic for a seed. Empty values
/// give NaN bounds; one value (or all equal) gives [v, v]. Throws std::invalid_argument for
/// resamples < 1 or a level outside (0, 1).
Interval bootstrap_mean_interval(const std::vector<double>& values, std::uint64_t seed, int resamples = 10000,
                                 double level = 0.95);

/// The paired 2 x 2 table of two arms on the same units (seeds).
struct PairedCounts {
  int both = 0;    ///< a and b succeeded
  int only_a = 0;  ///< a succeeded, b failed (McNemar's b)
  int only_b = 0;  ///< a failed, b succeeded (McNemar's c)
  int neither = 0;
};

/// Counts the pairs; a and b are outcomes of the same units in the same order. Throws
/// std::invalid_argument when their lengths differ.
PairedCounts paired_counts(const std::vector<bool>& a, const std::vector<bool>& b);

/// Two-sided exact McNemar p-value from the discordant counts (only_a, only_b); computed in log space
/// so that it holds for any n. Throws std::invalid_argument for negative counts.
double mcnemar_exact(int only_a, int only_b);
inline double mcnemar_exact(const PairedCounts& c) { return mcnemar_exact(c.only_a, c.only_b); }

}  // namespace mepnav::experiment
