#include "mepnav/sim/explore_driver.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "mepnav/model/angles.hpp"

namespace mepnav::sim {

ExploreDriver::ExploreDriver(const World& world, const Rect& region, const ModelOptions& model, std::uint64_t seed,
                             double swerve_fraction)
    : world_(world), region_(region), model_(model), rng_(mix_seed(seed, 4)), swerve_fraction_(swerve_fraction) {}

void ExploreDriver::new_segment(const Observation& obs) {
  const double t = obs.t;
  const double pick = rng_.uniform();
  if (pick < 0.40) {  // wander
    mode_ = Mode::kWander;
    u_ = Eigen::Vector2d(rng_.uniform(0.4, 1.0) * model_.v_max, rng_.uniform(-0.6, 0.6) * model_.omega_max);
    segment_end_ = t + rng_.uniform(1.0, 4.0);
  } else if (pick < 0.50) {  // straight at full speed
    mode_ = Mode::kWander;
    u_ = Eigen::Vector2d(model_.v_max, 0.0);
    segment_end_ = t + rng_.uniform(1.0, 4.0);
  } else if (pick < 0.60) {  // slow, sharp turn
    mode_ = Mode::kWander;
    u_ = Eigen::Vector2d(rng_.uniform(0.0, 0.25) * model_.v_max, (rng_.uniform() < 0.5 ? -1 : 1) * rng_.uniform(0.5, 1.0) * model_.omega_max);
    segment_end_ = t + rng_.uniform(1.0, 3.0);
  } else {  // aim at something: an obstacle (to drive into it or close by) or a terrain patch
    mode_ = Mode::kTarget;
    const auto& obstacles = world_.obstacles();
    const auto& patches = world_.patches();
    const Eigen::Vector2d here = obs.odometry.head<2>();
    struct Candidate {
      Eigen::Vector2d center;
      double radius;  // obstacle radius, 0 for a terrain patch
    };
    std::vector<Candidate> near;
    auto consider = [&](const Eigen::Vector2d& c, double radius) {
      if ((c - here).norm() < 12.0 && region_.contains(c)) near.push_back({c, radius});
    };
    if (rng_.uniform() < 0.5) {
      for (const auto& o : obstacles) consider(o.center, o.radius);
    } else {
      for (const auto& p : patches) {
        if (p.is_circle) consider(p.center, 0.0);
        else if (!p.polygon.empty()) {
          Eigen::Vector2d c(0, 0);
          for (const auto& v : p.polygon) c += v;
          consider(c / static_cast<double>(p.polygon.size()), 0.0);
        }
      }
    }
    swerve_clearance_ = -1;
    if (near.empty()) target_ = Eigen::Vector2d(rng_.uniform(region_.xmin, region_.xmax), rng_.uniform(region_.ymin, region_.ymax));
    else {
      const Candidate& picked = near[static_cast<std::size_t>(rng_.index(static_cast<int>(near.size())))];
      target_ = picked.center;
      // Half of the runs at an obstacle swerve away at the last moment, as a driver avoiding it
      // would: the data then has shrubs close ahead with sequences that miss them (low tau) next
      // to the pushes that hit them (high tau), the contrast the planner's ranking needs.
      if (picked.radius > 0 && rng_.uniform() < swerve_fraction_) {
        swerve_center_ = target_;
        swerve_clearance_ = picked.radius + rng_.uniform(0.6, 2.5);  // from the centre to the robot's front
      }
    }
    // Aim a little to the side sometimes, so that some passes graze or miss.
    target_ += Eigen::Vector2d(rng_.normal(0, 0.5), rng_.normal(0, 0.5));
    segment_end_ = t + rng_.uniform(3.0, 8.0);
    u_ = Eigen::Vector2d(rng_.uniform(0.6, 1.0) * model_.v_max, 0.0);
  }
}

Eigen::Vector2d ExploreDriver::command(const Observation& obs) {
  const double t = obs.t;
  const Eigen::Vector3d x = obs.odometry;
  if (obs.bumper && (mode_ == Mode::kWander || mode_ == Mode::kTarget)) {
    // Keep pushing for a while (the data must show what hitting something does), then back off.
    mode_ = Mode::kPush;
    segment_end_ = t + rng_.uniform(0.5, 4.0);
    u_ = Eigen::Vector2d(rng_.uniform(0.5, 1.0) * model_.v_max, rng_.uniform(-0.2, 0.2) * model_.omega_max);
  }
  if (mode_ == Mode::kTarget && swerve_clearance_ > 0 &&
      (swerve_center_ - x.head<2>()).norm() - kHalfLength < swerve_clearance_) {
    // Swerve: a fast turn to a random side for 1-2.5 s (the side may be the wrong one).
    mode_ = Mode::kWander;
    swerve_clearance_ = -1;
    segment_end_ = t + rng_.uniform(1.0, 2.5);
    u_ = Eigen::Vector2d(rng_.uniform(0.5, 1.0) * model_.v_max,
                         (rng_.uniform() < 0.5 ? -1 : 1) * rng_.uniform(0.6, 1.0) * model_.omega_max);
  }
  if (t >= segment_end_) {
    if (mode_ == Mode::kPush) {
      mode_ = Mode::kBackOff;
      segment_end_ = t + rng_.uniform(1.0, 2.0);
      u_ = Eigen::Vector2d(-0.5 * model_.v_max, (rng_.uniform() < 0.5 ? -0.5 : 0.5) * model_.omega_max);
    } else {
      new_segment(obs);
    }
  }
  Eigen::Vector2d u = u_;
  // Back to the region when outside it (or near the world's edge), whatever the mode.
  const Rect& b = world_.bounds();
  const bool outside = !region_.contains(x.head<2>()) || x(0) < b.xmin + 1.5 || x(0) > b.xmax - 1.5 ||
                       x(1) < b.ymin + 1.5 || x(1) > b.ymax - 1.5;
  Eigen::Vector2d aim;
  bool steer = false;
  if (outside && mode_ != Mode::kBackOff && mode_ != Mode::kPush) {
    aim = Eigen::Vector2d(0.5 * (region_.xmin + region_.xmax), 0.5 * (region_.ymin + region_.ymax));
    steer = true;
  } else if (mode_ == Mode::kTarget) {
    aim = target_;
    steer = true;
    if ((target_ - x.head<2>()).norm() < 0.3) segment_end_ = t;  // reached: next segment
  }
  if (steer) {
    const double bearing = std::atan2(aim(1) - x(1), aim(0) - x(0));
    const double err = wrap_angle(bearing - x(2));
    u(1) = std::clamp(1.5 * err, -model_.omega_max, model_.omega_max);
    u(0) = std::fabs(err) > 1.2 ? 0.2 * model_.v_max : std::max(u_(0), 0.5 * model_.v_max);
  }
  return u;
}

void ExploreDriver::on_reset(const Observation& obs) {
  mode_ = Mode::kWander;
  segment_end_ = obs.t;
}

}  // namespace mepnav::sim
