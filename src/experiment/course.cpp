#include "mepnav/experiment/course.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <type_traits>

#include "mepnav/io/csv.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/experiment/shadow.hpp"
#include "mepnav/experiment/statistics.hpp"
#include "mepnav/sim/oracle.hpp"
#include "mepnav/plan/overlay.hpp"
#include "mepnav/sim/map.hpp"
#include "mepnav/sim/simulation.hpp"

namespace mepnav::experiment {

using sim::MapFrame;
using sim::Rect;
using sim::Simulation;
using sim::StepEvents;

std::string to_string(CourseMethod m) {
  switch (m) {
    case CourseMethod::kLearned: return "learned";
    case CourseMethod::kGoalOnly: return "goal-only";
    case CourseMethod::kGeometric: return "geometric";
    case CourseMethod::kOracle: return "oracle";
  }
  return "?";
}

const std::vector<CourseMethod>& all_course_methods() {
  static const std::vector<CourseMethod> all{CourseMethod::kLearned, CourseMethod::kGoalOnly, CourseMethod::kGeometric,
                                             CourseMethod::kOracle};
  return all;
}

std::optional<CourseMethod> parse_course_method(const std::string& name) {
  for (const CourseMethod m : all_course_methods())
    if (to_string(m) == name) return m;
  return std::nullopt;
}

void summarise_oracle_agreement(const std::vector<OracleAgreement>& records, CourseResult& result) {
  // median(): NaN for none, the result's "not measured".
  std::vector<double> all, end, regret, favourite;
  const double end_from = result.time_s - 5.0;
  for (const OracleAgreement& a : records) {
    all.push_back(a.rank_correlation);
    favourite.push_back(a.favourite_tau);
    if (a.t >= end_from) {
      end.push_back(a.rank_correlation);
      regret.push_back(a.favourite_oracle_tau - a.best_oracle_tau);
    }
  }
  result.oracle_rank_correlation = median(all);
  result.oracle_rank_correlation_end = median(end);
  result.oracle_regret_end = median(regret);
  result.oracle_favourite_tau = median(favourite);
  result.contact_favourite_tau.clear();
  result.contact_favourite_oracle_tau.clear();
  // Both times sit on the control grid but come from different sums (the scorer's t - t0, the
  // shadow's clock): 1 microsecond of slack keeps the contact's own step out and the plan exactly
  // 2 s before it in.
  constexpr double kSlackS = 1e-6;
  for (const double c : result.collision_times_s) {
    double tau = -std::numeric_limits<double>::infinity(), oracle_tau = tau;
    bool any = false;
    for (const OracleAgreement& a : records) {
      if (a.t < c - CourseResult::kContactWindowS - kSlackS || a.t >= c - kSlackS) continue;
      any = true;
      tau = std::max(tau, a.favourite_tau);
      oracle_tau = std::max(oracle_tau, a.favourite_oracle_tau);
    }
    if (!any) continue;
    result.contact_favourite_tau.push_back(tau);
    result.contact_favourite_oracle_tau.push_back(oracle_tau);
  }
}

nlohmann::json to_json(const CourseResult& c) {
  nlohmann::json j = {{"method", to_string(c.method)}, {"success", c.success},
                      {"waypoints_reached", c.waypoints_reached}, {"waypoints_total", c.waypoints_total},
                      {"collisions", c.collisions}, {"resets", c.resets}, {"time_s", c.time_s},
                      {"path_length_m", c.path_length_m}, {"end_reason", c.end_reason}, {"seed", c.seed},
                      {"collision_times_s", c.collision_times_s}, {"contact_obstacles", c.contact_obstacles},
                      {"contact_last_drawn_s", c.contact_last_drawn_s}};
  if (std::isfinite(c.oracle_rank_correlation)) j["oracle_rank_correlation"] = c.oracle_rank_correlation;
  if (std::isfinite(c.oracle_rank_correlation_end)) j["oracle_rank_correlation_end"] = c.oracle_rank_correlation_end;
  if (std::isfinite(c.oracle_regret_end)) j["oracle_regret_end"] = c.oracle_regret_end;
  if (std::isfinite(c.oracle_favourite_tau)) j["oracle_favourite_tau"] = c.oracle_favourite_tau;
  if (c.method == CourseMethod::kLearned && std::isfinite(c.oracle_rank_correlation)) {
    j["contact_favourite_tau"] = c.contact_favourite_tau;
    j["contact_favourite_oracle_tau"] = c.contact_favourite_oracle_tau;
  }
  return j;
}

CourseResult course_result_from_json(const nlohmann::json& j, const std::string& source) {
  CourseResult c;
  auto get = [&](const char* key, auto& value) {
    try {
      value = j.at(key).get<std::remove_reference_t<decltype(value)>>();
    } catch (const nlohmann::json::exception&) {
      throw Error({source, 0, 0, key}, "missing or not of the right type in a course result");
    }
  };
  std::string method;
  get("method", method);
  const auto m = parse_course_method(method);
  if (!m) throw Error({source, 0, 0, "method"}, "unknown course method '" + method + "'");
  c.method = *m;
  get("success", c.success);
  get("waypoints_reached", c.waypoints_reached);
  get("waypoints_total", c.waypoints_total);
  get("collisions", c.collisions);
  get("resets", c.resets);
  get("time_s", c.time_s);
  get("path_length_m", c.path_length_m);
  get("end_reason", c.end_reason);
  get("seed", c.seed);
  // Written since session 16; older course results have none (the count above still holds).
  if (j.contains("collision_times_s")) get("collision_times_s", c.collision_times_s);
  // Written since session 30.
  if (j.contains("contact_obstacles")) get("contact_obstacles", c.contact_obstacles);
  if (j.contains("contact_last_drawn_s")) get("contact_last_drawn_s", c.contact_last_drawn_s);
  if (c.contact_obstacles.size() != c.contact_last_drawn_s.size() || c.contact_obstacles.size() > c.collision_times_s.size())
    throw Error({source, 0, 0, "contact_obstacles"},
                "must have as many entries as contact_last_drawn_s, and no more than collision_times_s");
  // The oracle fields are written only when finite (to_json); absent means NaN.
  if (j.contains("oracle_rank_correlation")) get("oracle_rank_correlation", c.oracle_rank_correlation);
  if (j.contains("oracle_rank_correlation_end")) get("oracle_rank_correlation_end", c.oracle_rank_correlation_end);
  if (j.contains("oracle_regret_end")) get("oracle_regret_end", c.oracle_regret_end);
  // Written since session 26 (learned attempts with a shadow log).
  if (j.contains("oracle_favourite_tau")) get("oracle_favourite_tau", c.oracle_favourite_tau);
  if (j.contains("contact_favourite_tau")) get("contact_favourite_tau", c.contact_favourite_tau);
  if (j.contains("contact_favourite_oracle_tau")) get("contact_favourite_oracle_tau", c.contact_favourite_oracle_tau);
  if (c.contact_favourite_tau.size() != c.contact_favourite_oracle_tau.size() ||
      c.contact_favourite_tau.size() > c.collision_times_s.size())
    throw Error({source, 0, 0, "contact_favourite_tau"},
                "must have as many entries as contact_favourite_oracle_tau, and no more than collision_times_s");
  return c;
}

std::unique_ptr<ErrorPredictor> make_course_predictor(CourseMethod method, const std::string& weights,
                                                      const Config& config) {
  switch (method) {
    case CourseMethod::kLearned:
      if (weights.empty() || weights == "none")
        throw Error({"", 0, 0, "--weights"}, "the learned method needs weights (a .safetensors file)");
      return load_error_predictor(weights, config);
    case CourseMethod::kOracle: return std::make_unique<sim::OraclePredictor>(config);
    case CourseMethod::kGoalOnly:
    case CourseMethod::kGeometric: return nullptr;
  }
  return nullptr;
}

// ---------------------------------------------------------------------------------------------
CourseScorer::CourseScorer(std::vector<Eigen::Vector2d> waypoints, const CourseOptions& options)
    : waypoints_(std::move(waypoints)), options_(options) {
  result_.waypoints_total = static_cast<int>(waypoints_.size());
  if (waypoints_.empty()) throw Error("CourseScorer: the course has no waypoints");
}

const Eigen::Vector2d& CourseScorer::current_waypoint() const {
  return waypoints_[static_cast<std::size_t>(std::min<int>(next_, static_cast<int>(waypoints_.size()) - 1))];
}

bool CourseScorer::update(double t, const Eigen::Vector2d& p, bool reset, bool new_collision, double step_distance) {
  if (finished_) return true;
  if (!started_) {
    started_ = true;
    t0_ = t;
  }
  result_.time_s = t - t0_;
  if (std::isfinite(step_distance) && step_distance > 0) result_.path_length_m += step_distance;
  if (new_collision) {
    ++result_.collisions;
    result_.collision_times_s.push_back(t - t0_);
  }
  // Order matters: only the current waypoint can be reached (a later one passed early does not count).
  if ((p - waypoints_[static_cast<std::size_t>(next_)]).norm() <= options_.reach_radius) {
    ++next_;
    result_.waypoints_reached = next_;
    recent_.clear();
    if (next_ == static_cast<int>(waypoints_.size())) {
      result_.success = !reset;
      result_.end_reason = reset ? "stuck" : "completed";
      if (reset) ++result_.resets;
      finished_ = true;
      return true;
    }
  }
  if (reset) {
    ++result_.resets;
    result_.end_reason = "stuck";
    finished_ = true;
    return true;
  }
  // The scorer's own stuck test (scripted trajectories, or a robot that creeps without a reset).
  recent_.emplace_back(t, p);
  while (!recent_.empty() && recent_.front().first < t - options_.stuck_time - 1e-9) recent_.pop_front();
  if (t - t0_ >= options_.stuck_time - 1e-9 && !recent_.empty() && recent_.front().first <= t - options_.stuck_time + 0.5) {
    double moved = 0;
    for (const auto& [tt, q] : recent_) moved = std::max(moved, (q - recent_.front().second).norm());
    if (moved < options_.stuck_distance) {
      result_.end_reason = "stuck";
      finished_ = true;
      return true;
    }
  }
  if (result_.time_s >= options_.time_limit_s) {
    result_.end_reason = "time_limit";
    finished_ = true;
    return true;
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
std::vector<Circle> geometric_obstacles(const World& world, double height, double cell) {
  std::vector<Circle> out;
  for (const auto& o : world.obstacles()) out.push_back({o.center.x(), o.center.y(), o.radius});
  const auto& types = world.types();
  const Rect& b = world.bounds();
  const double r = 0.5 * std::sqrt(2.0) * cell;
  for (double y = b.ymin + 0.5 * cell; y < b.ymax; y += cell)
    for (double x = b.xmin + 0.5 * cell; x < b.xmax; x += cell) {
      const int type = world.terrain_at(x, y);
      if (!types[static_cast<std::size_t>(type)].rigid && types[static_cast<std::size_t>(type)].height > height)
        out.push_back({x, y, r});
    }
  return out;
}

cv::Mat draw_course_map(const World& world, const std::vector<std::vector<Eigen::Vector2d>>& paths,
                        const std::vector<cv::Scalar>& colors, double scale) {
  MapFrame frame;
  cv::Mat map = render_map(world, scale, &frame);
  for (std::size_t i = 0; i < paths.size(); ++i)
    draw_path(map, frame, paths[i], i < colors.size() ? colors[i] : cv::Scalar(255, 0, 0), 2);
  return map;
}

namespace {

// The learned attempt's agreement with the oracle: one CSV row per control step, the summary into
// the result (summarise_oracle_agreement).
void write_agreement(const std::vector<OracleAgreement>& records, CourseResult& result,
                     const std::filesystem::path& csv_path) {
  std::ostringstream csv;
  csv << "t,rank_correlation,median_abs_error,favourite_tau,favourite_oracle_tau,best_oracle_tau\n";
  for (const OracleAgreement& a : records)
    csv << io::format_double(std::round(a.t * 1e6) / 1e6) << "," << io::format_double(a.rank_correlation) << ","
        << io::format_double(a.median_abs_error) << "," << io::format_double(a.favourite_tau) << ","
        << io::format_double(a.favourite_oracle_tau) << "," << io::format_double(a.best_oracle_tau) << "\n";
  io::write_file_atomically(csv_path, csv.str());
  summarise_oracle_agreement(records, result);
}

// Drives the Navigator to the scorer's current waypoint; for the geometric baseline it keeps the
// penalty term's circles culled to those the rollouts can reach (the planner tests every circle for
// every sample and step, so the whole map would cost N H |circles| per step).
class CourseDriver : public sim::Driver {
 public:
  CourseDriver(const Config& config, std::unique_ptr<ErrorPredictor> predictor, const CourseScorer& scorer)
      : navigator_(config, std::move(predictor)),
        scorer_(scorer),
        reach_(config.model.v_max * config.label.horizon * config.model.dt + 2.0) {}
  std::string name() const override { return "course"; }
  void on_image(double t, const cv::Mat& bgr) override { navigator_.push_image(t, bgr); }
  Eigen::Vector2d command(const sim::Observation& obs) override {
    const Eigen::Vector3d& x = obs.odometry;
    if (penalty_) {
      near_.clear();
      for (const Circle& c : all_circles_)
        if (std::hypot(c.x - x(0), c.y - x(1)) < reach_ + c.radius) near_.push_back(c);
      penalty_->set_circles(near_);
    }
    last_ = navigator_.command(obs.t, x, scorer_.current_waypoint());
    planned_ = last_.ok();
    if (!last_.drive()) ++stops_;
    return Eigen::Vector2d(last_.v, last_.omega);
  }
  void on_reset(const sim::Observation&) override { navigator_.reset(); }
  void add_penalty(std::vector<Circle> circles, double robot_radius, double penalty) {
    all_circles_ = std::move(circles);
    penalty_ = navigator_.reward().emplace<ObstaclePenaltyReward>(std::vector<Circle>{}, robot_radius, float(penalty));
  }
  Navigator& navigator() { return navigator_; }
  bool planned() const { return planned_; }
  int stops() const { return stops_; }

 private:
  Navigator navigator_;
  const CourseScorer& scorer_;
  double reach_;  // m, circles farther than this (plus their radius) cannot touch a rollout
  ObstaclePenaltyReward* penalty_ = nullptr;
  std::vector<Circle> all_circles_, near_;
  NavCommand last_;
  bool planned_ = false;
  int stops_ = 0;
};

}  // namespace

CourseResult run_course(const World& world, const Config& config, const CourseRequest& request) {
  namespace fs = std::filesystem;
  const CourseMethod method = request.method;
  if (world.waypoints().empty()) throw Error({world.source(), 0, 0, "waypoints"}, "the world has no course (no waypoints)");
  std::unique_ptr<ErrorPredictor> predictor = make_course_predictor(method, request.weights, config);
  ShadowedPredictor* shadow = nullptr;    // learned: the network with the oracle beside it
  sim::OraclePredictor* oracle = nullptr;  // oracle: the oracle alone
  if (method == CourseMethod::kLearned) {
    auto s = std::make_unique<ShadowedPredictor>(std::move(predictor), config);
    shadow = s.get();
    predictor = std::move(s);
  } else if (method == CourseMethod::kOracle) {
    oracle = static_cast<sim::OraclePredictor*>(predictor.get());
  }
  fs::create_directories(request.out);
  CourseScorer scorer(world.waypoints(), request.options);
  scorer.result().method = method;
  scorer.result().seed = request.seed;
  // Look back (navigator.look_back) is about what the camera showed; the oracle knows the terrain
  // itself, so only the learned method's Navigator looks back (its predictor is built for it).
  Config driving = config;
  if (method != CourseMethod::kLearned) driving.navigator.look_back = 0;
  CourseDriver driver(driving, std::move(predictor), scorer);
  if (method == CourseMethod::kGeometric) {
    const double robot_radius = 0.5 * std::hypot(config.sim.robot_length, config.sim.robot_width);
    driver.add_penalty(geometric_obstacles(world, request.options.geometric_height, request.options.geometric_cell),
                       robot_radius, request.options.geometric_penalty);
  }
  Simulation sim(world, config, request.seed);
  if (oracle) oracle->attach(&sim.robot(), [&sim] { return sim.time(); });
  // When each obstacle was last drawn (for contact_last_drawn_s); the view-limited oracle
  // (sim.oracle_view) learns what each frame showed as it is rendered.
  std::vector<double> last_drawn(world.obstacles().size(), -1.0);
  const bool oracle_watches = oracle && oracle->view() != OracleView::kExact;
  sim.set_frame_observer([&last_drawn, oracle, oracle_watches](double t, const std::vector<int>& drawn) {
    for (const int i : drawn) last_drawn[static_cast<std::size_t>(i)] = t;
    if (oracle_watches) oracle->observe_frame(t, drawn);
  });
  if (shadow) shadow->attach(&sim.robot(), [&sim] { return sim.time(); });
  std::ostringstream notes;
  notes << "course_method: \"" << to_string(method) << "\"\nweights: \"" << (request.weights.empty() ? "none" : request.weights) << "\"\n";
  sim.start_log(request.out / "run", notes.str());

  std::vector<Eigen::Vector2d> path{sim.pose().head<2>()};
  std::vector<int> contact_obstacles;
  std::vector<double> contact_last_drawn;
  double next_picture = 0, next_progress = 10.0;
  int pictures = 0;
  std::size_t steps = 0;
  while (!scorer.finished()) {
    const double d0 = sim.robot().distance_travelled();
    const double t_plan = sim.time();
    const StepEvents ev = sim.step(driver);
    ++steps;
    const std::size_t contacts_before = scorer.result().collision_times_s.size();
    scorer.update(sim.time(), sim.pose().head<2>(), ev.reset, ev.new_collision, sim.robot().distance_travelled() - d0);
    if (scorer.result().collision_times_s.size() > contacts_before) {
      // The contact the scorer counted: which obstacle, and when a frame last drew it (the robot
      // stops just clear of it, so the box is inflated by the contact's 5 cm hysteresis).
      const int hit = world.box_hits_obstacle(sim.pose(), config.sim.robot_length, config.sim.robot_width, 0.05);
      const double drawn = hit >= 0 ? last_drawn[static_cast<std::size_t>(hit)] : -1.0;
      contact_obstacles.push_back(hit);
      contact_last_drawn.push_back(drawn >= 0 ? t_plan - drawn : -1.0);
    }
    path.push_back(sim.pose().head<2>());
    if (request.options.picture_every_s > 0 && t_plan >= next_picture && driver.planned()) {
      const cv::Mat pic = draw_plan_picture(sim.last_image(), sim.renderer().camera(), driver.navigator().planner(),
                                            sim.odometry(), scorer.current_waypoint(), 240);
      char name[32];
      std::snprintf(name, sizeof name, "plan_%03d.png", pictures++);
      io::write_image_atomically(request.out / name, pic);
      next_picture = t_plan + request.options.picture_every_s;
    }
    if (request.progress && sim.time() >= next_progress) {
      request.progress(scorer.result(), sim.time());
      next_progress += 10.0;
    }
  }
  sim::RunSummary summary;
  summary.driver = "course-" + to_string(method);
  summary.minutes = sim.time() / 60.0;
  summary.collisions = sim.robot().collisions();
  summary.resets = sim.robot().resets();
  summary.boundary_contacts = sim.robot().boundary_contacts();
  summary.goals_reached = scorer.result().waypoints_reached;
  summary.goals_given = scorer.result().waypoints_total;
  summary.planner_stops = driver.stops();
  summary.steps = steps;
  summary.distance_m = sim.robot().distance_travelled();
  sim.finish_log(summary);

  CourseResult result = scorer.result();
  result.path = path;
  result.contact_obstacles = contact_obstacles;
  result.contact_last_drawn_s = contact_last_drawn;
  if (shadow) write_agreement(shadow->records(), result, request.out / "oracle_agreement.csv");
  const cv::Mat map = draw_course_map(world, {path}, {cv::Scalar(200, 40, 0)});
  io::write_image_atomically(request.out / "course.png", map);
  // The trajectory as CSV too (t is not needed for plots; one row per control step).
  std::ostringstream csv;
  csv << "x,y\n";
  for (const auto& p : path) csv << io::format_double(p.x()) << "," << io::format_double(p.y()) << "\n";
  io::write_file_atomically(request.out / "trajectory.csv", csv.str());
  io::write_file_atomically(request.out / "course.json", to_json(result).dump() + "\n");
  return result;
}

}  // namespace mepnav::experiment
