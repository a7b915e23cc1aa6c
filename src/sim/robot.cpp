#include "mepnav/sim/robot.hpp"

#include <algorithm>
#include <cmath>

#include "mepnav/error.hpp"
#include "mepnav/model/dubins.hpp"

namespace mepnav::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

SimRobot::SimRobot(const World& world, const ModelOptions& model, const SimOptions& options, std::uint64_t seed)
    : world_(world), model_(model), options_(options), rng_(mix_seed(seed, 1)) {
  throw_first_problem(check(model));
  throw_first_problem(check(options));
  delay_steps_ = static_cast<int>(std::lround(model.delay / model.dt));
  substeps_ = std::max(1, static_cast<int>(std::lround(model.dt / options.physics_dt)));
  set_pose(world.start());
}

void SimRobot::set_pose(const Eigen::Vector3d& pose) {
  pose_ = pose;
  rate_v_ = rate_omega_ = 0;
  delay_queue_.assign(static_cast<std::size_t>(delay_steps_), Eigen::Vector2d::Zero());
  in_contact_ = false;
  at_boundary_ = false;
  window_.clear();
}

bool SimRobot::free(const Eigen::Vector3d& p) const {
  return world_.box_hits_obstacle(p, options_.robot_length, options_.robot_width, obstacle_margin_, known_obstacles_) < 0 &&
         world_.box_inside_bounds(p, options_.robot_length, options_.robot_width);
}

StepEvents SimRobot::step(double v_cmd, double omega_cmd) {
  StepEvents ev;
  const double dt = model_.dt, h = dt / substeps_;
  v_cmd = std::clamp(v_cmd, -model_.v_max, model_.v_max);
  omega_cmd = std::clamp(omega_cmd, -model_.omega_max, model_.omega_max);
  // The command delay of the calibrated model: the command acting now was sent delay_steps ago.
  Eigen::Vector2d u(v_cmd, omega_cmd);
  if (delay_steps_ > 0) {
    delay_queue_.push_back(u);
    u = delay_queue_.front();
    delay_queue_.pop_front();
  }
  const TerrainType& terrain = world_.types()[static_cast<std::size_t>(world_.terrain_at(pose_(0), pose_(1)))];
  // Noise is drawn once per control step (the rate the planner and labeler see); a robot told to
  // stand still stands still, and a noise-free probe draws nothing.
  const bool draw_noise = !noise_free_ && (u(0) != 0.0 || u(1) != 0.0);
  const double noise_v = draw_noise ? rng_.normal(0, options_.actuation_noise_v) : 0.0;
  const double noise_w = draw_noise ? rng_.normal(0, options_.actuation_noise_omega) + rng_.normal(0, terrain.yaw_noise) : 0.0;
  const double lateral_std = 0.5 * terrain.slip * std::fabs(u(0));
  const double lateral = lateral_std > 0 && !noise_free_ ? rng_.normal(0, lateral_std) : 0.0;
  const double a_v = model_.lag_v > 0 ? 1.0 - std::exp(-h / model_.lag_v) : 1.0;
  const double a_w = model_.lag_omega > 0 ? 1.0 - std::exp(-h / model_.lag_omega) : 1.0;
  bool blocked_by_obstacle = false;
  for (int k = 0; k < substeps_; ++k) {
    rate_v_ += a_v * (model_.speed_gain * u(0) - rate_v_);
    rate_omega_ += a_w * (model_.yaw_rate_gain * u(1) - rate_omega_);
    const double vr = rate_v_ * terrain.speed_factor + noise_v;
    const double wr = rate_omega_ * (1.0 - terrain.slip) + noise_w;
    Eigen::Vector3d next = DubinsModeld::step_with_rates(pose_, vr, wr, h);
    next(0) += -std::sin(pose_(2)) * lateral * h;
    next(1) += std::cos(pose_(2)) * lateral * h;
    if (free(next)) {
      distance_ += (next.head<2>() - pose_.head<2>()).norm();
      pose_ = next;
      continue;
    }
    // Blocked: advance to contact (bisection on the fraction of the substep), or pivot if only the
    // translation is blocked, the way a skid-steer robot turns against a tree.
    ev.blocked = true;
    const bool obstacle =
        world_.box_hits_obstacle(next, options_.robot_length, options_.robot_width, obstacle_margin_, known_obstacles_) >= 0;
    blocked_by_obstacle = blocked_by_obstacle || obstacle;
    if (!obstacle) ev.boundary = true;
    double lo = 0, hi = 1;
    for (int it = 0; it < 6; ++it) {
      const double mid = 0.5 * (lo + hi);
      if (free(pose_ + mid * (next - pose_))) lo = mid; else hi = mid;
    }
    Eigen::Vector3d moved = pose_ + lo * (next - pose_);
    Eigen::Vector3d pivot = moved;
    pivot(2) = next(2);
    if (free(pivot)) moved = pivot;
    distance_ += (moved.head<2>() - pose_.head<2>()).norm();
    pose_ = moved;
    rate_v_ = 0;  // the wheels stall against the obstacle
  }
  if (blocked_by_obstacle && !in_contact_) {
    in_contact_ = true;
    ++collisions_;
    ev.new_collision = true;
  } else if (in_contact_ && !blocked_by_obstacle &&
             world_.box_hits_obstacle(pose_, options_.robot_length, options_.robot_width, 0.05, known_obstacles_) < 0) {
    // Hysteresis: the contact ends once the robot is 5 cm clear, so grinding along one obstacle
    // is one collision.
    in_contact_ = false;
  }
  if (ev.boundary && !at_boundary_) ++boundary_contacts_;
  at_boundary_ = ev.boundary;

  // Stuck: commanded to move for stuck_time but moved less than stuck_distance (never for a probe).
  if (!noise_free_) {
    window_.emplace_back(pose_(0), pose_(1), std::fabs(v_cmd));
    const std::size_t window_steps = static_cast<std::size_t>(std::lround(options_.stuck_time / dt));
    while (window_.size() > window_steps + 1) window_.pop_front();
    if (window_.size() == window_steps + 1) {
      double mean_v = 0;
      for (const auto& w : window_) mean_v += w(2);
      mean_v /= static_cast<double>(window_.size());
      // The farthest the robot got from where the window began, not the net displacement: a robot
      // that backs out of a shrub to where it was 3 s ago has moved (a stuck recovery,
      // navigator.stuck_time), and the human of the paper's resets would not carry it.
      double moved = 0;
      for (const auto& w : window_) moved = std::max(moved, (w.head<2>() - window_.front().head<2>()).norm());
      if (mean_v > 0.1 && moved < options_.stuck_distance) {
        reset_nearby();
        ev.reset = true;
      }
    }
  }
  ev.terrain = world_.terrain_at(pose_(0), pose_(1));
  return ev;
}

SimRobot SimRobot::noise_free_probe(double lateral_offset, double obstacle_margin,
                                    const std::uint8_t* known_obstacles) const {
  SimRobot probe(*this);
  probe.noise_free_ = true;
  probe.known_obstacles_ = known_obstacles;
  probe.window_.clear();
  probe.pose_(0) -= std::sin(pose_(2)) * lateral_offset;
  probe.pose_(1) += std::cos(pose_(2)) * lateral_offset;
  if (obstacle_margin > 0.0) {
    const double length = options_.robot_length, width = options_.robot_width;
    double margin = obstacle_margin;
    if (world_.box_hits_obstacle(probe.pose_, length, width, margin, known_obstacles) >= 0) {
      // Closer than the margin already: the largest margin still clear (lo), so that the probe is
      // held only by moving closer, not where it stands.
      double lo = 0.0, hi = margin;
      for (int it = 0; it < 10; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (world_.box_hits_obstacle(probe.pose_, length, width, mid, known_obstacles) < 0) lo = mid; else hi = mid;
      }
      margin = lo;
    }
    probe.obstacle_margin_ = margin;
  }
  return probe;
}

bool SimRobot::reset_nearby() {
  ++resets_;
  const Eigen::Vector3d from = pose_;
  for (int attempt = 0; attempt < 1000; ++attempt) {
    const double radius = 1.5 + 0.02 * attempt;  // 1.5 m .. 21.5 m
    const double angle = rng_.uniform(-kPi, kPi);
    Eigen::Vector3d p(from(0) + radius * std::cos(angle), from(1) + radius * std::sin(angle), rng_.uniform(-kPi, kPi));
    if (world_.box_hits_obstacle(p, options_.robot_length, options_.robot_width, options_.reset_clearance) >= 0) continue;
    if (!world_.box_inside_bounds(p, options_.robot_length + 2 * options_.reset_clearance,
                                  options_.robot_width + 2 * options_.reset_clearance)) continue;
    set_pose(p);
    return true;
  }
  set_pose(from);
  return false;
}

}  // namespace mepnav::sim
