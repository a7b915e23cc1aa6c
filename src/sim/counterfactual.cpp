#include "mepnav/sim/counterfactual.hpp"

#include <algorithm>

#include "mepnav/error.hpp"

namespace mepnav::sim {

double probe_deviations(const SimRobot& robot, const DubinsModeld& model, const StateErrorNorm& norm,
                        const DubinsModeld::Controls& u, DubinsModeld::States& canonical,
                        DubinsModeld::States& realized, Eigen::VectorXd& deviations, double lateral_offset,
                        double obstacle_margin, const std::uint8_t* known_obstacles) {
  SimRobot probe = robot.noise_free_probe(lateral_offset, obstacle_margin, known_obstacles);
  const Eigen::Vector3d x0 = probe.pose();
  const Eigen::Index h = u.rows();
  // The canonical trajectory the planner's goal reward also uses (lags from the first command's
  // steady state, as the labeler does).
  model.rollout(x0, u, canonical);
  realized.resize(h + 1, 3);
  realized.row(0) = x0.transpose();
  for (Eigen::Index t = 0; t < h; ++t) {
    probe.step(u(t, 0), u(t, 1));
    realized.row(t + 1) = probe.pose().transpose();
  }
  return trajectory_deviations(canonical, realized, norm, deviations);
}

double smoothed_probe_deviations(const SimRobot& robot, const DubinsModeld& model, const StateErrorNorm& norm,
                                 const DubinsModeld::Controls& u, double half_width, int points,
                                 DubinsModeld::States& canonical, DubinsModeld::States& realized,
                                 Eigen::VectorXd& deviations, double obstacle_margin) {
  if (!(half_width > 0.0) || points < 2)
    return probe_deviations(robot, model, norm, u, canonical, realized, deviations, 0.0, obstacle_margin);
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(u.rows());
  for (int p = 0; p < points; ++p) {
    const double offset = -half_width + 2.0 * half_width * p / (points - 1);
    probe_deviations(robot, model, norm, u, canonical, realized, deviations, offset, obstacle_margin);
    sum += deviations;
  }
  deviations = sum / points;
  return deviations.size() > 0 ? deviations.maxCoeff() : 0.0;
}

std::vector<std::pair<std::string, std::string>> CounterfactualRecorder::Options::problems() const {
  std::vector<std::pair<std::string, std::string>> p;
  if (sequences < 0) p.emplace_back("--counterfactual", "must be >= 0 (candidate sequences per recorded step)");
  if (every < 1) p.emplace_back("--counterfactual-every", "must be >= 1 (control steps between recorded steps)");
  if (!(smoothing >= 0.0 && smoothing <= 5.0))
    p.emplace_back("counterfactual_smoothing", "must be in [0, 5] m (half-width of the smoothed label's band)");
  if (smoothing_points < 2) p.emplace_back("counterfactual_smoothing_points", "must be >= 2 (shifted start poses)");
  if (favourites < 0) p.emplace_back("counterfactual_favourites", "must be >= 0 (planned favourites per recorded step)");
  if (!(margin >= 0.0 && margin <= 1.0))
    p.emplace_back("counterfactual_margin", "must be in [0, 1] m (the labels' obstacle margin)");
  if (hard_sequences < 0)
    p.emplace_back("counterfactual_hard_sequences", "must be >= 0 (extra sampled sequences at a hard step)");
  if (!(hard_tau >= 0.0 && hard_tau <= 100.0))
    p.emplace_back("counterfactual_hard_tau", "must be in [0, 100] m (the label that makes a step hard)");
  return p;
}

namespace {
/// sim.counterfactual_noise_std if set, else the planner's (the config check allows only both
/// entries 0 or both positive).
const std::array<double, 2>& counterfactual_noise_std(const Config& config) {
  return config.sim.counterfactual_noise_std[0] > 0 ? config.sim.counterfactual_noise_std : config.planner.noise_std;
}
}  // namespace

CounterfactualRecorder::CounterfactualRecorder(const Config& config, const Options& options, std::uint64_t seed)
    : options_(options),
      model_(config.model),
      norm_(StateErrorNorm::from(config.label)),
      horizon_(config.label.horizon),
      beta_(config.planner.smoothing),
      noise_v_(counterfactual_noise_std(config)[0]),
      noise_omega_(counterfactual_noise_std(config)[1]),
      v_min_(config.planner.allow_reverse ? -config.model.v_max : 0.0),
      v_max_(config.model.v_max),
      omega_max_(config.model.omega_max),
      rng_(mix_seed(seed, kSeedStream)) {
  const auto problems = options.problems();
  if (!problems.empty()) throw Error({"", 0, 0, problems.front().first}, problems.front().second);
  table_.horizon = horizon_;
  u_.resize(horizon_, 2);
}

void CounterfactualRecorder::on_control_step(std::size_t step, double t, const SimRobot& robot,
                                             const Eigen::Vector2d& command, const Driver* driver) {
  if (options_.sequences == 0 || step % static_cast<std::size_t>(options_.every) != 0) return;
  double largest = 0.0;
  for (int i = 0; i < options_.sequences; ++i) {
    draw_candidate(command);
    largest = std::max(largest, record(t, robot, u_));
  }
  // A hard step: one of the K candidates would touch something (or slip, or stall). Its E extra
  // draws come from the same generator after the K, so with E = 0 nothing changes.
  if (options_.hard_sequences > 0 && largest >= options_.hard_tau) {
    ++hard_steps_;
    for (int i = 0; i < options_.hard_sequences; ++i) {
      draw_candidate(command);
      record(t, robot, u_);
    }
  }
  if (options_.favourites <= 0 || driver == nullptr) return;
  driver->favourite_candidates(options_.favourites, favourites_);
  for (const auto& u : favourites_) {
    // A driver's sequences must have the label's horizon; anything else is a bug in the driver.
    if (u.rows() != horizon_ || !u.allFinite()) continue;
    // Clipped to the model's limits as the sampled rows are (a planner's samples already are, with
    // the same limits), so that the label is the tau of the sequence the file holds.
    for (int j = 0; j < horizon_; ++j) {
      u_(j, 0) = std::clamp(u(j, 0), v_min_, v_max_);
      u_(j, 1) = std::clamp(u(j, 1), -omega_max_, omega_max_);
    }
    record(t, robot, u_);
    ++favourite_rows_;
  }
}

void CounterfactualRecorder::draw_candidate(const Eigen::Vector2d& command) {
  // PDDM filtering of the unclipped values, clipped afterwards (as MppiPlanner::sample_and_filter).
  double prev_v = command(0), prev_w = command(1);
  for (int j = 0; j < horizon_; ++j) {
    const double ev = rng_.normal(), ew = rng_.normal();
    prev_v = beta_ * (command(0) + noise_v_ * ev) + (1.0 - beta_) * prev_v;
    prev_w = beta_ * (command(1) + noise_omega_ * ew) + (1.0 - beta_) * prev_w;
    u_(j, 0) = std::clamp(prev_v, v_min_, v_max_);
    u_(j, 1) = std::clamp(prev_w, -omega_max_, omega_max_);
  }
}

double CounterfactualRecorder::record(double t, const SimRobot& robot, const DubinsModeld::Controls& u) {
  const double tau = smoothed_probe_deviations(robot, model_, norm_, u, options_.smoothing, options_.smoothing_points,
                                               canonical_, realized_, deviations_, options_.margin);
  const Eigen::Vector3d& pose = robot.pose();
  table_.t.push_back(t);
  table_.x0.push_back(pose(0));
  table_.y0.push_back(pose(1));
  table_.yaw0.push_back(pose(2));
  for (int j = 0; j < horizon_; ++j) {
    table_.v.push_back(u(j, 0));
    table_.omega.push_back(u(j, 1));
  }
  table_.tau.push_back(tau);
  table_.deviations.insert(table_.deviations.end(), deviations_.data(), deviations_.data() + horizon_);
  table_.line.push_back(0);
  return tau;
}

}  // namespace mepnav::sim
