#include "mepnav/sim/navigate_driver.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "mepnav/plan/navigator.hpp"

namespace mepnav::sim {

NavigateDriver::NavigateDriver(const World& world, const Rect& region, const Config& config,
                               std::unique_ptr<ErrorPredictor> predictor, std::uint64_t seed)
    : world_(world),
      region_(region),
      config_(config),
      navigator_(std::make_unique<Navigator>(config, std::move(predictor))),
      rng_(mix_seed(seed, 5)) {}

NavigateDriver::~NavigateDriver() = default;

void NavigateDriver::on_image(double t, const cv::Mat& bgr) { navigator_->push_image(t, bgr); }

void NavigateDriver::new_goal(const Observation& obs) {
  const Eigen::Vector2d here = obs.odometry.head<2>();
  Eigen::Vector2d best = here;
  double best_d = -1;
  // Goals keep 2 m from the world's edge, which is an invisible wall.
  Rect r = region_;
  const Rect& b = world_.bounds();
  r.xmin = std::max(r.xmin, b.xmin + 2); r.ymin = std::max(r.ymin, b.ymin + 2);
  r.xmax = std::min(r.xmax, b.xmax - 2); r.ymax = std::min(r.ymax, b.ymax - 2);
  if (!(r.xmin < r.xmax && r.ymin < r.ymax)) r = region_;
  for (int attempt = 0; attempt < 200; ++attempt) {
    const Eigen::Vector2d g(rng_.uniform(r.xmin, r.xmax), rng_.uniform(r.ymin, r.ymax));
    bool clear = true;
    for (const auto& o : world_.obstacles())
      if ((o.center - g).norm() < o.radius + 0.8) { clear = false; break; }
    if (!clear) continue;
    const double d = (g - here).norm();
    if (d >= config_.sim.min_goal_distance) { best = g; best_d = d; break; }
    if (d > best_d) { best = g; best_d = d; }
  }
  goal_ = best;
  goal_deadline_ = obs.t + config_.sim.goal_time_limit;
  ++given_;
}

Eigen::Vector2d NavigateDriver::command(const Observation& obs) {
  if (given_ == 0) new_goal(obs);
  const Eigen::Vector3d x = obs.odometry;
  if ((goal_ - x.head<2>()).norm() < config_.navigator.goal_radius) {
    ++reached_;
    new_goal(obs);
  } else if (obs.t >= goal_deadline_) {
    ++timed_out_;
    new_goal(obs);
  }
  const NavCommand c = navigator_->command(obs.t, x, goal_);
  planned_ = c.ok();
  if (c.drive()) return Eigen::Vector2d(c.v, c.omega);
  ++stops_;
  return Eigen::Vector2d::Zero();
}

void NavigateDriver::favourite_candidates(int count, std::vector<Eigen::Matrix<double, Eigen::Dynamic, 2>>& out) const {
  out.clear();
  if (!planned_ || count <= 0) return;
  const Navigator::Planner& planner = navigator_->planner();
  const Eigen::ArrayXf& reward = planner.rewards();
  const Eigen::ArrayXXf& v = planner.samples_v();
  const Eigen::ArrayXXf& w = planner.samples_omega();
  std::vector<int> order;
  for (int i = 0; i < static_cast<int>(reward.size()); ++i)
    if (std::isfinite(reward[i])) order.push_back(i);
  const auto k = std::min(order.size(), static_cast<std::size_t>(count));
  // Highest reward first; ties by sample index, so that the choice is deterministic.
  std::partial_sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(k), order.end(), [&](int a, int b) {
    return reward[a] > reward[b] || (reward[a] == reward[b] && a < b);
  });
  out.resize(k);
  for (std::size_t j = 0; j < k; ++j) {
    const int i = order[j];
    out[j].resize(v.cols(), 2);
    out[j].col(0) = v.row(i).transpose().cast<double>();
    out[j].col(1) = w.row(i).transpose().cast<double>();
  }
}

void NavigateDriver::on_reset(const Observation& obs) {
  // A human carried the robot: the planner's warm start and the image history are stale.
  navigator_->reset();
  planned_ = false;
  goal_deadline_ = std::max(goal_deadline_, obs.t + 0.5 * config_.sim.goal_time_limit);
}

void NavigateDriver::add_counts(RunSummary& s) const {
  s.goals_reached = reached_;
  s.goals_given = given_;
  s.goals_timed_out = timed_out_;
  s.planner_stops = stops_;
}

}  // namespace mepnav::sim
