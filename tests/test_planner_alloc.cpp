// The control loop allocates nothing once warmed up (issue 4: "no allocation per step after
// warm-up"). tests/alloc_counter.hpp counts malloc calls while a flag is set (interposed malloc, or
// ASan's hook in a sanitizer build); Eigen's aligned allocations go through malloc, so they count too.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <opencv2/core.hpp>

#include "mepnav/plan/mppi.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/plan/rewards.hpp"

#include "alloc_counter.hpp"  // plain build: malloc interposed; ASan build: the sanitizer's hook

namespace {
auto& g_counting = mepnav::test::g_count_allocations;
auto& g_mallocs = mepnav::test::g_allocations;
}  // namespace

namespace mepnav {
namespace {

class ZeroPredictor : public ErrorPredictor {
 public:
  int horizon() const override { return 20; }
  int history_frames() const override { return 2; }
  void set_image_history(const std::vector<cv::Mat>&) override {}
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
    tau.setConstant(v.rows(), 0.01f);
  }
};

long count_mallocs(const std::function<void()>& f) {
  g_mallocs = 0;
  g_counting = true;
  f();
  g_counting = false;
  return g_mallocs.load();
}

TEST(PlannerAllocation, InterpositionWorks) {
  // Guard against a test that cannot fail: an Eigen allocation must be seen.
  const long n = count_mallocs([] {
    Eigen::ArrayXf a(1000);
    a.setZero();
    EXPECT_EQ(a.sum(), 0.0f);
  });
  EXPECT_GE(n, 1);
}

TEST(PlannerAllocation, PlanDoesNotAllocateAfterWarmUp) {
  const Config c;
  MppiPlanner<DubinsModelf, CompositeReward> planner(c.planner, c.label.horizon, ControlLimits::from(c.model, false),
                                                     DubinsModelf(c.model), make_paper_reward(c, nullptr));
  planner.reward().emplace<ObstaclePenaltyReward>(std::vector<Circle>{{3, 0, 0.5}, {2, 2, 0.3}}, 0.3);
  planner.plan({0, 0, 0}, {5, 1});  // warm-up sizes the buffers
  const long n = count_mallocs([&] {
    for (int k = 0; k < 10; ++k) planner.plan({0.1 * k, 0, 0.01 * k}, {5, 1});
  });
  EXPECT_EQ(n, 0);
}

TEST(PlannerAllocation, NavigatorCommandDoesNotAllocateAfterWarmUp) {
  Navigator nav(Config{}, std::make_unique<ZeroPredictor>());
  const cv::Mat image(24, 32, CV_8UC3, cv::Scalar(1, 2, 3));
  for (int k = 0; k <= 12; ++k) nav.push_image(-1.2 + 0.1 * k, image);
  ASSERT_TRUE(nav.command(0.0, {0, 0, 0}, {5, 1}).ok());
  long n = -1;
  n = count_mallocs([&] {
    for (int k = 0; k < 10; ++k) {
      const NavCommand c = nav.command(0.0, {0, 0, 0}, {5, 1});
      if (!c.ok()) std::abort();
    }
  });
  EXPECT_EQ(n, 0);
}

}  // namespace
}  // namespace mepnav
