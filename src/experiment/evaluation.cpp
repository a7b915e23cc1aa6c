#include "mepnav/experiment/evaluation.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <exception>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <mutex>
#include <ostream>
#include <set>
#include <sstream>
#include <streambuf>
#include <thread>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/yaml.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/plan/rewards.hpp"
#include "mepnav/random.hpp"

namespace mepnav::experiment {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {


std::string fmt(double v, int digits) {
  if (!std::isfinite(v)) return "-";
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

std::string p_value(double p) {
  if (!std::isfinite(p)) return "-";
  std::ostringstream s;
  if (p < 0.001) s << std::scientific << std::setprecision(1) << p;
  else s << std::fixed << std::setprecision(3) << p;
  return s.str();
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t") - b + 1);
}

double nan() { return std::numeric_limits<double>::quiet_NaN(); }

}  // namespace

// ---------------------------------------------------------------------------------------------
Arm standard_arm(const std::string& method) {
  if (!parse_course_method(method))
    throw Error({"", 0, 0, "--arms"}, "expected learned, goal-only, geometric or oracle, got '" + method + "'");
  return Arm{method, method, std::nullopt};
}

Config config_with_overlay(const Config& base, const std::string& overlay, const std::string& source) {
  YAML::Node merged = YAML::Load(to_yaml(base));
  const YAML::Node over = io::load_yaml(overlay, source);
  if (!over || over.IsNull()) return base;
  if (!over.IsMap()) throw Error(io::yaml_location(source, over), "expected a mapping of sections (planner:, label:, ...)");
  for (const auto& section : over) {
    const std::string name = section.first.as<std::string>();
    if (!merged[name] || !merged[name].IsMap()) throw Error(io::yaml_location(source, section.first, name), "unknown section");
    if (!section.second.IsMap())
      throw Error(io::yaml_location(source, section.second, name), "expected a mapping of keys");
    for (const auto& kv : section.second) {
      const std::string key = kv.first.as<std::string>();
      if (!merged[name][key]) throw Error(io::yaml_location(source, kv.first, name + "." + key), "unknown key");
      merged[name][key] = kv.second;
    }
  }
  YAML::Emitter emitter;
  emitter << merged;
  return parse_config(emitter.c_str(), source + " (over the base configuration)");
}

Arm parse_arm(const std::string& spec, const Config& base) {
  const auto eq = spec.find('=');
  if (eq == std::string::npos || eq == 0)
    throw Error({"", 0, 0, "--arm"}, "expected NAME=METHOD[:FILE.yaml | :section.key=value,...], got '" + spec + "'");
  Arm arm;
  arm.name = trim(spec.substr(0, eq));
  const std::string rest = spec.substr(eq + 1);
  const auto colon = rest.find(':');
  arm.method = trim(rest.substr(0, colon));
  if (!parse_course_method(arm.method))
    throw Error({"", 0, 0, "--arm"}, "'" + spec + "': expected the method learned, goal-only, geometric or oracle, got '" +
                                         arm.method + "'");
  if (arm.name.find_first_of(" /\\,:") != std::string::npos)
    throw Error({"", 0, 0, "--arm"}, "'" + spec + "': the arm name must not contain spaces, '/', ',' or ':'");
  if (colon == std::string::npos) return arm;
  const std::string what = trim(rest.substr(colon + 1));
  if (what.empty()) throw Error({"", 0, 0, "--arm"}, "'" + spec + "': nothing after ':'");
  if (what.find('=') == std::string::npos) {
    std::ifstream in(what);
    if (!in) throw Error({what, 0, 0, "--arm"}, "cannot open the arm's configuration file (missing or unreadable)");
    std::ostringstream text;
    text << in.rdbuf();
    arm.config = config_with_overlay(base, text.str(), what);
    return arm;
  }
  // Inline keys: section.key=value,... -> "section: {key: value}" lines.
  std::map<std::string, std::vector<std::pair<std::string, std::string>>> sections;
  std::stringstream items(what);
  std::string item;
  while (std::getline(items, item, ',')) {
    const auto e = item.find('=');
    const std::string key = trim(item.substr(0, e));
    const auto dot = key.find('.');
    if (e == std::string::npos || dot == std::string::npos || dot == 0 || dot + 1 == key.size())
      throw Error({"", 0, 0, "--arm"}, "'" + spec + "': expected section.key=value, got '" + item + "'");
    sections[key.substr(0, dot)].emplace_back(key.substr(dot + 1), trim(item.substr(e + 1)));
  }
  std::ostringstream yaml;
  for (const auto& [section, keys] : sections) {
    yaml << section << ":\n";
    for (const auto& [k, v] : keys) yaml << "  " << k << ": " << v << "\n";
  }
  arm.config = config_with_overlay(base, yaml.str(), "--arm " + arm.name);
  return arm;
}

std::vector<std::uint64_t> parse_seed_list(const std::string& text, const std::string& field) {
  auto bad = [&](const std::string& why) -> Error {
    return Error({"", 0, 0, field}, "expected seeds like 0-19 or 0,1,2 (" + why + "), got '" + text + "'");
  };
  auto number = [&](const std::string& s) {
    const std::string t = trim(s);
    if (t.empty() || t.find_first_not_of("0123456789") != std::string::npos) throw bad("'" + t + "' is not a seed");
    try {
      return static_cast<std::uint64_t>(std::stoull(t));
    } catch (const std::exception&) {
      throw bad("'" + t + "' is too large");
    }
  };
  std::vector<std::uint64_t> out;
  std::set<std::uint64_t> seen;
  std::stringstream items(text);
  std::string item;
  while (std::getline(items, item, ',')) {
    const auto dash = item.find('-');
    std::uint64_t lo, hi;
    if (dash == std::string::npos) lo = hi = number(item);
    else {
      lo = number(item.substr(0, dash));
      hi = number(item.substr(dash + 1));
      if (hi < lo) throw bad("a range must not run backwards");
      if (hi - lo >= 100000) throw bad("more than 100000 seeds in a range");
    }
    for (std::uint64_t s = lo;; ++s) {
      if (!seen.insert(s).second) throw bad("seed " + std::to_string(s) + " twice");
      out.push_back(s);
      if (s == hi) break;
    }
  }
  if (out.empty()) throw bad("no seeds");
  return out;
}

// ---------------------------------------------------------------------------------------------
FirstObstacle first_obstacle(const sim::World& world, double robot_radius) {
  FirstObstacle first;
  const auto waypoints = world.waypoints();
  if (waypoints.empty()) return first;
  const Eigen::Vector2d a = world.start().head<2>(), b = waypoints.front();
  const double length = (b - a).norm();
  if (!(length > 0)) return first;
  const Eigen::Vector2d u = (b - a) / length;
  double best = std::numeric_limits<double>::infinity();
  const auto& obstacles = world.obstacles();
  for (std::size_t i = 0; i < obstacles.size(); ++i) {
    const Eigen::Vector2d d = obstacles[i].center - a;
    const double along = d.dot(u);
    const double t = std::clamp(along, 0.0, length);
    const double distance = (d - t * u).norm();  // to the segment
    if (distance < obstacles[i].radius + robot_radius && along < best) {
      best = along;
      first.index = static_cast<int>(i);
      first.along_m = along + obstacles[i].radius;
    }
  }
  return first;
}

double first_leg_progress(const sim::World& world, const std::vector<Eigen::Vector2d>& path) {
  const auto waypoints = world.waypoints();
  if (waypoints.empty() || path.empty()) return 0;
  const Eigen::Vector2d a = world.start().head<2>();
  const Eigen::Vector2d d = waypoints.front() - a;
  if (!(d.norm() > 0)) return 0;
  const Eigen::Vector2d u = d.normalized();
  double best = 0;
  for (const auto& p : path) best = std::max(best, (p - a).dot(u));
  return best;
}

namespace {

// The attempt's true positions (CourseResult::path). A stuck reset moves the robot before the scorer
// ends the attempt, so the last position of an attempt with a reset is the reset's landing place, not
// somewhere the robot drove: it is left out.
std::vector<Eigen::Vector2d> driven_path(const CourseResult& result) {
  std::vector<Eigen::Vector2d> path = result.path;
  if (result.resets > 0 && !path.empty()) path.pop_back();
  return path;
}

// Progress lines from several threads, whole lines only.
class Log {
 public:
  explicit Log(std::ostream* out) : out_(out) {}
  void line(const std::string& text) {
    if (!out_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    *out_ << text << "\n" << std::flush;
  }
  bool enabled() const { return out_ != nullptr; }

 private:
  std::ostream* out_;
  std::mutex mutex_;
};

// An ostream whose lines go to the Log with a prefix (the schedule's own progress, one per training).
class PrefixBuffer : public std::streambuf {
 public:
  PrefixBuffer(Log& log, std::string prefix) : log_(log), prefix_(std::move(prefix)) {}
  ~PrefixBuffer() override {
    if (!line_.empty()) log_.line(prefix_ + line_);
  }

 protected:
  int overflow(int c) override {
    if (c == traits_type::eof()) return 0;
    if (c == '\n') {
      log_.line(prefix_ + line_);
      line_.clear();
    } else {
      line_.push_back(static_cast<char>(c));
    }
    return c;
  }

 private:
  Log& log_;
  std::string prefix_, line_;
};

std::string duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const long s = std::lround(seconds);
  std::ostringstream o;
  if (s >= 3600) o << s / 3600 << "h" << std::setw(2) << std::setfill('0') << (s % 3600) / 60 << "m";
  else o << s / 60 << "m" << std::setw(2) << std::setfill('0') << s % 60 << "s";
  return o.str();
}

std::string attempt_dir(const Arm& arm, const std::string& weights_from, std::int64_t train_seed, std::uint64_t seed) {
  std::string leaf = "seed" + std::to_string(seed);
  if (weights_from == "given") leaf = "given_" + leaf;
  else if (train_seed >= 0) leaf = "train" + std::to_string(train_seed) + "_" + leaf;
  return "attempts/" + arm.name + "/" + leaf;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
std::vector<ArmSummary> summarise(const std::vector<Arm>& arms, const std::vector<AttemptRecord>& attempts,
                                  const std::string& reference, int bootstrap_resamples, std::uint64_t bootstrap_seed) {
  // Outcome per (training seed, course seed) of each arm; -1 = no training seed (stands for all).
  std::map<std::string, std::map<std::pair<std::int64_t, std::uint64_t>, bool>> outcome;
  for (const auto& a : attempts) outcome[a.arm][{a.train_seed, a.course_seed}] = a.result.success;
  auto lookup = [&](const std::string& arm, std::int64_t t, std::uint64_t s) -> std::optional<bool> {
    const auto& m = outcome[arm];
    auto it = m.find({t, s});
    if (it == m.end()) it = m.find({-1, s});
    if (it == m.end()) return std::nullopt;
    return it->second;
  };
  std::vector<ArmSummary> out;
  for (std::size_t k = 0; k < arms.size(); ++k) {
    const Arm& arm = arms[k];
    ArmSummary s;
    s.arm = arm.name;
    s.method = arm.method;
    std::vector<double> collisions, contact_tau, contact_oracle_tau, rank, favourite;
    double waypoints = 0, time = 0, path = 0, success_time = 0, success_path = 0;
    for (const auto& a : attempts) {
      if (a.arm != arm.name) continue;
      const CourseResult& c = a.result;
      contact_tau.insert(contact_tau.end(), c.contact_favourite_tau.begin(), c.contact_favourite_tau.end());
      contact_oracle_tau.insert(contact_oracle_tau.end(), c.contact_favourite_oracle_tau.begin(),
                                c.contact_favourite_oracle_tau.end());
      for (std::size_t i = 0; i < c.contact_obstacles.size(); ++i) {
        ++s.contacts_recorded;
        const double ago = c.contact_last_drawn_s[i];
        if (c.contact_obstacles[i] < 0) ++s.contacts_unidentified;
        else if (ago < 0) ++s.contacts_never_shown;
        else if (ago <= CourseResult::kShownRecentlyS + 1e-9) ++s.contacts_shown_recently;
        else ++s.contacts_shown_earlier;
      }
      if (std::isfinite(c.oracle_rank_correlation)) rank.push_back(c.oracle_rank_correlation);
      if (std::isfinite(c.oracle_favourite_tau)) favourite.push_back(c.oracle_favourite_tau);
      ++s.attempts;
      s.successes += a.result.success ? 1 : 0;
      collisions.push_back(a.result.collisions);
      waypoints += a.result.waypoints_reached;
      s.waypoints_total = a.result.waypoints_total;
      s.past_first_obstacle += a.past_first_obstacle ? 1 : 0;
      time += a.result.time_s;
      path += a.result.path_length_m;
      if (a.result.success) {
        success_time += a.result.time_s;
        success_path += a.result.path_length_m;
      }
    }
    s.success_interval = wilson_interval(s.successes, s.attempts);
    s.collisions_mean = mean(collisions);
    // One bootstrap stream per arm (its position in the request), so adding an arm at the end does
    // not change the others' intervals.
    s.collisions_interval = bootstrap_mean_interval(collisions, mix_seed(bootstrap_seed, k), bootstrap_resamples);
    const double n = s.attempts;
    s.waypoints_mean = s.attempts ? waypoints / n : nan();
    s.time_mean_s = s.attempts ? time / n : nan();
    s.path_mean_m = s.attempts ? path / n : nan();
    s.success_time_mean_s = s.successes ? success_time / s.successes : nan();
    s.success_path_mean_m = s.successes ? success_path / s.successes : nan();
    s.shadow_contacts = static_cast<int>(contact_tau.size());
    s.contact_favourite_tau_median = median(contact_tau);
    s.contact_favourite_oracle_tau_median = median(contact_oracle_tau);
    s.rank_correlation_median = median(rank);
    s.favourite_tau_median = median(favourite);
    s.mcnemar_p = nan();
    if (arm.name != reference) {
      // The pairs: every (training seed, course seed) either arm has; an arm without training seeds
      // stands for each training seed of the other.
      std::set<std::pair<std::int64_t, std::uint64_t>> keys;
      for (const auto* name : {&arm.name, &reference})
        for (const auto& [key, ok] : outcome[*name]) keys.insert(key);
      std::set<std::int64_t> trained;
      for (const auto& key : keys)
        if (key.first >= 0) trained.insert(key.first);
      std::vector<bool> a, b;
      for (const auto& key : keys) {
        if (key.first < 0 && !trained.empty()) continue;  // covered by the training seeds' pairs
        const auto x = lookup(arm.name, key.first, key.second), y = lookup(reference, key.first, key.second);
        if (!x || !y) continue;
        a.push_back(*x);
        b.push_back(*y);
      }
      s.paired = paired_counts(a, b);
      s.pairs = static_cast<int>(a.size());
      s.mcnemar_p = mcnemar_exact(s.paired);
    }
    out.push_back(s);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
std::string EvaluationResult::to_json(const EvaluationRequest& r) const {
  auto finite = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  nlohmann::json j;
  j["world"] = world;
  j["reference"] = reference;
  j["first_obstacle"] = {{"index", first_obstacle.index}, {"along_m", first_obstacle.along_m}};
  j["threads"] = threads;
  j["wall_s"] = wall_s;
  nlohmann::json arms_in = nlohmann::json::array();
  for (const auto& a : r.arms)
    arms_in.push_back({{"name", a.name}, {"method", a.method}, {"own_config", a.config.has_value()}});
  j["options"] = {{"course_seeds", r.course_seeds}, {"train_seeds", r.train_seeds}, {"ensemble", r.ensemble}, {"weights", r.weights},
                  {"seed", r.seed}, {"time_limit_s", r.course.time_limit_s}, {"reach_radius", r.course.reach_radius},
                  {"quick", r.schedule.quick}, {"arms", arms_in}, {"bootstrap_resamples", r.bootstrap_resamples},
                  {"bootstrap_seed", r.bootstrap_seed}, {"config_yaml", to_yaml(r.config)},
                  {"ensemble_collection", r.ensemble_collection}};
  for (const auto& a : r.arms)
    if (a.config) j["options"]["arm_config_yaml"][a.name] = to_yaml(*a.config);
  j["trainings"] = nlohmann::json::array();
  for (const auto& t : trainings) {
    nlohmann::json e = {{"train_seed", t.train_seed}, {"dir", t.dir}, {"weights", t.weights}, {"wall_s", t.wall_s}};
    if (!t.reused_from.empty()) e["reused_from"] = t.reused_from;
    j["trainings"].push_back(e);
  }
  j["arms"] = nlohmann::json::array();
  for (const auto& s : arms) {
    j["arms"].push_back({{"arm", s.arm}, {"method", s.method}, {"attempts", s.attempts}, {"successes", s.successes},
                         {"success_rate", s.attempts ? double(s.successes) / s.attempts : nan()},
                         {"success_wilson95", {s.success_interval.lower, s.success_interval.upper}},
                         {"collisions_mean", finite(s.collisions_mean)},
                         {"collisions_bootstrap95", {finite(s.collisions_interval.lower), finite(s.collisions_interval.upper)}},
                         {"waypoints_mean", finite(s.waypoints_mean)}, {"waypoints_total", s.waypoints_total},
                         {"past_first_obstacle", s.past_first_obstacle}, {"time_mean_s", finite(s.time_mean_s)},
                         {"path_mean_m", finite(s.path_mean_m)}, {"success_time_mean_s", finite(s.success_time_mean_s)},
                         {"success_path_mean_m", finite(s.success_path_mean_m)},
                         {"shadow", {{"contacts", s.shadow_contacts},
                                     {"contact_favourite_tau_median", finite(s.contact_favourite_tau_median)},
                                     {"contact_favourite_oracle_tau_median", finite(s.contact_favourite_oracle_tau_median)},
                                     {"rank_correlation_median", finite(s.rank_correlation_median)},
                                     {"favourite_tau_median", finite(s.favourite_tau_median)}}},
                         {"contacts_shown", {{"recorded", s.contacts_recorded}, {"recently", s.contacts_shown_recently},
                                             {"earlier", s.contacts_shown_earlier}, {"never", s.contacts_never_shown},
                                             {"unidentified", s.contacts_unidentified}}},
                         {"paired", {{"reference", reference}, {"pairs", s.pairs}, {"both", s.paired.both},
                                     {"only_this", s.paired.only_a}, {"only_reference", s.paired.only_b},
                                     {"neither", s.paired.neither}, {"mcnemar_p", finite(s.mcnemar_p)}}}});
  }
  j["attempts"] = nlohmann::json::array();
  for (const auto& a : attempts) {
    nlohmann::json x = {{"arm", a.arm}, {"method", a.method}, {"weights_from", a.weights_from},
                        {"train_seed", a.train_seed}, {"course_seed", a.course_seed}, {"dir", a.dir},
                        {"first_leg_progress_m", a.first_leg_progress_m}, {"past_first_obstacle", a.past_first_obstacle},
                        {"wall_s", a.wall_s}};
    x["result"] = experiment::to_json(a.result);
    j["attempts"].push_back(std::move(x));
  }
  return j.dump(2) + "\n";
}

std::string EvaluationResult::to_markdown(const EvaluationRequest& r) const {
  std::ostringstream m;
  // Training seeds whose weights came from --trained: counted in the header, listed at the end.
  const auto reused = std::count_if(trainings.begin(), trainings.end(), [](const auto& t) { return !t.reused_from.empty(); });
  m << "# mepnav evaluation\n\n";
  m << "World `" << world << "`, " << r.course_seeds.size() << " course seed(s)";
  if (!trainings.empty()) {
    m << " x " << trainings.size() << " training seed(s) (" << (r.schedule.quick ? "quick" : "full") << " schedule:";
    for (const auto& t : trainings) m << " " << t.train_seed;
    m << ")";
    // One line here however many were taken (27 paths made the paragraph unreadable); the files are
    // listed in their own section at the end.
    if (reused > 0)
      m << " (" << (reused == 1 ? "one training seed's" : std::to_string(reused) + " training seeds'")
        << " weights taken from the experiments that trained them: \"Weights taken from experiments\" at the end)";
    if (r.ensemble > 1)
      m << ", the learned arms as " << trainings.size() / static_cast<std::size_t>(r.ensemble) << " ensemble(s) of "
        << r.ensemble << " consecutive training seeds (kappa " << fmt(r.config.reward.ensemble_kappa, 2)
        << "; per-training-seed rows are per ensemble, named by its first seed"
        << (r.ensemble_collection ? "; each member's on-policy data collected by its ensemble, --ensemble-collection" : "")
        << ")";
  } else if (!r.weights.empty()) {
    m << ", weights `" << r.weights << "`";
  }
  m << "; time limit " << fmt(r.course.time_limit_s, 0) << " s, reach radius " << fmt(r.course.reach_radius, 1)
    << " m. Wall time " << duration(wall_s) << " on " << threads << " thread(s). Every attempt: `evaluation.json`. "
    << "Protocol: docs/experiment.md, \"Evaluation protocol\".\n\n";
  m << "Success: all waypoints in order within the limit, no stuck reset; 95% Wilson interval. Collisions: mean per "
       "attempt, 95% percentile bootstrap interval (" << r.bootstrap_resamples << " resamples). Past the first obstacle: ";
  if (first_obstacle.index >= 0)
    m << "reached waypoint 1 or got more than " << fmt(first_obstacle.along_m, 1)
      << " m along the line from the start to waypoint 1 (the far edge of obstacle " << first_obstacle.index
      << ", the first one on that line).";
  else
    m << "reached waypoint 1 (no obstacle lies on the line from the start to waypoint 1).";
  m << " Time and path length: means over the successful attempts (all attempts in brackets). Paired: against `"
    << reference << "` on the same seeds, successes of this arm only / of `" << reference
    << "` only, exact McNemar p (two-sided).\n\n";
  m << "| arm | attempts | success (95% Wilson) | collisions per attempt (95% bootstrap) | waypoints reached (mean) | "
       "past first obstacle | time (s) | path length (m) | paired vs "
    << reference << ": only this / only " << reference << ", p |\n";
  m << "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (const auto& s : arms) {
    m << "| " << s.arm << (s.arm != s.method ? " (" + s.method + ")" : std::string()) << " | " << s.attempts << " | "
      << s.successes << "/" << s.attempts << " [" << fmt(s.success_interval.lower, 2) << "-"
      << fmt(s.success_interval.upper, 2) << "] | " << fmt(s.collisions_mean, 2) << " ["
      << fmt(s.collisions_interval.lower, 2) << "-" << fmt(s.collisions_interval.upper, 2) << "] | "
      << fmt(s.waypoints_mean, 2) << " of " << s.waypoints_total << " | " << s.past_first_obstacle << "/" << s.attempts
      << " | " << fmt(s.success_time_mean_s, 1) << " (" << fmt(s.time_mean_s, 1) << ") | "
      << fmt(s.success_path_mean_m, 1) << " (" << fmt(s.path_mean_m, 1) << ") | ";
    if (s.arm == reference) m << "reference";
    else m << s.paired.only_a << " / " << s.paired.only_b << ", p = " << p_value(s.mcnemar_p) << " (" << s.pairs << " pairs)";
    m << " |\n";
  }
  // Per training seed, for arms with weights from training seeds.
  if (!trainings.empty()) {
    // One column per training seed, or per ensemble (its first seed) with --ensemble.
    const auto K = static_cast<std::size_t>(std::max(1, r.ensemble));
    std::vector<TrainingRecord> columns;
    for (std::size_t i = 0; i < trainings.size(); i += K) columns.push_back(trainings[i]);
    m << "\n## Success per " << (K > 1 ? "ensemble" : "training seed") << "\n\n| arm |";
    for (std::size_t i = 0; i < columns.size(); ++i) {
      m << " train seed" << (K > 1 ? "s " : " ");
      for (std::size_t j = 0; j < K; ++j) m << (j ? "," : "") << trainings[i * K + j].train_seed;
      m << " |";
    }
    m << "\n| --- |";
    for (std::size_t i = 0; i < columns.size(); ++i) m << " --- |";
    m << "\n";
    for (const auto& arm : r.arms) {
      if (!arm.uses_weights()) continue;
      m << "| " << arm.name << " |";
      for (const auto& t : columns) {
        int k = 0, n = 0;
        for (const auto& a : attempts)
          if (a.arm == arm.name && a.train_seed == static_cast<std::int64_t>(t.train_seed)) {
            ++n;
            k += a.result.success ? 1 : 0;
          }
        m << " " << k << "/" << n << " |";
      }
      m << "\n";
    }
  }
  // The shadow oracle, for the arms that have its log (the learned ones).
  if (std::any_of(arms.begin(), arms.end(), [](const ArmSummary& s) { return std::isfinite(s.rank_correlation_median); })) {
    m << "\n## Shadow oracle\n\nThe simulator's exact tau beside the network on every control step of a learned "
         "attempt (docs/experiment.md, \"The shadow oracle on learned attempts\"). Before a contact: over the contacts with shadow records in the "
      << fmt(CourseResult::kContactWindowS, 0)
      << " s before them, the median of the largest tau~ the network gave its favourite (the candidate it rated lowest) "
         "in that window, and of the exact tau of those favourites; the planner's threshold beta / eta is "
      << fmt(r.config.reward.beta / reward_eta(r.config.model.v_max, r.config.label.horizon, r.config.model.dt), 2)
      << " m. Rank correlation: Spearman of tau~ with the exact tau over one step's candidates; it and the favourite's "
         "tau~ are medians over the attempts of each attempt's median over its steps.\n\n"
         "| arm | contacts (with a log) | favourite's tau~ before a contact (m) | its exact tau (m) | rank correlation | "
         "favourite's tau~, all steps (m) |\n| --- | --- | --- | --- | --- | --- |\n";
    for (const auto& s : arms) {
      if (!std::isfinite(s.rank_correlation_median)) continue;
      const long contacts = std::lround(s.collisions_mean * s.attempts);  // the mean of whole counts
      m << "| " << s.arm << " | " << contacts << " (" << s.shadow_contacts << ") | " << fmt(s.contact_favourite_tau_median, 2)
        << " | " << fmt(s.contact_favourite_oracle_tau_median, 2) << " | " << fmt(s.rank_correlation_median, 2) << " | "
        << fmt(s.favourite_tau_median, 3) << " |\n";
    }
  }
  // Could the camera show what was touched? For the arms with contact records.
  if (std::any_of(arms.begin(), arms.end(), [](const ArmSummary& s) { return s.contacts_recorded > 0; })) {
    m << "\n## What the camera showed of the touched obstacles\n\nFor each contact, the obstacle touched (within "
         "5 cm of the robot's box) and the last camera frame before the contact that drew it in at least one pixel: "
         "within "
      << fmt(CourseResult::kShownRecentlyS, 1)
      << " s (in the image history the network is given), only earlier, or never in the attempt.\n\n"
         "| arm | contacts | drawn within the history's span | drawn only earlier | never drawn | no obstacle found |\n"
         "| --- | --- | --- | --- | --- | --- |\n";
    for (const auto& s : arms) {
      if (s.contacts_recorded == 0) continue;
      m << "| " << s.arm << " | " << s.contacts_recorded << " | " << s.contacts_shown_recently << " | "
        << s.contacts_shown_earlier << " | " << s.contacts_never_shown << " | " << s.contacts_unidentified << " |\n";
    }
  }
  // One row per (training seed, course seed): waypoints reached, collisions, how it ended.
  m << "\n## Every attempt\n\nCell: waypoints reached / total, collisions (c), and the end (ok = completed, stuck, "
       "time = the time limit).\n\n| train seed | course seed |";
  for (const auto& arm : r.arms) m << " " << arm.name << " |";
  m << "\n| --- | --- |";
  for (std::size_t i = 0; i < r.arms.size(); ++i) m << " --- |";
  m << "\n";
  std::vector<std::int64_t> rows_t;
  for (const auto& t : trainings) rows_t.push_back(static_cast<std::int64_t>(t.train_seed));
  if (rows_t.empty()) rows_t.push_back(-1);
  for (const std::int64_t t : rows_t)
    for (const std::uint64_t s : r.course_seeds) {
      m << "| " << (t >= 0 ? std::to_string(t) : std::string("-")) << " | " << s << " |";
      for (const auto& arm : r.arms) {
        const AttemptRecord* hit = nullptr;
        for (const auto& a : attempts)
          if (a.arm == arm.name && a.course_seed == s && (a.train_seed == t || a.train_seed < 0)) hit = &a;
        if (!hit) {
          m << " - |";
          continue;
        }
        const auto& c = hit->result;
        const std::string end = c.end_reason == "completed" ? "ok" : c.end_reason == "time_limit" ? "time" : c.end_reason;
        m << " " << c.waypoints_reached << "/" << c.waypoints_total << ", " << c.collisions << "c, " << end << " |";
      }
      m << "\n";
    }
  if (reused > 0) {
    m << "\n## Weights taken from experiments\n\nTraining seeds not trained here (`--trained`): the weights of "
         "the experiment that trained them, bit for bit.\n\n| training seed | weights |\n| --- | --- |\n";
    for (const auto& t : trainings)
      if (!t.reused_from.empty()) m << "| " << t.train_seed << " | `" << t.reused_from << "` |\n";
  }
  return m.str();
}

// ---------------------------------------------------------------------------------------------
EvaluationResult evaluate(const sim::World& world, const EvaluationRequest& request, const fs::path& out) {
  const auto t0 = Clock::now();
  if (request.arms.empty()) throw Error({"", 0, 0, "--arms"}, "no arms to evaluate");
  if (request.course_seeds.empty()) throw Error({"", 0, 0, "--seeds"}, "no course seeds");
  if (world.waypoints().empty()) throw Error({world.source(), 0, 0, "waypoints"}, "the world has no course (no waypoints)");
  std::set<std::string> names;
  bool weights_needed = false;
  for (const auto& a : request.arms) {
    if (!names.insert(a.name).second) throw Error({"", 0, 0, "--arms"}, "arm '" + a.name + "' given twice");
    if (a.name.empty() || a.name.find_first_of(" /\\,:") != std::string::npos)
      throw Error({"", 0, 0, "--arms"}, "arm name '" + a.name + "' is empty or has a space, '/', ',' or ':'");
    if (!parse_course_method(a.method)) throw Error({"", 0, 0, "--arms"}, "arm '" + a.name + "': unknown method '" + a.method + "'");
    weights_needed = weights_needed || a.uses_weights();
  }
  if (weights_needed && request.weights.empty() && request.train_seeds.empty())
    throw Error({"", 0, 0, "--weights"}, "an arm uses weights: give --weights or --train-seeds");
  if (!request.weights.empty() && !request.train_seeds.empty())
    throw Error({"", 0, 0, "--train-seeds"}, "give either --weights or --train-seeds, not both");
  if (!weights_needed && !request.train_seeds.empty())
    throw Error({"", 0, 0, "--train-seeds"}, "no arm uses weights (add learned to --arms, or drop --train-seeds)");
  if (request.ensemble < 1 || request.ensemble > 64)
    throw Error({"", 0, 0, "--ensemble"}, "must be in [1, 64], got " + std::to_string(request.ensemble));
  if (request.ensemble > 1 && request.train_seeds.empty())
    throw Error({"", 0, 0, "--ensemble"}, "needs --train-seeds (given weights are an ensemble already when comma-separated)");
  if (request.train_seeds.size() % static_cast<std::size_t>(request.ensemble) != 0)
    throw Error({"", 0, 0, "--ensemble"}, std::to_string(request.train_seeds.size()) + " training seeds do not split into groups of " +
                                              std::to_string(request.ensemble));
  if (request.ensemble_collection && request.ensemble < 2)
    throw Error({"", 0, 0, "--ensemble-collection"}, "needs --ensemble K >= 2 (the members drive each other's collections)");
  if (request.ensemble_collection &&
      std::set<std::uint64_t>(request.train_seeds.begin(), request.train_seeds.end()).size() != request.train_seeds.size())
    throw Error({"", 0, 0, "--train-seeds"}, "a training seed twice (--ensemble-collection names each member by its seed)");
  if (request.ensemble_collection && !request.trained.empty())
    throw Error({"", 0, 0, "--ensemble-collection"},
                "not with --trained (each member's collections need the others' weights of every step)");
  validate(request.config);
  for (const auto& a : request.arms)
    if (a.config) validate(*a.config);
  // Given weights must load with every learned arm's configuration before anything runs.
  if (weights_needed && !request.weights.empty())
    for (const auto& a : request.arms)
      if (a.uses_weights()) load_error_predictor(request.weights, a.config ? *a.config : request.config);

  EvaluationResult result;
  result.world = world.source();
  const double robot_radius = 0.5 * std::hypot(request.config.sim.robot_length, request.config.sim.robot_width);
  result.first_obstacle = first_obstacle(world, robot_radius);
  result.reference = request.reference;
  if (result.reference.empty())
    result.reference = names.count("learned") ? std::string("learned") : request.arms.front().name;
  if (!names.count(result.reference))
    throw Error({"", 0, 0, "--reference"}, "'" + result.reference + "' is not one of the arms");
  const int threads = request.threads > 0 ? request.threads : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  result.threads = threads;
  fs::create_directories(out);
  Log log(request.progress);

  // The jobs, in the order workers take them: trainings first (the learned attempts wait for them),
  // then the attempts without weights (they keep the cores busy while a training runs), then those
  // with weights, by training seed.
  const bool trained = weights_needed && !request.train_seeds.empty();
  const std::size_t n_train = trained ? request.train_seeds.size() : 0;
  for (std::size_t t = 0; t < n_train; ++t) {
    TrainingRecord rec;
    rec.train_seed = request.train_seeds[t];
    rec.dir = "train_seed_" + std::to_string(rec.train_seed);
    result.trainings.push_back(rec);
  }
  // Training seed T's run: the schedule without its course step (the attempts are ours), with
  // ExperimentOptions::seed = T and train.seed = T. Several trainings in parallel each get one trainer
  // thread (the trainer's result does not depend on its thread count, test_experiment's
  // SameSeedSameResults), a lone one the configuration's.
  auto training_for = [&](std::uint64_t seed) {
    std::pair<Config, ExperimentOptions> t{request.config, request.schedule};
    if (n_train > 1 && threads > 1) t.first.train.threads = 1;
    t.first.train.seed = seed;
    t.second.seed = seed;
    t.second.course_seeds.clear();
    t.second.baselines.clear();
    if (request.ensemble_collection) {  // the seeds of the group `seed` is in
      const auto at = static_cast<std::size_t>(
          std::find(request.train_seeds.begin(), request.train_seeds.end(), seed) - request.train_seeds.begin());
      const std::size_t first = at / static_cast<std::size_t>(request.ensemble) * static_cast<std::size_t>(request.ensemble);
      t.second.driving_ensemble.assign(request.train_seeds.begin() + static_cast<std::ptrdiff_t>(first),
                                       request.train_seeds.begin() + static_cast<std::ptrdiff_t>(first) + request.ensemble);
    }
    return t;
  };
  // --trained: each directory's training seed, checked against the training this evaluation would run
  // for it, before anything runs.
  if (!request.trained.empty() && !trained)
    throw Error({"", 0, 0, "--trained"}, "needs --train-seeds (the trainings it stands in for)");
  for (const auto& dir : request.trained) {
    const std::uint64_t seed = recorded_training_seed(dir);
    const auto it = std::find(request.train_seeds.begin(), request.train_seeds.end(), seed);
    const std::string source = (dir / "results.json").string();
    if (it == request.train_seeds.end())
      throw Error({source, 0, 0, "options.seed"}, "--trained: the experiment's training seed " + std::to_string(seed) +
                                                      " is not one of --train-seeds");
    TrainingRecord& rec = result.trainings[static_cast<std::size_t>(it - request.train_seeds.begin())];
    if (!rec.reused_from.empty())
      throw Error({source, 0, 0, "--trained"}, "--trained: training seed " + std::to_string(seed) + " given twice");
    const auto [config, schedule] = training_for(seed);
    rec.reused_from = fs::absolute(finished_training_weights(dir, config, schedule)).lexically_normal().string();
  }
  struct AttemptJob {
    const Arm* arm;
    int training;  // index into result.trainings, -1 = none
    std::size_t record;
  };
  // Records in report order: arm, training seed, course seed.
  std::vector<AttemptJob> jobs_without, jobs_with;
  // Ensembles: group g is trainings g K .. g K + K - 1.
  const auto K = static_cast<std::size_t>(request.ensemble);
  const std::size_t n_groups = n_train / K;
  for (const auto& arm : request.arms) {
    const int n_t = arm.uses_weights() && trained ? static_cast<int>(n_groups) : 1;
    for (int t = 0; t < n_t; ++t)
      for (const std::uint64_t s : request.course_seeds) {
        AttemptRecord rec;
        rec.arm = arm.name;
        rec.method = arm.method;
        rec.course_seed = s;
        if (arm.uses_weights()) {
          if (trained) {
            const std::size_t first = static_cast<std::size_t>(t) * K;
            rec.train_seed = static_cast<std::int64_t>(request.train_seeds[first]);
            if (K == 1) {
              rec.weights_from = "train seed " + std::to_string(rec.train_seed);
            } else {
              rec.weights_from = "train seeds ";
              for (std::size_t m = 0; m < K; ++m)
                rec.weights_from += (m ? "," : "") + std::to_string(request.train_seeds[first + m]);
            }
          } else {
            rec.weights_from = "given";
          }
        }
        rec.dir = attempt_dir(arm, rec.weights_from, rec.train_seed, s);
        (arm.uses_weights() ? jobs_with : jobs_without)
            .push_back({&arm, arm.uses_weights() && trained ? t : -1, result.attempts.size()});
        result.attempts.push_back(std::move(rec));
      }
  }
  std::stable_sort(jobs_with.begin(), jobs_with.end(),
                   [](const AttemptJob& a, const AttemptJob& b) { return a.training < b.training; });
  std::vector<AttemptJob> attempt_jobs = jobs_without;
  attempt_jobs.insert(attempt_jobs.end(), jobs_with.begin(), jobs_with.end());
  const std::size_t n_jobs = n_train + attempt_jobs.size();
  // The shared parents (attempts/ARM) exist before the workers start: no two threads race to make one.
  for (const auto& arm : request.arms) fs::create_directories(out / "attempts" / arm.name);

  std::mutex mutex;
  std::condition_variable trained_cv;
  std::vector<int> training_state(n_train, 0);  // 0 running/pending, 1 done, -1 failed
  std::vector<std::exception_ptr> errors(n_jobs);
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false};
  std::atomic<int> attempts_done{0};
  const int attempts_total = static_cast<int>(attempt_jobs.size());

  // A run training's end (rec.weights set, "" if it trained none): logged with its wall time, its
  // runs and datasets dropped when asked.
  auto finish_training = [&](const TrainingRecord& rec) {
    if (rec.weights.empty())
      throw Error({(out / rec.dir).string()}, "the schedule trained no weights (no labeled samples?)");
    log.line("evaluate: training seed " + std::to_string(rec.train_seed) + " done in " + duration(rec.wall_s) + ": " +
             rec.weights);
    if (request.drop_training_data) {
      const std::uintmax_t bytes = drop_training_data(out / rec.dir);
      log.line("evaluate: training seed " + std::to_string(rec.train_seed) + ": dropped its runs and datasets (" +
               std::to_string(bytes / 1000000) + " MB)");
    }
  };

  // evaluate --resume: a training finished and dropped by an earlier run (--drop-training-data)
  // stands as it is; take_dropped gives it its weights, checked as --trained checks them.
  auto was_dropped = [&](const TrainingRecord& rec) {
    return request.resume && fs::exists(out / rec.dir / kTrainingDataDropped);
  };
  auto take_dropped = [&](TrainingRecord& rec, const Config& config, const ExperimentOptions& schedule) {
    rec.weights = fs::relative(finished_training_weights(out / rec.dir, config, schedule), out).generic_string();
    log.line("evaluate: training seed " + std::to_string(rec.train_seed) + " kept (finished, its data dropped): " +
             rec.weights);
  };
  // The training's schedule run (or continued) in OUT/train_seed_T, its progress lines prefixed;
  // rec.weights becomes its final weights ("" if it trained none).
  auto run_schedule = [&](TrainingRecord& rec, const Config& config, const ExperimentOptions& schedule) {
    PrefixBuffer buffer(log, "evaluate: [train seed " + std::to_string(rec.train_seed) + "] ");
    std::ostream stream(&buffer);
    const ExperimentResult r = run_experiment(config, schedule, out / rec.dir, log.enabled() ? &stream : nullptr);
    rec.weights = r.final_weights.empty() ? "" : rec.dir + "/" + r.final_weights;
  };

  auto run_training = [&](std::size_t t) {
    TrainingRecord& rec = result.trainings[t];
    const auto start = Clock::now();
    if (!rec.reused_from.empty()) {
      // The experiment's weights, copied so that OUT stands on its own (the metadata's "init" still
      // names the experiment's files, as the weights were trained there).
      std::ifstream in(rec.reused_from, std::ios::binary);
      if (!in) throw Error({rec.reused_from, 0, 0, "--trained"}, "cannot read the weights");
      std::stringstream bytes;
      bytes << in.rdbuf();
      rec.weights = rec.dir + "/weights.safetensors";
      io::write_file_atomically(out / rec.weights, bytes.str(), /*binary=*/true);
      rec.wall_s = std::chrono::duration<double>(Clock::now() - start).count();
      log.line("evaluate: training seed " + std::to_string(rec.train_seed) + " taken from " + rec.reused_from);
      return;
    }
    auto [config, schedule] = training_for(rec.train_seed);
    if (was_dropped(rec)) {
      take_dropped(rec, config, schedule);
      rec.wall_s = std::chrono::duration<double>(Clock::now() - start).count();
      return;
    }
    schedule.resume = request.resume && fs::exists(out / rec.dir / "results.json");
    run_schedule(rec, config, schedule);
    rec.wall_s = std::chrono::duration<double>(Clock::now() - start).count();
    finish_training(rec);
  };

  // --ensemble-collection: the trainings in rounds, round s running step s of every training
  // (ExperimentOptions::last_step) with `threads` workers, so that a navigate step drives with its
  // ensemble's weights of step s - 1, in the group's order; each round resumes the experiments of the
  // one before. Deterministic: every member's step s depends only on the group's steps before it.
  auto run_training_rounds = [&] {
    const int n_steps = (request.schedule.pretrain_world.empty() ? 0 : request.schedule.pretrain_iterations) + 1 +
                        request.schedule.iterations;
    std::vector<std::string> current(n_train);  // each training's weights after the last round (absolute)
    std::vector<double> wall(n_train, 0.0);
    std::vector<bool> finished(n_train, false);
    for (std::size_t g = 0; g < n_groups; ++g) {  // --resume: a group whose data were dropped is finished
      std::size_t dropped = 0;
      for (std::size_t m = g * K; m < (g + 1) * K; ++m) dropped += was_dropped(result.trainings[m]);
      if (dropped != 0 && dropped != K)
        throw Error({(out / result.trainings[g * K].dir).string()},
                    "--resume: only " + std::to_string(dropped) + " of the ensemble's " + std::to_string(K) +
                        " members had their data dropped; the others need them to continue (start again with a new --out)");
      for (std::size_t m = g * K; m < (g + 1) * K && dropped == K; ++m) {
        TrainingRecord& rec = result.trainings[m];
        const auto [config, schedule] = training_for(rec.train_seed);
        take_dropped(rec, config, schedule);
        finished[m] = true;
      }
    }
    for (int step = 0; step < n_steps; ++step) {
      std::atomic<std::size_t> next_training{0};
      std::vector<std::exception_ptr> round_errors(n_train);
      auto round_worker = [&] {
        for (std::size_t t; (t = next_training++) < n_train;) {
          if (finished[t]) continue;
          try {
            TrainingRecord& rec = result.trainings[t];
            const auto start = Clock::now();
            auto [config, schedule] = training_for(rec.train_seed);
            schedule.last_step = step;
            schedule.resume = step > 0 || (request.resume && fs::exists(out / rec.dir / "results.json"));
            const std::size_t first = t / K * K;
            if (step > 0)
              for (std::size_t m = first; m < first + K; ++m)
                schedule.driving_weights += (m > first ? "," : "") + current[m];
            // rec.weights is read into `current` only after the round, when no worker reads `current`.
            run_schedule(rec, config, schedule);
            wall[t] += std::chrono::duration<double>(Clock::now() - start).count();
          } catch (...) {
            round_errors[t] = std::current_exception();
          }
        }
      };
      std::vector<std::thread> round_pool;
      for (int w = 1; w < std::min<int>(threads, static_cast<int>(n_train)); ++w) round_pool.emplace_back(round_worker);
      round_worker();
      for (auto& th : round_pool) th.join();
      for (const auto& e : round_errors)
        if (e) std::rethrow_exception(e);
      for (std::size_t t = 0; t < n_train; ++t)
        if (!finished[t]) current[t] = result.trainings[t].weights.empty() ? "" : (out / result.trainings[t].weights).string();
      log.line("evaluate: ensemble collection: step " + std::to_string(step + 1) + " of " + std::to_string(n_steps) +
               " done for every training");
    }
    for (std::size_t t = 0; t < n_train; ++t) {
      if (finished[t]) continue;
      result.trainings[t].wall_s = wall[t];
      finish_training(result.trainings[t]);
    }
  };
  if (request.ensemble_collection && n_train > 0) run_training_rounds();

  auto run_attempt = [&](const AttemptJob& job) {
    AttemptRecord& rec = result.attempts[job.record];
    std::string weights;
    if (job.arm->uses_weights()) {
      if (job.training >= 0) {
        // The group's K trainings (K = 1 without an ensemble); the weights list is comma-separated.
        const std::size_t first = static_cast<std::size_t>(job.training) * K;
        std::unique_lock<std::mutex> lock(mutex);
        for (std::size_t m = first; m < first + K; ++m) {
          trained_cv.wait(lock, [&] { return training_state[m] != 0; });
          if (training_state[m] < 0) return;  // a member's training failed (reported)
          weights += (m > first ? "," : "") + (out / result.trainings[m].weights).string();
        }
      } else {
        weights = request.weights;
      }
    }
    const auto start = Clock::now();
    CourseRequest req;
    req.method = *parse_course_method(job.arm->method);  // checked when the request was validated
    req.weights = weights;
    req.seed = mix_seed(request.seed, 1000 + rec.course_seed);  // = run_experiment's course seed
    req.options = request.course;
    req.out = out / rec.dir;
    if (fs::exists(req.out)) fs::remove_all(req.out);
    const Config& config = job.arm->config ? *job.arm->config : request.config;
    rec.result = run_course(world, config, req);
    const auto path = driven_path(rec.result);
    rec.first_leg_progress_m = first_leg_progress(world, path);
    rec.past_first_obstacle = rec.result.waypoints_reached >= 1 ||
                              (result.first_obstacle.index >= 0 && rec.first_leg_progress_m > result.first_obstacle.along_m);
    rec.wall_s = std::chrono::duration<double>(Clock::now() - start).count();
    const int done = ++attempts_done;
    const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
    const auto& c = rec.result;
    log.line("evaluate: [" + std::to_string(done) + "/" + std::to_string(attempts_total) + "] " + rec.arm +
             (rec.train_seed >= 0 ? " train seed " + std::to_string(rec.train_seed) : std::string()) + " course seed " +
             std::to_string(rec.course_seed) + ": " + (c.success ? "success" : "failure (" + c.end_reason + ")") +
             ", waypoints " + std::to_string(c.waypoints_reached) + "/" + std::to_string(c.waypoints_total) +
             ", collisions " + std::to_string(c.collisions) + ", " + fmt(c.time_s, 1) + " s | elapsed " +
             duration(elapsed) + ", ETA " + duration(elapsed / done * (attempts_total - done)));
  };

  auto worker = [&] {
    for (;;) {
      const std::size_t j = next++;
      if (j >= n_jobs) return;
      if (failed) {
        // Stop early; a training not run counts as failed, so that no attempt waits for it.
        if (j < n_train) {
          std::lock_guard<std::mutex> lock(mutex);
          training_state[j] = -1;
          trained_cv.notify_all();
        }
        continue;
      }
      try {
        if (j < n_train) {
          try {
            if (!request.ensemble_collection) run_training(j);  // else trained in rounds above
          } catch (...) {
            std::lock_guard<std::mutex> lock(mutex);
            training_state[j] = -1;
            trained_cv.notify_all();
            throw;
          }
          std::lock_guard<std::mutex> lock(mutex);
          training_state[j] = 1;
          trained_cv.notify_all();
        } else {
          run_attempt(attempt_jobs[j - n_train]);
        }
      } catch (...) {
        errors[j] = std::current_exception();
        failed = true;
      }
    }
  };
  // A worker waiting for a training never blocks it: trainings come first in the queue, so each one
  // has been taken by a running worker before any attempt that waits for it.
  std::vector<std::thread> pool;
  const int n_workers = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(threads), n_jobs));
  for (int w = 1; w < n_workers; ++w) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  for (const auto& e : errors)
    if (e) std::rethrow_exception(e);

  result.arms = summarise(request.arms, result.attempts, result.reference, request.bootstrap_resamples,
                          request.bootstrap_seed);
  result.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  io::write_file_atomically(out / "evaluation.json", result.to_json(request));
  io::write_file_atomically(out / "evaluation.md", result.to_markdown(request));
  log.line("evaluate: done in " + duration(result.wall_s) + ": " + (out / "evaluation.md").string());
  return result;
}

}  // namespace mepnav::experiment
