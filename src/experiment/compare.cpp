#include "mepnav/experiment/compare.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <set>
#include <sstream>
#include <utility>

#include <nlohmann/json.hpp>

#include "mepnav/error.hpp"
#include "json_field.hpp"

namespace mepnav::experiment {

namespace {

template <class T>
T field_of(const nlohmann::json& j, const char* key, const std::string& source, const std::string& field) {
  T value{};
  detail::read_field(j, key, value, source, field);
  return value;
}

CompareSummary summarise_side(const std::vector<CompareAttempt>& attempts, std::uint64_t seed, int resamples) {
  CompareSummary s;
  s.attempts = static_cast<int>(attempts.size());
  std::vector<double> collisions;
  double waypoints = 0;
  for (const auto& a : attempts) {
    s.successes += a.success ? 1 : 0;
    collisions.push_back(a.collisions);
    waypoints += a.waypoints_reached;
  }
  s.success_interval = wilson_interval(s.successes, s.attempts);
  s.collisions_mean = mean(collisions);
  s.collisions_interval = bootstrap_mean_interval(collisions, seed, resamples);
  s.waypoints_mean = s.attempts > 0 ? waypoints / s.attempts : std::nan("");
  return s;
}

std::string fixed(double v, int digits) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(digits) << v;
  return o.str();
}

std::string signed_fixed(double v, int digits) { return (v >= 0 ? "+" : "") + fixed(v, digits); }

std::string side_name(const CompareSide& s) {
  std::string n;
  for (const auto& d : s.dirs) n += (n.empty() ? "" : ",") + d;
  return "`" + n + "` arm `" + s.arm + "`";
}

std::string summary_row(const std::string& name, const CompareSummary& s) {
  return "| " + name + " | " + std::to_string(s.attempts) + " | " + std::to_string(s.successes) + "/" +
         std::to_string(s.attempts) + " [" + fixed(s.success_interval.lower, 2) + "-" +
         fixed(s.success_interval.upper, 2) + "] | " + fixed(s.collisions_mean, 2) + " [" +
         fixed(s.collisions_interval.lower, 2) + "-" + fixed(s.collisions_interval.upper, 2) + "] | " +
         fixed(s.waypoints_mean, 2) + " |\n";
}

}  // namespace

std::vector<CompareAttempt> read_compare_side(const CompareSide& side) {
  if (side.dirs.empty()) throw Error("compare: a side names no evaluation directory");
  std::vector<CompareAttempt> out;
  int group_base = 0;
  for (const auto& dir : side.dirs) {
    const std::string source = (std::filesystem::path(dir) / "evaluation.json").string();
    std::ifstream in(source, std::ios::binary);
    if (!in) throw Error({source, 0, 0, ""}, "cannot open (missing or unreadable; give the directory evaluate --out wrote)");
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception& e) {
      throw Error({source, 0, 0, ""}, std::string("not valid JSON: ") + e.what());
    }
    if (!j.contains("attempts") || !j["attempts"].is_array())
      throw Error({source, 0, 0, "attempts"}, "missing or not an array");
    std::vector<CompareAttempt> mine;
    std::set<std::string> arms;
    std::set<std::pair<std::int64_t, std::uint64_t>> seen;
    for (std::size_t i = 0; i < j["attempts"].size(); ++i) {
      const auto& a = j["attempts"][i];
      const std::string field = "attempts[" + std::to_string(i) + "].";
      const auto arm = field_of<std::string>(a, "arm", source, field);
      arms.insert(arm);
      if (arm != side.arm) continue;
      CompareAttempt c;
      c.train_seed = field_of<std::int64_t>(a, "train_seed", source, field);
      c.course_seed = field_of<std::uint64_t>(a, "course_seed", source, field);
      if (!a.contains("result") || !a["result"].is_object())
        throw Error({source, 0, 0, field + "result"}, "missing or not an object");
      const std::string rf = field + "result.";
      c.success = field_of<bool>(a["result"], "success", source, rf);
      c.collisions = field_of<int>(a["result"], "collisions", source, rf);
      c.waypoints_reached = field_of<int>(a["result"], "waypoints_reached", source, rf);
      c.waypoints_total = field_of<int>(a["result"], "waypoints_total", source, rf);
      if (!seen.insert({c.train_seed, c.course_seed}).second)
        throw Error({source, 0, 0, field + "course_seed"},
                    "arm '" + side.arm + "' has training seed " + std::to_string(c.train_seed) + " and course seed " +
                        std::to_string(c.course_seed) + " twice");
      mine.push_back(c);
    }
    if (mine.empty()) {
      std::string list;
      for (const auto& a : arms) list += (list.empty() ? "" : ", ") + a;
      throw Error({source, 0, 0, "attempts"},
                  "no attempt of arm '" + side.arm + "' (its arms: " + (list.empty() ? "none" : list) + ")");
    }
    // Training groups: this directory's distinct training seeds in ascending order.
    std::map<std::int64_t, int> group;
    for (const auto& c : mine) group.emplace(c.train_seed, 0);
    int g = group_base;
    for (auto& [seed, index] : group) index = g++;
    for (auto& c : mine) c.group = group.at(c.train_seed);
    group_base = g;
    out.insert(out.end(), mine.begin(), mine.end());
  }
  return out;
}

CompareResult compare_attempts(std::vector<CompareAttempt> a, std::vector<CompareAttempt> b, int resamples,
                               std::uint64_t seed) {
  CompareResult r;
  r.a = summarise_side(a, seed, resamples);
  r.b = summarise_side(b, seed + 1, resamples);
  std::map<std::pair<int, std::uint64_t>, const CompareAttempt*> by_key;
  for (const auto& x : b) by_key[{x.group, x.course_seed}] = &x;
  std::vector<bool> success_a, success_b;
  std::vector<double> difference;
  std::set<std::pair<int, std::uint64_t>> matched;
  for (const auto& x : a) {
    const auto it = by_key.find({x.group, x.course_seed});
    if (it == by_key.end()) {
      ++r.unpaired_a;
      continue;
    }
    matched.insert(it->first);
    success_a.push_back(x.success);
    success_b.push_back(it->second->success);
    difference.push_back(static_cast<double>(x.collisions) - it->second->collisions);
  }
  r.unpaired_b = static_cast<int>(b.size() - matched.size());
  r.pairs = static_cast<int>(difference.size());
  r.paired = paired_counts(success_a, success_b);
  r.mcnemar_p = mcnemar_exact(r.paired);
  r.collisions_difference = mean(difference);
  r.collisions_difference_interval = bootstrap_mean_interval(difference, seed + 2, resamples);
  r.attempts_a = std::move(a);
  r.attempts_b = std::move(b);
  return r;
}

std::string compare_markdown(const CompareResult& r, const CompareSide& a, const CompareSide& b) {
  std::ostringstream m;
  m << "A: " << side_name(a) << "\n\nB: " << side_name(b) << "\n\n";
  m << "| side | attempts | success (95% Wilson) | collisions per attempt (95% bootstrap) | waypoints reached (mean) |\n";
  m << "| --- | --- | --- | --- | --- |\n";
  m << summary_row("A", r.a) << summary_row("B", r.b);
  m << "\nPaired on (training group, course seed): " << r.pairs << " pairs; successes only A / only B "
    << r.paired.only_a << " / " << r.paired.only_b << ", exact McNemar p = ";
  std::ostringstream p;
  p << std::setprecision(2) << r.mcnemar_p;
  m << p.str() << "; collisions A - B " << signed_fixed(r.collisions_difference, 2) << " ["
    << signed_fixed(r.collisions_difference_interval.lower, 2) << ", "
    << signed_fixed(r.collisions_difference_interval.upper, 2) << "] (paired 95% bootstrap).\n";
  if (r.unpaired_a > 0 || r.unpaired_b > 0)
    m << "\nWithout a partner, left out of the paired figures: " << r.unpaired_a << " attempt(s) of A, " << r.unpaired_b
      << " of B.\n";
  return m.str();
}

}  // namespace mepnav::experiment
