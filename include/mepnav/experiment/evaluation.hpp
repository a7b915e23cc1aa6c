// The evaluation protocol (issue 11 item 1; docs/experiment.md, "Evaluation protocol"): every claim
// about navigation rests on many seeds. evaluate() runs the world's course (run_course) for each
// arm over a range of course seeds, optionally for networks trained from several training seeds (the
// experiment schedule run once per training seed, without its course step), on a small thread pool,
// and summarises each arm: success k/n with the 95% Wilson interval, collisions per attempt with a
// percentile bootstrap interval, waypoints reached, the share past the first obstacle, time, path
// length, and the exact McNemar test of each arm against the reference arm on the same seeds.
//
// Seeds: course seed s is simulated with mix_seed(request.seed, 1000 + s) for EVERY arm and every
// training seed (the seed run_experiment gives its course seed s), so arms differ on a course seed only
// by their method, and training seeds only by their weights. Arms that use no weights (goal-only,
// geometric, oracle) are deterministic given the course seed, so they run once per course seed and
// are paired with every training seed's learned attempt on that seed.
//
// Output directory layout (everything below OUT):
//   evaluation.json, evaluation.md
//   train_seed_T/...                     the experiment schedule's outputs for training seed T
//   attempts/ARM/seedS/                  course outputs (course.json, run/, course.png, trajectory.csv)
//   attempts/ARM/trainT_seedS/           the same for arms with weights from training seed T
//   attempts/ARM/given_seedS/            the same with the given weights file
//
// Threads: each attempt owns its World reference (read-only), Simulation, Navigator and predictor;
// nothing in run_course is shared between attempts except the const World and the output directory
// tree (every attempt writes its own directory; temporary names carry a process-wide counter), so
// attempts run concurrently. Results are stored by job index, so they do not depend on the number of
// threads or their timing.
#pragma once

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/experiment/statistics.hpp"
#include "mepnav/experiment/course.hpp"
#include "mepnav/experiment/experiment.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav::experiment {

/// One arm: a name (the column of the tables), a course method, and optionally its own configuration
/// (e.g. another planning horizon); without one it uses the request's configuration.
struct Arm {
  std::string name;    ///< unique within a request
  std::string method;  ///< learned | goal-only | geometric | oracle
  std::optional<Config> config;
  /// Whether the arm needs weights (learned).
  bool uses_weights() const { return method == "learned"; }
};

/// The arm named after its method ("learned", "goal-only", "geometric", "oracle"). Throws
/// mepnav::Error (field --arms) for an unknown method.
Arm standard_arm(const std::string& method);

/// A named arm from "NAME=METHOD" (the request's configuration), "NAME=METHOD:FILE.yaml" (FILE's
/// keys over the base configuration) or "NAME=METHOD:section.key=value,section.key=value" (inline
/// keys over the base); label.horizon is the one horizon key (labels, network, planner). Throws mepnav::Error naming --arm for a
/// malformed spec, and the file/spec, line and key for a bad configuration key or value.
Arm parse_arm(const std::string& spec, const Config& base);

/// `base` with the keys of the YAML text `overlay` (sections of keys, like mepnav.yaml) replaced;
/// `source` names the overlay in errors. Unknown sections or keys are errors.
Config config_with_overlay(const Config& base, const std::string& overlay, const std::string& source);

/// Seeds from "A-B" (inclusive), "A,B,C" or a mix ("0-4,9"). Throws mepnav::Error naming `field`
/// for anything else (empty, negative, B < A, duplicates).
std::vector<std::uint64_t> parse_seed_list(const std::string& text, const std::string& field);

struct EvaluationRequest {
  Config config;                   ///< base configuration (already with the quick settings, if wanted)
  std::vector<Arm> arms;           ///< in table order
  std::vector<std::uint64_t> course_seeds;  ///< default protocol: 0..19
  /// Weights of the arms that use them: either a given file ...
  std::string weights;
  /// ... or networks trained by `schedule` once per training seed T (schedule.seed = T and
  /// config.train.seed = T; the schedule's course step is skipped). Default protocol: 0, 1, 2.
  std::vector<std::uint64_t> train_seeds;
  /// K > 1: the arms with weights use ensembles of K networks (reward.ensemble_kappa; docs/network.md,
  /// "Ensembles"): train_seeds in consecutive groups of K, one ensemble per group (its attempts carry
  /// the group's first seed as train_seed); the size of train_seeds must be a multiple of K.
  int ensemble = 1;
  ExperimentOptions schedule;  ///< quick_schedule or full_schedule (training only)
  /// evaluate --resume: each training whose OUT/train_seed_T/results.json exists continues that
  /// experiment (ExperimentOptions::resume: finished steps kept, the interrupted training continued
  /// from its checkpoint); every attempt runs again (they are cheap beside the trainings).
  bool resume = false;
  /// evaluate --trained DIR: finished experiments (e.g. the main job's quick experiment) whose
  /// training is taken for its training seed instead of being run again: DIR's configuration and
  /// schedule must be this evaluation's for that seed (finished_training_weights; the same weights,
  /// bit for bit), and its seed one of train_seeds. Its weights are copied to OUT/train_seed_T/.
  std::vector<std::filesystem::path> trained;
  /// evaluate --drop-training-data: after each training finishes, drop_training_data on its
  /// directory (its runs, datasets and checkpoints, about 260 of a quick training's 265 MB; the
  /// weights, logs and results.json stay). With resume, a training dropped so is taken as finished
  /// (finished_training_weights) instead of being continued.
  bool drop_training_data = false;
  /// evaluate --ensemble-collection (mepnav's, not the paper's; docs/experiment.md, "Ensemble
  /// collection"; needs ensemble >= 2, not with `trained`): each training's navigate collections
  /// drive with its ensemble's current weights (ExperimentOptions::driving_ensemble) instead of its
  /// own, so the data are what the deployed ensemble does. The trainings then run one step at a
  /// time, every training's step s before any step s + 1 (the members' weights of step s drive step
  /// s + 1); each member still trains only on its own data, from its own weights.
  bool ensemble_collection = false;
  CourseOptions course;        ///< scoring and time limit of every attempt
  std::uint64_t seed = 0;           ///< base of the simulator seeds (file comment)
  int threads = 0;                  ///< worker threads; 0 = std::thread::hardware_concurrency()
  /// The arm the others are compared with (McNemar); empty = "learned" if there is such an arm, else
  /// the first arm.
  std::string reference;
  int bootstrap_resamples = 10000;
  std::uint64_t bootstrap_seed = 0;
  std::ostream* progress = nullptr;  ///< one line per finished training and attempt (and the schedule's own)
};

/// "Past the first obstacle" (the "got past the first shrubs"): the first obstacle is the
/// rigid obstacle whose circle, inflated by the robot's half-diagonal, touches the straight line from
/// the start to waypoint 1 nearest the start; an attempt is past it when it reached waypoint 1 or its
/// true position got further along that line than the obstacle's far edge (projection > centre's
/// projection + radius). A course whose first leg no obstacle blocks has none; then "past" = reached
/// waypoint 1.
struct FirstObstacle {
  int index = -1;          ///< into World::obstacles(); -1 = the first leg is not blocked
  double along_m = 0;      ///< the far edge's distance along the first leg from the start
};
FirstObstacle first_obstacle(const sim::World& world, double robot_radius);
/// The largest projection (m) on the first leg of the given positions (the start's is 0).
double first_leg_progress(const sim::World& world, const std::vector<Eigen::Vector2d>& path);

struct AttemptRecord {
  std::string arm, method;
  std::string weights_from;          ///< "" (no weights), "given", "train seed T" or "train seeds T1,T2,..." (an ensemble)
  std::int64_t train_seed = -1;      ///< -1 unless weights came from a training seed
  std::uint64_t course_seed = 0;     ///< the entry of course_seeds; result.seed is the simulator seed
  std::string dir;                   ///< relative to OUT
  CourseResult result;
  double first_leg_progress_m = 0;   ///< see FirstObstacle
  bool past_first_obstacle = false;
  double wall_s = 0;
};

struct ArmSummary {
  std::string arm, method;
  int attempts = 0, successes = 0;
  Interval success_interval;              ///< Wilson 95%
  double collisions_mean = 0;             ///< per attempt
  Interval collisions_interval;           ///< percentile bootstrap 95% of the mean
  double waypoints_mean = 0;
  int waypoints_total = 0;
  int past_first_obstacle = 0;            ///< attempts
  double time_mean_s = 0, path_mean_m = 0;                      ///< all attempts
  double success_time_mean_s = 0, success_path_mean_m = 0;      ///< successful attempts (NaN if none)
  /// Against the reference arm on the same (training seed, course seed) pairs; for the reference
  /// itself pairs = 0 and p = NaN.
  PairedCounts paired;                    ///< a = this arm, b = the reference
  int pairs = 0;
  double mcnemar_p = 0;
  /// The shadow oracle (learned arms; 0 / NaN for the others and for attempts without a shadow log):
  /// CourseResult::contact_favourite_tau and _oracle_tau pooled over the arm's attempts (their count
  /// and medians, m: was the planner told about what it touched?), and the medians over attempts of
  /// each attempt's median rank correlation with the oracle and median favourite tau~ (m).
  int shadow_contacts = 0;
  double contact_favourite_tau_median = 0, contact_favourite_oracle_tau_median = 0;
  double rank_correlation_median = 0, favourite_tau_median = 0;
  /// Could the camera show what was touched (CourseResult::contact_obstacles, contact_last_drawn_s,
  /// pooled over the arm's attempts; every method): contacts with that record, and of them the
  /// obstacle drawn by a frame at most CourseResult::kShownRecentlyS before (in the image history),
  /// drawn only earlier, never drawn in the attempt, and not identified (no obstacle within 5 cm).
  int contacts_recorded = 0, contacts_shown_recently = 0, contacts_shown_earlier = 0, contacts_never_shown = 0,
      contacts_unidentified = 0;
};

struct TrainingRecord {
  std::uint64_t train_seed = 0;
  std::string dir;       ///< relative to OUT
  std::string weights;   ///< relative to OUT
  /// Empty, or the weights file of the experiment it was taken from (EvaluationRequest::trained).
  std::string reused_from;
  double wall_s = 0;
};

struct EvaluationResult {
  std::string world;                       ///< the world's source file
  FirstObstacle first_obstacle;
  std::string reference;                   ///< the arm the McNemar tests compare with
  std::vector<TrainingRecord> trainings;
  std::vector<AttemptRecord> attempts;     ///< ordered by arm (request order), training seed, course seed
  std::vector<ArmSummary> arms;            ///< request order
  int threads = 0;
  double wall_s = 0;
  /// evaluation.json: {world, reference, first_obstacle, threads, wall_s, options, trainings,
  /// arms: [summaries], attempts: [records with their CourseResult]}.
  std::string to_json(const EvaluationRequest& request) const;
  /// evaluation.md: the summary table, per-training-seed success, the shadow oracle's table (arms
  /// with a shadow log), and one row per course seed.
  std::string to_markdown(const EvaluationRequest& request) const;
};

/// The summaries of `attempts` (pure; evaluate() calls it). Pairs an arm's attempt with the
/// reference's attempt of the same course seed and training seed, where an arm without weights stands
/// for every training seed.
std::vector<ArmSummary> summarise(const std::vector<Arm>& arms, const std::vector<AttemptRecord>& attempts,
                                  const std::string& reference, int bootstrap_resamples, std::uint64_t bootstrap_seed);

/// Runs the protocol into out (created; the training and attempt directories it uses are rebuilt)
/// and writes evaluation.json and evaluation.md. Throws mepnav::Error for bad requests (no arms,
/// duplicate arm names, arms with weights but neither weights nor training seeds, no course seeds,
/// an unknown reference) and rethrows the first failure of a training or attempt (in job order).
EvaluationResult evaluate(const sim::World& world, const EvaluationRequest& request, const std::filesystem::path& out);

}  // namespace mepnav::experiment
