#include "mepnav/experiment/report.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <iomanip>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/experiment/experiment.hpp"
#include "mepnav/io/csv.hpp"
#include "json_field.hpp"

namespace mepnav::experiment {

namespace fs = std::filesystem;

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
  nlohmann::json j = to_json(a.result);
  j["attempt"] = a.attempt;
  j["dir"] = a.dir;
  j["seed_index"] = a.seed_index;
  return j;
}

using detail::read_field;

IterationRow row_from_json(const nlohmann::json& j, const std::string& source, const std::string& field) {
  IterationRow r;
  read_field(j, "stage", r.stage, source, field);
  read_field(j, "iteration", r.iteration, source, field);
  read_field(j, "driver", r.driver, source, field);
  read_field(j, "weights_used", r.weights_used, source, field);
  read_field(j, "goals_reached", r.goals_reached, source, field);
  read_field(j, "goals_given", r.goals_given, source, field);
  read_field(j, "goals_timed_out", r.goals_timed_out, source, field);
  read_field(j, "collisions", r.collisions, source, field);
  read_field(j, "resets", r.resets, source, field);
  read_field(j, "minutes", r.minutes, source, field);
  read_field(j, "total_minutes", r.total_minutes, source, field);
  read_field(j, "samples", r.samples, source, field);
  read_field(j, "train_samples", r.train_samples, source, field);
  read_field(j, "validation_samples", r.validation_samples, source, field);
  read_field(j, "validation_loss", r.validation_loss, source, field);
  read_field(j, "constant_mean_mse", r.constant_mean_mse, source, field);
  read_field(j, "epochs", r.epochs, source, field);
  read_field(j, "best_epoch", r.best_epoch, source, field);
  read_field(j, "wall_s", r.wall_s, source, field);
  return r;
}

std::vector<std::string> baseline_names(const std::vector<CourseMethod>& methods) {
  std::vector<std::string> names;
  for (const CourseMethod m : methods) names.push_back(to_string(m));
  return names;
}

std::string fmt(double v, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

std::string opt(double v, int digits) { return std::isfinite(v) ? fmt(v, digits) : std::string("-"); }

}  // namespace

std::string to_json(const ExperimentResult& r_, const ExperimentOptions& o) {
  const auto& wall_s = r_.wall_s;
  const auto& final_weights = r_.final_weights;
  const auto& config_yaml = r_.config_yaml;
  const auto& pretrain = r_.pretrain;
  const auto& grassland = r_.grassland;
  const auto& courses = r_.courses;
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
                  {"baselines", baseline_names(o.baselines)}, {"course_seeds", o.course_seeds},
                  {"course_time_limit_s", o.course.time_limit_s}, {"reach_radius", o.course.reach_radius},
                  {"seed", o.seed}};
  if (!o.driving_ensemble.empty()) j["options"]["driving_ensemble"] = o.driving_ensemble;
  return j.dump(2) + "\n";
}

ExperimentResult experiment_result_from_json(const std::string& text, const std::string& source) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw Error({source, 0, 0, ""}, std::string("not valid JSON: ") + e.what());
  }
  if (!j.is_object()) throw Error({source, 0, 0, ""}, "not an experiment's results.json (not a JSON object)");
  ExperimentResult r;
  read_field(j, "wall_s", r.wall_s, source, "");
  read_field(j, "final_weights", r.final_weights, source, "");
  read_field(j, "config_yaml", r.config_yaml, source, "");
  for (const char* stage : {"pretrain", "grassland"}) {
    auto& rows = std::string(stage) == "pretrain" ? r.pretrain : r.grassland;
    if (!j.contains(stage) || !j[stage].is_array()) throw Error({source, 0, 0, stage}, "missing or not an array");
    for (std::size_t i = 0; i < j[stage].size(); ++i)
      rows.push_back(row_from_json(j[stage][i], source, std::string(stage) + "[" + std::to_string(i) + "]."));
  }
  if (!j.contains("courses") || !j["courses"].is_array()) throw Error({source, 0, 0, "courses"}, "missing or not an array");
  for (std::size_t i = 0; i < j["courses"].size(); ++i) {
    const auto& c = j["courses"][i];
    const std::string field = "courses[" + std::to_string(i) + "].";
    CourseAttempt a;
    read_field(c, "attempt", a.attempt, source, field);
    read_field(c, "dir", a.dir, source, field);
    read_field(c, "seed_index", a.seed_index, source, field);
    a.result = course_result_from_json(c, source);
    r.courses.push_back(std::move(a));
  }
  return r;
}

std::string experiment_report(const ExperimentResult& r, const ExperimentOptions& o, const fs::path& out) {
  std::ostringstream m;
  m << "# mepnav experiment report" << (o.quick ? " (quick)" : "") << "\n\n";
  m << "Wall time: " << io::format_duration(r.wall_s) << ". Machine-readable: `results.json` (with the configuration used). "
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

}  // namespace mepnav::experiment
