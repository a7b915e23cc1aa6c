#include "mepnav/experiment/experiment.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <ostream>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/driver.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav::experiment {

namespace fs = std::filesystem;
using sim::World;

Config simulator_defaults() {
  Config c;
  c.model.dt = 0.2;               // 4 s = 20 steps of 0.2 s (docs/planner.md, "Horizon")
  c.label.horizon = 20;
  c.label.history_spacing = 5;    // still 1 s between the two frames (paper)
  c.sim.counterfactual_sequences = 8;
  // Counterfactuals at every control step (0.2 s), three times the image states that carry them:
  // with per-step outputs, 56/60 against 44/60 at every third step on the validation course seeds
  // (16 / 4, p = 0.012), 52/60 against 50/60 on the main ones (docs/results.md, "Session 12").
  c.sim.counterfactual_every = 1;
  // The planner's four favourites of each recorded step as counterfactuals too (hard examples: the
  // candidates the planner picks because the network rates them lowest, labelled with their exact
  // tau). With the protocol's nine-member ensembles (27 trainings, planner as shipped) the contacts fell
  // from 0.78 to 0.52 per attempt on the main course seeds and from 0.87 to 0.52 on the validation ones,
  // pooled paired difference -0.31 [-0.57, -0.03], at 52/60 against 52/60 and 50/60 against 54/60
  // successes (pooled 11 / 15, p = 0.56) (docs/results.md, "Session 17"). Session 8, with its far
  // weaker planner, had found no effect.
  c.sim.counterfactual_favourites = 4;
  // More labels at hard steps (docs/data-format.md; docs/results.md, "Session 27 (fourth rule)"): at a
  // recorded step where one of the 8 sampled counterfactuals reaches the course's Eq. 5 threshold
  // (0.32 m), 16 more sampled sequences with their exact tau. Judged over two independent sets of 27
  // trainings: on the validation course seeds 110/120 against 95/120 successes (p = 0.014), 0.61
  // against 0.84 contacts per attempt; on the main ones 107/120 against 101/120, 0.59 against 1.01
  // (paired -0.42 [-0.72, -0.12]). On the first set alone (session 26) it had only finished more.
  c.sim.counterfactual_hard_sequences = 16;
  // Footprint path features (docs/network.md, "Path features"; docs/results.md, "Session 8"): the
  // last conv layer read at 0.6 m above the path's centre line and 0.35 m to either side (about
  // half the simulated robot's 0.67 m width), where a contact happens.
  c.network.path_layers = {3};
  c.network.path_heights = {0.6};
  c.network.path_offsets = {-0.35, 0.0, 0.35};
  // Per-step error outputs (dense supervision, docs/network.md, "Output forms"): the head predicts
  // every e_t and tau~ = max_t e~_t. With the session-10 planner it cut the contacts by about a third
  // at the same successes, on the main course seeds (2.37 against 3.45 per attempt, paired difference
  // -1.08 [-1.83, -0.37]) and on the validation ones (2.65 against 4.03, -1.38 [-2.62, -0.18])
  // (docs/results.md, "Session 12"). Session 9, with its planner, had found it worse.
  c.network.output = NetworkOutput::kPerStep;
  // Ensembles (evaluate --ensemble, --weights a,b,c): tau~ = mean + 1 std over the members (the
  // library's default kappa). Session 8 chose 2 without a recovery; with the recovery below, on the
  // validation course seeds, kappa 1 with the rest of these settings finished 52/60 where kappa 2
  // with the session-9 recovery finished 31/60 (docs/results.md, "Session 10").
  c.reward.ensemble_kappa = 1.0;
  // Stuck recovery (docs/planner.md, "Navigator"): when held for 1 s, back up for 3 s (0.9 m at
  // 0.3 m/s), then plan afresh. Held 1 s leaves the recovery time to act before the simulator's 3 s
  // stuck reset (at 1.5 s, 26 of 29 stuck ends came while a recovery was under way), and 0.9 m
  // gives the 4 s plans room to turn past what held the robot. Session 9's 1.5 s / 1.5 s turned
  // stuck ends into successes (42/60 against 26/60 on the validation seeds, docs/results.md,
  // "Session 9"); these settings were chosen on the validation seeds in session 10.
  c.navigator.stuck_time = 1.0;
  c.navigator.recovery_time = 3.0;
  // The course samples narrowly (MPPI noise std 0.3 for v and omega), the training data is still
  // collected with the paper's 0.5 (sim.collection_noise_std), so the networks are the ones the
  // paper's noise trains, bit for bit. With the protocol's ensembles of nine (evaluate --ensemble 9),
  // on the main course seeds: 0.78 contacts per attempt against 1.75 at 0.5 (paired -0.97
  // [-1.55, -0.45]) at 52/60 against 55/60 successes (5 / 8, p = 0.58); on the validation seeds 0.30
  // against 1.15 at 18/20 each (docs/results.md, "Session 15"). With ensembles of five the same
  // change lost successes (146/180 against 159/180, session 14), which kept it out of the defaults then.
  c.planner.noise_std = {0.3, 0.3};
  c.sim.collection_noise_std = {0.5, 0.5};
  return c;
}

ExperimentOptions full_schedule(const fs::path& worlds_dir) {
  ExperimentOptions o;
  o.pretrain_world = (worlds_dir / "trees.yaml").string();
  o.world = (worlds_dir / "grassland.yaml").string();
  o.pretrain_iterations = 5;
  o.pretrain_minutes = 4.0;  // 20 minutes in 5 iterations (issue 7, 1.1)
  o.explore_minutes = 15.0;
  o.iterations = 5;
  o.iteration_minutes = 3.0;
  o.course.time_limit_s = 600.0;
  o.course_seeds = {0, 1, 2};
  return o;
}

ExperimentOptions quick_schedule(const fs::path& worlds_dir) {
  ExperimentOptions o = full_schedule(worlds_dir);
  o.pretrain_iterations = 5;
  o.pretrain_minutes = 1.0;
  o.explore_minutes = 5.0;
  o.iterations = 5;
  o.iteration_minutes = 1.5;
  o.course.time_limit_s = 300.0;
  o.course.picture_every_s = 30.0;
  o.course_seeds = {0, 1, 2};
  o.quick = true;
  return o;
}

void apply_quick_config(Config& c) {
  c.camera.image_width = 64;
  c.camera.image_height = 48;
  c.network.image_rows = 48;
  c.network.image_cols = 64;
  c.network.conv_channels = {8, 16, 16};
  c.network.conv_kernels = {5, 3, 3};
  c.network.conv_strides = {2, 2, 2};
  c.network.image_fc = 64;
  c.network.image_embedding = 32;
  c.network.init_hidden = 32;
  c.network.action_hidden = 16;
  c.network.action_embedding = 16;
  c.network.lstm_hidden = 32;
  c.network.head_hidden = {32, 16};
  c.train.epochs = 6;
  c.train.patience = 2;
  c.train.lr = 1e-3;
}

namespace {
std::string rel(const fs::path& p, const fs::path& base) { return fs::relative(p, base).generic_string(); }

// Colours of the course comparison picture (BGR): blue learned, cyan retrained, red goal-only,
// magenta geometric, green oracle.
cv::Scalar attempt_color(const CourseAttempt& a) {
  if (a.attempt == "learned-retrained") return {220, 200, 0};
  switch (a.result.method) {
    case CourseMethod::kLearned: return {200, 40, 0};
    case CourseMethod::kGoalOnly: return {0, 0, 220};
    case CourseMethod::kOracle: return {0, 170, 0};
    case CourseMethod::kGeometric: break;
  }
  return {200, 0, 200};
}
// The first line where two texts differ (1-based) and both lines; {0, "", ""} when equal.
struct LineDifference {
  int line = 0;
  std::string was, now;
};
LineDifference first_difference(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  std::string la, lb;
  for (int n = 1;; ++n) {
    const bool ha = static_cast<bool>(std::getline(sa, la)), hb = static_cast<bool>(std::getline(sb, lb));
    if (!ha && !hb) return {};
    if (!ha) la = "(end)";
    if (!hb) lb = "(end)";
    if (!ha || !hb || la != lb) return {n, la, lb};
  }
}

// The directory of row i of a stage: pretrain/iter_{i+1}; grassland/explore, then grassland/iter_i.
fs::path step_dir(const fs::path& out, const std::string& stage, std::size_t i) {
  if (stage == "grassland") return out / stage / (i == 0 ? std::string("explore") : "iter_" + std::to_string(i));
  return out / stage / ("iter_" + std::to_string(i + 1));
}

// The experiment's configuration as --resume compares it with this run's: the keys that change no
// result (train.threads: the same weights with any thread count; train.checkpoint_seconds) are taken
// from this run, and keys the experiment's version did not write get their defaults. A text that no
// longer parses is compared as it stands (and so differs).
std::string comparable_config_yaml(const std::string& experiment_yaml, const Config& now) {
  try {
    Config was = parse_config(experiment_yaml, "results.json config_yaml");
    was.train.threads = now.train.threads;
    was.train.checkpoint_seconds = now.train.checkpoint_seconds;
    return to_yaml(was);
  } catch (const std::exception&) {
    return experiment_yaml;
  }
}

// The checks --resume and evaluate --trained share: OUT/results.json's configuration against
// `config` (comparable_config_yaml) and its "quick" and "options" entries against what `o` writes,
// except the option keys in `ignored`. `what` begins each message ("--resume", "--trained"); `hint`
// ends the configuration's.
void check_recorded_setup(const std::string& text, const ExperimentResult& prior, const Config& config,
                          const ExperimentOptions& o, const std::string& source, const std::string& what,
                          const std::string& hint, const std::set<std::string>& ignored) {
  const LineDifference d = first_difference(comparable_config_yaml(prior.config_yaml, config), to_yaml(config));
  if (d.line > 0)
    throw Error({source, 0, 0, "config_yaml"},
                what + " with another configuration: its line " + std::to_string(d.line) + " is '" + d.was +
                    "' in the experiment, '" + d.now + "' now (" + hint + ")");
  const nlohmann::json was = nlohmann::json::parse(text);
  const nlohmann::json now = nlohmann::json::parse(to_json(ExperimentResult{}, o));
  if (was.value("quick", false) != now["quick"].get<bool>())
    throw Error({source, 0, 0, "quick"}, what + " with another schedule: the experiment ran " +
                                             std::string(now["quick"].get<bool>() ? "without" : "with") + " --quick");
  // A key written only when set: the experiment's value against this run's, none as none.
  const nlohmann::json none = nlohmann::json::array();
  const nlohmann::json driving_was = was.contains("options") ? was["options"].value("driving_ensemble", none) : none;
  const nlohmann::json driving_now = now["options"].value("driving_ensemble", none);
  if (!ignored.count("driving_ensemble") && driving_was != driving_now)
    throw Error({source, 0, 0, "options.driving_ensemble"},
                what + " with another schedule: the experiment's navigate steps drove with " +
                    (driving_was.empty() ? std::string("its own weights") : "the ensemble of training seeds " + driving_was.dump()) +
                    ", now " + (driving_now.empty() ? std::string("its own weights") : "the ensemble of training seeds " + driving_now.dump()) +
                    " (evaluate --ensemble-collection)");
  for (const auto& [key, value] : now["options"].items()) {
    if (key == "driving_ensemble") continue;
    if (ignored.count(key)) continue;
    if (!was.contains("options") || !was["options"].contains(key) || was["options"][key] != value)
      throw Error({source, 0, 0, "options." + key},
                  what + " with another schedule: " +
                      (was.contains("options") && was["options"].contains(key) ? was["options"][key].dump() : std::string("(none)")) +
                      " in the experiment, " + value.dump() + " now");
  }
}

std::string read_text(const fs::path& path, const std::string& missing) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error({path.string(), 0, 0, ""}, missing);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// --resume: what OUT/results.json says is done, checked against this configuration and schedule,
// and every kept step's files checked to be there.
ExperimentResult read_resume_state(const fs::path& out, const Config& config, const ExperimentOptions& o) {
  const fs::path path = out / "results.json";
  const std::string source = path.string();
  const std::string text =
      read_text(path, "--resume: nothing to resume (an experiment writes results.json after its first step)");
  if (fs::exists(out / kTrainingDataDropped))
    throw Error({(out / kTrainingDataDropped).string()},
                "--resume: this experiment's runs and datasets were dropped (evaluate --drop-training-data); its "
                "weights still serve evaluate --trained, or start again with a new --out");
  ExperimentResult prior = experiment_result_from_json(text, source);
  check_recorded_setup(text, prior, config, o, source, "--resume", "give the experiment's --config, or a new --out", {});
  if (prior.pretrain.size() > static_cast<std::size_t>(o.pretrain_iterations) ||
      prior.grassland.size() > static_cast<std::size_t>(1 + o.iterations))
    throw Error({source, 0, 0, "grassland"}, "--resume: more iterations than the schedule has");
  if (prior.grassland.empty() && !prior.courses.empty())
    throw Error({source, 0, 0, "courses"}, "--resume: course attempts without the grassland steps before them");
  // Every kept iteration's data and weights, which the next steps build on.
  auto check_rows = [&](const std::vector<IterationRow>& rows, const std::string& stage) {
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const fs::path dir = step_dir(out, stage, i);
      const std::string field = stage + "[" + std::to_string(i) + "]";
      if (rows[i].samples > 0 && !fs::exists(dir / "dataset" / "labels.csv"))
        throw Error({source, 0, 0, field}, "--resume: " + (dir / "dataset").string() + " is missing (the step's data)");
      if (rows[i].epochs > 0 && !fs::exists(dir / "weights.safetensors"))
        throw Error({source, 0, 0, field}, "--resume: " + (dir / "weights.safetensors").string() + " is missing");
    }
  };
  check_rows(prior.pretrain, "pretrain");
  check_rows(prior.grassland, "grassland");
  return prior;
}

// A kept course attempt's path (trajectory.csv), for the comparison picture; empty if it is gone.
std::vector<Eigen::Vector2d> read_trajectory(const fs::path& dir) {
  std::vector<Eigen::Vector2d> path;
  if (!fs::exists(dir / "trajectory.csv")) return path;
  const io::CsvTable t = io::CsvTable::read((dir / "trajectory.csv").string());
  const std::size_t x = t.column("x"), y = t.column("y");
  for (std::size_t r = 0; r < t.rows(); ++r) path.emplace_back(t.number(r, x), t.number(r, y));
  return path;
}

}  // namespace

std::uint64_t recorded_training_seed(const fs::path& dir) {
  const fs::path path = dir / "results.json";
  const std::string text = read_text(path, "--trained: no results.json (not an experiment's output directory?)");
  try {
    return nlohmann::json::parse(text).at("options").at("seed").get<std::uint64_t>();
  } catch (const nlohmann::json::exception& e) {
    throw Error({path.string(), 0, 0, "options.seed"}, std::string("--trained: unreadable: ") + e.what());
  }
}

fs::path finished_training_weights(const fs::path& dir, const Config& config, const ExperimentOptions& o) {
  const fs::path path = dir / "results.json";
  const std::string source = path.string();
  const std::string text = read_text(path, "--trained: no results.json (not an experiment's output directory?)");
  const ExperimentResult prior = experiment_result_from_json(text, source);
  // The keys of the course step: the grassland steps' weights do not depend on them.
  check_recorded_setup(text, prior, config, o, source, "--trained",
                       "the experiment's --config must be the evaluation's",
                       {"baselines", "course_seeds", "course_time_limit_s", "reach_radius", "retrain_after_course"});
  const std::size_t pretrain_steps = o.pretrain_world.empty() ? 0 : static_cast<std::size_t>(std::max(0, o.pretrain_iterations));
  const std::size_t grassland_steps = 1 + static_cast<std::size_t>(std::max(0, o.iterations));
  if (prior.pretrain.size() != pretrain_steps || prior.grassland.size() != grassland_steps)
    throw Error({source, 0, 0, "grassland"},
                "--trained: the experiment's training is not finished (" + std::to_string(prior.pretrain.size()) + " of " +
                    std::to_string(pretrain_steps) + " pretraining and " + std::to_string(prior.grassland.size()) + " of " +
                    std::to_string(grassland_steps) + " grassland steps; experiment --resume finishes it)");
  // The weights the course step starts from, found as a kept run finds them: the last step's of a
  // stage that has data (run_experiment's `iteration`).
  fs::path weights;
  auto walk = [&](const std::vector<IterationRow>& rows, const std::string& stage) {
    bool data = false;
    for (std::size_t i = 0; i < rows.size(); ++i) {
      data = data || rows[i].samples > 0;
      if (data) weights = step_dir(dir, stage, i) / "weights.safetensors";
    }
  };
  walk(prior.pretrain, "pretrain");
  walk(prior.grassland, "grassland");
  if (weights.empty()) throw Error({source, 0, 0, "grassland"}, "--trained: the experiment trained no weights");
  if (!fs::exists(weights)) throw Error({source, 0, 0, "grassland"}, "--trained: " + weights.string() + " is missing");
  return weights;
}

std::uintmax_t drop_training_data(const fs::path& dir) {
  if (!fs::exists(dir / "results.json"))
    throw Error({(dir / "results.json").string()}, "drop_training_data: not an experiment's directory (no results.json)");
  std::uintmax_t bytes = 0;
  std::error_code ec;
  const auto remove = [&](const fs::path& p) {
    if (fs::is_directory(p)) {
      for (const auto& e : fs::recursive_directory_iterator(p))
        if (e.is_regular_file()) bytes += e.file_size();
    } else {
      bytes += fs::file_size(p);
    }
    fs::remove_all(p, ec);
    if (ec) throw Error({p.string()}, "drop_training_data: cannot remove: " + ec.message());
  };
  for (const char* stage : {"pretrain", "grassland"}) {
    if (!fs::is_directory(dir / stage)) continue;
    for (const auto& step : fs::directory_iterator(dir / stage)) {
      if (!step.is_directory()) continue;
      for (const char* data : {"run", "dataset"})
        if (fs::exists(step.path() / data)) remove(step.path() / data);
      for (const auto& f : fs::directory_iterator(step.path()))
        if (f.is_regular_file() && f.path().extension() == ".checkpoint") remove(f.path());
    }
  }
  io::write_file_atomically(dir / kTrainingDataDropped,
                            "The simulated runs, datasets and training checkpoints of this experiment's steps were "
                            "removed (evaluate --drop-training-data): " +
                                std::to_string(bytes) + " bytes. The weights are kept; experiment --resume cannot "
                                "continue it.\n");
  return bytes;
}

ExperimentResult run_experiment(const Config& config_in, const ExperimentOptions& o, const fs::path& out,
                                std::ostream* progress_out) {
  Config config = config_in;
  validate(config);
  if (!o.resume) fs::create_directories(out);  // a resume needs out/results.json: it exists
  const World grass = World::load(o.world);
  OnPolicyStage grassland{&grass, sim::driver_region(grass, o.train_region), "grassland"};  // checks the region first
  if (grass.waypoints().empty()) throw Error({o.world, 0, 0, "waypoints"}, "the experiment's world has no course");
  std::optional<World> trees;
  if (!o.pretrain_world.empty() && o.pretrain_iterations > 0) trees = World::load(o.pretrain_world);

  const double course_estimate = std::min(o.course.time_limit_s, 150.0) / 60.0;
  const int attempts_per_seed = 1 + (o.retrain_after_course ? 1 : 0) + static_cast<int>(o.baselines.size());
  double planned = (trees ? o.pretrain_iterations * o.pretrain_minutes : 0.0) + o.explore_minutes +
                   o.iterations * o.iteration_minutes +
                   course_estimate * attempts_per_seed * static_cast<double>(o.course_seeds.size());
  // --resume: the steps results.json lists are kept as they are (rows, directories, weights); the
  // first one it does not list is run again with its training continued from its checkpoint.
  ExperimentResult prior;
  if (o.resume) {
    prior = read_resume_state(out, config, o);
    for (const auto* rows : {&prior.pretrain, &prior.grassland})
      for (const auto& r : *rows) planned -= r.minutes;
    for (const auto& c : prior.courses) planned -= std::min(c.result.time_s, o.course.time_limit_s) / 60.0;
    planned = std::max(planned, 1e-3);
  }
  Progress progress(progress_out, planned);
  ExperimentResult result;
  result.config_yaml = to_yaml(config);
  std::uint64_t stream = 100;  // every iteration's simulation seed is mix_seed(o.seed, stream++)
  std::string weights;         // current weights (absolute path), empty before the first training
  bool continue_training = o.resume;  // only the first step that runs (the interrupted one)
  int step_index = 0;                 // of the next iteration() call (ExperimentOptions::last_step)

  auto write_outputs = [&] {
    result.wall_s = prior.wall_s + progress.elapsed();  // a resumed experiment's wall time adds up its runs
    result.final_weights = weights.empty() ? "" : rel(weights, out);
    io::write_file_atomically(out / "results.json", to_json(result, o));
    io::write_file_atomically(out / "report.md", experiment_report(result, o, out));
  };
  // One iteration of a stage: kept (resume) or run.
  auto iteration = [&](OnPolicyStage& stage, std::vector<IterationRow>& rows, const std::vector<IterationRow>& kept,
                       int k, bool explore, double minutes, const fs::path& dir) {
    const std::uint64_t seed = mix_seed(o.seed, stream++);
    const int this_step = step_index++;
    // One round of evaluate --ensemble-collection stops at last_step even where later steps are kept
    // (results.json keeps them; the next rounds keep them), so that the weights returned are those
    // after last_step.
    if (o.last_step >= 0 && this_step > o.last_step) return;
    if (rows.size() < kept.size()) {
      const IterationRow& row = kept[rows.size()];
      if (row.samples > 0) {
        stage.datasets.push_back(dir / "dataset");
        stage.total_minutes += row.minutes;
      }
      if (!stage.datasets.empty()) weights = fs::absolute(dir / "weights.safetensors").string();
      rows.push_back(row);
      if (o.last_step < 0 || this_step == o.last_step) progress.note(rel(dir, out) + ": kept (results.json)");
      return;
    }
    // Ensemble collection: a navigate step drives with the members' weights (evaluate passes them).
    const bool navigates = !explore && !weights.empty();
    if (navigates && !o.driving_ensemble.empty() && o.driving_weights.empty())
      throw Error({(out / "results.json").string(), 0, 0, "options.driving_ensemble"},
                  "the experiment is a member of an ensemble whose members drive its collections (evaluate "
                  "--ensemble-collection); " + rel(dir, out) + " needs their weights, which only evaluate gives");
    rows.push_back(run_iteration(stage, k, explore, minutes, dir, out, seed, config, weights, progress, continue_training,
                                 o.driving_ensemble.empty() ? std::string() : o.driving_weights));
    continue_training = false;
    write_outputs();
  };

  // Step 1: pretraining in the tree world (iteration 1 explores, the others navigate).
  if (trees) {
    OnPolicyStage stage{&*trees, sim::driver_region(*trees, trees->regions().count(o.train_region) ? o.train_region : ""),
                        "pretrain"};
    for (int k = 1; k <= o.pretrain_iterations; ++k)
      iteration(stage, result.pretrain, prior.pretrain, k, k == 1, o.pretrain_minutes,
                step_dir(out, "pretrain", static_cast<std::size_t>(k - 1)));
  }
  // Step 2: grassland explore (trained from the tree weights) and the on-policy iterations.
  iteration(grassland, result.grassland, prior.grassland, 0, true, o.explore_minutes, step_dir(out, "grassland", 0));
  for (int k = 1; k <= o.iterations; ++k)
    iteration(grassland, result.grassland, prior.grassland, k, false, o.iteration_minutes,
              step_dir(out, "grassland", static_cast<std::size_t>(k)));
  if (o.last_step >= 0) {  // one round of evaluate --ensemble-collection: no course step
    // results.json was written after the step that ran (a round that kept every step leaves it as
    // it was, with any later kept steps); the result is the steps up to last_step.
    result.final_weights = weights.empty() ? "" : rel(weights, out);
    return result;
  }

  // Steps 3-4: the course, per seed: learned, optional retraining + second attempt, baselines.
  auto attempt = [&](const std::string& name, CourseMethod method, const std::string& w, std::uint64_t index) {
    const fs::path dir = out / "course" / (name + "_seed" + std::to_string(index));
    const std::size_t n = result.courses.size();
    if (n < prior.courses.size()) {
      CourseAttempt kept = prior.courses[n];
      if (kept.attempt != name || kept.seed_index != index)
        throw Error({(out / "results.json").string(), 0, 0, "courses[" + std::to_string(n) + "]"},
                    "--resume: the experiment's attempt " + std::to_string(n) + " is " + kept.attempt + " seed " +
                        std::to_string(kept.seed_index) + ", the schedule's " + name + " seed " + std::to_string(index));
      kept.result.path = read_trajectory(dir);
      result.courses.push_back(std::move(kept));
      progress.note(rel(dir, out) + ": kept (results.json)");
      return dir;
    }
    CourseRequest req;
    req.method = method;
    req.weights = w;
    req.seed = mix_seed(o.seed, 1000 + index);
    req.options = o.course;
    if (fs::exists(dir)) fs::remove_all(dir);
    req.out = dir;
    const std::string step = "course " + name + " seed " + std::to_string(index);
    req.progress = [&](const CourseResult& c, double t) {
      progress.line(step, t / 60.0, o.course.time_limit_s / 60.0, c.waypoints_reached, c.collisions);
    };
    const CourseResult c = run_course(grass, config, req);
    continue_training = false;
    progress.finish_step(c.time_s / 60.0);
    progress.note(step + ": " + (c.success ? "success" : "failure (" + c.end_reason + ")") + ", waypoints " +
                  std::to_string(c.waypoints_reached) + "/" + std::to_string(c.waypoints_total) + ", collisions " +
                  std::to_string(c.collisions) + ", " + io::format_double(std::round(c.time_s * 10) / 10) + " s, " +
                  io::format_double(std::round(c.path_length_m * 10) / 10) + " m");
    result.courses.push_back({name, rel(dir, out), index, c});
    write_outputs();
    return dir;
  };
  const std::string learned_weights = weights;
  for (const std::uint64_t course_seed : o.course_seeds) {
    if (!learned_weights.empty()) {
      const fs::path first = attempt("learned", CourseMethod::kLearned, learned_weights, course_seed);
      if (o.retrain_after_course) {
        const fs::path w = first / "retrained.safetensors";
        // Kept by --resume with its second attempt: the retrained weights are there already.
        if (result.courses.size() >= prior.courses.size()) {
          // The paper's second trial: add the first attempt's data, retrain from the current weights.
          const fs::path ds = first / "dataset";
          std::vector<fs::path> data = grassland.datasets;
          if (fs::exists(ds)) fs::remove_all(ds);
          if (label_run(first / "run", ds, rel(first, out), config) > 0) data.push_back(ds);
          progress.note("retraining with the first course attempt's data");
          train_on(data, learned_weights, w, config, continue_training, &progress);
          continue_training = false;
        }
        attempt("learned-retrained", CourseMethod::kLearned, fs::absolute(w).string(), course_seed);
      }
    }
    for (const CourseMethod b : o.baselines) attempt(to_string(b), b, "", course_seed);
  }

  // One picture with every first-seed trajectory.
  {
    std::vector<std::vector<Eigen::Vector2d>> paths;
    std::vector<cv::Scalar> colors;
    for (const auto& c : result.courses) {
      if (!o.course_seeds.empty() && c.seed_index != o.course_seeds.front()) continue;
      paths.push_back(c.result.path);
      colors.push_back(attempt_color(c));
    }
    io::write_image_atomically(out / "course_comparison.png", draw_course_map(grass, paths, colors));
  }
  write_outputs();
  progress.note("done: " + (out / "report.md").string());
  return result;
}

}  // namespace mepnav::experiment
