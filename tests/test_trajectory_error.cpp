// The one definition of the model error (paper Eq. 1, model/trajectory_error.hpp): closed forms of
// the state error in both norms, heading wrap, the per-step deviations and their maximum, the same
// code in float, double and Ceres Jets (explicit instantiations below), and the one odometry
// resampler (label/odometry_interpolator.hpp).
#include <gtest/gtest.h>

#include <ceres/jet.h>

#include <cmath>

#include "mepnav/label/odometry_interpolator.hpp"
#include "mepnav/model/angles.hpp"
#include "mepnav/model/trajectory_error.hpp"

namespace mepnav {

using Jet3 = ceres::Jet<double, 3>;

// Explicit instantiations: the header compiles for every Scalar the project uses.
template float state_error<float>(const float&, const float&, const float&, const StateErrorNorm&);
template double state_error<double>(const double&, const double&, const double&, const StateErrorNorm&);
template Jet3 state_error<Jet3>(const Jet3&, const Jet3&, const Jet3&, const StateErrorNorm&);
template Eigen::Matrix<float, 3, 1> state_error_vector<float>(const float&, const float&, const float&,
                                                              const StateErrorNorm&, double);
template Eigen::Matrix<double, 3, 1> state_error_vector<double>(const double&, const double&, const double&,
                                                                const StateErrorNorm&, double);
template Eigen::Matrix<Jet3, 3, 1> state_error_vector<Jet3>(const Jet3&, const Jet3&, const Jet3&,
                                                            const StateErrorNorm&, double);
template float trajectory_deviations<float, Eigen::MatrixX3f, Eigen::MatrixX3f>(
    const Eigen::MatrixBase<Eigen::MatrixX3f>&, const Eigen::MatrixBase<Eigen::MatrixX3f>&, const StateErrorNorm&,
    Eigen::VectorXf&);
template double trajectory_deviations<double, Eigen::MatrixX3d, Eigen::MatrixX3d>(
    const Eigen::MatrixBase<Eigen::MatrixX3d>&, const Eigen::MatrixBase<Eigen::MatrixX3d>&, const StateErrorNorm&,
    Eigen::VectorXd&);
template Jet3 trajectory_deviations<Jet3, Eigen::Matrix<Jet3, Eigen::Dynamic, 3>, Eigen::MatrixX3d>(
    const Eigen::MatrixBase<Eigen::Matrix<Jet3, Eigen::Dynamic, 3>>&, const Eigen::MatrixBase<Eigen::MatrixX3d>&,
    const StateErrorNorm&, Eigen::Matrix<Jet3, Eigen::Dynamic, 1>&);

namespace {

constexpr StateErrorNorm kPose{ErrorNorm::kPose, 1.0};
constexpr StateErrorNorm kPosition{ErrorNorm::kPosition, 1.0};

TEST(StateError, ClosedFormsInBothNorms) {
  EXPECT_DOUBLE_EQ(state_error(3.0, 4.0, 0.0, kPose), 5.0);
  EXPECT_DOUBLE_EQ(state_error(3.0, 4.0, 0.7, kPosition), 5.0);  // the heading does not count
  EXPECT_DOUBLE_EQ(state_error(0.0, 0.0, 0.5, kPose), 0.5);
  const StateErrorNorm weighted{ErrorNorm::kPose, 2.0};  // 2 m per rad
  EXPECT_DOUBLE_EQ(state_error(0.0, 0.3, 0.2, weighted), std::sqrt(0.09 + 0.16));
  EXPECT_FLOAT_EQ(state_error(3.0f, 4.0f, 0.0f, kPose), 5.0f);
}

TEST(StateError, HeadingDifferenceIsWrapped) {
  // +3.1 and -3.1 rad are 0.083 rad apart, not 6.2; a full turn is no error.
  EXPECT_NEAR(state_error(0.0, 0.0, 3.1 - (-3.1), kPose), 2 * kPi - 6.2, 1e-12);
  EXPECT_NEAR(state_error(0.0, 0.0, 2 * kPi, kPose), 0.0, 1e-12);
  EXPECT_NEAR(state_error(0.0f, 0.0f, 6.2f, kPose), float(2 * kPi - 6.2), 1e-6f);
  // Jets wrap by atan2: the same value.
  EXPECT_NEAR(state_error(Jet3(0.0), Jet3(0.0), Jet3(6.2), kPose).a, 2 * kPi - 6.2, 1e-12);
}

TEST(StateError, ErrorVectorScalesAndItsNormIsTheError) {
  const StateErrorNorm w3{ErrorNorm::kPose, 3.0};
  const Eigen::Vector3d r = state_error_vector(0.1, -0.2, 0.05, w3, 0.5);
  EXPECT_DOUBLE_EQ(r(0), 0.05);
  EXPECT_DOUBLE_EQ(r(1), -0.1);
  EXPECT_DOUBLE_EQ(r(2), 0.05 * 1.5);
  EXPECT_NEAR(r.norm(), 0.5 * state_error(0.1, -0.2, 0.05, w3), 1e-15);
  EXPECT_EQ(state_error_vector(0.1, -0.2, 0.05, kPosition)(2), 0.0);
}

TEST(StateError, JetDerivativesAreTheAnalyticOnes) {
  // d e / d(dx, dy, dyaw) = (dx, dy, w^2 dyaw) / e for the pose norm.
  const StateErrorNorm w2{ErrorNorm::kPose, 2.0};
  const Jet3 dx(0.3, 0), dy(-0.4, 1), dyaw(0.25, 2);
  const Jet3 e = state_error(dx, dy, dyaw, w2);
  const double ev = std::sqrt(0.09 + 0.16 + 0.25);
  EXPECT_NEAR(e.a, ev, 1e-15);
  EXPECT_NEAR(e.v[0], 0.3 / ev, 1e-12);
  EXPECT_NEAR(e.v[1], -0.4 / ev, 1e-12);
  EXPECT_NEAR(e.v[2], 4.0 * 0.25 / ev, 1e-12);
  // The heading component's derivative through the wrap is the weight times the scale, also for
  // a difference outside (-pi, pi].
  const Eigen::Matrix<Jet3, 3, 1> r = state_error_vector(Jet3(0.0), Jet3(0.0), Jet3(6.0, 2), w2, 0.5);
  EXPECT_NEAR(r(2).a, (6.0 - 2 * kPi) * 1.0, 1e-12);
  EXPECT_NEAR(r(2).v[2], 1.0, 1e-12);
  // And the value part of every Jet computation equals the double one.
  EXPECT_DOUBLE_EQ(state_error(Jet3(0.3), Jet3(-0.4), Jet3(0.25), w2).a, state_error(0.3, -0.4, 0.25, w2));
}

TEST(TrajectoryDeviations, StoresEOneToHAndTauIsTheirMaximum) {
  Eigen::MatrixX3d canonical(4, 3), realized(4, 3);
  canonical << 0, 0, 0, 1, 0, 0, 2, 0, 0, 3, 0, 0;
  realized << 0, 0, 0, 1, 0.1, 0, 1.5, 0, 0, 2.8, 0, 0.1;
  Eigen::VectorXd e;
  const double tau = trajectory_deviations(canonical, realized, kPose, e);
  ASSERT_EQ(e.size(), 3);  // e_0 = 0 is not stored
  EXPECT_DOUBLE_EQ(e(0), 0.1);
  EXPECT_DOUBLE_EQ(e(1), 0.5);
  EXPECT_NEAR(e(2), std::sqrt(0.2 * 0.2 + 0.1 * 0.1), 1e-12);
  EXPECT_EQ(tau, e(1));  // the same double
  EXPECT_EQ(max_deviation(e), tau);
  // Position norm: the heading error at the last step no longer counts.
  trajectory_deviations(canonical, realized, kPosition, e);
  EXPECT_NEAR(e(2), 0.2, 1e-15);
}

TEST(TrajectoryDeviations, ZeroHorizonAndIdenticalTrajectoriesGiveZero) {
  Eigen::MatrixX3d one(1, 3);
  one << 1, 2, 3;
  Eigen::VectorXd e;
  EXPECT_EQ(trajectory_deviations(one, one, kPose, e), 0.0);
  EXPECT_EQ(e.size(), 0);
  Eigen::MatrixX3d traj = Eigen::MatrixX3d::Random(21, 3);
  traj.row(0) = traj.row(1);
  EXPECT_EQ(trajectory_deviations(traj, traj, kPose, e), 0.0);
  EXPECT_EQ(e.size(), 20);
}

TEST(TrajectoryDeviations, FloatDoubleAndJetAgree) {
  Eigen::MatrixX3d c = Eigen::MatrixX3d::Random(6, 3), r = Eigen::MatrixX3d::Random(6, 3);
  r.row(0) = c.row(0);
  c.col(2) *= 4.0;  // headings beyond pi, so the wrap matters
  Eigen::VectorXd ed;
  const double td = trajectory_deviations(c, r, kPose, ed);
  Eigen::VectorXf ef;
  const Eigen::MatrixX3f cf = c.cast<float>(), rf = r.cast<float>();
  const float tf = trajectory_deviations(cf, rf, kPose, ef);
  EXPECT_NEAR(tf, td, 1e-5);
  Eigen::Matrix<Jet3, Eigen::Dynamic, 3> cj = c.cast<Jet3>();
  Eigen::Matrix<Jet3, Eigen::Dynamic, 1> ej;
  const Jet3 tj = trajectory_deviations(cj, r, kPose, ej);
  EXPECT_NEAR(tj.a, td, 1e-12);
  for (int j = 0; j < 5; ++j) EXPECT_NEAR(ej(j).a, ed(j), 1e-12) << j;
}

TEST(OdometryInterpolator, LinearPositionsUnwrappedYawAndHeldEnds) {
  OdometryStream o;
  o.push_back(0.0, 0.0, 1.0, 3.0);
  o.push_back(1.0, 2.0, 3.0, -3.0);  // +0.283 rad the short way round, through +-pi
  o.push_back(2.0, 2.0, 3.0, -2.9);
  const OdometryInterpolator odom(o);
  const double step = 2 * kPi - 6.0;
  EXPECT_NEAR(odom.unwrapped_yaw()[1], 3.0 + step, 1e-12);
  EXPECT_NEAR(odom.unwrapped_yaw()[2], 3.0 + step + 0.1, 1e-12);
  Eigen::Vector3d p = odom.pose(0.25);
  EXPECT_DOUBLE_EQ(p(0), 0.5);
  EXPECT_DOUBLE_EQ(p(1), 1.5);
  EXPECT_NEAR(p(2), 3.0 + 0.25 * step, 1e-12);
  p = odom.pose(0.75);
  EXPECT_NEAR(p(2), 3.0 + 0.75 * step - 2 * kPi, 1e-12);  // wrapped to (-pi, pi]
  EXPECT_EQ(odom.pose(-1.0), Eigen::Vector3d(0.0, 1.0, 3.0));  // before the stream: the first row
  EXPECT_NEAR(odom.pose(5.0)(2), -2.9, 1e-12);                  // after it: the last
  EXPECT_EQ(odom.row_at_or_before(-1.0), 0u);
  EXPECT_EQ(odom.row_at_or_before(1.0), 1u);
  EXPECT_EQ(odom.row_at_or_before(1.5), 1u);
  EXPECT_EQ(odom.row_at_or_before(9.0), 2u);
  // A row's own time gives the row exactly.
  EXPECT_EQ(odom.pose(1.0)(0), 2.0);
}

}  // namespace
}  // namespace mepnav
