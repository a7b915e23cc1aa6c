// Running and scoring a waypoint course (paper, "Experiments": the five-waypoint course through
// grassland, most of it in an area training never saw; issue 7 section 1.3-1.4).
//
// Scoring rules (CourseScorer), checked once per control step on the TRUE (realized) position:
//   - the waypoints are visited in order: only the current one counts; passing within the reach
//     radius of a later waypoint before its turn does not count (nor later);
//   - success = every waypoint reached, in order, within the time limit and without being stuck;
//   - stuck = the simulator's stuck reset fired (the paper's "human reset") or, for trajectories
//     without resets, the robot moved less than stuck_distance in the last stuck_time seconds while
//     waypoints remain; stuck ends the course as a failure;
//   - time limit: time_limit_s after the first update ends the course as a failure.
// Collisions (new contacts with rigid obstacles) are counted but do not end the course: the paper
// counts them separately from success.
//
// Methods (CourseMethod, run_course; make_course_predictor is the one factory):
//   learned   : the Navigator with the network (paper Eq. 6: goal + traversability);
//   goal-only : the Navigator without a predictor (goal reward only);
//   geometric : goal reward + ObstaclePenaltyReward built from the TRUE world, where everything taller
//               than geometric_height (0.3 m) is an obstacle: rigid obstacles and tall grass alike, the
//               way a geometric (height) map sees them;
//   oracle    : the learned method's planner and reward with the simulator's own noise-free tau
//               (sim/oracle.hpp): the upper bound of the approach, no weights needed.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>
#include <opencv2/core/mat.hpp>

#include "mepnav/config.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/plan/rewards.hpp"
#include "mepnav/sim/world.hpp"

namespace mepnav::experiment {

using sim::World;

enum class CourseMethod { kLearned, kGoalOnly, kGeometric, kOracle };
/// "learned", "goal-only", "geometric", "oracle" (the names of the CLI and of the outputs).
std::string to_string(CourseMethod m);
/// The method named `name`, or nullopt for an unknown name.
std::optional<CourseMethod> parse_course_method(const std::string& name);
/// Every method, in the order above.
const std::vector<CourseMethod>& all_course_methods();

/// The result of one course attempt (DIR/course.json).
struct CourseResult {
  CourseMethod method = CourseMethod::kLearned;
  bool success = false;        ///< all waypoints in order within the time limit, not stuck
  int waypoints_reached = 0;   ///< in order
  int waypoints_total = 0;
  int collisions = 0;          ///< new contacts with rigid obstacles
  /// s from the start, one per counted contact (the step that began it), so that a contact can be
  /// matched with the shadow oracle's log (oracle_agreement.csv, whose t is simulation time: the
  /// same clock plus the start's time, 0 in the simulator). Empty in files written before session 16.
  std::vector<double> collision_times_s;
  int resets = 0;              ///< stuck resets (the first one ends the course)
  double time_s = 0;           ///< from the start to the end of the attempt (success, failure or limit)
  double path_length_m = 0;    ///< realized path length
  std::string end_reason;      ///< "completed", "stuck", "time_limit"
  std::uint64_t seed = 0;
  /// learned method only (NaN otherwise): how the network's tau~ agreed with the oracle's over the
  /// planner's candidates (ShadowedPredictor, DIR/oracle_agreement.csv), medians over control steps:
  double oracle_rank_correlation = std::numeric_limits<double>::quiet_NaN();      ///< Spearman, all steps
  double oracle_rank_correlation_end = std::numeric_limits<double>::quiet_NaN();  ///< Spearman, last 5 s
  /// m, oracle tau of the network's favourite candidate minus the best oracle tau, last 5 s
  double oracle_regret_end = std::numeric_limits<double>::quiet_NaN();
  /// m, the network's tau~ of its favourite candidate (the one it rates lowest), median over steps
  double oracle_favourite_tau = std::numeric_limits<double>::quiet_NaN();
  /// Before each contact (learned method only; empty otherwise, and in files written before
  /// session 26): for every entry c of collision_times_s with shadow-oracle records at
  /// t in [c - kContactWindowS, c) (1 us of slack at both ends for the clocks' rounding), the
  /// largest tau~ the network gave its favourite over those steps, and the largest oracle tau of
  /// those favourites (m; one entry per such contact, in order). c is
  /// the plan time of the step that began the contact (collision_times_s counts from the first
  /// update, one control step after the clock's start), so the window holds the plans that led
  /// into it. The question they answer: was the planner told about the shrub it touched?
  std::vector<double> contact_favourite_tau, contact_favourite_oracle_tau;
  static constexpr double kContactWindowS = 2.0;
  /// Per entry of collision_times_s (every method; empty in files written before session 30): the
  /// touched obstacle (index into World::obstacles(), the one within 5 cm of the robot's box after
  /// the step that began the contact; -1 if none is) and how long before that step's plan a camera
  /// frame last drew it (s, Renderer::drawn_obstacles; -1 = no frame of the attempt drew it). The
  /// question they answer: could the camera have shown what the robot touched?
  std::vector<int> contact_obstacles;
  std::vector<double> contact_last_drawn_s;
  /// A contact whose obstacle was drawn at most this long before it counts as "in the image
  /// history" (the history's span, 1 s, plus navigator.max_image_age, 0.5 s).
  static constexpr double kShownRecentlyS = 1.5;
  /// The realized (true) position after every control step, the start first (world frame). Not
  /// serialised; run_course also writes it as DIR/trajectory.csv.
  std::vector<Eigen::Vector2d> path;
};
struct OracleAgreement;  // experiment/shadow.hpp

/// The shadow oracle's log of a learned attempt summarised into `result` (pure): the medians
/// oracle_rank_correlation (all steps), oracle_rank_correlation_end and oracle_regret_end (steps at
/// t >= result.time_s - 5 s), oracle_favourite_tau (all steps), and the contact_favourite_* entries
/// from result.collision_times_s (see there). No records: NaN medians and no contact entries.
void summarise_oracle_agreement(const std::vector<OracleAgreement>& records, CourseResult& result);

/// The one serialisation of a CourseResult (course.json, results.json, evaluation.json): every field
/// above but the path, values unrounded, the oracle fields only when finite.
nlohmann::json to_json(const CourseResult& r);
/// Its inverse (experiment --resume reads results.json back): the path stays empty. Throws
/// mepnav::Error naming `source` and the field for a missing or mistyped field or an unknown method.
CourseResult course_result_from_json(const nlohmann::json& j, const std::string& source);

struct CourseOptions {
  double reach_radius = 1.0;    ///< m, a waypoint is reached within this distance (true position)
  double time_limit_s = 600.0;  ///< s, the attempt fails after this long
  double stuck_time = 20.0;     ///< s, scorer's own stuck test: moved less than stuck_distance ...
  double stuck_distance = 0.3;  ///< m, ... in the last stuck_time seconds
  double geometric_height = 0.3;  ///< m, geometric baseline: taller than this is an obstacle
  double geometric_cell = 0.5;    ///< m, grid on which tall terrain patches become penalty circles
  double geometric_penalty = -10.0;  ///< added to a sample whose rollout touches an obstacle
  double picture_every_s = 20.0;  ///< s, a camera frame with the plan overlaid this often (0 = none)
};

/// Pure scoring of a trajectory against a course (the rules in the file comment).
class CourseScorer {
 public:
  /// waypoints in the world frame, in order.
  CourseScorer(std::vector<Eigen::Vector2d> waypoints, const CourseOptions& options);

  /// One control step: time (s), true position, whether the simulator reset the robot in this step,
  /// whether a new collision began, and the distance moved in this step (m). Returns true when the
  /// course has ended (then further updates are ignored).
  bool update(double t, const Eigen::Vector2d& position, bool reset, bool new_collision, double step_distance);

  bool finished() const { return finished_; }
  /// The waypoint being driven to (the last one once finished successfully).
  const Eigen::Vector2d& current_waypoint() const;
  int next_index() const { return next_; }
  const CourseResult& result() const { return result_; }
  CourseResult& result() { return result_; }

 private:
  std::vector<Eigen::Vector2d> waypoints_;
  CourseOptions options_;
  CourseResult result_;
  int next_ = 0;
  bool started_ = false, finished_ = false;
  double t0_ = 0;
  std::deque<std::pair<double, Eigen::Vector2d>> recent_;  // positions within the stuck window
};

/// The penalty circles of the geometric baseline: every rigid obstacle (inflated by nothing: the
/// reward adds the robot radius) plus one circle per cell of `cell` metres whose terrain is taller
/// than `height` (circle radius = half the cell diagonal).
std::vector<Circle> geometric_obstacles(const World& world, double height, double cell);

/// What run_course needs besides the world.
struct CourseRequest {
  CourseMethod method = CourseMethod::kLearned;
  std::string weights;             ///< learned: weights.safetensors (required); others: ignored
  std::filesystem::path out;       ///< output directory: course.json, run/ (run log), course.png, plan_*.png
  std::uint64_t seed = 0;
  CourseOptions options;
  /// Optional progress (called about every simulated 10 s) with the scorer's result so far.
  std::function<void(const CourseResult&, double t)> progress;
};

/// Drives the course once from the world's start and writes into request.out:
///   course.json  (CourseResult), run/ (the run log, labelable like any other),
///   course.png   (top-down: world, regions, waypoints, trajectory), plan_NNN.png (camera frames with
///   sampled (red) and chosen (blue) trajectories). Throws mepnav::Error for a learned method without
///   weights, a world without waypoints.
CourseResult run_course(const World& world, const Config& config, const CourseRequest& request);

/// The predictor a method plans with: learned = the network of `weights`, oracle = the simulator's
/// exact tau (sim::OraclePredictor, attached to the robot by run_course), goal-only and geometric = none
/// (goal reward alone; geometric adds its penalty term). Throws mepnav::Error for a learned method
/// without weights or weights that do not load.
std::unique_ptr<ErrorPredictor> make_course_predictor(CourseMethod method, const std::string& weights,
                                                      const Config& config);

/// Draws a top-down picture of the world with its regions and waypoints and the given trajectories
/// (world points; one colour each, BGR), like the paper's Fig. 7.
cv::Mat draw_course_map(const World& world, const std::vector<std::vector<Eigen::Vector2d>>& paths,
                        const std::vector<cv::Scalar>& colors, double scale = 12.0);

}  // namespace mepnav::experiment
