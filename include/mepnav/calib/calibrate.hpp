// Calibration of the canonical model (docs/calibration.md): fit the speed gain k_v, the yaw-rate gain
// k_omega, the command delay d and optionally first-order lag time constants T_v, T_omega of
// DubinsModel (paper Eq. 7 plus the calibrated extension) to recorded runs, by robust nonlinear
// least squares (Ceres) over the labeler's windows.
//
// The paper chose its traversability bias beta because "there always existed some level of baseline
// error between the realized and canonical state trajectories". A model fitted on benign terrain
// shrinks that baseline, so that tau (paper Eq. 1) measures the terrain rather than the model.
#pragma once

#include <ceres/jet.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <iosfwd>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/label/labeler.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/model/angles.hpp"
#include "mepnav/model/dubins.hpp"
#include "mepnav/model/held_command.hpp"

namespace mepnav::calib {

/// The plain value of a double or of a (possibly nested) Ceres Jet: used only to choose the
/// interpolation segment, which is piecewise constant in the delay.
inline double scalar_value(double x) { return x; }
template <class T, int N>
double scalar_value(const ceres::Jet<T, N>& j) {
  return scalar_value(j.a);
}

/// The command stream sampled at a continuous time s, by linear interpolation between the stream's
/// samples (no longer what the windows use: see window_commands). With a Jet time the derivative is the segment's
/// slope, so the delay is differentiable everywhere except at the samples themselves (where either
/// one-sided slope is a valid subgradient). Outside the stream the end value is held (derivative 0);
/// calibration windows are chosen so that this never happens inside the delay bounds.
/// `commands` must have strictly increasing t and at least one sample.
template <class T>
void interpolate_command(const CommandStream& commands, const T& s, T& v, T& omega) {
  const std::vector<double>& t = commands.t;
  const double s0 = scalar_value(s);
  if (t.size() == 1 || s0 <= t.front()) {
    v = T(commands.v.front());
    omega = T(commands.omega.front());
    return;
  }
  if (s0 >= t.back()) {
    v = T(commands.v.back());
    omega = T(commands.omega.back());
    return;
  }
  // i: the last sample at or before s0, so t[i] <= s0 < t[i + 1].
  const std::size_t i = static_cast<std::size_t>(std::upper_bound(t.begin(), t.end(), s0) - t.begin()) - 1;
  const double span = t[i + 1] - t[i];
  const T frac = (s - T(t[i])) / span;
  v = T(commands.v[i]) + frac * (commands.v[i + 1] - commands.v[i]);
  omega = T(commands.omega[i]) + frac * (commands.omega[i + 1] - commands.omega[i]);
}

/// One window: H = label.horizon steps starting at grid time t0 of one run.
struct Window {
  std::size_t run = 0;  ///< index into the runs given to calibrate()
  double t0 = 0.0;      ///< s, grid time of the start state
  /// Realized states xhat_0..xhat_H resampled from odometry at t0 + j dt: row j = (x, y, yaw), yaw
  /// wrapped to (-pi, pi]. Column-major (Eigen default).
  Eigen::Matrix<double, Eigen::Dynamic, 3> realized;
};

/// Grid times that do not start a window, by reason (nothing is dropped silently).
struct WindowDrops {
  std::size_t gap = 0;             ///< the window (or its delayed command span) crosses a gap > label.max_gap
  std::size_t before_commands = 0; ///< commands at t0 - delay_bounds[1] (minus the lag history) precede the stream
  std::size_t past_end = 0;        ///< the window runs past the end of the odometry or command stream
  std::size_t total() const { return gap + before_commands + past_end; }
};

/// Cuts every run into windows: each run's grid starts at the later of its first odometry and first
/// command timestamps and has period model.dt; a window starts every calibrate.window_stride grid
/// steps where the whole window lies in valid data for every delay inside calibrate.delay_bounds.
/// Odometry is resampled by the labeler's OdometryInterpolator (linear, yaw unwrapped along the
/// stream, then wrapped), so windows and labels see the same realized states.
/// Throws mepnav::Error for a run whose streams are empty or not strictly increasing in time.
std::vector<Window> make_windows(const std::vector<RunLog>& runs, const Config& config, WindowDrops* drops = nullptr);

/// Boundaries of a step's command window closer than this to a send time snap to it (rounding of
/// t0 + j dt - d), as in the labeler (average_held_command).
inline constexpr double kCommandTimeSlack = 1e-9;

/// The commands acting at steps 0..H-1 of a window for a delay d: row j = the time average of the
/// held command signal over [t0 + j dt - d, t0 + (j + 1) dt - d) (average_held_command,
/// model/held_command.hpp). The robot applies the held signal continuously, d late; the model takes
/// one command per step, so the average over the step is what matches the robot and the fitted d is
/// the physical delay (sampling the command at t0 + j dt - d would bias d by about half a step).
/// Column-major (H, 2): column 0 = v, column 1 = omega.
template <class T>
Eigen::Matrix<T, Eigen::Dynamic, 2> window_commands(const CommandStream& commands, double t0, int horizon,
                                                    double dt, const T& delay) {
  Eigen::Matrix<T, Eigen::Dynamic, 2> u(horizon, 2);
  for (int j = 0; j < horizon; ++j) {
    T v, w;
    average_held_command(commands.t, commands.v, commands.omega, T(t0 + j * dt) - delay, dt, kCommandTimeSlack, v, w);
    u(j, 0) = v;
    u(j, 1) = w;
  }
  return u;
}

/// Grid steps of command history a window's lag state is run over (calibrate.lag_history when a lag
/// is fitted or the model has one, else 0: without lags the history does not matter).
int lag_history_steps(const Config& config);

/// The canonical rollout of one window: H + 1 states from the window's realized start state, with
/// the commands delayed by model.delay; when history > 0 the lag state starts from the `history`
/// grid steps of commands before the window (DubinsModel::lagged_rates), else at steady state.
template <class T>
void window_rollout(const DubinsModel<T>& model, const T& delay, const CommandStream& commands,
                    const Window& window, int horizon, int history, typename DubinsModel<T>::States& states) {
  const double dt = scalar_value(model.dt);
  const auto u = window_commands<T>(commands, window.t0, horizon, dt, delay);
  const auto& real = window.realized;
  const typename DubinsModel<T>::Vector3 x0(T(real(0, 0)), T(real(0, 1)), T(real(0, 2)));
  if (history > 0) {
    const auto past = window_commands<T>(commands, window.t0 - history * dt, history, dt, delay);
    const typename DubinsModel<T>::Vector2 rates = model.lagged_rates(past);
    model.rollout(x0, u, states, &rates);
  } else {
    model.rollout(x0, u, states);
  }
}

/// tau of one window as the labeler defines it (paper Eq. 1, trajectory_deviations in
/// model/trajectory_error.hpp): max over j = 0..H of the state error
/// between the canonical rollout of `model` (commands delayed by model.delay, lag history as in
/// window_rollout) and the realized states, in label.error_norm with label.heading_weight.
double window_tau(const ModelOptions& model, const LabelOptions& label, const CommandStream& commands,
                  const Window& window, int history = 0);

struct ParameterEstimate {
  double value = 0.0;    ///< the estimate (or the fixed value when not fitted)
  /// 1-sigma, cluster-robust: ceres::Covariance's (J^T J)^-1 in a sandwich with the per-cluster
  /// gradients (docs/calibration.md, "Uncertainty"); 0 when not fitted, NaN at a bound.
  double std_dev = 0.0;
  /// 1-sigma as if every residual were independent: ceres::Covariance x residual variance (smaller,
  /// optimistic with overlapping windows); for comparison.
  double std_dev_independent = 0.0;
  bool fitted = false;
  bool at_bound = false; ///< the estimate sits on a bound (std_dev is then NaN)
  /// Delay only: the cost is flat around the estimate (step-like commands, see docs/calibration.md);
  /// value is the middle of the flat stretch and std_dev that of a uniform distribution over it.
  bool flat = false;
};

struct CalibrationResult {
  ModelOptions model;  ///< the fitted model; parameters not fitted keep the input config's values
  ParameterEstimate speed_gain, yaw_rate_gain, delay, lag_v, lag_omega;
  TauStats tau_before;  ///< the input config's model, over the windows used (the labeler's statistics)
  TauStats tau_after;   ///< the fitted model, over the same windows
  std::size_t windows = 0;          ///< windows used in the fit
  std::size_t moving_windows = 0;   ///< windows with mean |commanded v| >= calibrate.min_speed
  std::size_t turning_windows = 0;  ///< windows with mean |commanded omega| >= calibrate.min_turn_rate
  WindowDrops drops;
  double residual_sigma = 0.0;      ///< sqrt(2 cost / (residuals - parameters)), the covariance scale
  int iterations = 0;                           ///< of the winning local fit
  double initial_cost = 0.0, final_cost = 0.0;  ///< Ceres costs of the winning local fit (1/2 sum rho)
  std::string solver_report;        ///< ceres::Solver::Summary::BriefReport()
};

/// Fits the parameters chosen by config.calibrate.fit_* (starting from config.model) over the
/// windows of make_windows, minimising sum over windows of rho(s_w), where s_w is the window's mean
/// squared state error (1/H) sum_{j=1..H} (dx_j^2 + dy_j^2 + (w wrap(dyaw_j))^2), rho the robust
/// loss with scale calibrate.loss_scale and w = label.heading_weight. The delay starts at the best
/// value of a coarse scan (dt/5) over delay_bounds, for each lag of a ladder when lags are fitted
/// (multi-start, lowest cost wins); a fine scan (dt/50) around the result then catches the
/// staircase cost of step-like commands (docs/calibration.md, "Solving"). Deterministic (one
/// thread). Ceres' iteration progress goes to `progress` when it is not null (mepnav-calibrate
/// passes std::cerr); nothing is printed otherwise.
///
/// Throws mepnav::Error with a clear message when: fewer than calibrate.min_windows windows are
/// usable; the gains are fitted but the robot never moved (speed gain not identifiable) or never
/// turned (yaw-rate gain not identifiable); the delay is fitted but the commands never change; the
/// solver fails; the covariance cannot be computed (parameters not identifiable from these runs).
CalibrationResult calibrate(const std::vector<RunLog>& runs, const Config& config,
                            std::ostream* progress = nullptr);

/// Parses the --fit list "gains,delay,lag" (any subset, comma separated) into calibrate.fit_*.
/// Throws mepnav::Error naming the unknown word.
void parse_fit_list(const std::string& list, CalibrateOptions& options);

/// The YAML that mepnav-calibrate writes: a `model:` section (dt, v_max, omega_max, speed_gain,
/// yaw_rate_gain, delay, lag_v, lag_omega) that every CLI accepts via --config, and an informational
/// `fit:` section (standard deviations, tau before and after, windows, loss) that config parsing
/// accepts and ignores. `runs` are listed in fit.runs.
std::string calibration_yaml(const CalibrationResult& result, const Config& config,
                             const std::vector<std::string>& runs);

/// A short human-readable report (estimates +- std, tau before/after, windows) for stdout.
std::string format_report(const CalibrationResult& result);

}  // namespace mepnav::calib
