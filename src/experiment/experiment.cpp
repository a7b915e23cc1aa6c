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
}  // namespace

ExperimentResult run_experiment(const Config& config_in, const ExperimentOptions& o, const fs::path& out,
                                std::ostream* progress_out) {
  Config config = config_in;
  validate(config);
  fs::create_directories(out);
  const World grass = World::load(o.world);
  OnPolicyStage grassland{&grass, sim::driver_region(grass, o.train_region), "grassland"};  // checks the region first
  if (grass.waypoints().empty()) throw Error({o.world, 0, 0, "waypoints"}, "the experiment's world has no course");
  std::optional<World> trees;
  if (!o.pretrain_world.empty() && o.pretrain_iterations > 0) trees = World::load(o.pretrain_world);

  const double course_estimate = std::min(o.course.time_limit_s, 150.0) / 60.0;
  const int attempts_per_seed = 1 + (o.retrain_after_course ? 1 : 0) + static_cast<int>(o.baselines.size());
  const double planned = (trees ? o.pretrain_iterations * o.pretrain_minutes : 0.0) + o.explore_minutes +
                         o.iterations * o.iteration_minutes +
                         course_estimate * attempts_per_seed * static_cast<double>(o.course_seeds.size());
  Progress progress(progress_out, planned);
  ExperimentResult result;
  result.config_yaml = to_yaml(config);
  std::uint64_t stream = 100;  // every iteration's simulation seed is mix_seed(o.seed, stream++)
  std::string weights;         // current weights (absolute path), empty before the first training

  auto write_outputs = [&] {
    result.wall_s = progress.elapsed();
    result.final_weights = weights.empty() ? "" : rel(weights, out);
    io::write_file_atomically(out / "results.json", to_json(result, o));
    io::write_file_atomically(out / "report.md", experiment_report(result, o, out));
  };

  // Step 1: pretraining in the tree world (iteration 1 explores, the others navigate).
  if (trees) {
    OnPolicyStage stage{&*trees, sim::driver_region(*trees, trees->regions().count(o.train_region) ? o.train_region : ""),
                        "pretrain"};
    for (int k = 1; k <= o.pretrain_iterations; ++k) {
      result.pretrain.push_back(run_iteration(stage, k, k == 1, o.pretrain_minutes,
                                              out / "pretrain" / ("iter_" + std::to_string(k)), out,
                                              mix_seed(o.seed, stream++), config, weights, progress));
      write_outputs();
    }
  }
  // Step 2: grassland explore (trained from the tree weights) and the on-policy iterations.
  result.grassland.push_back(run_iteration(grassland, 0, true, o.explore_minutes, out / "grassland" / "explore", out,
                                           mix_seed(o.seed, stream++), config, weights, progress));
  write_outputs();
  for (int k = 1; k <= o.iterations; ++k) {
    result.grassland.push_back(run_iteration(grassland, k, false, o.iteration_minutes,
                                             out / "grassland" / ("iter_" + std::to_string(k)), out,
                                             mix_seed(o.seed, stream++), config, weights, progress));
    write_outputs();
  }

  // Steps 3-4: the course, per seed: learned, optional retraining + second attempt, baselines.
  auto attempt = [&](const std::string& name, CourseMethod method, const std::string& w, std::uint64_t index) {
    CourseRequest req;
    req.method = method;
    req.weights = w;
    req.seed = mix_seed(o.seed, 1000 + index);
    req.options = o.course;
    const fs::path dir = out / "course" / (name + "_seed" + std::to_string(index));
    if (fs::exists(dir)) fs::remove_all(dir);
    req.out = dir;
    const std::string step = "course " + name + " seed " + std::to_string(index);
    req.progress = [&](const CourseResult& c, double t) {
      progress.line(step, t / 60.0, o.course.time_limit_s / 60.0, c.waypoints_reached, c.collisions);
    };
    const CourseResult c = run_course(grass, config, req);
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
        // The paper's second trial: add the first attempt's data, retrain from the current weights.
        const fs::path ds = first / "dataset";
        std::vector<fs::path> data = grassland.datasets;
        if (label_run(first / "run", ds, rel(first, out), config) > 0) data.push_back(ds);
        const fs::path w = first / "retrained.safetensors";
        progress.note("retraining with the first course attempt's data");
        train_on(data, learned_weights, w, config);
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
