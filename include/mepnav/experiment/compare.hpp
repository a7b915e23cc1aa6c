// Paired comparison of two evaluations (`mepnav-sim compare`; docs/experiment.md, "Comparing two
// evaluations"): the arm of one set of evaluate runs against the arm of another on the same course
// seeds and the same trainings, e.g. a trained ablation row against the defaults' networks driven
// planner-only, or one planner setting against another. The same statistics as within one
// evaluation (statistics.hpp): Wilson intervals, bootstrap intervals of the mean collisions, the exact
// McNemar test on the paired successes, and a paired bootstrap of the per-pair collision difference.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "mepnav/experiment/statistics.hpp"

namespace mepnav::experiment {

/// One side: evaluation directories (each holding evaluation.json) and the arm to read from each.
/// Its attempts fall into training groups: the directories in the order given, and within one
/// directory the arm's distinct training seeds in ascending order (-1, the given weights, is one
/// group; an ensemble is its first member's seed). Group g of one side pairs with group g of the
/// other, and within a group attempts pair by course seed. So a run that trained three ensembles
/// pairs with three planner-only runs, one per ensemble, given in that order.
struct CompareSide {
  std::vector<std::string> dirs;
  std::string arm = "learned";
};

/// One side's attempts, flattened.
struct CompareAttempt {
  int group = 0;                 ///< training group (see CompareSide)
  std::int64_t train_seed = -1;  ///< as in evaluation.json
  std::uint64_t course_seed = 0;
  bool success = false;
  int collisions = 0;
  int waypoints_reached = 0, waypoints_total = 0;
};

struct CompareSummary {
  int attempts = 0, successes = 0;
  Interval success_interval;     ///< Wilson 95 %
  double collisions_mean = 0;
  Interval collisions_interval;  ///< percentile bootstrap 95 % of the mean
  double waypoints_mean = 0;
};

struct CompareResult {
  CompareSummary a, b;           ///< over each side's attempts (paired or not)
  int pairs = 0;                 ///< attempts with a partner on the other side
  int unpaired_a = 0, unpaired_b = 0;  ///< attempts without one (counted, left out of the paired figures)
  PairedCounts paired;           ///< only_a = A succeeded where B failed
  double mcnemar_p = 1;
  double collisions_difference = 0;    ///< mean over pairs of (A - B) collisions
  Interval collisions_difference_interval;  ///< paired percentile bootstrap 95 %
  std::vector<CompareAttempt> attempts_a, attempts_b;
};

/// Reads one side's attempts. Throws mepnav::Error naming the file and field for a missing or
/// unreadable evaluation.json, an arm the file does not have (the error lists the arms it has), a
/// missing or mistyped field, or the same (training seed, course seed) twice.
std::vector<CompareAttempt> read_compare_side(const CompareSide& side);

/// Pairs and summarises (pure). resamples / seed: the bootstrap's (the seed is offset for the
/// difference's bootstrap, so the intervals do not share a stream).
CompareResult compare_attempts(std::vector<CompareAttempt> a, std::vector<CompareAttempt> b, int resamples = 10000,
                               std::uint64_t seed = 0);

/// The comparison as a Markdown table (one row per side, then the paired row), with the sides named.
std::string compare_markdown(const CompareResult& r, const CompareSide& a, const CompareSide& b);

}  // namespace mepnav::experiment
