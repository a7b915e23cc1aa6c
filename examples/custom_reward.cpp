// Adding a reward term is one small class: here a rectangular keep-out zone that the planner must
// drive around on its way to a goal behind it. Links the installed package; exits 0 when the goal is
// reached without ever entering the zone.
#include <mepnav/config.hpp>
#include <mepnav/model/dubins.hpp>
#include <mepnav/plan/navigator.hpp>
#include <mepnav/plan/rewards.hpp>

#include <cstdio>
#include <memory>

namespace {

/// Axis-aligned box in world coordinates. Every sample whose rollout enters it gets `penalty`.
class KeepOutZone final : public mepnav::RewardTerm {
 public:
  KeepOutZone(double x0, double y0, double x1, double y1, float penalty)
      : x0_(x0), y0_(y0), x1_(x1), y1_(y1), penalty_(penalty) {}

  // Rollouts are (N, H + 1) arrays, sample = row, positions relative to r.origin (see RolloutView).
  void accumulate(const mepnav::RolloutView& r, Eigen::ArrayXf& reward) override {
    const float ax = float(x0_ - r.origin.x()), bx = float(x1_ - r.origin.x());
    const float ay = float(y0_ - r.origin.y()), by = float(y1_ - r.origin.y());
    inside_.setConstant(r.samples(), false);
    for (Eigen::Index t = 1; t <= r.horizon(); ++t) {
      const auto x = r.x->col(t), y = r.y->col(t);
      inside_ = inside_ || (x > ax && x < bx && y > ay && y < by);
    }
    values_ = inside_.select(Eigen::ArrayXf::Constant(r.samples(), penalty_), 0.0f);
    reward += values_;
  }
  std::string name() const override { return "keep_out"; }
  bool contains(double x, double y) const { return x > x0_ && x < x1_ && y > y0_ && y < y1_; }

 private:
  double x0_, y0_, x1_, y1_;
  float penalty_;
  Eigen::Array<bool, Eigen::Dynamic, 1> inside_;
};

}  // namespace

int main() {
  mepnav::Config config;  // the paper's settings, except:
  // keep negative goal progress (docs/planner.md, "The goal plateau"): when the zone blocks the way,
  // sequences that turn away from the goal still rank, instead of all scoring 0.
  config.reward.goal_lower_clip = false;
  mepnav::Navigator nav(config, nullptr);  // no network: goal reward + our term
  KeepOutZone* zone = nav.reward().emplace<KeepOutZone>(2.0, -0.6, 3.0, 0.8, -5.0f);

  const mepnav::DubinsModeld robot(config.model);
  Eigen::Vector3d x(0, 0, 0);
  const Eigen::Vector2d goal(6.0, 0.0);  // straight through the zone would be shortest
  bool entered = false;
  int step = 0;
  for (; step < 400; ++step) {
    const mepnav::NavCommand c = nav.command(0.1 * step, x, goal);
    if (c.status == mepnav::NavStatus::kGoalReached) break;
    if (!c.ok()) {
      std::printf("stopped: %s (%s)\n", mepnav::to_string(c.status).c_str(), c.message.c_str());
      return 1;
    }
    x = robot.step(x, Eigen::Vector2d(c.v, c.omega));
    entered = entered || zone->contains(x.x(), x.y());
  }
  std::printf("custom_reward: %s after %d steps at (%.2f, %.2f); entered the keep-out zone: %s\n",
              step < 400 ? "goal reached" : "goal NOT reached", step, x.x(), x.y(), entered ? "yes" : "no");
  return (step < 400 && !entered) ? 0 : 1;
}
