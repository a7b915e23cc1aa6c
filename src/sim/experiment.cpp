#include "mepnav/sim/experiment.hpp"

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
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/sim/map.hpp"
#include "mepnav/sim/simulation.hpp"
#include "mepnav/sim/world.hpp"
#include "mepnav/train/dataset.hpp"
#include "mepnav/train/trainer.hpp"

namespace mepnav::sim {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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

nlohmann::json row_json(const IterationRow& r) {
  return {{"stage", r.stage}, {"iteration", r.iteration}, {"driver", r.driver}, {"weights_used", r.weights_used},
          {"goals_reached", r.goals_reached}, {"goals_given", r.goals_given}, {"goals_timed_out", r.goals_timed_out},
          {"collisions", r.collisions}, {"resets", r.resets}, {"minutes", r.minutes}, {"total_minutes", r.total_minutes},
          {"samples", r.samples}, {"train_samples", r.train_samples}, {"validation_samples", r.validation_samples},
          {"validation_loss", r.validation_loss}, {"constant_mean_mse", r.constant_mean_mse}, {"epochs", r.epochs},
          {"best_epoch", r.best_epoch}, {"wall_s", r.wall_s}};
}

nlohmann::json course_json(const CourseAttempt& a) {
  const CourseResult& c = a.result;
  nlohmann::json j = {{"attempt", a.attempt}, {"dir", a.dir}, {"seed_index", a.seed_index}, {"method", c.method}, {"success", c.success},
          {"waypoints_reached", c.waypoints_reached}, {"waypoints_total", c.waypoints_total},
          {"collisions", c.collisions}, {"resets", c.resets}, {"time_s", c.time_s},
          {"path_length_m", c.path_length_m}, {"end_reason", c.end_reason}, {"seed", c.seed}};
  // The learned attempts' agreement with the oracle (CourseResult); absent for the other methods.
  if (std::isfinite(c.oracle_rank_correlation)) j["oracle_rank_correlation"] = c.oracle_rank_correlation;
  if (std::isfinite(c.oracle_rank_correlation_end)) j["oracle_rank_correlation_end"] = c.oracle_rank_correlation_end;
  if (std::isfinite(c.oracle_regret_end)) j["oracle_regret_end"] = c.oracle_regret_end;
  return j;
}

std::string fmt(double v, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

std::string opt(double v, int digits) { return std::isfinite(v) ? fmt(v, digits) : std::string("-"); }

std::string duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const long s = std::lround(seconds);
  std::ostringstream o;
  if (s >= 3600) o << s / 3600 << "h" << std::setw(2) << std::setfill('0') << (s % 3600) / 60 << "m";
  else o << s / 60 << "m" << std::setw(2) << std::setfill('0') << s % 60 << "s";
  return o.str();
}

// Progress and ETA: the ETA scales the wall time so far by the simulated minutes still planned
// (training time is folded into the rate, which is what makes it pessimistic early on).
class Progress {
 public:
  Progress(std::ostream* out, double planned_minutes) : out_(out), planned_(planned_minutes), t0_(Clock::now()) {}
  double elapsed() const { return std::chrono::duration<double>(Clock::now() - t0_).count(); }
  void line(const std::string& step, double step_minutes, double step_total, int goals, int collisions) {
    if (!out_) return;
    const double done = done_ + step_minutes;
    const double eta = done > 0 ? elapsed() / done * std::max(0.0, planned_ - done) : -1;
    *out_ << "experiment: [" << step << "] " << fmt(step_minutes, 2) << "/" << fmt(step_total, 2) << " sim min, goals "
          << goals << ", collisions " << collisions << " | total " << fmt(done, 1) << "/" << fmt(planned_, 1)
          << " sim min, elapsed " << duration(elapsed()) << ", ETA " << duration(eta) << "\n"
          << std::flush;
  }
  void note(const std::string& text) {
    if (out_) *out_ << "experiment: " << text << " (elapsed " << duration(elapsed()) << ")\n" << std::flush;
  }
  void finish_step(double minutes) { done_ += minutes; }

 private:
  std::ostream* out_;
  double planned_, done_ = 0;
  Clock::time_point t0_;
};

RunSummary collect(const World& world, const Config& config, Driver& driver, double minutes, std::uint64_t seed,
                   const fs::path& run_dir, const std::string& notes, const std::string& step, Progress& progress) {
  Simulation sim(world, config, seed);
  sim.start_log(run_dir, notes);
  const double chunk = 0.25;
  double done = 0;
  RunSummary s;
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
                            const Config& config) {
  std::vector<std::string> dirs;
  for (const auto& d : datasets) dirs.push_back(d.string());
  const train::Dataset data = train::Dataset::load(dirs, config);
  const train::Trainer trainer(config);
  train::TrainRequest request;
  request.out = out.string();
  request.init = init;
  // A fresh training each time (not a --resume of an earlier experiment's checkpoint).
  std::error_code ec;
  fs::remove(train::Trainer::checkpoint_path(request.out), ec);
  return trainer.train(data, request);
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

std::string ExperimentResult::to_json(const ExperimentOptions& o) const {
  nlohmann::json j;
  j["quick"] = o.quick;
  j["wall_s"] = wall_s;
  j["final_weights"] = final_weights;
  j["config_yaml"] = config_yaml;
  j["pretrain"] = nlohmann::json::array();
  for (const auto& r : pretrain) j["pretrain"].push_back(row_json(r));
  j["grassland"] = nlohmann::json::array();
  for (const auto& r : grassland) j["grassland"].push_back(row_json(r));
  j["courses"] = nlohmann::json::array();
  for (const auto& c : courses) j["courses"].push_back(course_json(c));
  j["options"] = {{"pretrain_world", o.pretrain_world}, {"world", o.world}, {"train_region", o.train_region},
                  {"pretrain_iterations", o.pretrain_iterations}, {"pretrain_minutes", o.pretrain_minutes},
                  {"explore_minutes", o.explore_minutes}, {"iterations", o.iterations},
                  {"iteration_minutes", o.iteration_minutes}, {"retrain_after_course", o.retrain_after_course},
                  {"baselines", o.baselines}, {"course_seeds", o.course_seeds},
                  {"course_time_limit_s", o.course.time_limit_s}, {"reach_radius", o.course.reach_radius},
                  {"seed", o.seed}};
  return j.dump(2) + "\n";
}

std::string experiment_report(const ExperimentResult& r, const ExperimentOptions& o, const fs::path& out) {
  std::ostringstream m;
  m << "# mepnav experiment report" << (o.quick ? " (quick)" : "") << "\n\n";
  m << "Wall time: " << duration(r.wall_s) << ". Machine-readable: `results.json` (with the configuration used). "
       "Schedule: docs/experiment.md.\n\n";
  auto table = [&](const std::vector<IterationRow>& rows, const std::string& title) {
    if (rows.empty()) return;
    m << "## " << title << "\n\n";
    m << "| iteration | driver | goals reached / given | collisions | resets | minutes of data (this / trained on) | "
         "samples | validation loss (m^2) | constant-mean MSE | epochs (best) |\n";
    m << "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for (const auto& x : rows) {
      m << "| " << (x.iteration == 0 ? std::string("explore") : std::to_string(x.iteration)) << " | " << x.driver << " | ";
      if (x.driver == "navigate") m << x.goals_reached << " / " << x.goals_given;
      else m << "-";
      m << " | " << x.collisions << " | " << x.resets << " | " << fmt(x.minutes, 2) << " / " << fmt(x.total_minutes, 2)
        << " | " << x.samples << " | " << fmt(x.validation_loss, 5) << " | " << fmt(x.constant_mean_mse, 5) << " | "
        << x.epochs << " (" << x.best_epoch << ") |\n";
    }
    m << "\n";
  };
  table(r.pretrain, "Step 1: pretraining in " + o.pretrain_world);
  table(r.grassland, "Step 2: grassland (" + o.world + "), explore then on-policy iterations (like Table I)");
  m << "## Steps 3-4: the course\n\n";
  m << "Success = all waypoints in order within " << fmt(o.course.time_limit_s, 0) << " s, reach radius "
    << fmt(o.course.reach_radius, 1) << " m, no stuck reset.\n\n";
  m << "Last three columns, learned attempts only: Spearman correlation between the network's and the oracle's "
       "tau over the planner's candidates (median over control steps, all and last 5 s), and the oracle tau of the "
       "network's favourite candidate minus the best oracle tau (median, last 5 s).\n\n";
  m << "| attempt | seed | success | waypoints | collisions | resets | time (s) | path length (m) | end | "
       "rank corr. | rank corr. last 5 s | regret last 5 s (m) |\n";
  m << "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (const auto& c : r.courses) {
    const CourseResult& x = c.result;
    m << "| " << c.attempt << " | " << c.seed_index << " | " << (x.success ? "yes" : "no") << " | " << x.waypoints_reached << "/"
      << x.waypoints_total << " | " << x.collisions << " | " << x.resets << " | " << fmt(x.time_s, 1) << " | "
      << fmt(x.path_length_m, 1) << " | " << x.end_reason << " | " << opt(x.oracle_rank_correlation, 2) << " | "
      << opt(x.oracle_rank_correlation_end, 2) << " | " << opt(x.oracle_regret_end, 2) << " |\n";
  }
  m << "\nAll trajectories of the first seed (blue learned, cyan learned after retraining, red goal-only, "
       "magenta geometric, green oracle):\n\n![course comparison](course_comparison.png)\n\n";
  for (const auto& c : r.courses) {
    m << "### " << c.attempt << " (seed " << c.seed_index << ")\n\n![" << c.attempt << "](" << c.dir << "/course.png)\n\n";
    // The first two plan pictures, if any.
    for (int k = 0; k < 2; ++k) {
      char name[32];
      std::snprintf(name, sizeof name, "plan_%03d.png", k);
      if (!out.empty() && !fs::exists(out / c.dir / name)) continue;
      m << "![plan " << k << "](" << c.dir << "/" << name << ") ";
    }
    m << "\n\n";
  }
  return m.str();
}

ExperimentResult run_experiment(const Config& config_in, const ExperimentOptions& o, const fs::path& out,
                                std::ostream* progress_out) {
  Config config = config_in;
  validate(config);
  fs::create_directories(out);
  const World grass = World::load(o.world);
  const Rect grass_region = driver_region(grass, o.train_region);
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
  std::uint64_t stream = 100;
  std::string weights;  // current weights (absolute path), empty before the first training

  auto step_collect_train = [&](const World& world, const Rect& region, const std::string& stage, int iteration,
                                bool explore, double minutes, const fs::path& dir, std::vector<fs::path>& datasets,
                                double& total_minutes) {
    const auto t0 = Clock::now();
    IterationRow row;
    row.stage = stage;
    row.iteration = iteration;
    row.driver = explore ? "explore" : "navigate";
    row.weights_used = explore || weights.empty() ? "none" : rel(weights, out);
    const std::uint64_t seed = mix_seed(o.seed, stream++);
    std::unique_ptr<Driver> driver;
    if (explore || weights.empty()) {
      driver = std::make_unique<ExploreDriver>(world, region, config.model, seed);
      row.driver = "explore";
    } else {
      driver = std::make_unique<NavigateDriver>(world, region, config, load_error_predictor(weights, config), seed);
    }
    const std::string step = stage + (iteration == 0 ? std::string(" explore") : " iter " + std::to_string(iteration)) +
                             " " + row.driver;
    // A step directory is rebuilt from nothing: a dataset's image cache or a checkpoint left by an
    // earlier experiment in the same OUT must not leak into this one.
    if (fs::exists(dir)) fs::remove_all(dir);
    fs::create_directories(dir);
    const RunSummary s = collect(world, config, *driver, minutes, seed, dir / "run",
                                 "experiment_step: \"" + step + "\"\n", step, progress);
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
      datasets.push_back(dir / "dataset");
      total_minutes += s.minutes;
    } else {
      progress.note(step + ": no labeled samples (run too short?); not added to the training data");
    }
    row.total_minutes = total_minutes;
    if (!datasets.empty()) {
      progress.note(step + ": training on " + std::to_string(datasets.size()) + " dataset(s)" +
                    (weights.empty() ? std::string(" from scratch") : " from " + rel(weights, out)));
      const fs::path w = dir / "weights.safetensors";
      const train::TrainResult t = train_on(datasets, weights, w, config);
      fill_training(row, t);
      weights = fs::absolute(w).string();
      progress.note(step + ": validation loss " + fmt(t.best_validation_loss, 5) + " (constant mean " +
                    fmt(t.constant_mean_validation_mse, 5) + "), " + std::to_string(t.log.size()) + " epochs");
    }
    row.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
    return row;
  };

  auto write_outputs = [&] {
    result.wall_s = progress.elapsed();
    result.final_weights = weights.empty() ? "" : rel(weights, out);
    io::write_file_atomically(out / "results.json", result.to_json(o));
    io::write_file_atomically(out / "report.md", experiment_report(result, o, out));
  };

  // Step 1: pretraining in the tree world.
  if (trees) {
    const Rect region = driver_region(*trees, trees->regions().count(o.train_region) ? o.train_region : "");
    std::vector<fs::path> datasets;
    double total = 0;
    for (int k = 1; k <= o.pretrain_iterations; ++k) {
      result.pretrain.push_back(step_collect_train(*trees, region, "pretrain", k, k == 1, o.pretrain_minutes,
                                                   out / "pretrain" / ("iter_" + std::to_string(k)), datasets, total));
      write_outputs();
    }
  }
  // Step 2: grassland explore (trained from the tree weights) and the on-policy iterations.
  std::vector<fs::path> grass_data;
  double grass_total = 0;
  result.grassland.push_back(step_collect_train(grass, grass_region, "grassland", 0, true, o.explore_minutes,
                                                out / "grassland" / "explore", grass_data, grass_total));
  write_outputs();
  for (int k = 1; k <= o.iterations; ++k) {
    result.grassland.push_back(step_collect_train(grass, grass_region, "grassland", k, false, o.iteration_minutes,
                                                  out / "grassland" / ("iter_" + std::to_string(k)), grass_data,
                                                  grass_total));
    write_outputs();
  }

  // Steps 3-4: the course, per seed: learned, optional retraining + second attempt, baselines.
  auto attempt = [&](const std::string& name, const std::string& method, const std::string& w, std::uint64_t index) {
    const std::uint64_t seed = mix_seed(o.seed, 1000 + index);
    CourseRequest req;
    req.method = method;
    req.weights = w;
    req.seed = seed;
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
                  std::to_string(c.collisions) + ", " + fmt(c.time_s, 1) + " s, " + fmt(c.path_length_m, 1) + " m");
    result.courses.push_back({name, rel(dir, out), index, c});
    write_outputs();
    return dir;
  };
  const std::string learned_weights = weights;
  for (const std::uint64_t course_seed : o.course_seeds) {
    if (!learned_weights.empty()) {
      const fs::path first = attempt("learned", "learned", learned_weights, course_seed);
      if (o.retrain_after_course) {
        // The paper's second trial: add the first attempt's data, retrain from the current weights.
        const fs::path ds = first / "dataset";
        std::vector<fs::path> data = grass_data;
        if (label_run(first / "run", ds, rel(first, out), config) > 0) data.push_back(ds);
        const fs::path w = first / "retrained.safetensors";
        progress.note("retraining with the first course attempt's data");
        train_on(data, learned_weights, w, config);
        attempt("learned-retrained", "learned", fs::absolute(w).string(), course_seed);
      }
    }
    for (const auto& b : o.baselines) attempt(b, b, "", course_seed);
  }

  // One picture with every first-seed trajectory.
  {
    std::vector<std::vector<Eigen::Vector2d>> paths;
    std::vector<cv::Scalar> colors;
    for (const auto& c : result.courses) {
      if (!o.course_seeds.empty() && c.seed_index != o.course_seeds.front()) continue;
      std::vector<Eigen::Vector2d> p;
      std::ifstream in(out / c.dir / "trajectory.csv");
      std::string line;
      std::getline(in, line);
      while (std::getline(in, line)) {
        double x, y;
        if (std::sscanf(line.c_str(), "%lf,%lf", &x, &y) == 2) p.emplace_back(x, y);
      }
      paths.push_back(std::move(p));
      colors.push_back(c.attempt == "learned"             ? cv::Scalar(200, 40, 0)
                       : c.attempt == "learned-retrained" ? cv::Scalar(220, 200, 0)
                       : c.attempt == "goal-only"         ? cv::Scalar(0, 0, 220)
                       : c.attempt == "oracle"            ? cv::Scalar(0, 170, 0)
                                                          : cv::Scalar(200, 0, 200));
    }
    io::write_image_atomically(out / "course_comparison.png", draw_course_map(grass, paths, colors));
  }
  write_outputs();
  progress.note("done: " + (out / "report.md").string());
  return result;
}

}  // namespace mepnav::sim
