// The on-policy loop of the paper ("Dataset Collection"): collect data with a driver (explore, or the
// Navigator with the current weights), label it (ModelErrorLabeler), train from the current weights
// (train::Trainer) on everything collected so far, and record one row of a Table-I-like table.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/sim/driver.hpp"
#include "mepnav/sim/world.hpp"
#include "mepnav/train/trainer.hpp"

namespace mepnav::experiment {

/// One row of a Table-I-like table (one data-collection iteration and the training after it).
struct IterationRow {
  std::string stage;          ///< "pretrain" or "grassland"
  int iteration = 0;          ///< 1-based within the stage; 0 = grassland explore
  std::string driver;         ///< explore | navigate
  std::string weights_used;   ///< weights driving this iteration ("none" for explore; comma-separated for an ensemble)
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

/// Progress lines and an ETA for a long run: the ETA scales the wall time so far by the simulated
/// minutes still planned (training time is folded into the rate, which makes it pessimistic early on).
class Progress {
 public:
  Progress(std::ostream* out, double planned_minutes);
  double elapsed() const;
  void line(const std::string& step, double step_minutes, double step_total, int goals, int collisions);
  void note(const std::string& text);
  void finish_step(double minutes) { done_ += minutes; }

 private:
  std::ostream* out_;
  double planned_, done_ = 0;
  double t0_;
};

/// Runs driver for `minutes` of simulated time in a new Simulation(world, config, seed), logging into
/// run_dir (notes go into run.yaml).
sim::RunSummary collect(const sim::World& world, const Config& config, sim::Driver& driver, double minutes,
                        std::uint64_t seed, const std::filesystem::path& run_dir, const std::string& notes,
                        const std::string& step, Progress& progress);

/// Labels run_dir into dataset_dir (run name `name`); returns the number of samples.
std::size_t label_run(const std::filesystem::path& run_dir, const std::filesystem::path& dataset_dir,
                      const std::string& name, const Config& config);

/// A training on datasets, from init (may be empty), into out. Fresh by default: a checkpoint left
/// beside out is deleted first. With `continue_checkpoint` an out.checkpoint that belongs to this
/// configuration and these data (the trainer checks both) is continued exactly, as mepnav-train
/// --resume does; any other checkpoint is reported on `progress` and the training starts afresh.
train::TrainResult train_on(const std::vector<std::filesystem::path>& datasets, const std::string& init,
                            const std::filesystem::path& out, const Config& config,
                            bool continue_checkpoint = false, Progress* progress = nullptr);

/// One stage of the loop (pretraining in one world, or the grassland): the datasets and minutes
/// collected so far and the current weights, which each iteration extends.
struct OnPolicyStage {
  const sim::World* world = nullptr;
  sim::Rect region;
  std::string name;                          ///< "pretrain" or "grassland" (IterationRow::stage)
  std::vector<std::filesystem::path> datasets;
  double total_minutes = 0;
};

/// One iteration: collect (explore, or navigate with `weights` when not empty), label, train from
/// `weights` on the stage's datasets; `weights` becomes the new weights' absolute path. dir is rebuilt
/// from nothing; out is the experiment's root (paths in the row are relative to it).
/// continue_training (experiment --resume, for the step that was interrupted): the training's
/// checkpoint in dir survives the rebuild and the training continues from it when it matches the
/// re-collected data (collection and labeling are deterministic, so it does unless the code changed).
/// driving_weights (ExperimentOptions::driving_weights): when not empty, a navigate collection
/// plans with these (comma-separated: an ensemble) instead of `weights`, which the training still
/// starts from; the row's weights_used lists them.
IterationRow run_iteration(OnPolicyStage& stage, int iteration, bool explore, double minutes,
                           const std::filesystem::path& dir, const std::filesystem::path& out,
                           std::uint64_t seed, const Config& config, std::string& weights, Progress& progress,
                           bool continue_training = false, const std::string& driving_weights = "");

}  // namespace mepnav::experiment
