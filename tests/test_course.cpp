// Course scoring on scripted trajectories (issue 7 section 2), the geometric baseline's obstacle
// map, and one short simulated attempt through run_course and the CLI.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/experiment/course.hpp"
#include "mepnav/experiment/shadow.hpp"
#include "mepnav/sim/world.hpp"
#include "test_support.hpp"

namespace {

using mepnav::experiment::CourseOptions;
using mepnav::experiment::CourseScorer;
using Eigen::Vector2d;

constexpr double kDt = 0.1;

// Drives the scorer along straight lines at speed v through the given points; returns the time.
double drive(CourseScorer& s, double t, Vector2d& p, const Vector2d& to, double v = 0.8) {
  while (!s.finished() && (to - p).norm() > 1e-9) {
    const Vector2d d = to - p;
    const double step = std::min(v * kDt, d.norm());
    p += d.normalized() * step;
    t += kDt;
    s.update(t, p, false, false, step);
  }
  return t;
}

TEST(CourseScorer, WaypointsInOrderSucceed) {
  CourseOptions o;
  o.reach_radius = 1.0;
  CourseScorer s({{5, 0}, {10, 0}}, o);
  Vector2d p(0, 0);
  s.update(0.0, p, false, false, 0.0);
  drive(s, 0.0, p, {12, 0});
  ASSERT_TRUE(s.finished());
  const auto& r = s.result();
  EXPECT_TRUE(r.success);
  EXPECT_EQ(r.end_reason, "completed");
  EXPECT_EQ(r.waypoints_reached, 2);
  EXPECT_EQ(r.waypoints_total, 2);
  // Reached at x = 9 (reach radius 1): 9 m at 0.8 m/s.
  EXPECT_NEAR(r.time_s, 9.0 / 0.8, 0.11);
  EXPECT_NEAR(r.path_length_m, 9.0, 0.09);
  EXPECT_EQ(r.collisions, 0);
}

TEST(CourseScorer, OutOfOrderDoesNotCount) {
  CourseOptions o;
  o.time_limit_s = 1000;
  CourseScorer s({{0, 10}, {5, 0}}, o);
  Vector2d p(0, 0);
  double t = 0;
  s.update(t, p, false, false, 0.0);
  t = drive(s, t, p, {5, 0});  // through waypoint 2 first: not counted
  EXPECT_EQ(s.result().waypoints_reached, 0);
  EXPECT_FALSE(s.finished());
  EXPECT_EQ(s.current_waypoint(), Vector2d(0, 10));
  t = drive(s, t, p, {0, 10});
  EXPECT_EQ(s.result().waypoints_reached, 1);
  EXPECT_FALSE(s.finished());
  t = drive(s, t, p, {5, 0});  // now in order
  EXPECT_TRUE(s.finished());
  EXPECT_TRUE(s.result().success);
  EXPECT_EQ(s.result().waypoints_reached, 2);
}

TEST(CourseScorer, NeverRevisitingFailsAtTheTimeLimit) {
  CourseOptions o;
  o.time_limit_s = 60;
  CourseScorer s({{0, 10}, {5, 0}}, o);
  Vector2d p(0, 0);
  double t = 0;
  s.update(t, p, false, false, 0.0);
  t = drive(s, t, p, {5, 0});
  t = drive(s, t, p, {0, 10});
  // Circle around, away from waypoint 2, moving (so not stuck), until the limit.
  const Vector2d c(-10, 10);
  double a = 0;
  while (!s.finished()) {
    a += 0.05;
    const Vector2d q = c + 3.0 * Vector2d(std::cos(a), std::sin(a));
    t += kDt;
    s.update(t, q, false, false, (q - p).norm());
    p = q;
  }
  EXPECT_FALSE(s.result().success);
  EXPECT_EQ(s.result().end_reason, "time_limit");
  EXPECT_EQ(s.result().waypoints_reached, 1);
  EXPECT_NEAR(s.result().time_s, 60.0, 0.11);
}

TEST(CourseScorer, StandingStillIsStuck) {
  CourseOptions o;
  o.stuck_time = 20;
  o.stuck_distance = 0.3;
  CourseScorer s({{5, 0}, {10, 0}}, o);
  Vector2d p(0, 0);
  double t = 0;
  s.update(t, p, false, false, 0.0);
  t = drive(s, t, p, {5, 0});  // waypoint 1
  ASSERT_EQ(s.result().waypoints_reached, 1);
  const double t_stop = t;
  // Jitter in place (less than stuck_distance).
  int k = 0;
  while (!s.finished() && t < t_stop + 100) {
    t += kDt;
    const Vector2d q = p + Vector2d(0.05 * ((k++ % 2) ? 1 : -1), 0);
    s.update(t, q, false, false, 0.05);
  }
  ASSERT_TRUE(s.finished());
  EXPECT_FALSE(s.result().success);
  EXPECT_EQ(s.result().end_reason, "stuck");
  EXPECT_EQ(s.result().waypoints_reached, 1);
  // Stuck = moved less than 0.3 m over the last 20 s: the window may begin in the last 0.3 m of the
  // approach (0.375 s at 0.8 m/s), so it fires between 19.6 and 20 s after the stop.
  EXPECT_GE(t - t_stop, 20.0 - 0.3 / 0.8 - 0.11);
  EXPECT_LE(t - t_stop, 20.0 + 0.11);
}

TEST(CourseScorer, ResetMeansFailureAndCollisionsAreCounted) {
  CourseScorer s({{5, 0}, {10, 0}}, CourseOptions{});
  Vector2d p(0, 0);
  s.update(0.0, p, false, false, 0.0);
  s.update(0.1, {0.05, 0}, false, true, 0.05);
  s.update(0.2, {0.05, 0}, false, false, 0.0);
  s.update(0.3, {0.06, 0}, false, true, 0.01);  // a second contact
  EXPECT_FALSE(s.finished());
  EXPECT_EQ(s.result().collisions, 2);
  EXPECT_EQ(s.result().collision_times_s, (std::vector<double>{0.1, 0.3}));
  EXPECT_TRUE(s.update(0.4, {2.0, 1.0}, true, false, 0.0));
  EXPECT_FALSE(s.result().success);
  EXPECT_EQ(s.result().end_reason, "stuck");
  EXPECT_EQ(s.result().resets, 1);
  // Further updates are ignored, even one that reaches a waypoint.
  EXPECT_TRUE(s.update(0.5, {5, 0}, false, false, 3.0));
  EXPECT_EQ(s.result().waypoints_reached, 0);
  EXPECT_NEAR(s.result().path_length_m, 0.06, 1e-12);
}

TEST(CourseScorer, JsonHasEveryField) {
  CourseScorer s({{1, 0}}, CourseOptions{});
  s.result().method = mepnav::experiment::CourseMethod::kGoalOnly;
  s.update(0.0, {0, 0}, false, false, 0);
  s.update(0.1, {0.5, 0}, false, false, 0.5);
  const auto j = to_json(s.result());
  for (const char* k : {"method", "success", "waypoints_reached", "waypoints_total", "collisions", "resets", "time_s",
                        "path_length_m"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_EQ(j["method"], "goal-only");
  EXPECT_EQ(j["success"], true);
  EXPECT_EQ(j["waypoints_total"], 1);
  EXPECT_TRUE(j["collision_times_s"].is_array());
  // Contact times survive the round trip; a result written before they existed reads as none.
  s.result().collision_times_s = {1.5, 42.25};
  const auto back = mepnav::experiment::course_result_from_json(to_json(s.result()), "course.json");
  EXPECT_EQ(back.collision_times_s, (std::vector<double>{1.5, 42.25}));
  auto old = to_json(s.result());
  old.erase("collision_times_s");
  EXPECT_TRUE(mepnav::experiment::course_result_from_json(old, "course.json").collision_times_s.empty());
  old["collision_times_s"] = "soon";
  EXPECT_THROW(mepnav::experiment::course_result_from_json(old, "course.json"), mepnav::Error);
  // The touched obstacles and when they were last drawn: round trip, absent in older files, and
  // refused when the two lists disagree or outnumber the contacts.
  s.result().contact_obstacles = {3, -1};
  s.result().contact_last_drawn_s = {0.4, -1.0};
  const auto with = mepnav::experiment::course_result_from_json(to_json(s.result()), "course.json");
  EXPECT_EQ(with.contact_obstacles, (std::vector<int>{3, -1}));
  EXPECT_EQ(with.contact_last_drawn_s, (std::vector<double>{0.4, -1.0}));
  auto older = to_json(s.result());
  older.erase("contact_obstacles");
  older.erase("contact_last_drawn_s");
  EXPECT_TRUE(mepnav::experiment::course_result_from_json(older, "course.json").contact_obstacles.empty());
  auto bad = to_json(s.result());
  bad["contact_last_drawn_s"] = std::vector<double>{0.4};
  EXPECT_THROW(mepnav::experiment::course_result_from_json(bad, "course.json"), mepnav::Error);
  bad = to_json(s.result());
  bad["contact_obstacles"] = std::vector<int>{1, 2, 3};
  bad["contact_last_drawn_s"] = std::vector<double>{1, 2, 3};
  EXPECT_THROW(mepnav::experiment::course_result_from_json(bad, "course.json"), mepnav::Error);
}

// The shadow oracle's summary (docs/experiment.md, "Shadow oracle"): medians over steps, and per
// contact the largest favourite tau~ and exact tau over the plans in [c - 2 s, c).
TEST(OracleAgreementSummary, ContactWindowsAndMediansByHand) {
  using mepnav::experiment::OracleAgreement;
  std::vector<OracleAgreement> records;
  // t, rank, median |error|, favourite tau~, its exact tau, best exact tau
  for (const auto& r : std::vector<std::array<double, 6>>{{0.0, 0.2, 0.1, 0.05, 0.01, 0.0},
                                                          {1.0 - 2e-15, 0.4, 0.1, 0.30, 0.90, 0.1},
                                                          {2.8, 0.6, 0.1, 0.10, 1.40, 0.2},
                                                          {3.0, 0.8, 0.1, 0.90, 0.20, 0.0},   // the contact's own step
                                                          {9.0, 0.5, 0.1, 0.20, 0.30, 0.1}})
    records.push_back({r[0], r[1], r[2], r[3], r[4], r[5]});
  mepnav::experiment::CourseResult result;
  result.time_s = 10.0;
  // Contact at 3.0: window [1.0, 3.0) holds t = 1.0 and 2.8. Contact at 0.0: nothing before it.
  // Contact at 9.5: t = 9.0 only.
  // The contact at 3.0 as the scorer's sums give it (its own step's t = 3.0 must stay out).
  result.collision_times_s = {0.0, 3.0 + 4e-15, 9.5};
  mepnav::experiment::summarise_oracle_agreement(records, result);
  EXPECT_EQ(result.contact_favourite_tau, (std::vector<double>{0.30, 0.20}));
  EXPECT_EQ(result.contact_favourite_oracle_tau, (std::vector<double>{1.40, 0.30}));
  EXPECT_DOUBLE_EQ(result.oracle_rank_correlation, 0.5);     // median of 0.2 0.4 0.5 0.6 0.8
  EXPECT_DOUBLE_EQ(result.oracle_favourite_tau, 0.20);       // median of 0.05 0.1 0.2 0.3 0.9
  EXPECT_DOUBLE_EQ(result.oracle_rank_correlation_end, 0.5); // t >= 5: the step at 9.0 only
  EXPECT_DOUBLE_EQ(result.oracle_regret_end, 0.2);
  // They survive course.json; a learned result without them (before session 26) reads as none,
  // and lists of different lengths are named.
  result.method = mepnav::experiment::CourseMethod::kLearned;
  const auto j = to_json(result);
  const auto back = mepnav::experiment::course_result_from_json(j, "course.json");
  EXPECT_EQ(back.contact_favourite_tau, result.contact_favourite_tau);
  EXPECT_EQ(back.contact_favourite_oracle_tau, result.contact_favourite_oracle_tau);
  EXPECT_DOUBLE_EQ(back.oracle_favourite_tau, 0.20);
  auto old = j;
  old.erase("contact_favourite_tau");
  old.erase("contact_favourite_oracle_tau");
  old.erase("oracle_favourite_tau");
  EXPECT_TRUE(mepnav::experiment::course_result_from_json(old, "course.json").contact_favourite_tau.empty());
  auto bad = j;
  bad["contact_favourite_oracle_tau"] = std::vector<double>{1.0};
  EXPECT_CONTAINS(mepnav::test::error_of([&] { mepnav::experiment::course_result_from_json(bad, "course.json"); }),
                  "contact_favourite_tau");
  // No records: NaN medians, no contact entries.
  mepnav::experiment::summarise_oracle_agreement({}, result);
  EXPECT_TRUE(std::isnan(result.oracle_rank_correlation));
  EXPECT_TRUE(result.contact_favourite_tau.empty());
}

TEST(CourseScorer, EmptyCourseIsAnError) { EXPECT_THROW(CourseScorer({}, CourseOptions{}), mepnav::Error); }

TEST(GeometricObstacles, RigidObstaclesAndTallGrassOnly) {
  const auto world = mepnav::sim::World::load((mepnav::test::source_dir() / "worlds/tiny.yaml").string());
  const auto circles = mepnav::experiment::geometric_obstacles(world, 0.3, 0.5);
  ASSERT_GE(circles.size(), world.obstacles().size());
  // The first ones are the obstacles themselves.
  for (std::size_t i = 0; i < world.obstacles().size(); ++i) {
    EXPECT_DOUBLE_EQ(circles[i].x, world.obstacles()[i].center.x());
    EXPECT_DOUBLE_EQ(circles[i].radius, world.obstacles()[i].radius);
  }
  // The rest cover the tall-grass circle (centre (4, 3), r 1.8) and nothing else (mud is low).
  const std::size_t grass = circles.size() - world.obstacles().size();
  const double expected = M_PI * 1.8 * 1.8 / 0.25;
  EXPECT_NEAR(double(grass), expected, 0.25 * expected);
  for (std::size_t i = world.obstacles().size(); i < circles.size(); ++i)
    EXPECT_LT(std::hypot(circles[i].x - 4.0, circles[i].y - 3.0), 1.8 + 0.3);
  // With a threshold above the grass height only the obstacles remain.
  EXPECT_EQ(mepnav::experiment::geometric_obstacles(world, 1.0, 0.5).size(), world.obstacles().size());
}

// A short attempt's request and a configuration with a 32 x 24 camera (cheap frames).
mepnav::Config small_camera_config() {
  mepnav::Config config;
  config.camera.image_width = 32;
  config.camera.image_height = 24;
  return config;
}
mepnav::experiment::CourseRequest short_request(mepnav::experiment::CourseMethod method, const std::filesystem::path& out,
                                                double time_limit_s, double picture_every_s) {
  mepnav::experiment::CourseRequest req;
  req.method = method;
  req.out = out;
  req.options.time_limit_s = time_limit_s;
  req.options.picture_every_s = picture_every_s;
  return req;
}

TEST(RunCourse, GoalOnlyOnTheTinyWorldWritesEverything) {
  mepnav::test::TempDir tmp;
  const auto world = mepnav::sim::World::load((mepnav::test::source_dir() / "worlds/tiny.yaml").string());
  const auto req = short_request(mepnav::experiment::CourseMethod::kGoalOnly, tmp / "c", 40, 5);
  const auto r = mepnav::experiment::run_course(world, small_camera_config(), req);
  EXPECT_EQ(r.waypoints_total, 2);
  EXPECT_LE(r.time_s, 40.0 + 1e-6);
  EXPECT_GT(r.path_length_m, 0.5);
  // Goal-only on open ground reaches the first waypoint (3 m straight ahead) at least.
  EXPECT_GE(r.waypoints_reached, 1);
  for (const char* f : {"course.json", "course.png", "trajectory.csv", "run/run.yaml", "run/odometry.csv", "plan_000.png"})
    EXPECT_TRUE(std::filesystem::exists(tmp / "c" / f)) << f;
  std::ifstream in(tmp / "c" / "course.json");
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["waypoints_reached"], r.waypoints_reached);
  EXPECT_EQ(j["success"], r.success);
}

// The view-limited oracle arms (sim.oracle_view) drive through run_course like the exact one: the
// frame observer and the clock are wired for the whole attempt (open ground to the first waypoint).
TEST(RunCourse, ViewLimitedOraclesDriveTheTinyWorld) {
  const auto world = mepnav::sim::World::load((mepnav::test::source_dir() / "worlds/tiny.yaml").string());
  for (const auto view : {mepnav::OracleView::kFrames, mepnav::OracleView::kSeen}) {
    mepnav::test::TempDir tmp;
    mepnav::Config config = small_camera_config();
    config.sim.oracle_view = view;
    const auto req = short_request(mepnav::experiment::CourseMethod::kOracle, tmp / "c", 20, 0);
    const auto r = mepnav::experiment::run_course(world, config, req);
    EXPECT_GE(r.waypoints_reached, 1) << mepnav::to_string(view);
    EXPECT_TRUE(std::filesystem::exists(tmp / "c" / "course.json"));
  }
}

// A contact's record names the obstacle touched and when a frame last drew it: goal-only drives
// straight into a shrub on the line to the waypoint, which the camera shows all the way.
TEST(RunCourse, AContactRecordsTheObstacleAndWhenTheCameraLastDrewIt) {
  mepnav::test::TempDir tmp;
  const auto world = mepnav::sim::World::parse(
      "bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\n"
      "obstacles:\n  - {type: rock, center: [-5, 5], radius: 0.3}\n  - {type: shrub, center: [3, 0], radius: 0.6, height: 1.0}\n"
      "waypoints: [[6, 0]]\n",
      "line.yaml");
  const auto req = short_request(mepnav::experiment::CourseMethod::kGoalOnly, tmp / "c", 15, 0);
  const auto r = mepnav::experiment::run_course(world, small_camera_config(), req);
  ASSERT_GE(r.collisions, 1);
  ASSERT_EQ(r.contact_obstacles.size(), r.collision_times_s.size());
  EXPECT_EQ(r.contact_obstacles[0], 1);
  EXPECT_GE(r.contact_last_drawn_s[0], 0.0);
  EXPECT_LE(r.contact_last_drawn_s[0], 0.2);  // the camera (10 Hz) draws the shrub up to the contact
}

TEST(RunCourse, BadRequests) {
  mepnav::test::TempDir tmp;
  const auto world = mepnav::sim::World::load((mepnav::test::source_dir() / "worlds/tiny.yaml").string());
  mepnav::Config config;
  mepnav::experiment::CourseRequest req;
  req.out = tmp / "c";
  req.method = mepnav::experiment::CourseMethod::kLearned;  // without weights
  EXPECT_THROW(mepnav::experiment::run_course(world, config, req), mepnav::Error);
}

TEST(CourseMethod, NamesRoundTripAndUnknownNamesAreRefused) {
  using mepnav::experiment::CourseMethod;
  for (const CourseMethod m : mepnav::experiment::all_course_methods())
    EXPECT_EQ(mepnav::experiment::parse_course_method(to_string(m)), m);
  EXPECT_EQ(to_string(CourseMethod::kGoalOnly), "goal-only");
  EXPECT_FALSE(mepnav::experiment::parse_course_method("teleport").has_value());
}

TEST(CourseCli, GeometricAndErrors) {
  mepnav::test::TempDir tmp;
  const std::string exe = (mepnav::test::tools_dir() / "mepnav-sim").string();
  const std::string world = (mepnav::test::source_dir() / "worlds/tiny.yaml").string();
  std::string out;
  ASSERT_EQ(mepnav::test::run_command(exe + " course --world " + world + " --method geometric --out " +
                                          (tmp / "g").string() + " --time-limit 20",
                                      &out),
            0)
      << out;
  EXPECT_NE(out.find("\"method\":\"geometric\""), std::string::npos) << out;
  EXPECT_TRUE(std::filesystem::exists(tmp / "g" / "course.json"));
  EXPECT_NE(mepnav::test::run_command(exe + " course --world " + world + " --method learned --weights none --out " +
                                          (tmp / "l").string(),
                                      &out),
            0);
  EXPECT_NE(out.find("--weights"), std::string::npos) << out;
}

}  // namespace
