// The canonical model of the paper: a discretised Dubins car (paper Eq. 7),
//   chi_{t+1} = chi_t + dt v cos(phi_t)
//   y_{t+1}   = y_t   + dt v sin(phi_t)
//   phi_{t+1} = phi_t + dt omega
// with state x = (chi, y, phi) in the world frame (REP-103, yaw counter-clockwise) and control
// u = (v, omega). The calibrated extension (docs/calibration.md) scales the commands by gains k_v,
// k_omega and optionally passes them through first-order lags; with the defaults (1, 1, no lag) this
// is exactly Eq. 7. The command delay is a property of the command stream and is applied where the
// stream is resampled (labeler, calibration), not here.
#pragma once

#include <Eigen/Core>
#include <cmath>

#include "mepnav/config.hpp"

namespace mepnav {

/// Templated on Scalar so that the same code runs in float (planner), double (labeler) and with
/// Ceres Jets (calibration, where the parameters themselves are Jets).
template <class Scalar>
class DubinsModel {
 public:
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;  ///< (x, y, yaw)
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;  ///< (v, omega)
  /// One control per row: row t is u_t = (v_t, omega_t). Column-major (Eigen default).
  using Controls = Eigen::Matrix<Scalar, Eigen::Dynamic, 2>;
  /// One state per row: row t is x_t = (x, y, yaw). Column-major.
  using States = Eigen::Matrix<Scalar, Eigen::Dynamic, 3>;
  /// Batch arrays: (N, T), element (i, t) is sample i at time t. Column-major, so the batch is the
  /// fast (contiguous) dimension and every time step is one vectorised column operation.
  using BatchArray = Eigen::Array<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

  DubinsModel() = default;
  explicit DubinsModel(const ModelOptions& o)
      : dt(Scalar(o.dt)),
        v_max(Scalar(o.v_max)),
        omega_max(Scalar(o.omega_max)),
        speed_gain(Scalar(o.speed_gain)),
        yaw_rate_gain(Scalar(o.yaw_rate_gain)),
        lag_v(Scalar(o.lag_v)),
        lag_omega(Scalar(o.lag_omega)) {}

  /// Same parameters in another scalar type (e.g. float for the planner, Jet for Ceres).
  template <class Other>
  DubinsModel<Other> cast() const {
    DubinsModel<Other> m;
    m.dt = Other(dt); m.v_max = Other(v_max); m.omega_max = Other(omega_max);
    m.speed_gain = Other(speed_gain); m.yaw_rate_gain = Other(yaw_rate_gain);
    m.lag_v = Other(lag_v); m.lag_omega = Other(lag_omega);
    return m;
  }

  /// Eq. 7 with gains: one explicit Euler step; the position uses the heading before the step.
  /// `rates` are the realized (v, omega) after gains and lags.
  static Vector3 step_with_rates(const Vector3& x, const Scalar& v, const Scalar& omega, const Scalar& dt) {
    using std::cos;
    using std::sin;
    Vector3 next;
    next(0) = x(0) + dt * v * cos(x(2));
    next(1) = x(1) + dt * v * sin(x(2));
    next(2) = x(2) + dt * omega;
    return next;
  }

  /// One step of the canonical model without lag: x_{t+1} = f(x_t, u_t). Yaw is not wrapped (it is
  /// a continuous quantity through a rollout; compare headings with wrap_angle).
  Vector3 step(const Vector3& x, const Vector2& u) const {
    return step_with_rates(x, speed_gain * u(0), yaw_rate_gain * u(1), dt);
  }

  /// Rolls out H = u.rows() controls from x0: states.row(0) = x0, states.row(t+1) = f(x_t, u_t),
  /// so states has H + 1 rows. With lags, the realized rates start at `initial_rates` (defaults to
  /// the first command's steady state, which makes a lag invisible on a constant command) and
  /// follow r_{t+1} = r_t + a (k u_t - r_t) with a = 1 - exp(-dt / T), the exact discretisation of
  /// a first-order lag, and the step uses the updated rate (docs/calibration.md).
  void rollout(const Vector3& x0, const Controls& u, States& states,
               const Vector2* initial_rates = nullptr) const {
    using std::exp;
    const Eigen::Index horizon = u.rows();
    states.resize(horizon + 1, 3);
    states.row(0) = x0.transpose();
    Scalar rv = initial_rates ? (*initial_rates)(0) : Scalar(speed_gain * (horizon > 0 ? u(0, 0) : Scalar(0)));
    Scalar rw = initial_rates ? (*initial_rates)(1) : Scalar(yaw_rate_gain * (horizon > 0 ? u(0, 1) : Scalar(0)));
    const bool has_lag_v = lag_v > Scalar(0), has_lag_w = lag_omega > Scalar(0);
    const Scalar av = has_lag_v ? Scalar(1) - exp(-dt / lag_v) : Scalar(1);
    const Scalar aw = has_lag_w ? Scalar(1) - exp(-dt / lag_omega) : Scalar(1);
    Vector3 x = x0;
    for (Eigen::Index t = 0; t < horizon; ++t) {
      // The lag filters the command before it acts, so the step uses the updated rate; without a
      // lag (a = 1) this is exactly r_t = k u_t, Eq. 7.
      rv = has_lag_v ? Scalar(rv + av * (speed_gain * u(t, 0) - rv)) : Scalar(speed_gain * u(t, 0));
      rw = has_lag_w ? Scalar(rw + aw * (yaw_rate_gain * u(t, 1) - rw)) : Scalar(yaw_rate_gain * u(t, 1));
      x = step_with_rates(x, rv, rw, dt);
      states.row(t + 1) = x.transpose();
    }
  }

  /// The realized rates (after gains and lags) at the end of a command history u_{-W}..u_{-1} (rows
  /// in time order), starting from the first row's steady state and following the same exact
  /// first-order update as rollout(). Passed as rollout()'s initial_rates, the lag state of a window
  /// continues from the commands before it instead of restarting at steady state (the calibration
  /// does this, docs/calibration.md). Without lags this is just the gains times the last command.
  Vector2 lagged_rates(const Controls& history) const {
    using std::exp;
    Vector2 r(Scalar(0), Scalar(0));
    if (history.rows() == 0) return r;
    r(0) = speed_gain * history(0, 0);
    r(1) = yaw_rate_gain * history(0, 1);
    const Scalar av = lag_v > Scalar(0) ? Scalar(Scalar(1) - exp(-dt / lag_v)) : Scalar(1);
    const Scalar aw = lag_omega > Scalar(0) ? Scalar(Scalar(1) - exp(-dt / lag_omega)) : Scalar(1);
    for (Eigen::Index t = 1; t < history.rows(); ++t) {
      r(0) = r(0) + av * (speed_gain * history(t, 0) - r(0));
      r(1) = r(1) + aw * (yaw_rate_gain * history(t, 1) - r(1));
    }
    return r;
  }

  /// Batched rollout of N control sequences of H steps from one start state (the planner's shape).
  ///   v, omega:  (N, H) commands, element (i, t) = u_{i,t}
  ///   x, y, yaw: (N, H + 1) outputs, column 0 = x0 for every sample, column t + 1 = f(x_t, u_t)
  /// Lags start from each sample's first command (as in rollout()). No allocation when the outputs
  /// already have the right size.
  void rollout_batch(const Vector3& x0, const BatchArray& v, const BatchArray& omega, BatchArray& x,
                     BatchArray& y, BatchArray& yaw) const {
    using std::exp;
    const Eigen::Index n = v.rows(), horizon = v.cols();
    x.resize(n, horizon + 1);
    y.resize(n, horizon + 1);
    yaw.resize(n, horizon + 1);
    x.col(0).setConstant(x0(0));
    y.col(0).setConstant(x0(1));
    yaw.col(0).setConstant(x0(2));
    const bool has_lag = lag_v > Scalar(0) || lag_omega > Scalar(0);
    if (!has_lag) {
      for (Eigen::Index t = 0; t < horizon; ++t) {
        const auto step_v = (dt * speed_gain) * v.col(t);
        x.col(t + 1) = x.col(t) + step_v * yaw.col(t).cos();
        y.col(t + 1) = y.col(t) + step_v * yaw.col(t).sin();
        yaw.col(t + 1) = yaw.col(t) + (dt * yaw_rate_gain) * omega.col(t);
      }
      return;
    }
    const Scalar av = lag_v > Scalar(0) ? Scalar(1) - exp(-dt / lag_v) : Scalar(1);
    const Scalar aw = lag_omega > Scalar(0) ? Scalar(1) - exp(-dt / lag_omega) : Scalar(1);
    Eigen::Array<Scalar, Eigen::Dynamic, 1> rv = speed_gain * v.col(0), rw = yaw_rate_gain * omega.col(0);
    for (Eigen::Index t = 0; t < horizon; ++t) {
      rv += av * (speed_gain * v.col(t) - rv);
      rw += aw * (yaw_rate_gain * omega.col(t) - rw);
      x.col(t + 1) = x.col(t) + dt * rv * yaw.col(t).cos();
      y.col(t + 1) = y.col(t) + dt * rv * yaw.col(t).sin();
      yaw.col(t + 1) = yaw.col(t) + dt * rw;
    }
  }

  /// Clips a command to the limits: v in [v_min, v_max] (v_min = 0, or -v_max when reverse is
  /// allowed), omega in [-omega_max, omega_max].
  Vector2 clip(const Vector2& u, bool allow_reverse = false) const {
    const Scalar v_lo = allow_reverse ? Scalar(-v_max) : Scalar(0);
    Vector2 out;
    out(0) = u(0) < v_lo ? v_lo : (u(0) > v_max ? v_max : u(0));
    out(1) = u(1) < -omega_max ? Scalar(-omega_max) : (u(1) > omega_max ? omega_max : u(1));
    return out;
  }

  Scalar dt = Scalar(0.1);
  Scalar v_max = Scalar(0.8);
  Scalar omega_max = Scalar(1.0);
  Scalar speed_gain = Scalar(1);
  Scalar yaw_rate_gain = Scalar(1);
  Scalar lag_v = Scalar(0);      ///< s; 0 = no lag
  Scalar lag_omega = Scalar(0);  ///< s; 0 = no lag
};

using DubinsModeld = DubinsModel<double>;
using DubinsModelf = DubinsModel<float>;

}  // namespace mepnav
