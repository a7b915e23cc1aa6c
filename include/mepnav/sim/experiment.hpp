// The paper's experiments in the simulator (issue 7; docs/experiment.md): the on-policy loop
// (collect, label with ModelErrorLabeler, train from the current weights with train::Trainer,
// collect again with the Navigator using the new weights), the per-iteration table like the paper's
// Table I, the five-waypoint grassland course with an optional retraining on the first attempt's
// data and a second attempt, and the goal-only and geometric baselines on the same course and seeds.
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
#include "mepnav/sim/course.hpp"

namespace mepnav::sim {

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
  std::vector<std::string> baselines{"goal-only", "geometric", "oracle"};
  std::vector<std::uint64_t> course_seeds{0};  ///< every course attempt and baseline runs once per seed
  CourseOptions course;                 ///< scoring and time limit
  std::uint64_t seed = 0;               ///< base seed of every simulation (mixed with the step)
  bool quick = false;                   ///< recorded in results.json
};

/// The paper's schedule with the worlds under worlds_dir (trees.yaml, grassland.yaml).
ExperimentOptions full_schedule(const std::filesystem::path& worlds_dir);
/// The same steps, fewer minutes (docs/experiment.md lists the figures).
ExperimentOptions quick_schedule(const std::filesystem::path& worlds_dir);
/// The quick run's smaller network and images: 64 x 48 camera, 48 x 64 network input, narrower
/// layers, fewer epochs. Applied on top of the user's config.
void apply_quick_config(Config& config);

/// One row of a Table-I-like table (one data-collection iteration and the training after it).
struct IterationRow {
  std::string stage;          ///< "pretrain" or "grassland"
  int iteration = 0;          ///< 1-based within the stage; 0 = grassland explore
  std::string driver;         ///< explore | navigate
  std::string weights_used;   ///< weights driving this iteration ("none" for explore)
  int goals_reached = 0, goals_given = 0, goals_timed_out = 0;
  int collisions = 0, resets = 0;
  double minutes = 0;         ///< simulated minutes of this iteration's data
  double total_minutes = 0;   ///< minutes of data the training after it used
  std::size_t samples = 0;    ///< labeled samples of this iteration
  std::size_t train_samples = 0, validation_samples = 0;  ///< of the training after it
  double validation_loss = 0;      ///< best validation MSE (m^2) of that training
  double constant_mean_mse = 0;    ///< MSE of predicting the train mean tau (the baseline to beat)
  int epochs = 0, best_epoch = 0;
  double wall_s = 0;          ///< wall time of collect + label + train
};

struct CourseAttempt {
  std::string attempt;  ///< "learned", "learned-retrained", "goal-only", "geometric"
  std::string dir;      ///< relative to OUT
  std::uint64_t seed_index = 0;  ///< the entry of course_seeds (result.seed is the simulator seed made from it)
  CourseResult result;
};

struct ExperimentResult {
  std::vector<IterationRow> pretrain, grassland;
  std::vector<CourseAttempt> courses;
  double wall_s = 0;
  std::string final_weights;  ///< relative to OUT
  std::string config_yaml;    ///< the configuration used (to_yaml), after the quick settings
  /// results.json: {"quick":..,"wall_s":..,"pretrain":[rows],"grassland":[rows],"courses":[...],"options":{..}}
  std::string to_json(const ExperimentOptions& options) const;
};

/// Runs the schedule into out (created if missing). Each step's directory (pretrain/iter_K,
/// grassland/..., course/...) is deleted and rebuilt; nothing else in out is touched.
/// progress: progress lines (step, simulated minutes, goals, collisions, ETA), e.g. &std::cerr.
/// Throws mepnav::Error for bad worlds, a missing region, an invalid config.
ExperimentResult run_experiment(const Config& config, const ExperimentOptions& options,
                                const std::filesystem::path& out, std::ostream* progress);

/// report.md for a finished experiment (written by run_experiment too). With `out` (the experiment's
/// directory), pictures that do not exist there are left out of the report.
std::string experiment_report(const ExperimentResult& result, const ExperimentOptions& options,
                              const std::filesystem::path& out = {});

}  // namespace mepnav::sim
