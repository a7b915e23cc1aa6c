#include <gtest/gtest.h>

#include <cmath>

#include "mepnav/model/angles.hpp"
#include "mepnav/model/dubins.hpp"

namespace mepnav {

// Every member compiles for both scalar types.
template class DubinsModel<float>;
template class DubinsModel<double>;

namespace {

TEST(Dubins, StraightLineMatchesClosedForm) {
  DubinsModeld model;
  const double yaw = 0.3;
  DubinsModeld::Controls u(20, 2);
  u.col(0).setConstant(0.8);
  u.col(1).setZero();
  DubinsModeld::States s;
  model.rollout(Eigen::Vector3d(1.0, -2.0, yaw), u, s);
  ASSERT_EQ(s.rows(), 21);
  for (int t = 0; t <= 20; ++t) {
    EXPECT_NEAR(s(t, 0), 1.0 + 0.8 * 0.1 * t * std::cos(yaw), 1e-12);
    EXPECT_NEAR(s(t, 1), -2.0 + 0.8 * 0.1 * t * std::sin(yaw), 1e-12);
    EXPECT_NEAR(s(t, 2), yaw, 1e-12);
  }
}

TEST(Dubins, TurningInPlaceOnlyChangesYaw) {
  DubinsModeld model;
  DubinsModeld::Controls u(10, 2);
  u.col(0).setZero();
  u.col(1).setConstant(-1.0);
  DubinsModeld::States s;
  model.rollout(Eigen::Vector3d(0.5, 0.5, 0.0), u, s);
  EXPECT_DOUBLE_EQ(s(10, 0), 0.5);
  EXPECT_DOUBLE_EQ(s(10, 1), 0.5);
  EXPECT_NEAR(s(10, 2), -1.0, 1e-12);
}

// The explicit Euler scheme of Eq. 7 on a constant (v, omega) visits points on a circle: each step
// is a chord of length v dt at heading phi_t, and the chords of a regular polygon have vertices on
// its circumcircle of radius R = v dt / (2 sin(omega dt / 2)).
TEST(Dubins, ConstantTurnLiesOnTheEulerCircle) {
  DubinsModeld model;
  const double v = 0.8, w = 0.5, dt = 0.1;
  DubinsModeld::Controls u(200, 2);
  u.col(0).setConstant(v);
  u.col(1).setConstant(w);
  DubinsModeld::States s;
  model.rollout(Eigen::Vector3d::Zero(), u, s);
  const double radius = v * dt / (2.0 * std::sin(w * dt / 2.0));
  // The centre from three vertices (circumcentre), then every vertex must be at radius R from it.
  auto vertex = [&](int t) { return Eigen::Vector2d(s(t, 0), s(t, 1)); };
  const Eigen::Vector2d a = vertex(0), b = vertex(1), c = vertex(2);
  const double d = 2 * (a.x() * (b.y() - c.y()) + b.x() * (c.y() - a.y()) + c.x() * (a.y() - b.y()));
  const Eigen::Vector2d o((a.squaredNorm() * (b.y() - c.y()) + b.squaredNorm() * (c.y() - a.y()) +
                           c.squaredNorm() * (a.y() - b.y())) / d,
                          (a.squaredNorm() * (c.x() - b.x()) + b.squaredNorm() * (a.x() - c.x()) +
                           c.squaredNorm() * (b.x() - a.x())) / d);
  for (int t = 0; t <= 200; ++t) EXPECT_NEAR((vertex(t) - o).norm(), radius, 1e-9) << "t=" << t;
  // ... and approaches the continuous arc radius v / omega as dt -> 0.
  EXPECT_NEAR(radius, v / w, 1e-3);
  EXPECT_NEAR(s(200, 2), 200 * w * dt, 1e-9);
}

TEST(Dubins, GainsScaleTheCommands) {
  ModelOptions o;
  o.speed_gain = 0.5;
  o.yaw_rate_gain = 2.0;
  DubinsModeld model(o);
  const Eigen::Vector3d next = model.step(Eigen::Vector3d::Zero(), Eigen::Vector2d(0.8, 0.3));
  EXPECT_NEAR(next(0), 0.1 * 0.4, 1e-12);
  EXPECT_NEAR(next(1), 0.0, 1e-12);
  EXPECT_NEAR(next(2), 0.1 * 0.6, 1e-12);
}

TEST(Dubins, LagApproachesTheCommandExponentially) {
  ModelOptions o;
  o.lag_v = 0.5;
  DubinsModeld model(o);
  DubinsModeld::Controls u(30, 2);
  u.col(0).setConstant(0.8);
  u.col(1).setZero();
  DubinsModeld::States s;
  const Eigen::Vector2d rest(0.0, 0.0);
  model.rollout(Eigen::Vector3d::Zero(), u, s, &rest);
  // Distance covered = dt * sum_t r_t with r_t = 0.8 (1 - e^{-(t+1) dt / T}).
  double expected = 0.0;
  for (int t = 0; t < 30; ++t) expected += 0.1 * 0.8 * (1.0 - std::exp(-(t + 1) * 0.1 / 0.5));
  EXPECT_NEAR(s(30, 0), expected, 1e-12);
}

template <class Scalar>
void expect_batch_equals_single(const ModelOptions& options) {
  DubinsModel<Scalar> model(options);
  const int n = 7, horizon = 13;
  typename DubinsModel<Scalar>::BatchArray v(n, horizon), w(n, horizon), x, y, yaw;
  for (int i = 0; i < n; ++i)
    for (int t = 0; t < horizon; ++t) {
      v(i, t) = Scalar(0.1 * ((i + t) % 8));
      w(i, t) = Scalar(0.2 * std::sin(i + 0.3 * t));
    }
  const typename DubinsModel<Scalar>::Vector3 x0(Scalar(1), Scalar(2), Scalar(3));
  model.rollout_batch(x0, v, w, x, y, yaw);
  ASSERT_EQ(x.cols(), horizon + 1);
  for (int i = 0; i < n; ++i) {
    typename DubinsModel<Scalar>::Controls u(horizon, 2);
    u.col(0) = v.row(i).transpose().matrix();
    u.col(1) = w.row(i).transpose().matrix();
    typename DubinsModel<Scalar>::States s;
    model.rollout(x0, u, s);
    for (int t = 0; t <= horizon; ++t) {
      EXPECT_NEAR(x(i, t), s(t, 0), 1e-5);
      EXPECT_NEAR(y(i, t), s(t, 1), 1e-5);
      EXPECT_NEAR(yaw(i, t), s(t, 2), 1e-5);
    }
  }
}

TEST(Dubins, BatchRolloutEqualsSingleRollout) {
  expect_batch_equals_single<float>({});
  expect_batch_equals_single<double>({});
  ModelOptions lagged;
  lagged.lag_v = 0.3;
  lagged.lag_omega = 0.2;
  lagged.speed_gain = 0.9;
  expect_batch_equals_single<double>(lagged);
}

TEST(Dubins, ClipRespectsLimitsAndReverseFlag) {
  DubinsModeld model;
  EXPECT_EQ(model.clip(Eigen::Vector2d(2.0, -3.0)), Eigen::Vector2d(0.8, -1.0));
  EXPECT_EQ(model.clip(Eigen::Vector2d(-0.5, 0.2)), Eigen::Vector2d(0.0, 0.2));
  EXPECT_EQ(model.clip(Eigen::Vector2d(-0.5, 0.2), true), Eigen::Vector2d(-0.5, 0.2));
  EXPECT_EQ(model.clip(Eigen::Vector2d(-5, 0.2), true), Eigen::Vector2d(-0.8, 0.2));
}

TEST(Angles, WrapIsInHalfOpenInterval) {
  EXPECT_NEAR(wrap_angle(3 * kPi / 2), -kPi / 2, 1e-12);
  EXPECT_NEAR(wrap_angle_fast(3 * kPi / 2), -kPi / 2, 1e-12);
  EXPECT_NEAR(wrap_angle_fast(-3 * kPi / 2), kPi / 2, 1e-12);
  EXPECT_NEAR(wrap_angle_fast(kPi), kPi, 1e-12);
  EXPECT_NEAR(wrap_angle_fast(-kPi), kPi, 1e-12);
  EXPECT_NEAR(wrap_angle_fast(7 * kPi), kPi, 1e-9);
}

}  // namespace
}  // namespace mepnav
