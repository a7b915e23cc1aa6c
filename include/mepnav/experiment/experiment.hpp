// The paper's experiments in the simulator (issue 7; docs/experiment.md): the on-policy loop
// (collect, label with ModelErrorLabeler, train from the current weights with train::Trainer,
// collect again with the Navigator using the new weights), the per-iteration table like the paper's
// Table I, the five-waypoint grassland course with an optional retraining on the first attempt's
// data and a second attempt, and the goal-only and geometric baselines on the same course and seeds.
//
// The pieces: on_policy.hpp (collect, label, train: one Table-I row per iteration), course.hpp (one
// attempt), report.hpp (results.json, report.md); run_experiment composes them.
//
// Output directory layout (everything below OUT):
//   pretrain/iter_K/{run,dataset,weights.safetensors,...}   trees world, K = 1..pretrain_iterations
//   grassland/explore/{run,dataset,weights.safetensors}     explore in the train region
//   grassland/iter_K/{run,dataset,weights.safetensors}      on-policy iterations
//   course/<attempt>_seed<S>/{course.json,run,course.png,plan_NNN.png,trajectory.csv}
//   course_comparison.png, results.json, report.md
#pragma once

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/experiment/course.hpp"
#include "mepnav/experiment/report.hpp"

namespace mepnav::experiment {

/// The schedule. full_schedule() is the paper's (issue 7 section 1); quick_schedule() the same steps
/// with fewer minutes.
struct ExperimentOptions {
  std::string pretrain_world;           ///< world file of step 1 (trees); empty = skip pretraining
  std::string world;                    ///< world file of steps 2-4 (grassland); needs `train_region` and waypoints
  std::string train_region = "train";   ///< region where exploring and on-policy goals happen
  int pretrain_iterations = 5;          ///< step 1: iteration 1 explores, the others navigate
  double pretrain_minutes = 4.0;        ///< simulated minutes per pretraining iteration (5 x 4 = 20)
  double explore_minutes = 15.0;        ///< step 2: explore in the train region
  int iterations = 5;                   ///< step 2: on-policy iterations
  double iteration_minutes = 3.0;       ///< simulated minutes per on-policy iteration
  bool retrain_after_course = true;     ///< step 3: retrain with the first attempt's data, second attempt
  /// step 4; "oracle" is not a baseline but the upper bound: the same planner and reward with the
  /// simulator's own noise-free tau (sim/oracle.hpp)
  std::vector<CourseMethod> baselines{CourseMethod::kGoalOnly, CourseMethod::kGeometric, CourseMethod::kOracle};
  std::vector<std::uint64_t> course_seeds{0};  ///< every course attempt and baseline runs once per seed
  CourseOptions course;                 ///< scoring and time limit
  std::uint64_t seed = 0;               ///< base seed of every simulation (mixed with the step)
  bool quick = false;                   ///< recorded in results.json
  /// experiment --resume (not recorded): continue the experiment in out. The steps its results.json
  /// lists are kept (rows, data, weights; their files must be there), the first one it does not list
  /// is run again (its collection and labeling are deterministic) with its training continued from
  /// the checkpoint the trainer left after its last finished epoch, and the rest run as usual. The
  /// configuration and these options must be the ones results.json records (else mepnav::Error
  /// naming the first difference). wall_s then adds up the runs.
  bool resume = false;
  /// evaluate --ensemble-collection (mepnav's, not the paper's; docs/experiment.md, "Ensemble
  /// collection"): the training seeds of the ensemble this experiment is a member of, whose members'
  /// current weights, not this experiment's own, drive its navigate collections (the planner an
  /// ensemble deploys, so its own favourites and mistakes are labelled). Recorded in results.json and
  /// compared by --resume and --trained (a file without the key reads as empty); empty = the paper's
  /// loop, each experiment driving with its own weights.
  std::vector<std::uint64_t> driving_ensemble;
  /// With driving_ensemble: the comma-separated weights files (the members' current weights, in the
  /// order of driving_ensemble) the navigate step run by this call drives with. Not recorded; a
  /// navigate step to run without it is an error.
  std::string driving_weights;
  /// Run the steps up to this index and stop before the course step (0-based over the pretraining
  /// iterations, the grassland explore and the grassland iterations; with resume the kept steps count);
  /// -1 = all. Not recorded: evaluate --ensemble-collection runs the members one step at a time.
  int last_step = -1;
};

/// The configuration the simulator commands (mepnav-sim experiment, evaluate, course) start from;
/// a --config file overrides the keys it names (configs/paper.yaml restores the paper's settings).
/// It differs from the library's defaults (the paper's) in these keys, each measured with the
/// evaluation protocol (docs/results.md, docs/planner.md "Horizon"):
///   model.dt = 0.2, label.horizon = 20, label.history_spacing = 5: a 4 s plan (at 2 s this robot
///     cannot turn away from a shrub on its line in time, even with exact tau), the frames still 1 s
///     apart;
///   sim.counterfactual_sequences = 8, sim.counterfactual_every = 1 (simulator pretraining with
///     counterfactual labels, issue 11 item 5; a real robot has none), sim.counterfactual_favourites
///     = 4 (the planner's four favourites of each recorded on-policy step labelled too; docs/results.md,
///     "Session 17"), sim.counterfactual_hard_sequences = 16 (16 more sampled labels at a step where
///     one reaches 0.32 m; docs/results.md, "Session 27 (fourth rule)");
///   network.path_layers = [3], path_heights = [0.6], path_offsets = [-0.35, 0, 0.35] (footprint
///     path features; docs/results.md, "Session 8");
///   reward.ensemble_kappa = 1 (ensembles only; docs/results.md, "Session 10");
///   navigator.stuck_time = 1, recovery_time = 3 (stuck recovery: held 1 s, back up 3 s;
///     docs/results.md, "Sessions 9 and 10");
///   planner.noise_std = [0.3, 0.3] with sim.collection_noise_std = [0.5, 0.5] (the course samples
///     narrowly, the data is collected with the paper's noise; docs/results.md, "Session 15").
Config simulator_defaults();

/// The paper's schedule with the worlds under worlds_dir (trees.yaml, grassland.yaml).
ExperimentOptions full_schedule(const std::filesystem::path& worlds_dir);
/// The same steps, fewer minutes (docs/experiment.md lists the figures).
ExperimentOptions quick_schedule(const std::filesystem::path& worlds_dir);
/// The quick run's smaller network and images: 64 x 48 camera, 48 x 64 network input, narrower
/// layers, fewer epochs. Applied on top of the user's config.
void apply_quick_config(Config& config);

/// The weights a finished experiment in `dir` trained before its course step (the grassland stage's
/// last), if that training is the one run_experiment(config, o, ...) would do: the same configuration
/// (train.threads and train.checkpoint_seconds aside, as --resume compares; the weights do not
/// depend on them), the same schedule up to the course step (its course seeds, baselines, time
/// limit, reach radius and retraining aside) and every pretraining and grassland step finished.
/// evaluate --trained uses it to take the quick experiment's training instead of running it again.
/// Throws mepnav::Error naming DIR/results.json and the first difference otherwise.
std::filesystem::path finished_training_weights(const std::filesystem::path& dir, const Config& config,
                                                const ExperimentOptions& options);
/// The training seed (options.seed) DIR/results.json records; mepnav::Error naming the file and the
/// field if it is missing or unreadable.
std::uint64_t recorded_training_seed(const std::filesystem::path& dir);

/// The file drop_training_data leaves in an experiment's directory (what it removed, in bytes).
inline constexpr const char* kTrainingDataDropped = "training_data_dropped.txt";
/// Deletes what an experiment in `dir` recorded to train on: every pretraining and grassland step's
/// simulated run (`run/`: images, logs, counterfactuals.csv), its labeled `dataset/` and its training
/// checkpoint, and writes DIR/training_data_dropped.txt. Kept: every step's weights, train_log.csv and
/// loss curve, results.json and report.md. About 260 of a quick training's 265 MB (docs/experiment.md);
/// what evaluate --drop-training-data does after each training. Afterwards the experiment's weights
/// still serve evaluate --trained and evaluate --resume, but experiment --resume refuses it (its
/// steps' data are gone). Returns the bytes removed; throws mepnav::Error if DIR/results.json is missing
/// (not an experiment) or a file cannot be removed.
std::uintmax_t drop_training_data(const std::filesystem::path& dir);

/// Runs the schedule into out (created if missing). Each step's directory (pretrain/iter_K,
/// grassland/..., course/...) is deleted and rebuilt (with options.resume: each step results.json
/// does not list yet); nothing else in out is touched.
/// progress: progress lines (step, simulated minutes, goals, collisions, ETA), e.g. &std::cerr.
/// Throws mepnav::Error for bad worlds, a missing region, an invalid config.
ExperimentResult run_experiment(const Config& config, const ExperimentOptions& options,
                                const std::filesystem::path& out, std::ostream* progress);

}  // namespace mepnav::experiment
