// The model error of paper Eq. 1, defined once: the state error between a canonical state x_j
// (the Dubins rollout of Eq. 7 from the realized start) and the realized state xhat_j, the per-step
// deviations e_j of a window, and their maximum
//   tau = max_{j=0..H} e_j,   e_j = || x_j - xhat_j ||,   e_0 = 0 by construction (x_0 = xhat_0).
// The labeler (labels.csv), the calibration (its residuals and window_tau) and the simulator's
// oracle (OraclePredictor, counterfactual labels) all call these functions, so the norm cannot
// differ between them. Templated on Scalar so that float, double and Ceres Jets run the same code.
#pragma once

#include <Eigen/Core>
#include <cmath>

#include "mepnav/config.hpp"
#include "mepnav/model/angles.hpp"

namespace mepnav {

/// Which norm the state error uses (label.error_norm, label.heading_weight):
///   pose:     e = sqrt(dx^2 + dy^2 + (w wrap(dyaw))^2),  w = heading_weight, metres per radian
///   position: e = sqrt(dx^2 + dy^2)
struct StateErrorNorm {
  ErrorNorm norm = ErrorNorm::kPose;
  double heading_weight = 1.0;  ///< w, metres per radian; ignored for position

  static StateErrorNorm from(const LabelOptions& label) { return {label.error_norm, label.heading_weight}; }
  /// The heading's weight as it enters the error vector: w for pose, 0 for position.
  double effective_heading_weight() const { return norm == ErrorNorm::kPose ? heading_weight : 0.0; }
};

/// A heading difference wrapped to (-pi, pi], so that a full turn is no error. For double and float
/// without trigonometry (exact for in-range inputs, wrap_angle_fast); for any other Scalar (Ceres
/// Jets) by atan2(sin, cos), whose derivative is 1: wrapping subtracts a constant.
inline double wrap_heading_difference(double a) { return wrap_angle_fast(a); }
inline float wrap_heading_difference(float a) { return static_cast<float>(wrap_angle_fast(static_cast<double>(a))); }
template <class Scalar>
Scalar wrap_heading_difference(const Scalar& a) {
  return wrap_angle(a);
}

/// The state error as a vector whose Euclidean norm is `scale` times the state error:
///   (scale dx, scale dy, wrap(dyaw) (scale w)),  w = norm.effective_heading_weight(),
/// with d = canonical - realized. The calibration uses it as its residual block (scale 1/sqrt(H),
/// docs/calibration.md); state_error() is its norm with scale 1.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> state_error_vector(const Scalar& dx, const Scalar& dy, const Scalar& dyaw,
                                               const StateErrorNorm& norm, double scale = 1.0) {
  Eigen::Matrix<Scalar, 3, 1> r;
  r(0) = dx * scale;
  r(1) = dy * scale;
  r(2) = wrap_heading_difference(dyaw) * (norm.effective_heading_weight() * scale);
  return r;
}

/// The state error e between a canonical and a realized state, d = canonical - realized (paper
/// Eq. 1's norm). With Jets, note that sqrt has no derivative at 0: fit squared errors instead.
template <class Scalar>
Scalar state_error(const Scalar& dx, const Scalar& dy, const Scalar& dyaw, const StateErrorNorm& norm) {
  using std::sqrt;
  const Eigen::Matrix<Scalar, 3, 1> r = state_error_vector(dx, dy, dyaw, norm);
  return sqrt(r(0) * r(0) + r(1) * r(1) + r(2) * r(2));
}

/// The per-step deviations of one window and their maximum (paper Eq. 1).
///   canonical, realized: (H + 1, 3) states, row j = (x, y, yaw) at step j of the window (any yaw
///                        branch: differences are wrapped); row 0 is the common start state.
///   deviations:          resized to H; deviations(j - 1) = e_j, j = 1..H (e_0 = 0 is not stored).
/// Returns tau = max(0, e_1, ..., e_H): exactly the maximum of the stored doubles.
template <class Scalar, class CanonicalDerived, class RealizedDerived>
Scalar trajectory_deviations(const Eigen::MatrixBase<CanonicalDerived>& canonical,
                             const Eigen::MatrixBase<RealizedDerived>& realized, const StateErrorNorm& norm,
                             Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& deviations) {
  const Eigen::Index horizon = canonical.rows() - 1;
  deviations.resize(horizon < 0 ? 0 : horizon);
  Scalar tau = Scalar(0);  // j = 0 contributes 0 by construction
  for (Eigen::Index j = 1; j <= horizon; ++j) {
    const Scalar e = state_error<Scalar>(Scalar(canonical(j, 0) - realized(j, 0)), Scalar(canonical(j, 1) - realized(j, 1)),
                                         Scalar(canonical(j, 2) - realized(j, 2)), norm);
    deviations(j - 1) = e;
    if (tau < e) tau = e;
  }
  return tau;
}

/// tau of a window given its deviations: max(0, e_1, ..., e_H) (Eq. 1).
template <class Scalar>
Scalar max_deviation(const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& deviations) {
  Scalar tau = Scalar(0);
  for (Eigen::Index j = 0; j < deviations.size(); ++j)
    if (tau < deviations(j)) tau = deviations(j);
  return tau;
}

}  // namespace mepnav
