#include "mepnav/experiment/on_policy.hpp"

#include <algorithm>
#include <chrono>
#include <iomanip>
#include <memory>
#include <ostream>
#include <sstream>
#include <system_error>

#include "mepnav/error.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/sim/counterfactual.hpp"
#include "mepnav/sim/explore_driver.hpp"
#include "mepnav/sim/navigate_driver.hpp"
#include "mepnav/sim/simulation.hpp"
#include "mepnav/train/dataset.hpp"

namespace mepnav::experiment {

namespace fs = std::filesystem;

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string fixed(double v, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

std::string rel(const fs::path& p, const fs::path& base) { return fs::relative(p, base).generic_string(); }

void fill_training(IterationRow& row, const train::TrainResult& t) {
  row.train_samples = t.train_samples;
  row.validation_samples = t.validation_samples;
  row.validation_loss = t.best_validation_loss;
  row.constant_mean_mse = t.constant_mean_validation_mse;
  row.epochs = static_cast<int>(t.log.size());
  row.best_epoch = t.best_epoch;
}

}  // namespace

Progress::Progress(std::ostream* out, double planned_minutes) : out_(out), planned_(planned_minutes), t0_(now_s()) {}

double Progress::elapsed() const { return now_s() - t0_; }

void Progress::line(const std::string& step, double step_minutes, double step_total, int goals, int collisions) {
  if (!out_) return;
  const double done = done_ + step_minutes;
  const double eta = done > 0 ? elapsed() / done * std::max(0.0, planned_ - done) : -1;
  *out_ << "experiment: [" << step << "] " << fixed(step_minutes, 2) << "/" << fixed(step_total, 2)
        << " sim min, goals " << goals << ", collisions " << collisions << " | total " << fixed(done, 1) << "/"
        << fixed(planned_, 1) << " sim min, elapsed " << io::format_duration(elapsed()) << ", ETA "
        << io::format_duration(eta) << "\n"
        << std::flush;
}

void Progress::note(const std::string& text) {
  if (out_) *out_ << "experiment: " << text << " (elapsed " << io::format_duration(elapsed()) << ")\n" << std::flush;
}

sim::RunSummary collect(const sim::World& world, const Config& config, sim::Driver& driver, double minutes,
                        std::uint64_t seed, const fs::path& run_dir, const std::string& notes, const std::string& step,
                        Progress& progress) {
  sim::Simulation sim(world, config, seed);
  // Counterfactual labels (issue 11 item 5): only the simulator can give them; off by default.
  std::unique_ptr<sim::CounterfactualRecorder> counterfactuals;
  if (config.sim.counterfactual_sequences > 0) {
    counterfactuals = std::make_unique<sim::CounterfactualRecorder>(
        config, sim::CounterfactualRecorder::Options::from(config.sim), seed);
    sim.set_counterfactual_recorder(counterfactuals.get());
  }
  sim.start_log(run_dir, notes);
  const double chunk = 0.25;
  double done = 0;
  sim::RunSummary s;
  while (done < minutes - 1e-9) {
    const double m = std::min(chunk, minutes - done);
    s = sim.run(driver, m);
    done += s.minutes;
    progress.line(step, done, minutes, s.goals_reached, s.collisions);
  }
  s.minutes = done;
  sim.finish_log(s);
  return s;
}

std::size_t label_run(const fs::path& run_dir, const fs::path& dataset_dir, const std::string& name,
                      const Config& config) {
  RunLogReadOptions ro;
  ro.image_check = ImageCheck::kSignature;  // the simulator just wrote them
  const RunLog log = read_run_log(run_dir, ro);
  const ModelErrorLabeler labeler(config.model, config.label);
  const LabeledRun run = labeler.label(log, name);
  write_dataset(dataset_dir, {run}, config);
  return run.samples.size();
}

train::TrainResult train_on(const std::vector<fs::path>& datasets, const std::string& init, const fs::path& out,
                            const Config& config, bool continue_checkpoint, Progress* progress) {
  std::vector<std::string> dirs;
  for (const auto& d : datasets) dirs.push_back(d.string());
  const train::Dataset data = train::Dataset::load(dirs, config);
  const train::Trainer trainer(config);
  train::TrainRequest request;
  request.out = out.string();
  request.init = init;
  const std::string checkpoint = train::Trainer::checkpoint_path(request.out);
  if (continue_checkpoint && fs::exists(checkpoint)) {
    request.resume = true;
    try {
      train::TrainResult t = trainer.train(data, request);
      if (progress) progress->note("continued the interrupted training from " + checkpoint);
      return t;
    } catch (const Error& e) {
      // Another configuration or other data (the checkpoint's identity check): not this training's.
      if (progress) progress->note("not continuing " + checkpoint + " (" + e.what() + "); training afresh");
      request.resume = false;
    }
  }
  // A fresh training (not a continuation of an earlier experiment's checkpoint).
  std::error_code ec;
  fs::remove(checkpoint, ec);
  return trainer.train(data, request);
}

IterationRow run_iteration(OnPolicyStage& stage, int iteration, bool explore, double minutes, const fs::path& dir,
                           const fs::path& out, std::uint64_t seed, const Config& config, std::string& weights,
                           Progress& progress, bool continue_training, const std::string& driving_weights) {
  const double t0 = now_s();
  IterationRow row;
  row.stage = stage.name;
  row.iteration = iteration;
  row.driver = explore ? "explore" : "navigate";
  const std::string& drive = driving_weights.empty() ? weights : driving_weights;
  row.weights_used = "none";
  if (!explore && !weights.empty()) {
    row.weights_used.clear();
    for (const std::string& w : split_weights_list(drive))
      row.weights_used += (row.weights_used.empty() ? "" : ",") + rel(w, out);
  }
  // The run plans with the collection noise (sim.collection_noise_std); labels and training use config.
  const Config collecting = sim::collection_config(config);
  std::unique_ptr<sim::Driver> driver;
  if (explore || weights.empty()) {
    driver = std::make_unique<sim::ExploreDriver>(*stage.world, stage.region, config.model, seed);
    row.driver = "explore";
  } else {
    driver = std::make_unique<sim::NavigateDriver>(*stage.world, stage.region, collecting,
                                                   load_error_predictor(drive, collecting), seed);
  }
  const std::string step = stage.name + (iteration == 0 ? std::string(" explore") : " iter " + std::to_string(iteration)) +
                           " " + row.driver;
  // A step directory is rebuilt from nothing: a dataset's image cache or a checkpoint left by an
  // earlier experiment in the same OUT must not leak into this one. Only a resumed step keeps its
  // training checkpoint (train_on checks that it belongs to these data before continuing it).
  const fs::path w = dir / "weights.safetensors";
  const fs::path checkpoint = train::Trainer::checkpoint_path(w.string());
  // While dir is rebuilt the checkpoint waits in out/.resume.checkpoint; a resume killed in between
  // finds it there (and not in dir) and takes it back, so the epochs it holds are never lost.
  const fs::path kept = out / ".resume.checkpoint";
  std::error_code ec;
  if (continue_training && fs::exists(checkpoint)) fs::rename(checkpoint, kept);
  else if (!continue_training) fs::remove(kept, ec);
  if (fs::exists(dir)) fs::remove_all(dir);
  fs::create_directories(dir);
  if (fs::exists(kept)) fs::rename(kept, checkpoint);
  const sim::RunSummary s =
      collect(*stage.world, collecting, *driver, minutes, seed, dir / "run", "experiment_step: \"" + step + "\"\n", step, progress);
  progress.finish_step(minutes);
  row.goals_reached = s.goals_reached;
  row.goals_given = s.goals_given;
  row.goals_timed_out = s.goals_timed_out;
  row.collisions = s.collisions;
  row.resets = s.resets;
  row.minutes = s.minutes;
  const std::string run_name = rel(dir, out);
  row.samples = label_run(dir / "run", dir / "dataset", run_name, config);
  if (row.samples > 0) {
    stage.datasets.push_back(dir / "dataset");
    stage.total_minutes += s.minutes;
  } else {
    progress.note(step + ": no labeled samples (run too short?); not added to the training data");
  }
  row.total_minutes = stage.total_minutes;
  if (!stage.datasets.empty()) {
    progress.note(step + ": training on " + std::to_string(stage.datasets.size()) + " dataset(s)" +
                  (weights.empty() ? std::string(" from scratch") : " from " + rel(weights, out)));
    const train::TrainResult t = train_on(stage.datasets, weights, w, config, continue_training, &progress);
    fill_training(row, t);
    weights = fs::absolute(w).string();
    progress.note(step + ": validation loss " + fixed(t.best_validation_loss, 5) + " (constant mean " +
                  fixed(t.constant_mean_validation_mse, 5) + "), " + std::to_string(t.log.size()) + " epochs");
  }
  row.wall_s = now_s() - t0;
  return row;
}

}  // namespace mepnav::experiment
