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
#include "mepnav/sim/robot.hpp"

namespace mepnav::sim {

/// The exact model error of the commands u ((H, 2), row t = (v, omega) sent at step t) from the
/// robot's current state: a noise-free probe of the robot (SimRobot::noise_free_probe: true pose,
/// lag state, pending delayed commands, terrain, obstacles; no random draws) is stepped through u,
/// and compared with the canonical rollout of u by `model` from the same true pose.
///   canonical, realized: outputs, (H + 1, 3) states (row 0 = the true pose; yaw continuous)
///   deviations:          output, (H) e_1..e_H (trajectory_deviations)
/// Returns tau = max_j e_j. The robot is not changed.
double probe_deviations(const SimRobot& robot, const DubinsModeld& model, const StateErrorNorm& norm,
                        const DubinsModeld::Controls& u, DubinsModeld::States& canonical,
                        DubinsModeld::States& realized, Eigen::VectorXd& deviations);

class CounterfactualRecorder {
 public:
  struct Options {
    int sequences = 0;  ///< K candidate sequences per recorded step; 0 = recording off
    int every = 10;     ///< record every this many control steps (10 = once a second at dt 0.1 s)
    /// The config's `sim.counterfactual_sequences` / `counterfactual_every`.
    static Options from(const SimOptions& sim) { return {sim.counterfactual_sequences, sim.counterfactual_every}; }
    /// (field, message) for every out-of-range option; empty when valid.
    std::vector<std::pair<std::string, std::string>> problems() const;
  };

  /// Candidates are H = label.horizon actions around the executed command: with mu = the command
  /// u_k held for H steps and u_{-1} = u_k, eps_t ~ N(0, diag(planner.noise_std^2)),
  ///   c_t = beta (mu + eps_t) + (1 - beta) c_{t-1},   beta = planner.smoothing,
  /// then clipped to [v_min, model.v_max] x [-model.omega_max, model.omega_max] (v_min = -v_max with
  /// planner.allow_reverse, else 0): the planner's PDDM sampling (plan/mppi.hpp) around the command
  /// being executed. The draws come from their own generator, mix_seed(seed, kSeedStream) with
  /// `seed` the run's seed, so they change nothing else in the run and the same seed gives the
  /// same file. Throws mepnav::Error for invalid options.
  CounterfactualRecorder(const Config& config, const Options& options, std::uint64_t seed);

  static constexpr std::uint64_t kSeedStream = 11;

  /// Called by the simulation once per control step, before the robot moves under `command`.
  /// Records when step % every == 0: K rows at time t from the robot's true state.
  void on_control_step(std::size_t step, double t, const SimRobot& robot, const Eigen::Vector2d& command);

  const Options& options() const { return options_; }
  const CounterfactualTable& table() const { return table_; }

 private:
  Options options_;
  DubinsModeld model_;
  StateErrorNorm norm_;
  int horizon_;
  double beta_, noise_v_, noise_omega_, v_min_, v_max_, omega_max_;
  Rng rng_;
  CounterfactualTable table_;
  DubinsModeld::Controls u_;
  DubinsModeld::States canonical_, realized_;
  Eigen::VectorXd deviations_;
};

}  // namespace mepnav::sim
