// Counterfactual labels (issue 11 item 5): in simulation the exact model error of any action
// sequence is free. Every `every`-th control step the recorder samples K candidate sequences the
// way the planner samples its candidates and computes, for each, the per-step deviations e_1..e_H
// and tau (paper Eq. 1) from a noise-free probe of the TRUE robot state, exactly what
// OraclePredictor computes. The simulation writes them as counterfactuals.csv beside the run log
// (label/counterfactuals.hpp, docs/data-format.md); the labeler adds them as samples with
// source = counterfactual, with the image history of the executed sample at the same time.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/label/counterfactuals.hpp"
#include "mepnav/model/dubins.hpp"
#include "mepnav/model/trajectory_error.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/driver.hpp"
#include "mepnav/sim/robot.hpp"

namespace mepnav::sim {

/// The exact model error of the commands u ((H, 2), row t = (v, omega) sent at step t) from the
/// robot's current state: a noise-free probe of the robot (SimRobot::noise_free_probe: true pose,
/// lag state, pending delayed commands, terrain, obstacles; no random draws) is stepped through u,
/// and compared with the canonical rollout of u by `model` from the same true pose.
///   canonical, realized: outputs, (H + 1, 3) states (row 0 = the true pose; yaw continuous)
///   deviations:          output, (H) e_1..e_H (trajectory_deviations)
/// Returns tau = max_j e_j. The robot is not changed. lateral_offset (m, to the robot's left)
/// starts the probe and the canonical rollout from the sideways-shifted pose instead
/// (SimRobot::noise_free_probe). obstacle_margin (m, sim.counterfactual_margin): the probe is
/// stopped by the obstacles inflated by up to that much (SimRobot::noise_free_probe); 0 = exact.
/// known_obstacles: null = every obstacle; else only the flagged ones stop the probe
/// (SimRobot::noise_free_probe; the view-limited oracle).
double probe_deviations(const SimRobot& robot, const DubinsModeld& model, const StateErrorNorm& norm,
                        const DubinsModeld::Controls& u, DubinsModeld::States& canonical,
                        DubinsModeld::States& realized, Eigen::VectorXd& deviations,
                        double lateral_offset = 0.0, double obstacle_margin = 0.0,
                        const std::uint8_t* known_obstacles = nullptr);

/// The path-smoothed label of u (sim.counterfactual_smoothing): with d = half_width and
/// P = points, offsets o_p = -d + 2 d p / (P - 1), p = 0..P-1,
///   e_smooth_j = (1/P) sum_p e_j(u | start shifted by o_p),   tau_smooth = max_j e_smooth_j,
/// i.e. Eq. 1 applied to the deviations averaged over a band of parallel paths 2d wide. Why: within one state the
/// exact tau is a cliff between neighbouring sequences (one grazes a shrub, the next passes it;
/// docs/results.md, session 5), which a regressor blurs into the mean everywhere; the average over
/// the band rises steadily from 0 (no shifted path touches) to tau (all do), so neighbouring
/// sequences get neighbouring labels and a planner that keeps the label low keeps a margin of up
/// to d. tau_smooth is the maximum of the mean deviations (so tau = max_j e_j holds in
/// counterfactuals.csv as for every label), not the mean of the shifted paths' tau, which can only
/// be larger; after a contact the deviations grow to the horizon's end, so the two are close where
/// it matters. half_width 0 (or points < 2) is the exact tau. deviations: output, (H).
/// obstacle_margin: as probe_deviations, for every shifted probe.
double smoothed_probe_deviations(const SimRobot& robot, const DubinsModeld& model, const StateErrorNorm& norm,
                                 const DubinsModeld::Controls& u, double half_width, int points,
                                 DubinsModeld::States& canonical, DubinsModeld::States& realized,
                                 Eigen::VectorXd& deviations, double obstacle_margin = 0.0);

class CounterfactualRecorder {
 public:
  struct Options {
    int sequences = 0;  ///< K candidate sequences per recorded step; 0 = recording off
    int every = 10;     ///< record every this many control steps (10 = once a second at dt 0.1 s)
    double smoothing = 0.0;   ///< m, half-width of the path-smoothed label; 0 = the exact tau
    int smoothing_points = 5; ///< shifted start poses of the smoothed label (>= 2)
    int favourites = 0;       ///< F of the driver's planned favourites per recorded step, besides the K
    double margin = 0.0;      ///< m, the labels' obstacle margin (probe_deviations); 0 = the exact tau
    int hard_sequences = 0;   ///< E more sampled sequences at a hard step (below); 0 = off
    double hard_tau = 0.32;   ///< m, a step is hard when one of its K sampled labels reaches this
    /// The config's `sim.counterfactual_sequences` / `counterfactual_every` / `counterfactual_smoothing(_points)`
    /// / `counterfactual_favourites` / `counterfactual_margin` / `counterfactual_hard_sequences` /
    /// `counterfactual_hard_tau`.
    static Options from(const SimOptions& sim) {
      return {sim.counterfactual_sequences, sim.counterfactual_every, sim.counterfactual_smoothing,
              sim.counterfactual_smoothing_points, sim.counterfactual_favourites, sim.counterfactual_margin,
              sim.counterfactual_hard_sequences, sim.counterfactual_hard_tau};
    }
    /// (field, message) for every out-of-range option; empty when valid.
    std::vector<std::pair<std::string, std::string>> problems() const;
  };

  /// Candidates are H = label.horizon actions around the executed command: with mu = the command
  /// u_k held for H steps and u_{-1} = u_k, eps_t ~ N(0, diag(s^2)) with s = sim.counterfactual_noise_std
  /// if set, else planner.noise_std,
  ///   c_t = beta (mu + eps_t) + (1 - beta) c_{t-1},   beta = planner.smoothing,
  /// then clipped to [v_min, model.v_max] x [-model.omega_max, model.omega_max] (v_min = -v_max with
  /// planner.allow_reverse, else 0): the planner's PDDM sampling (plan/mppi.hpp) around the command
  /// being executed. The draws come from their own generator, mix_seed(seed, kSeedStream) with
  /// `seed` the run's seed, so they change nothing else in the run and the same seed gives the
  /// same file. Throws mepnav::Error for invalid options.
  CounterfactualRecorder(const Config& config, const Options& options, std::uint64_t seed);

  static constexpr std::uint64_t kSeedStream = 11;

  /// Called by the simulation once per control step, before the robot moves under `command`.
  /// Records when step % every == 0: K rows at time t from the robot's true state; then, if E > 0
  /// and one of those K labels is >= hard_tau (a hard step), E more rows drawn and labelled the
  /// same way (so the states where a candidate touches something get K + E sampled labels, the
  /// others K); then (F > 0 and a driver given) one row for each of
  /// driver->favourite_candidates(F), the sequences the driver's planner scored best at this step
  /// (fewer or none when the driver did not plan), each labelled as the sampled ones are (probe
  /// from the true state, smoothing as set). With K = 0 the recorder is off, whatever E and F.
  /// With E = 0 the draws and rows are exactly those without the option.
  void on_control_step(std::size_t step, double t, const SimRobot& robot, const Eigen::Vector2d& command,
                       const Driver* driver = nullptr);

  /// Rows recorded from a driver's favourites so far (included in table().size()).
  std::size_t favourite_rows() const { return favourite_rows_; }
  /// Recorded steps that were hard (E > 0 only) and the E-row draws they added (in table().size()).
  std::size_t hard_steps() const { return hard_steps_; }
  std::size_t hard_rows() const { return hard_steps_ * static_cast<std::size_t>(options_.hard_sequences); }

  const Options& options() const { return options_; }
  const CounterfactualTable& table() const { return table_; }

 private:
  /// Appends one row: u ((H, 2), within the limits) from the robot's true state at time t; returns its tau.
  double record(double t, const SimRobot& robot, const DubinsModeld::Controls& u);
  /// Draws one PDDM candidate around `command` into u_ (planner-like, clipped).
  void draw_candidate(const Eigen::Vector2d& command);

  Options options_;
  DubinsModeld model_;
  StateErrorNorm norm_;
  int horizon_;
  double beta_, noise_v_, noise_omega_, v_min_, v_max_, omega_max_;
  Rng rng_;
  CounterfactualTable table_;
  DubinsModeld::Controls u_;
  std::vector<DubinsModeld::Controls> favourites_;
  std::size_t favourite_rows_ = 0, hard_steps_ = 0;
  DubinsModeld::States canonical_, realized_;
  Eigen::VectorXd deviations_;
};

}  // namespace mepnav::sim
