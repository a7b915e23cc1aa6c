// Navigator: every stop reason, the image-history selection, and avoidance of a region that a stub
// predictor reports as high model error.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <stdexcept>

#include "mepnav/error.hpp"
#include "mepnav/model/dubins.hpp"
#include "mepnav/plan/navigator.hpp"

namespace mepnav {
namespace {

cv::Mat frame(int value = 100) { return cv::Mat(24, 32, CV_8UC3, cv::Scalar(value, value, value)); }

/// Records what it is given; behaviour switchable per test.
class StubPredictor : public ErrorPredictor {
 public:
  enum class Mode { kZero, kThrowOnHistory, kThrowOnPredict, kNaN };
  explicit StubPredictor(Mode mode = Mode::kZero) : mode_(mode) {}
  int horizon() const override { return 20; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>& frames) override {
    if (mode_ == Mode::kThrowOnHistory) throw std::runtime_error("camera branch exploded");
    frames_seen = frames;
  }
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
    if (mode_ == Mode::kThrowOnPredict) throw std::runtime_error("sequence branch exploded");
    tau.setConstant(v.rows(), mode_ == Mode::kNaN ? std::nanf("") : 0.0f);
    ++predictions;
  }
  std::vector<cv::Mat> frames_seen;
  int predictions = 0;

 private:
  Mode mode_;
};

Navigator make(StubPredictor::Mode mode, StubPredictor** raw = nullptr) {
  auto p = std::make_unique<StubPredictor>(mode);
  if (raw) *raw = p.get();
  return Navigator(Config{}, std::move(p));
}

/// Pushes frames at 10 Hz over [t0, t1], each filled with its index so that tests can tell them apart.
void push_frames(Navigator& nav, double t0, double t1) {
  int k = 0;
  for (double t = t0; t <= t1 + 1e-9; t += 0.1) nav.push_image(t, frame(k++ % 256));
}

TEST(Navigator, InvalidStateOrGoalStops) {
  Navigator nav(Config{}, nullptr);
  const double nan = std::nan(""), inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(nav.command(0, {nan, 0, 0}, {5, 0}).status, NavStatus::kInvalidState);
  EXPECT_EQ(nav.command(0, {0, inf, 0}, {5, 0}).status, NavStatus::kInvalidState);
  EXPECT_EQ(nav.command(0, {0, 0, nan}, {5, 0}).status, NavStatus::kInvalidState);
  EXPECT_EQ(nav.command(nan, {0, 0, 0}, {5, 0}).status, NavStatus::kInvalidState);
  const NavCommand c = nav.command(0, {0, 0, 0}, {nan, 0});
  EXPECT_EQ(c.status, NavStatus::kInvalidGoal);
  EXPECT_EQ(c.v, 0.0);
  EXPECT_EQ(c.omega, 0.0);
  EXPECT_FALSE(c.message.empty());
  EXPECT_EQ(to_string(c.status), "invalid_goal");
}

TEST(Navigator, GoalReachedStopsAndGoalOnlyNeedsNoImages) {
  Config cfg;
  cfg.navigator.goal_radius = 0.5;
  Navigator nav(cfg, nullptr);
  EXPECT_EQ(nav.command(0, {0, 0, 0}, {0.3, 0.3}).status, NavStatus::kGoalReached);
  const NavCommand c = nav.command(0, {0, 0, 0}, {5, 0});
  EXPECT_EQ(c.status, NavStatus::kOk) << c.message;
  EXPECT_GT(c.v, 0.0);
  EXPECT_TRUE(c.message.empty());
}

// Stuck recovery (navigator.stuck_time): a robot held in place while the planner drives forward backs
// up for recovery_time, then plans again; a robot that moves never triggers it; off by default.
TEST(Navigator, StuckRobotBacksUpThenPlansAgain) {
  Config cfg;
  cfg.navigator.stuck_time = 1.0;
  cfg.navigator.recovery_time = 0.5;
  cfg.navigator.recovery_speed = 0.3;
  Navigator held(cfg, nullptr);
  const Eigen::Vector2d goal(10, 0);
  double t = 0;
  int planned = 0;
  NavCommand c;
  for (; t < 3.0; t += 0.1) {  // the robot never moves (a shrub holds it)
    c = held.command(t, {0, 0, 0}, goal);
    if (c.status != NavStatus::kOk) break;
    EXPECT_GT(c.v, 0.0);
    ++planned;
  }
  ASSERT_EQ(c.status, NavStatus::kRecovering) << to_string(c.status) << " at t = " << t;
  EXPECT_GE(t, 1.0 - 1e-9);  // not before stuck_time of pushing
  EXPECT_LE(t, 1.6);         // the goal reward's first steps ramp up; then 1 s
  EXPECT_DOUBLE_EQ(c.v, -0.3);
  EXPECT_EQ(c.omega, 0.0);
  EXPECT_TRUE(c.drive());
  EXPECT_FALSE(c.ok());
  EXPECT_EQ(held.recoveries(), 1u);
  const double started = t;
  for (t += 0.1; t < started + 0.5 - 1e-9; t += 0.1)
    EXPECT_EQ(held.command(t, {-0.1, 0, 0}, goal).status, NavStatus::kRecovering) << t;
  c = held.command(t, {-0.15, 0, 0}, goal);
  EXPECT_EQ(c.status, NavStatus::kOk) << t;  // recovery over: planning again

  // A robot that follows its commands never recovers.
  Navigator free(cfg, nullptr);
  Eigen::Vector3d x(0, 0, 0);
  for (t = 0; t < 5.0; t += 0.1) {
    c = free.command(t, x, goal);
    ASSERT_EQ(c.status, NavStatus::kOk) << t;
    x += Eigen::Vector3d(c.v * 0.1 * std::cos(x(2)), c.v * 0.1 * std::sin(x(2)), c.omega * 0.1);
  }
  EXPECT_EQ(free.recoveries(), 0u);

  // Off by default: the held robot keeps planning.
  Navigator off(Config{}, nullptr);
  for (t = 0; t < 5.0; t += 0.1) ASSERT_EQ(off.command(t, {0, 0, 0}, goal).status, NavStatus::kOk);
  EXPECT_EQ(off.recoveries(), 0u);
}

// navigator.retrace_lookahead: a robot that drove a quarter circle (radius 1 m, turning left) and is
// held at its end backs up along that arc, where straight back (the default) leaves it by a third of a
// metre toward the inside of the turn; reset() forgets the path.
TEST(Navigator, RetraceBacksUpAlongTheDrivenPath) {
  const double radius = 1.0, pi = std::acos(-1.0), dt = 0.1;
  // Distance from the arc x = R sin(phi), y = R (1 - cos(phi)), phi in [0, pi/2] (centre (0, R)).
  auto off_arc = [&](double x, double y) {
    const double phi = std::atan2(x, radius - y);
    if (phi < 0) return std::hypot(x, y);
    if (phi > pi / 2) return std::hypot(x - radius, y - radius);
    return std::fabs(std::hypot(x, y - radius) - radius);
  };
  Config cfg;
  cfg.navigator.stuck_time = 1.0;
  cfg.navigator.recovery_time = 3.0;
  cfg.navigator.recovery_speed = 0.3;
  const Eigen::Vector2d goal(radius, 10);
  double t = 0;
  // Drives the arc from phi0 (0.5 m/s), is held at its end, and backs up; returns the largest
  // distance from the arc while recovering and the largest |omega| commanded, and the end pose.
  auto drive_then_recover = [&](Navigator& nav, double phi0, Eigen::Vector3d& end, double* max_omega = nullptr) {
    for (double phi = phi0; phi < pi / 2; phi += 0.05, t += dt)
      EXPECT_EQ(nav.command(t, {radius * std::sin(phi), radius * (1 - std::cos(phi)), phi}, goal).status,
                NavStatus::kOk);
    Eigen::Vector3d x(radius, radius, pi / 2);  // held here, facing the goal
    NavCommand c;
    for (int k = 0; k < 40 && c.status != NavStatus::kRecovering; ++k, t += dt) c = nav.command(t, x, goal);
    EXPECT_EQ(c.status, NavStatus::kRecovering);
    double worst = 0, omega = 0;
    int steps = 0;
    while (c.status == NavStatus::kRecovering && steps < 100) {
      EXPECT_DOUBLE_EQ(c.v, -0.3);
      omega = std::max(omega, std::fabs(c.omega));
      for (int sub = 0; sub < 10; ++sub) {  // the unicycle, 10 substeps per control step
        x += Eigen::Vector3d(c.v * std::cos(x(2)), c.v * std::sin(x(2)), c.omega) * (dt / 10);
        worst = std::max(worst, off_arc(x(0), x(1)));
      }
      c = nav.command(t += dt, x, goal);
      ++steps;
    }
    EXPECT_EQ(c.status, NavStatus::kOk);
    EXPECT_NEAR(steps, 30, 1);  // recovery_time at dt (t accumulates rounding)
    end = x;
    if (max_omega) *max_omega = omega;
    return worst;
  };
  Eigen::Vector3d end;
  cfg.navigator.retrace_lookahead = 0.5;
  Navigator retrace(cfg, nullptr);
  double omega = 0;
  EXPECT_LT(drive_then_recover(retrace, 0, end, &omega), 0.05);
  EXPECT_GT(omega, 0.2);  // it turned (about 0.3 / 1 rad/s along the arc)
  // 0.9 m back along the arc: heading pi/2 - 0.9 rad.
  EXPECT_NEAR(end(2), pi / 2 - 0.9, 0.1);
  EXPECT_NEAR(end(0), radius * std::sin(pi / 2 - 0.9), 0.05);
  EXPECT_NEAR(end(1), radius * (1 - std::cos(pi / 2 - 0.9)), 0.05);
  // Driven up the arc again and held at the same place: the repeat backs up straight (no loop).
  EXPECT_GT(drive_then_recover(retrace, pi / 2 - 0.9, end, &omega), 0.3);
  EXPECT_EQ(omega, 0.0);
  EXPECT_EQ(retrace.recoveries(), 2u);
  // After reset() the same place is new again: retraced.
  retrace.reset();
  EXPECT_LT(drive_then_recover(retrace, 0, end), 0.05);
  // The default (0) backs up straight.
  cfg.navigator.retrace_lookahead = 0;
  Navigator straight(cfg, nullptr);
  EXPECT_GT(drive_then_recover(straight, 0, end, &omega), 0.3);
  EXPECT_EQ(omega, 0.0);
  EXPECT_NEAR(end(2), pi / 2, 1e-12);
}

// Contact memory (navigator.contact_radius): a recovery remembers a disc ahead of where the robot was
// held; afterwards the samples that drive into it are penalised and the plan turns away from a goal
// straight ahead, which without the memory it drives straight at; reset() forgets.
TEST(Navigator, ContactMemoryPlansAroundWhereTheRobotWasHeld) {
  Config cfg;
  cfg.navigator.stuck_time = 1.0;
  cfg.navigator.recovery_time = 0.5;
  cfg.navigator.contact_radius = 0.8;
  cfg.navigator.contact_ahead = 1.0;
  const Eigen::Vector2d goal(10, 0);
  auto drive_held_then_back_off = [&](Navigator& nav) {
    double t = 0;
    NavCommand c;
    for (; t < 3.0; t += 0.1) {
      c = nav.command(t, {2, 1, 0}, goal);  // held at (2, 1), facing +x
      if (c.status != NavStatus::kOk) break;
    }
    EXPECT_EQ(c.status, NavStatus::kRecovering);
    for (; c.status == NavStatus::kRecovering; t += 0.1) c = nav.command(t, {1.85, 1, 0}, goal);
    // Planning again from 0.15 m behind: a few steps for the mean sequence to settle.
    for (int k = 0; k < 8; ++k, t += 0.1) {  // under stuck_time: no second recovery
      c = nav.command(t, {1.85, 1, 0}, goal);
      EXPECT_EQ(c.status, NavStatus::kOk);
    }
    // The plan's closest approach to the disc's centre (3, 1): its mean sequence's rollout,
    // relative to the start (1.85, 1).
    double closest = 1e9;
    const auto& p = nav.planner();
    for (Eigen::Index k = 1; k < p.mean_rollout_x().cols(); ++k)
      closest = std::min(closest, std::hypot(p.mean_rollout_x()(0, k) + 1.85 - 3.0, p.mean_rollout_y()(0, k)));
    return closest;
  };
  Navigator memory(cfg, nullptr);
  const double closest = drive_held_then_back_off(memory);
  ASSERT_EQ(memory.contacts().size(), 1u);
  EXPECT_NEAR(memory.contacts()[0].x, 3.0, 1e-12);
  EXPECT_NEAR(memory.contacts()[0].y, 1.0, 1e-12);
  EXPECT_EQ(memory.contacts()[0].radius, 0.8);
  // The last plan: every sample whose rollout entered the disc carries the penalty, the others none.
  const auto* term = memory.reward().find<ObstaclePenaltyReward>();
  ASSERT_NE(term, nullptr);
  const Eigen::ArrayXf& values = term->last_values();
  const auto& planner = memory.planner();
  int penalised = 0;
  for (int i = 0; i < planner.samples(); ++i) {
    bool inside = false;
    for (int t = 1; t <= planner.horizon(); ++t) {
      // Rollouts are relative to the start (1.85, 1).
      const double dx = planner.rollout_x()(i, t) + 1.85 - 3.0, dy = planner.rollout_y()(i, t) + 1.0 - 1.0;
      inside = inside || dx * dx + dy * dy < 0.8 * 0.8;
    }
    EXPECT_EQ(values[i], inside ? -10.0f : 0.0f) << i;
    penalised += inside ? 1 : 0;
  }
  EXPECT_GT(penalised, 0);
  EXPECT_LT(penalised, planner.samples());
  EXPECT_GT(closest, 0.8);  // around the disc, not into it
  // Without the memory the same robot drives straight at the goal.
  Config plain = cfg;
  plain.navigator.contact_radius = 0;
  Navigator no_memory(plain, nullptr);
  EXPECT_LT(drive_held_then_back_off(no_memory), 0.3);  // straight through where it was held
  EXPECT_TRUE(no_memory.contacts().empty());
  EXPECT_EQ(no_memory.reward().find<ObstaclePenaltyReward>(), nullptr);
  memory.reset();
  EXPECT_TRUE(memory.contacts().empty());
}

TEST(Navigator, MissingStaleAndIncompleteHistoriesStop) {
  auto nav = make(StubPredictor::Mode::kZero);
  EXPECT_EQ(nav.command(10, {0, 0, 0}, {5, 0}).status, NavStatus::kNoImages);
  // Only the last 0.3 s: the newest is fresh but nothing near t - 1 s.
  push_frames(nav, 9.7, 10.0);
  const NavCommand incomplete = nav.command(10.0, {0, 0, 0}, {5, 0});
  EXPECT_EQ(incomplete.status, NavStatus::kIncompleteHistory) << incomplete.message;
  // A full second of frames: ok.
  push_frames(nav, 8.8, 9.6);
  const NavCommand ok = nav.command(10.0, {0, 0, 0}, {5, 0});
  EXPECT_EQ(ok.status, NavStatus::kOk) << ok.message;
  // 0.6 s later without a new frame: stale (max_image_age 0.5 s).
  const NavCommand stale = nav.command(10.6, {0, 0, 0}, {5, 0});
  EXPECT_EQ(stale.status, NavStatus::kStaleImages) << stale.message;
  EXPECT_NE(stale.message.find("old"), std::string::npos);
}

TEST(Navigator, HistoryIsTheNearestFrameToEachHistoryTime) {
  StubPredictor* stub = nullptr;
  auto nav = make(StubPredictor::Mode::kZero, &stub);
  // Frames at 0.0, 0.13, 0.26, ... (7.7 Hz), pushed out of order.
  std::vector<double> times;
  for (int k = 0; k <= 20; ++k) times.push_back(0.13 * k);
  for (int k = 20; k >= 0; k -= 2) ASSERT_TRUE(nav.push_image(times[k], frame(k)));
  for (int k = 1; k <= 20; k += 2) ASSERT_TRUE(nav.push_image(times[k], frame(k)));
  const double t = 2.6;  // = times[20]
  const NavCommand c = nav.command(t, {0, 0, 0}, {5, 0});
  ASSERT_EQ(c.status, NavStatus::kOk) << c.message;
  ASSERT_EQ(nav.history_times().size(), 2u);
  EXPECT_DOUBLE_EQ(nav.history_times()[0], times[20]);
  // t - 1 s = 1.6: nearest of 1.56 (k = 12) and 1.69 (k = 13) is 1.56.
  EXPECT_DOUBLE_EQ(nav.history_times()[1], times[12]);
  ASSERT_EQ(stub->frames_seen.size(), 2u);
  EXPECT_EQ(stub->frames_seen[0].at<cv::Vec3b>(0, 0)[0], 20);
  EXPECT_EQ(stub->frames_seen[1].at<cv::Vec3b>(0, 0)[0], 12);
  EXPECT_EQ(stub->predictions, 1);
}

TEST(Navigator, RejectsBadImagesWithoutThrowing) {
  auto nav = make(StubPredictor::Mode::kZero);
  EXPECT_FALSE(nav.push_image(0.0, cv::Mat()));
  EXPECT_FALSE(nav.push_image(std::nan(""), frame()));
  EXPECT_FALSE(nav.push_image(0.0, cv::Mat(4, 4, CV_32FC3, cv::Scalar(0))));
  EXPECT_FALSE(nav.push_image(0.0, cv::Mat(4, 4, CV_8UC2, cv::Scalar(0))));
  EXPECT_TRUE(nav.push_image(0.0, frame()));
  EXPECT_EQ(nav.rejected_images(), 4u);
  EXPECT_EQ(nav.buffered_images(), 1u);
}

TEST(Navigator, OldFramesArePruned) {
  auto nav = make(StubPredictor::Mode::kZero);
  push_frames(nav, 0.0, 100.0);
  // Keeps m n dt + 2 max_image_age = 1 + 1 = 2 s of frames at 10 Hz.
  EXPECT_LE(nav.buffered_images(), 22u);
  EXPECT_GE(nav.buffered_images(), 20u);
}

TEST(Navigator, PredictorAndPlannerFailuresStop) {
  for (auto mode : {StubPredictor::Mode::kThrowOnHistory, StubPredictor::Mode::kThrowOnPredict}) {
    auto nav = make(mode);
    push_frames(nav, 0.0, 1.2);
    const NavCommand c = nav.command(1.2, {0, 0, 0}, {5, 0});
    EXPECT_EQ(c.status, NavStatus::kPredictorFailed);
    EXPECT_NE(c.message.find("exploded"), std::string::npos) << c.message;
    EXPECT_EQ(c.v, 0.0);
  }
  auto nav = make(StubPredictor::Mode::kNaN);
  push_frames(nav, 0.0, 1.2);
  const NavCommand c = nav.command(1.2, {0, 0, 0}, {5, 0});
  EXPECT_EQ(c.status, NavStatus::kPlannerFailed);
  EXPECT_NE(c.message.find("finite"), std::string::npos) << c.message;
  // After a stop the next filter starts from the stop the robot executed.
  EXPECT_TRUE(nav.planner().previous_action().isZero());
}

TEST(Navigator, RejectsAPredictorThatDisagreesWithTheConfig) {
  Config cfg;
  cfg.label.history_frames = 3;
  EXPECT_THROW(Navigator(cfg, std::make_unique<StubPredictor>()), Error);
}

/// Reports a large model error (2 m) for every sequence whose canonical rollout from the current pose
/// enters a disc, 0 otherwise: the stand-in for a network that has learned "that bush is trouble".
class RegionPredictor : public ErrorPredictor {
 public:
  RegionPredictor(Eigen::Vector2d centre, double radius) : centre_(centre), radius_(radius) {}
  int horizon() const override { return 20; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>&) override {}
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override {
    model_.rollout_batch(Eigen::Vector3f(0, 0, float(pose_.z())), v, omega, x_, y_, yaw_);
    const float cx = float(centre_.x() - pose_.x()), cy = float(centre_.y() - pose_.y()), r = float(radius_);
    tau.setZero(v.rows());
    for (Eigen::Index i = 0; i < v.rows(); ++i)
      for (Eigen::Index t = 1; t < x_.cols(); ++t)
        if ((x_(i, t) - cx) * (x_(i, t) - cx) + (y_(i, t) - cy) * (y_(i, t) - cy) < r * r) tau[i] = 2.0f;
  }
  Eigen::Vector3d pose_ = Eigen::Vector3d::Zero();

 private:
  Eigen::Vector2d centre_;
  double radius_;
  DubinsModelf model_{ModelOptions{}};
  Eigen::ArrayXXf x_, y_, yaw_;
};

TEST(Navigator, AvoidsARegionOfHighPredictedErrorWhileTheGoalLiesBeyondIt) {
  const Eigen::Vector2d centre(3.0, 0.0);
  const double radius = 1.0;
  auto owned = std::make_unique<RegionPredictor>(centre, radius);
  RegionPredictor* predictor = owned.get();
  Navigator nav(Config{}, std::move(owned));
  const DubinsModeld robot{ModelOptions{}};

  // One command from 0.6 m in front of the region, heading straight at it: the chosen (mean)
  // trajectory must stay out of the disc, although going straight maximises goal progress.
  Eigen::Vector3d x(1.4, 0.0, 0.0);
  const Eigen::Vector2d goal(7.0, 0.0);
  double t = 0;
  push_frames(nav, t - 1.2, t);
  predictor->pose_ = x;
  for (int k = 0; k < 3; ++k) {  // a few iterations of the mean, robot held in place
    const NavCommand c = nav.command(t, x, goal);
    ASSERT_EQ(c.status, NavStatus::kOk) << c.message;
  }
  const auto& mx = nav.planner().mean_rollout_x();
  const auto& my = nav.planner().mean_rollout_y();
  for (Eigen::Index k = 0; k < mx.cols(); ++k)
    EXPECT_GT(std::hypot(x.x() + mx(0, k) - centre.x(), x.y() + my(0, k) - centre.y()), radius) << "step " << k;

  // The whole run, for several seeds: from the origin to a goal behind the region, never entering it.
  for (std::uint64_t seed = 0; seed < 5; ++seed) {
    Config cfg;
    cfg.planner.seed = seed;
    auto region = std::make_unique<RegionPredictor>(centre, radius);
    RegionPredictor* p = region.get();
    Navigator run(cfg, std::move(region));
    t = 0;
    push_frames(run, t - 1.2, t - 0.1);
    x.setZero();
    double closest = 1e9;
    int steps = 0;
    for (; steps < 400; ++steps) {
      run.push_image(t, frame());
      p->pose_ = x;
      const NavCommand c = run.command(t, x, goal);
      if (c.status == NavStatus::kGoalReached) break;
      ASSERT_EQ(c.status, NavStatus::kOk) << to_string(c.status) << ": " << c.message << " at step " << steps;
      x = robot.step(x, Eigen::Vector2d(c.v, c.omega));
      t += 0.1;
      closest = std::min(closest, (x.head<2>() - centre).norm());
    }
    EXPECT_LT(steps, 400) << "seed " << seed << ": goal not reached; ended at " << x.transpose();
    EXPECT_GT(closest, radius) << "seed " << seed;
    std::printf("seed %d: goal reached in %d steps, closest approach to the region's centre %.2f m (radius %.1f)\n",
                int(seed), steps, closest, radius);
  }
}

/// Rates the first `rough_rows` sequences of every batch at `value` metres and the rest at 0, so the
/// share of rough samples is rough_rows / N exactly.
class ShareRoughPredictor : public ErrorPredictor {
 public:
  int horizon() const override { return 20; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>&) override {}
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
    tau.setZero(v.rows());
    tau.head(std::min<Eigen::Index>(rough_rows, v.rows())).setConstant(value);
  }
  Eigen::Index rough_rows = 0;
  float value = 1.0f;  ///< m; Eq. 5's threshold with the defaults is beta / eta = 0.1 * 0.8 * 20 * 0.1 = 0.16 m
};

// navigator.caution_share: the next plan's samples are capped at
// v_max (1 - (1 - caution_speed) min(share / caution_share, 1)); the cap falls at once and rises by
// caution_release * v_max per second; off by default. Defaults: N = 128, v_max = 0.8 m/s.
TEST(Navigator, CautionCapsTheSpeedWhereMuchAheadIsRatedRough) {
  Config cfg;
  cfg.navigator.caution_share = 0.5;
  cfg.navigator.caution_speed = 0.5;
  cfg.navigator.caution_release = 0.5;
  auto owned = std::make_unique<ShareRoughPredictor>();
  ShareRoughPredictor* predictor = owned.get();
  Navigator nav(cfg, std::move(owned));
  const Eigen::Vector2d goal(20, 0);
  push_frames(nav, -1.2, -0.1);
  double t = 0;
  auto step = [&] {
    nav.push_image(t, frame());
    const NavCommand c = nav.command(t, {0, 0, 0}, goal);
    EXPECT_EQ(c.status, NavStatus::kOk) << c.message;
    t += 0.1;
    return c;
  };
  // Nothing rough: no cap, and the speed builds up past what full caution would allow.
  for (int k = 0; k < 30; ++k) step();
  EXPECT_DOUBLE_EQ(nav.speed_cap(), 0.8);
  EXPECT_GT(nav.planner().samples_v().maxCoeff(), 0.6f);
  // A quarter of the samples rough: share / caution_share = 0.5, cap 0.8 (1 - 0.5 * 0.5) = 0.6 at once.
  predictor->rough_rows = 32;
  step();
  EXPECT_NEAR(nav.speed_cap(), 0.6, 1e-6);
  // All rough: full caution, 0.4 m/s; the next plan samples no faster and commands no faster.
  predictor->rough_rows = 128;
  step();
  EXPECT_NEAR(nav.speed_cap(), 0.4, 1e-6);
  const NavCommand slow = step();
  EXPECT_LE(nav.planner().samples_v().maxCoeff(), 0.4f + 1e-6f);
  EXPECT_LE(slow.v, 0.4 + 1e-6);
  EXPECT_GT(slow.v, 0.2);  // still driving toward the goal, just slower
  predictor->rough_rows = 0;
  // Nothing rough again: the cap rises by 0.5 * 0.8 m/s per s, 0.04 per 0.1 s step, not at once.
  step();
  EXPECT_NEAR(nav.speed_cap(), 0.44, 1e-6);
  step();
  EXPECT_NEAR(nav.speed_cap(), 0.48, 1e-6);
  for (int k = 0; k < 10; ++k) step();
  EXPECT_DOUBLE_EQ(nav.speed_cap(), 0.8);
  // A sample rated NaN counts as rough (dropped from the weights, not from the share): half of them.
  predictor->rough_rows = 64;
  predictor->value = std::nanf("");
  step();
  EXPECT_NEAR(nav.speed_cap(), 0.4, 1e-6);
  predictor->rough_rows = 0;
  for (int k = 0; k < 12; ++k) step();
  EXPECT_DOUBLE_EQ(nav.speed_cap(), 0.8);
  // reset() forgets the caution.
  predictor->value = 1.0f;
  predictor->rough_rows = 128;
  step();
  EXPECT_NEAR(nav.speed_cap(), 0.4, 1e-6);
  nav.reset();
  EXPECT_DOUBLE_EQ(nav.speed_cap(), 0.8);

  // Off (the default): the same rough ratings leave the speed alone.
  auto plain_owned = std::make_unique<ShareRoughPredictor>();
  plain_owned->rough_rows = 128;
  Navigator plain(Config{}, std::move(plain_owned));
  push_frames(plain, -1.2, -0.1);
  for (t = 0; t < 3.0; t += 0.1) {
    plain.push_image(t, frame());
    ASSERT_EQ(plain.command(t, {0, 0, 0}, goal).status, NavStatus::kOk);
  }
  EXPECT_DOUBLE_EQ(plain.speed_cap(), 0.8);
  EXPECT_GT(plain.planner().samples_v().maxCoeff(), 0.6f);
}

// A bad caution setting is one config problem naming the key.
TEST(Navigator, RejectsABadCautionSetting) {
  Config cfg;
  cfg.navigator.caution_speed = 0.0;
  try {
    Navigator nav(cfg, nullptr);
    FAIL() << "accepted navigator.caution_speed = 0";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("navigator.caution_speed"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mepnav
