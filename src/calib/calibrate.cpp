#include "mepnav/calib/calibrate.hpp"

#include <ceres/autodiff_cost_function.h>
#include <ceres/covariance.h>
#include <ceres/iteration_callback.h>
#include <ceres/loss_function.h>
#include <ceres/problem.h>
#include <ceres/solver.h>
#include <yaml-cpp/yaml.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <memory>
#include <numeric>
#include <ostream>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/label/odometry_interpolator.hpp"
#include "mepnav/model/trajectory_error.hpp"

namespace mepnav::calib {

namespace {

// ---- stream checks and resampling ----

void check_times(const std::vector<double>& t, const RunLog& run, const char* file, const char* what) {
  const std::string path = (run.dir / file).string();
  if (t.empty()) throw Error({path, 0, 0, "t"}, std::string("the ") + what + " stream is empty");
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (!std::isfinite(t[i])) throw Error({path, static_cast<int>(i + 2), 0, "t"}, "timestamp is not finite");
    if (i > 0 && !(t[i] > t[i - 1]))
      throw Error({path, static_cast<int>(i + 2), 0, "t"}, "timestamps must be strictly increasing");
  }
}

void check_run(const RunLog& run) {
  check_times(run.odometry.t, run, "odometry.csv", "odometry");
  check_times(run.commands.t, run, "commands.csv", "command");
  const auto& o = run.odometry;
  const auto& c = run.commands;
  if (o.x.size() != o.size() || o.y.size() != o.size() || o.yaw.size() != o.size())
    throw Error({(run.dir / "odometry.csv").string()}, "odometry columns have different lengths");
  if (c.v.size() != c.size() || c.omega.size() != c.size())
    throw Error({(run.dir / "commands.csv").string()}, "command columns have different lengths");
  for (std::size_t i = 0; i < o.size(); ++i) {
    if (!std::isfinite(o.x[i]) || !std::isfinite(o.y[i]) || !std::isfinite(o.yaw[i]))
      throw Error({(run.dir / "odometry.csv").string(), static_cast<int>(i + 2), 0, "x,y,yaw"}, "value is not finite");
  }
  for (std::size_t i = 0; i < c.size(); ++i) {
    if (!std::isfinite(c.v[i]) || !std::isfinite(c.omega[i]))
      throw Error({(run.dir / "commands.csv").string(), static_cast<int>(i + 2), 0, "v,omega"}, "value is not finite");
  }
}

/// The gaps (t[i], t[i+1]) longer than max_gap, as (start, end) pairs in time order.
std::vector<std::pair<double, double>> find_gaps(const std::vector<double>& t, double max_gap) {
  std::vector<std::pair<double, double>> gaps;
  for (std::size_t i = 1; i < t.size(); ++i)
    if (t[i] - t[i - 1] > max_gap) gaps.emplace_back(t[i - 1], t[i]);
  return gaps;
}

/// True if some gap overlaps the open interval (a, b).
bool crosses_gap(const std::vector<std::pair<double, double>>& gaps, double a, double b) {
  auto it = std::upper_bound(gaps.begin(), gaps.end(), a,
                             [](double value, const std::pair<double, double>& g) { return value < g.second; });
  return it != gaps.end() && it->first < b;
}

// ---- the cost of one window ----

/// Residuals of one window: for j = 1..H, (x_j - xhat_j, y_j - yhat_j, w wrap(yaw_j - yawhat_j)) /
/// sqrt(H), so that the squared norm of the block is the window's mean squared state error and the
/// robust loss's scale reads as an RMS error in metres. Parameter blocks (one scalar each):
/// k_v, k_omega, d, T_v, T_omega.
struct WindowCost {
  const CommandStream* commands;
  const Window* window;
  double dt;
  int horizon;
  double heading_weight;
  int history;  ///< lag_history_steps

  template <class T>
  bool operator()(const T* kv, const T* kw, const T* d, const T* tv, const T* tw, T* r) const {
    DubinsModel<T> m;
    m.dt = T(dt);
    m.speed_gain = kv[0];
    m.yaw_rate_gain = kw[0];
    m.lag_v = tv[0];
    m.lag_omega = tw[0];
    typename DubinsModel<T>::States states;
    window_rollout<T>(m, d[0], *commands, *window, horizon, history, states);
    const auto& real = window->realized;
    // The pose norm's error vector (model/trajectory_error.hpp), whatever label.error_norm says:
    // the heading is part of the state the model must get right.
    const StateErrorNorm norm{ErrorNorm::kPose, heading_weight};
    const double scale = 1.0 / std::sqrt(static_cast<double>(horizon));
    for (int j = 1; j <= horizon; ++j) {
      const Eigen::Matrix<T, 3, 1> e = state_error_vector<T>(T(states(j, 0) - real(j, 0)), T(states(j, 1) - real(j, 1)),
                                                            T(states(j, 2) - real(j, 2)), norm, scale);
      T* rj = r + 3 * (j - 1);
      rj[0] = e(0);
      rj[1] = e(1);
      rj[2] = e(2);
    }
    return true;
  }
};

std::unique_ptr<ceres::LossFunction> make_loss(const CalibrateOptions& o) {
  switch (o.loss) {
    // Ceres' losses take the scale of the squared norm s: rho flattens past s = a^2 for a scale a.
    case RobustLoss::kCauchy: return std::make_unique<ceres::CauchyLoss>(o.loss_scale);
    case RobustLoss::kHuber: return std::make_unique<ceres::HuberLoss>(o.loss_scale);
    case RobustLoss::kNone: return nullptr;
  }
  return nullptr;
}

/// 1/2 sum rho(s_w) in double, the cost Ceres minimises (used for the delay scan).
double total_cost(const std::vector<RunLog>& runs, const std::vector<Window>& windows, const Config& config,
                  const ceres::LossFunction* loss, const double p[5]) {
  const int h = config.label.horizon;
  std::vector<double> r(3 * h);
  double cost = 0.0;
  for (const Window& w : windows) {
    WindowCost c{&runs[w.run].commands, &w, config.model.dt, h, config.label.heading_weight,
                 lag_history_steps(config)};
    c(&p[0], &p[1], &p[2], &p[3], &p[4], r.data());
    double s = 0.0;
    for (double v : r) s += v * v;
    if (loss) {
      double rho[3];
      loss->Evaluate(s, rho);
      s = rho[0];
    }
    cost += 0.5 * s;
  }
  return cost;
}

/// Prints Ceres' per-iteration summary (the same columns as minimizer_progress_to_stdout, which
/// would write to stdout) to a stream of our choosing: progress belongs on stderr.
class ProgressCallback : public ceres::IterationCallback {
 public:
  explicit ProgressCallback(std::ostream& out) : out_(out) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    if (s.iteration == 0)
      out_ << "calibrate: iter      cost      cost_change  |gradient|   |step|    tr_ratio  tr_radius\n";
    char line[200];
    std::snprintf(line, sizeof line, "calibrate: %4d % 12.6e % 10.3e % 10.3e % 9.3e % 9.3e % 9.3e\n", s.iteration,
                  s.cost, s.cost_change, s.gradient_max_norm, s.step_norm, s.relative_decrease,
                  s.trust_region_radius);
    out_ << line;
    return ceres::SOLVER_CONTINUE;
  }

 private:
  std::ostream& out_;
};

double clamp_to(double v, const std::array<double, 2>& b) { return std::min(std::max(v, b[0]), b[1]); }

std::string num(double v) {
  std::ostringstream s;
  s.precision(4);
  s << v;
  return s.str();
}

}  // namespace

// ---- windows ----

int lag_history_steps(const Config& config) {
  const bool lag = config.calibrate.fit_lag || config.model.lag_v > 0 || config.model.lag_omega > 0;
  return lag ? config.calibrate.lag_history : 0;
}

std::vector<Window> make_windows(const std::vector<RunLog>& runs, const Config& config, WindowDrops* drops_out) {
  const double dt = config.model.dt;
  const int h = config.label.horizon;
  const auto& cal = config.calibrate;
  const double d_lo = cal.fit_delay ? cal.delay_bounds[0] : config.model.delay;
  const double d_hi = cal.fit_delay ? cal.delay_bounds[1] : config.model.delay;
  const double eps = 1e-9;
  WindowDrops drops;
  std::vector<Window> windows;
  for (std::size_t r = 0; r < runs.size(); ++r) {
    const RunLog& run = runs[r];
    check_run(run);
    const auto& o = run.odometry;
    const auto& c = run.commands;
    const auto odom_gaps = find_gaps(o.t, config.label.max_gap);
    const auto cmd_gaps = find_gaps(c.t, config.label.max_gap);
    const OdometryInterpolator odometry(o);
    const double g0 = std::max(o.t.front(), c.t.front());
    const double g_end = std::min(o.t.back(), c.t.back());
    for (long k = 0;; k += cal.window_stride) {
      const double t0 = g0 + static_cast<double>(k) * dt;
      if (t0 > g_end + eps) break;
      const double t_end = t0 + h * dt;                      // last realized state
      const double c_lo = t0 - d_hi - lag_history_steps(config) * dt, c_hi = t0 + h * dt - d_lo;  // delayed command span (to the end of the last step's average)
      if (t_end > o.t.back() + eps || c_hi > c.t.back() + eps) {
        ++drops.past_end;
      } else if (c_lo < c.t.front() - eps) {
        ++drops.before_commands;
      } else if (crosses_gap(odom_gaps, t0, t_end) || crosses_gap(cmd_gaps, c_lo, c_hi)) {
        ++drops.gap;
      } else {
        Window w;
        w.run = r;
        w.t0 = t0;
        w.realized.resize(h + 1, 3);
        for (int j = 0; j <= h; ++j) w.realized.row(j) = odometry.pose(t0 + j * dt).transpose();
        windows.push_back(std::move(w));
      }
    }
  }
  if (drops_out) *drops_out = drops;
  return windows;
}

double window_tau(const ModelOptions& model, const LabelOptions& label, const CommandStream& commands,
                  const Window& window, int history) {
  const DubinsModeld m(model);
  const int h = label.horizon;
  DubinsModeld::States states;
  window_rollout<double>(m, model.delay, commands, window, h, history, states);
  Eigen::VectorXd deviations;
  return trajectory_deviations(states, window.realized, StateErrorNorm::from(label), deviations);
}

// ---- the fit, in three phases: windows, fit, uncertainty ----

namespace {

/// What the fit and uncertainty phases read: the runs, their windows, the configuration and the
/// robust loss (null for plain least squares).
struct FitContext {
  const std::vector<RunLog>& runs;
  const Config& config;
  const std::vector<Window>& windows;
  ceres::LossFunction* loss;
  int history;  ///< lag_history_steps(config)
};

/// The five parameters, one scalar block each in the order of WindowCost (k_v, k_omega, d, T_v,
/// T_omega), with their bounds and whether each is fitted.
struct Parameters {
  double p[5];
  const std::array<double, 2>* bounds[5];
  bool fitted[5];
  int free() const {
    int n = 0;
    for (int i = 0; i < 5; ++i) n += fitted[i];
    return n;
  }
};

/// One local fit. One Problem per start; the winner's Problem is kept for the covariance. The
/// parameter storage must outlive its Problem and stay at a fixed address.
struct Fit {
  std::unique_ptr<std::array<double, 5>> x;
  std::unique_ptr<ceres::Problem> problem;
  ceres::Solver::Summary summary;
};

/// The winning local fit and the flat stretch of the delay around it (fine scan).
struct FitOutcome {
  Fit best;
  double plateau_lo = 0.0, plateau_hi = 0.0;
};

/// Phase 1, windows: cuts the runs into windows (make_windows) and refuses a problem the data
/// cannot determine (too few windows, a gain without motion on its axis, a delay or lag without
/// changing commands). Fills result.drops, windows, moving_windows, turning_windows.
std::vector<Window> usable_windows(const std::vector<RunLog>& runs, const Config& config, CalibrationResult& result) {
  const auto& cal = config.calibrate;
  const int h = config.label.horizon;
  const double dt = config.model.dt;
  std::vector<Window> windows = make_windows(runs, config, &result.drops);
  result.windows = windows.size();
  auto dropped_text = [&] {
    return "dropped: " + std::to_string(result.drops.gap) + " crossing a gap > label.max_gap, " +
           std::to_string(result.drops.before_commands) + " before the (delayed) command stream starts, " +
           std::to_string(result.drops.past_end) + " past the end";
  };
  if (windows.size() < static_cast<std::size_t>(cal.min_windows)) {
    throw Error({"", 0, 0, "calibrate.min_windows"},
                "too few windows: " + std::to_string(windows.size()) + " usable windows of " + std::to_string(h) +
                    " steps, need at least " + std::to_string(cal.min_windows) + " (" + dropped_text() + ")");
  }

  // Identifiability: a gain is only seen through motion on its own axis.
  const double d_init = cal.fit_delay ? clamp_to(config.model.delay, cal.delay_bounds) : config.model.delay;
  double total_v_change = 0.0, total_w_change = 0.0;
  for (const Window& w : windows) {
    const auto u = window_commands<double>(runs[w.run].commands, w.t0, h, dt, d_init);
    if (u.col(0).cwiseAbs().mean() >= cal.min_speed) ++result.moving_windows;
    if (u.col(1).cwiseAbs().mean() >= cal.min_turn_rate) ++result.turning_windows;
    for (int j = 1; j < h; ++j) {
      total_v_change += std::fabs(u(j, 0) - u(j - 1, 0));
      total_w_change += std::fabs(u(j, 1) - u(j - 1, 1));
    }
  }
  const std::size_t need = static_cast<std::size_t>(cal.min_windows);
  if (cal.fit_gains && result.moving_windows < need) {
    throw Error({"", 0, 0, "calibrate.fit_gains"},
                "degenerate problem: the robot never moved (only " + std::to_string(result.moving_windows) + " of " +
                    std::to_string(windows.size()) + " windows have mean |commanded v| >= calibrate.min_speed = " +
                    num(cal.min_speed) + " m/s, need " + std::to_string(need) +
                    "), so the speed gain cannot be fitted; record a run that drives, or fit without gains");
  }
  if (cal.fit_gains && result.turning_windows < need) {
    throw Error({"", 0, 0, "calibrate.fit_gains"},
                "degenerate problem: the robot never turned (only " + std::to_string(result.turning_windows) +
                    " of " + std::to_string(windows.size()) +
                    " windows have mean |commanded omega| >= calibrate.min_turn_rate = " + num(cal.min_turn_rate) +
                    " rad/s, need " + std::to_string(need) +
                    "), so the yaw-rate gain cannot be fitted; record a run with turns, or fit without gains");
  }
  if ((cal.fit_delay || cal.fit_lag) && result.moving_windows + result.turning_windows < need) {
    throw Error({"", 0, 0, cal.fit_delay ? "calibrate.fit_delay" : "calibrate.fit_lag"},
                "degenerate problem: the robot neither moved nor turned in enough windows (" +
                    std::to_string(result.moving_windows + result.turning_windows) + ", need " +
                    std::to_string(need) + "), so the delay and lags cannot be fitted");
  }
  if ((cal.fit_delay || cal.fit_lag) && total_v_change + total_w_change < 1e-9) {
    throw Error({"", 0, 0, cal.fit_delay ? "calibrate.fit_delay" : "calibrate.fit_lag"},
                "degenerate problem: the commands never change, so the delay and lags cannot be fitted");
  }

  return windows;
}

/// The starting values: config.model clamped into the bounds of what is fitted (the delay as in
/// usable_windows, a lag of 0 moved inside the family).
Parameters initial_parameters(const Config& config) {
  const auto& cal = config.calibrate;
  const double d_init = cal.fit_delay ? clamp_to(config.model.delay, cal.delay_bounds) : config.model.delay;
  // Parameters: one scalar block each, in the order of WindowCost.
  Parameters params{{config.model.speed_gain, config.model.yaw_rate_gain, d_init, config.model.lag_v,
                 config.model.lag_omega},
                    {&cal.speed_gain_bounds, &cal.yaw_rate_gain_bounds, &cal.delay_bounds,
                                            &cal.lag_bounds, &cal.lag_bounds},
                    {cal.fit_gains, cal.fit_gains, cal.fit_delay, cal.fit_lag, cal.fit_lag}};
  double (&p)[5] = params.p;
  const std::array<double, 2>* const (&bounds)[5] = params.bounds;
  if (cal.fit_gains) { p[0] = clamp_to(p[0], *bounds[0]); p[1] = clamp_to(p[1], *bounds[1]); }
  if (cal.fit_lag) {
    // A lag of 0 is the boundary of the model family (no lag); start inside it.
    for (int i = 3; i < 5; ++i) p[i] = clamp_to(p[i] > 0 ? p[i] : 0.1, cal.lag_bounds);
  }

  return params;
}

/// Phase 2a, starting points for the local fits (see the comment inside).
std::vector<std::array<double, 5>> starting_points(const FitContext& c, const Parameters& params) {
  const std::vector<RunLog>& runs = c.runs;
  const Config& config = c.config;
  const std::vector<Window>& windows = c.windows;
  const auto& cal = config.calibrate;
  const double dt = config.model.dt;
  ceres::LossFunction* const loss = c.loss;
  const double (&p)[5] = params.p;
  // Starting points. The cost is not convex in the delay (commands repeat, and each grid sample
  // crossing a command step is a kink), and a delay and a lag both make the robot answer late, so a
  // local method started from one of them can settle with the other absorbing it. A coarse scan of
  // the delay (steps of dt/5) for each lag of a geometric ladder gives one start per lag; the local
  // fit runs from each and the lowest final cost wins (one start when no lag is fitted).
  std::vector<std::array<double, 5>> starts;
  {
    std::vector<double> delays{p[2]}, lags{p[3]};
    if (cal.fit_delay) {
      delays.clear();
      for (int i = 0;; ++i) {
        const double d = cal.delay_bounds[0] + i * dt / 5.0;
        if (d > cal.delay_bounds[1] + 1e-12) break;
        delays.push_back(d);
      }
    }
    if (cal.fit_lag) {
      lags.clear();
      for (double l = cal.lag_bounds[0]; l <= cal.lag_bounds[1] * 1.0001; l = std::max(2 * l, dt / 4)) lags.push_back(l);
    }
    for (double l : lags) {
      double best = std::numeric_limits<double>::infinity();
      std::array<double, 5> best_q{};
      for (double d : delays) {
        std::array<double, 5> q{p[0], p[1], d, cal.fit_lag ? l : p[3], cal.fit_lag ? l : p[4]};
        const double c = (delays.size() > 1) ? total_cost(runs, windows, config, loss, q.data()) : 0.0;
        if (c < best) { best = c; best_q = q; }
      }
      starts.push_back(best_q);
    }
  }

  return starts;
}

/// Phase 2b, the fit: a bounded local fit (Levenberg-Marquardt) from every start, the lowest final
/// cost wins; with a fitted delay a fine scan then looks for a better step of the staircase and
/// measures the flat stretch around the estimate.
FitOutcome fit_from(const FitContext& c, const Parameters& params, const std::vector<std::array<double, 5>>& starts,
                    std::ostream* progress) {
  const std::vector<RunLog>& runs = c.runs;
  const Config& config = c.config;
  const std::vector<Window>& windows = c.windows;
  const auto& cal = config.calibrate;
  const int h = config.label.horizon;
  const double dt = config.model.dt;
  ceres::LossFunction* const loss = c.loss;
  const int history = c.history;
  const std::array<double, 2>* const (&bounds)[5] = params.bounds;
  const bool (&fitted)[5] = params.fitted;
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = cal.max_iterations;
  options.num_threads = 1;  // same result on any machine
  options.function_tolerance = 1e-10;
  options.gradient_tolerance = 1e-12;
  options.parameter_tolerance = 1e-10;
  options.logging_type = ceres::SILENT;
  options.minimizer_progress_to_stdout = false;  // it writes to stdout; our callback writes to `progress`
  ProgressCallback callback(progress ? *progress : std::cerr);
  if (progress) options.callbacks.push_back(&callback);

  auto solve_from = [&](const std::array<double, 5>& start) {
    Fit fit;
    fit.x = std::make_unique<std::array<double, 5>>(start);
    double* x = fit.x->data();
    ceres::Problem::Options problem_options;
    problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    fit.problem = std::make_unique<ceres::Problem>(problem_options);
    for (const Window& w : windows) {
      auto* cost = new ceres::AutoDiffCostFunction<WindowCost, ceres::DYNAMIC, 1, 1, 1, 1, 1>(
          new WindowCost{&runs[w.run].commands, &w, dt, h, config.label.heading_weight, history}, 3 * h);
      fit.problem->AddResidualBlock(cost, loss, &x[0], &x[1], &x[2], &x[3], &x[4]);
    }
    for (int i = 0; i < 5; ++i) {
      if (fitted[i]) {
        fit.problem->SetParameterLowerBound(&x[i], 0, (*bounds[i])[0]);
        fit.problem->SetParameterUpperBound(&x[i], 0, (*bounds[i])[1]);
      } else {
        fit.problem->SetParameterBlockConstant(&x[i]);
      }
    }
    if (progress) {
      *progress << "calibrate: local fit from speed_gain " << x[0] << ", yaw_rate_gain " << x[1] << ", delay " << x[2]
                << " s, lags " << x[3] << ", " << x[4] << " s\n";
    }
    ceres::Solve(options, fit.problem.get(), &fit.summary);
    if (!fit.summary.IsSolutionUsable() || fit.summary.termination_type == ceres::FAILURE) {
      throw Error("calibration solver failed: " + fit.summary.message);
    }
    return fit;
  };
  FitOutcome outcome;
  Fit& best = outcome.best;
  for (const auto& start : starts) {
    Fit fit = solve_from(start);
    if (!best.problem || fit.summary.final_cost < best.summary.final_cost) best = std::move(fit);
  }

  // With step-like commands (a joystick, a planner holding each command for dt) the cost is a
  // staircase in the delay: point samples of the command move only when t - d crosses a command
  // change, so the local fit cannot leave the step it started on. A fine scan (dt/50) around the
  // local optimum with the fitted gains finds a better step if there is one; the local fit then
  // runs again from it. The scan also measures the flat stretch around the estimate, reported as
  // the delay's uncertainty when the delay's derivative vanishes (see below).
  double& plateau_lo = outcome.plateau_lo;
  double& plateau_hi = outcome.plateau_hi;
  auto fine_scan = [&](const std::array<double, 5>& at, double& best_d, double& best_cost) {
    const double step = dt / 50.0;
    best_d = at[2];
    best_cost = total_cost(runs, windows, config, loss, at.data());
    std::vector<std::pair<double, double>> costs;
    for (int i = -50; i <= 50; ++i) {
      const double d = at[2] + i * step;
      if (d < cal.delay_bounds[0] - 1e-12 || d > cal.delay_bounds[1] + 1e-12) continue;
      std::array<double, 5> q = at;
      q[2] = d;
      costs.emplace_back(d, total_cost(runs, windows, config, loss, q.data()));
      if (costs.back().second < best_cost * (1 - 1e-12)) { best_cost = costs.back().second; best_d = d; }
    }
    // The contiguous stretch of scanned delays around at[2] whose cost equals its own.
    const double c0 = total_cost(runs, windows, config, loss, at.data());
    const double tol = 1e-9 * std::fabs(c0) + 1e-15;
    plateau_lo = plateau_hi = at[2];
    std::size_t centre = 0;
    while (centre + 1 < costs.size() && costs[centre].first < at[2] - 1e-12) ++centre;
    for (std::size_t i = centre + 1; i-- > 0 && std::fabs(costs[i].second - c0) <= tol;) plateau_lo = costs[i].first;
    for (std::size_t i = centre; i < costs.size() && std::fabs(costs[i].second - c0) <= tol; ++i) plateau_hi = costs[i].first;
  };
  if (cal.fit_delay) {
    double d_new = 0.0, c_new = 0.0;
    fine_scan(*best.x, d_new, c_new);
    if (d_new != (*best.x)[2]) {
      std::array<double, 5> start = *best.x;
      start[2] = d_new;
      Fit fit = solve_from(start);
      if (fit.summary.final_cost < best.summary.final_cost) best = std::move(fit);
      fine_scan(*best.x, d_new, c_new);
    }
  }
  return outcome;
}

/// The cluster-robust ("sandwich") covariance A^-1 B A^-1 of the free parameters (see
/// estimate_uncertainty): a_inv = A^-1 from ceres::Covariance over free_blocks (pointers into q,
/// the fitted parameters), B from the robust cost's gradients summed per cluster of consecutive
/// windows spanning H grid steps. Returns a_inv when nothing is free.
Eigen::MatrixXd cluster_robust_covariance(const FitContext& c, const double* q,
                                          const std::vector<const double*>& free_blocks, const Eigen::MatrixXd& a_inv) {
  const std::vector<RunLog>& runs = c.runs;
  const Config& config = c.config;
  const std::vector<Window>& windows = c.windows;
  const int h = config.label.horizon;
  const double dt = config.model.dt;
  ceres::LossFunction* const loss = c.loss;
  const int history = c.history;
  const std::size_t k = free_blocks.size();
  if (k == 0) return a_inv;
  Eigen::MatrixXd b = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(k));
  Eigen::VectorXd g_cluster = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(k));
  std::vector<double> r(3 * static_cast<std::size_t>(h));
  std::vector<std::vector<double>> jac(5, std::vector<double>(r.size()));
  double* jac_ptr[5] = {jac[0].data(), jac[1].data(), jac[2].data(), jac[3].data(), jac[4].data()};
  const double* params[5] = {&q[0], &q[1], &q[2], &q[3], &q[4]};
  std::size_t clusters = 0;
  long current = -1;
  std::size_t current_run = 0;
  double run_t0 = 0.0;
  for (std::size_t wi = 0; wi < windows.size(); ++wi) {
    const Window& w = windows[wi];
    if (wi == 0 || w.run != current_run) { current_run = w.run; run_t0 = w.t0; current = -1; }
    const long cluster = static_cast<long>(std::floor((w.t0 - run_t0) / (h * dt) + 1e-9));
    if (cluster != current) {
      if (wi > 0) { b += g_cluster * g_cluster.transpose(); ++clusters; }
      g_cluster.setZero();
      current = cluster;
    }
    const ceres::AutoDiffCostFunction<WindowCost, ceres::DYNAMIC, 1, 1, 1, 1, 1> cost(
        new WindowCost{&runs[w.run].commands, &w, dt, h, config.label.heading_weight, history}, 3 * h);
    cost.Evaluate(params, r.data(), jac_ptr);
    double s2 = 0.0;
    for (double v : r) s2 += v * v;
    double rho[3] = {s2, 1.0, 0.0};
    if (loss) loss->Evaluate(s2, rho);
    for (std::size_t i = 0; i < k; ++i) {
      const int block = static_cast<int>(free_blocks[i] - q);
      double dot = 0.0;
      for (std::size_t n = 0; n < r.size(); ++n) dot += jac[static_cast<std::size_t>(block)][n] * r[n];
      g_cluster(static_cast<Eigen::Index>(i)) += rho[1] * dot;  // d(rho(s)/2)/dparam
    }
  }
  b += g_cluster * g_cluster.transpose();
  ++clusters;
  if (clusters > 1) b *= static_cast<double>(clusters) / static_cast<double>(clusters - 1);
  return a_inv * b * a_inv;
}

/// Phase 3, uncertainty: residual scale, parameters on a bound, the flat delay, the cluster-robust
/// covariance; fills result.residual_sigma and every ParameterEstimate (values from params.p, the
/// fitted values). problem is the winning fit's, q its parameter storage.
void estimate_uncertainty(const FitContext& c, const Parameters& params, ceres::Problem* problem, double* q,
                          const ceres::Solver::Summary& summary, const FitOutcome& outcome, CalibrationResult& result) {
  const Config& config = c.config;
  const std::vector<Window>& windows = c.windows;
  const int h = config.label.horizon;
  const double dt = config.model.dt;
  const double (&p)[5] = params.p;
  const std::array<double, 2>* const (&bounds)[5] = params.bounds;
  const bool (&fitted)[5] = params.fitted;
  const int free_parameters = params.free();
  const double plateau_lo = outcome.plateau_lo, plateau_hi = outcome.plateau_hi;
  // Covariance of the free parameters: (J^T J)^-1 at the solution, scaled by the residual variance
  // estimated from the fit (Ceres assumes unit-variance residuals).
  const std::size_t m = 3 * static_cast<std::size_t>(h) * windows.size();
  result.residual_sigma = m > static_cast<std::size_t>(free_parameters)
                              ? std::sqrt(2.0 * summary.final_cost / static_cast<double>(m - free_parameters))
                              : 0.0;
  // A parameter on a bound is not at a stationary point of the cost (and a lag at its lower bound
  // has a vanishing derivative), so it is left out of the covariance and reported as at_bound.
  bool on_bound[5] = {false, false, false, false, false};
  for (int i = 0; i < 5; ++i) {
    if (!fitted[i]) continue;
    const double span = (*bounds[i])[1] - (*bounds[i])[0];
    on_bound[i] = std::fabs(p[i] - (*bounds[i])[0]) < 1e-6 * span || std::fabs(p[i] - (*bounds[i])[1]) < 1e-6 * span;
  }
  ceres::Covariance::Options cov_options;
  cov_options.algorithm_type = ceres::DENSE_SVD;
  cov_options.null_space_rank = 0;  // rank deficient -> Compute fails -> degenerate
  cov_options.num_threads = 1;
  ceres::Covariance covariance(cov_options);
  std::vector<std::pair<const double*, const double*>> blocks;
  for (int i = 0; i < 5; ++i) {
    if (fitted[i] && on_bound[i]) problem->SetParameterBlockConstant(&q[i]);
    if (fitted[i] && !on_bound[i]) blocks.emplace_back(&q[i], &q[i]);
  }
  // A fitted parameter whose derivative vanishes on every window cannot have a covariance. For the
  // delay that is the staircase case: its estimate is the middle of the flat stretch found by the
  // fine scan, and its standard deviation that of a uniform distribution over the stretch.
  bool delay_flat = false;
  if (!blocks.empty()) {
    ceres::Problem::EvaluateOptions eval;
    for (const auto& b : blocks) eval.parameter_blocks.push_back(const_cast<double*>(b.first));
    ceres::CRSMatrix jacobian;
    double cost = 0.0;
    problem->Evaluate(eval, &cost, nullptr, nullptr, &jacobian);
    std::vector<double> norm2(static_cast<std::size_t>(jacobian.num_cols), 0.0);
    for (int r = 0; r < jacobian.num_rows; ++r)
      for (int k = jacobian.rows[r]; k < jacobian.rows[r + 1]; ++k)
        norm2[static_cast<std::size_t>(jacobian.cols[k])] += jacobian.values[k] * jacobian.values[k];
    const char* names[5] = {"speed_gain", "yaw_rate_gain", "delay", "lag_v", "lag_omega"};
    std::vector<std::pair<const double*, const double*>> kept;
    for (std::size_t c = 0; c < blocks.size(); ++c) {
      if (norm2[c] > 0.0) { kept.push_back(blocks[c]); continue; }
      const int i = static_cast<int>(blocks[c].first - q);
      if (i == 2) {
        delay_flat = true;
        problem->SetParameterBlockConstant(&q[2]);
        continue;
      }
      throw Error(std::string("degenerate problem: ") + names[i] +
                  " has no effect on any window (its derivative is zero everywhere), so it cannot be fitted; "
                  "fit fewer parameters with --fit");
    }
    blocks = kept;
  }
  // Ask for every pair: the sandwich below needs the whole (J^T J)^-1.
  std::vector<const double*> free_blocks;
  for (const auto& b : blocks) free_blocks.push_back(b.first);
  blocks.clear();
  for (std::size_t a = 0; a < free_blocks.size(); ++a)
    for (std::size_t b = a; b < free_blocks.size(); ++b) blocks.emplace_back(free_blocks[a], free_blocks[b]);
  if (!blocks.empty() && !covariance.Compute(blocks, problem)) {
    std::ostringstream values;
    const char* names[5] = {"speed_gain", "yaw_rate_gain", "delay", "lag_v", "lag_omega"};
    for (int i = 0; i < 5; ++i) if (fitted[i]) values << " " << names[i] << " = " << num(p[i]);
    throw Error("degenerate problem: the covariance of the fitted parameters cannot be computed (the Jacobian is "
                "rank deficient at" + values.str() + ": these runs do not determine every fitted parameter; "
                "fit fewer with --fit)");
  }
  // Standard deviations. ceres::Covariance gives (J^T J)^-1 with the robust loss applied, which is
  // the covariance only if every residual is independent with unit variance. Neither holds here:
  // overlapping windows reuse the same odometry samples (window_stride 1 counts each sample in up
  // to H windows) and the residuals within one window share its start state. So the reported
  // std_dev is the cluster-robust ("sandwich") estimate  A^-1 B A^-1  with A^-1 from Ceres and
  // B = G/(G-1) sum_c g_c g_c^T, g_c the gradient of the robust cost summed over cluster c of
  // consecutive windows spanning H grid steps (G clusters). std_dev_independent keeps Ceres' figure
  // scaled by the residual variance, for comparison.
  const std::size_t k = free_blocks.size();
  Eigen::MatrixXd a_inv = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(k));
  for (std::size_t i = 0; i < k; ++i)
    for (std::size_t j = i; j < k; ++j) {
      double v = 0.0;
      covariance.GetCovarianceBlock(free_blocks[i], free_blocks[j], &v);
      a_inv(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = v;
      a_inv(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(i)) = v;
    }
  const Eigen::MatrixXd sandwich = cluster_robust_covariance(c, q, free_blocks, a_inv);
  auto free_index = [&](int i) {
    for (std::size_t j = 0; j < k; ++j) if (free_blocks[j] == &q[i]) return static_cast<Eigen::Index>(j);
    return Eigen::Index(-1);
  };

  ParameterEstimate* estimates[5] = {&result.speed_gain, &result.yaw_rate_gain, &result.delay, &result.lag_v,
                                     &result.lag_omega};
  for (int i = 0; i < 5; ++i) {
    ParameterEstimate& e = *estimates[i];
    e.value = p[i];
    e.fitted = fitted[i];
    if (!fitted[i]) continue;
    e.at_bound = on_bound[i];
    if (on_bound[i]) {
      e.std_dev = e.std_dev_independent = std::numeric_limits<double>::quiet_NaN();
      continue;
    }
    if (i == 2 && delay_flat) {
      e.value = 0.5 * (plateau_lo + plateau_hi);
      e.std_dev = e.std_dev_independent = (plateau_hi - plateau_lo + dt / 50.0) / std::sqrt(12.0);
      e.flat = true;
      continue;
    }
    const Eigen::Index j = free_index(i);
    e.std_dev = std::sqrt(std::max(sandwich(j, j), 0.0));
    e.std_dev_independent = std::sqrt(std::max(a_inv(j, j), 0.0)) * result.residual_sigma;
  }

}

}  // namespace

CalibrationResult calibrate(const std::vector<RunLog>& runs, const Config& config, std::ostream* progress) {
  validate(config);
  const auto& cal = config.calibrate;
  const int history = lag_history_steps(config);
  if (runs.empty()) throw Error("calibration needs at least one run");
  if (!cal.fit_gains && !cal.fit_delay && !cal.fit_lag)
    throw Error({"", 0, 0, "calibrate.fit"}, "nothing to fit: choose at least one of gains, delay, lag");

  CalibrationResult result;
  const std::vector<Window> windows = usable_windows(runs, config, result);
  Parameters params = initial_parameters(config);
  const std::unique_ptr<ceres::LossFunction> loss = make_loss(cal);
  const FitContext context{runs, config, windows, loss.get(), history};
  FitOutcome outcome = fit_from(context, params, starting_points(context, params), progress);

  std::unique_ptr<ceres::Problem> problem = std::move(outcome.best.problem);
  const ceres::Solver::Summary summary = outcome.best.summary;
  double* q = outcome.best.x->data();
  double (&p)[5] = params.p;
  std::copy(q, q + 5, p);
  result.solver_report = summary.BriefReport();
  result.iterations = static_cast<int>(summary.iterations.size()) - 1;
  result.initial_cost = summary.initial_cost;
  result.final_cost = summary.final_cost;

  estimate_uncertainty(context, params, problem.get(), q, summary, outcome, result);

  result.model = config.model;
  result.model.speed_gain = p[0];
  result.model.yaw_rate_gain = p[1];
  result.model.delay = result.delay.value;
  result.model.lag_v = p[3];
  result.model.lag_omega = p[4];

  std::vector<double> before, after;
  before.reserve(windows.size());
  after.reserve(windows.size());
  for (const Window& w : windows) {
    before.push_back(window_tau(config.model, config.label, runs[w.run].commands, w, history));
    after.push_back(window_tau(result.model, config.label, runs[w.run].commands, w, history));
  }
  result.tau_before = mepnav::tau_stats(std::move(before));
  result.tau_after = mepnav::tau_stats(std::move(after));
  return result;
}

// ---- CLI helpers ----

void parse_fit_list(const std::string& list, CalibrateOptions& o) {
  o.fit_gains = o.fit_delay = o.fit_lag = false;
  std::stringstream in(list);
  std::string word;
  bool any = false;
  while (std::getline(in, word, ',')) {
    word.erase(0, word.find_first_not_of(" \t"));
    word.erase(word.find_last_not_of(" \t") + 1);
    if (word == "gains") o.fit_gains = true;
    else if (word == "delay") o.fit_delay = true;
    else if (word == "lag") o.fit_lag = true;
    else throw Error({"", 0, 0, "--fit"}, "unknown parameter group '" + word + "' (expected gains, delay, lag)");
    any = true;
  }
  if (!any) throw Error({"", 0, 0, "--fit"}, "empty list (expected a subset of gains,delay,lag)");
}

std::string calibration_yaml(const CalibrationResult& r, const Config& config, const std::vector<std::string>& runs) {
  YAML::Emitter out;
  out << YAML::Precision(10);
  out << YAML::BeginMap;
  out << YAML::Key << "model" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "dt" << YAML::Value << r.model.dt;
  out << YAML::Key << "v_max" << YAML::Value << r.model.v_max;
  out << YAML::Key << "omega_max" << YAML::Value << r.model.omega_max;
  out << YAML::Key << "speed_gain" << YAML::Value << r.model.speed_gain;
  out << YAML::Key << "yaw_rate_gain" << YAML::Value << r.model.yaw_rate_gain;
  out << YAML::Key << "delay" << YAML::Value << r.model.delay;
  out << YAML::Key << "lag_v" << YAML::Value << r.model.lag_v;
  out << YAML::Key << "lag_omega" << YAML::Value << r.model.lag_omega;
  out << YAML::EndMap;

  out << YAML::Key << "fit" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "note" << YAML::Value
      << "informational (mepnav-calibrate); ignored when this file is read as --config";
  const std::pair<const char*, const ParameterEstimate*> params[] = {
      {"speed_gain", &r.speed_gain}, {"yaw_rate_gain", &r.yaw_rate_gain}, {"delay", &r.delay},
      {"lag_v", &r.lag_v}, {"lag_omega", &r.lag_omega}};
  out << YAML::Key << "fitted" << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (const auto& [name, e] : params) if (e->fitted) out << name;
  out << YAML::EndSeq;
  out << YAML::Key << "std_dev" << YAML::Value << YAML::BeginMap;
  for (const auto& [name, e] : params) if (e->fitted) out << YAML::Key << name << YAML::Value << e->std_dev;
  out << YAML::EndMap;
  out << YAML::Key << "std_dev_independent" << YAML::Value << YAML::BeginMap;
  for (const auto& [name, e] : params)
    if (e->fitted) out << YAML::Key << name << YAML::Value << e->std_dev_independent;
  out << YAML::EndMap;
  out << YAML::Key << "at_bound" << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (const auto& [name, e] : params) if (e->fitted && e->at_bound) out << name;
  out << YAML::EndSeq;
  out << YAML::Key << "delay_flat" << YAML::Value << r.delay.flat;
  auto stats = [&](const char* key, const TauStats& s) {
    out << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginMap;
    out << YAML::Key << "p50" << YAML::Value << s.p50 << YAML::Key << "p95" << YAML::Value << s.p95;
    out << YAML::Key << "mean" << YAML::Value << s.mean << YAML::Key << "max" << YAML::Value << s.max;
    out << YAML::EndMap;
  };
  stats("tau_before", r.tau_before);
  stats("tau_after", r.tau_after);
  out << YAML::Key << "tau_norm" << YAML::Value << to_string(config.label.error_norm);
  out << YAML::Key << "heading_weight" << YAML::Value << config.label.heading_weight;
  out << YAML::Key << "horizon" << YAML::Value << config.label.horizon;
  out << YAML::Key << "windows" << YAML::Value << r.windows;
  out << YAML::Key << "moving_windows" << YAML::Value << r.moving_windows;
  out << YAML::Key << "turning_windows" << YAML::Value << r.turning_windows;
  out << YAML::Key << "dropped" << YAML::Value << YAML::Flow << YAML::BeginMap;
  out << YAML::Key << "gap" << YAML::Value << r.drops.gap;
  out << YAML::Key << "before_commands" << YAML::Value << r.drops.before_commands;
  out << YAML::Key << "past_end" << YAML::Value << r.drops.past_end;
  out << YAML::EndMap;
  out << YAML::Key << "loss" << YAML::Value << to_string(config.calibrate.loss);
  out << YAML::Key << "loss_scale" << YAML::Value << config.calibrate.loss_scale;
  out << YAML::Key << "residual_sigma" << YAML::Value << r.residual_sigma;
  out << YAML::Key << "iterations" << YAML::Value << r.iterations;
  out << YAML::Key << "solver" << YAML::Value << r.solver_report;
  out << YAML::Key << "runs" << YAML::Value << YAML::BeginSeq;
  for (const auto& run : runs) out << run;
  out << YAML::EndSeq;
  out << YAML::EndMap;
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

std::string format_report(const CalibrationResult& r) {
  std::ostringstream s;
  char line[256];
  const std::pair<const char*, const ParameterEstimate*> params[] = {
      {"speed_gain", &r.speed_gain}, {"yaw_rate_gain", &r.yaw_rate_gain}, {"delay", &r.delay},
      {"lag_v", &r.lag_v}, {"lag_omega", &r.lag_omega}};
  for (const auto& [name, e] : params) {
    if (e->fitted) {
      if (e->at_bound || e->flat) {
        std::snprintf(line, sizeof line, "%-14s %.6g +- %.2g%s\n", name, e->value, e->std_dev,
                      e->at_bound ? "  (at a bound)" : "  (flat cost: step-like commands)");
      } else {
        std::snprintf(line, sizeof line, "%-14s %.6g +- %.2g  (independent-residual figure %.2g)\n", name, e->value,
                      e->std_dev, e->std_dev_independent);
      }
    } else {
      std::snprintf(line, sizeof line, "%-14s %.6g (fixed)\n", name, e->value);
    }
    s << line;
  }
  std::snprintf(line, sizeof line, "tau before     p50 %.4f  p95 %.4f  mean %.4f  max %.4f\n", r.tau_before.p50,
                r.tau_before.p95, r.tau_before.mean, r.tau_before.max);
  s << line;
  std::snprintf(line, sizeof line, "tau after      p50 %.4f  p95 %.4f  mean %.4f  max %.4f\n", r.tau_after.p50,
                r.tau_after.p95, r.tau_after.mean, r.tau_after.max);
  s << line;
  s << "windows        " << r.windows << " used (" << r.moving_windows << " moving, " << r.turning_windows
    << " turning); dropped " << r.drops.gap << " gap, " << r.drops.before_commands << " before commands, "
    << r.drops.past_end << " past end\n";
  s << "solver         " << r.solver_report << "\n";
  return s.str();
}

}  // namespace mepnav::calib
