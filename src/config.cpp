#include "mepnav/config.hpp"

#include <nlohmann/json.hpp>

#include "mepnav/io/yaml.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "mepnav/error.hpp"

namespace mepnav {

namespace {

// ---- one field list per section: the YAML reader, the YAML writer and the docs all follow it ----

template <class V> void visit(ModelOptions& o, V& v) {
  v("dt", o.dt); v("v_max", o.v_max); v("omega_max", o.omega_max);
  v("speed_gain", o.speed_gain); v("yaw_rate_gain", o.yaw_rate_gain); v("delay", o.delay);
  v("lag_v", o.lag_v); v("lag_omega", o.lag_omega);
}
template <class V> void visit(LabelOptions& o, V& v) {
  v("horizon", o.horizon); v("history_frames", o.history_frames); v("history_spacing", o.history_spacing);
  v("error_norm", o.error_norm); v("heading_weight", o.heading_weight);
  v("command_interpolation", o.command_interpolation); v("image_tolerance", o.image_tolerance);
  v("max_gap", o.max_gap);
}
template <class V> void visit(NetworkOptions& o, V& v) {
  v("image_rows", o.image_rows); v("image_cols", o.image_cols); v("conv_channels", o.conv_channels);
  v("conv_kernels", o.conv_kernels); v("conv_strides", o.conv_strides); v("image_fc", o.image_fc);
  v("image_embedding", o.image_embedding); v("init_hidden", o.init_hidden);
  v("action_hidden", o.action_hidden); v("action_embedding", o.action_embedding);
  v("lstm_hidden", o.lstm_hidden); v("head_hidden", o.head_hidden); v("leaky_slope", o.leaky_slope);
  v("output", o.output); v("path_layers", o.path_layers); v("path_heights", o.path_heights);
  v("path_offsets", o.path_offsets); v("fc1_weights", o.fc1_weights);
}
template <class V> void visit(TrainOptions& o, V& v) {
  v("lr", o.lr); v("batch", o.batch); v("epochs", o.epochs); v("patience", o.patience);
  v("min_delta", o.min_delta); v("val_fraction", o.val_fraction);
  v("val_block", o.val_block); v("image_cache", o.image_cache); v("seed", o.seed); v("threads", o.threads);
  v("checkpoint_seconds", o.checkpoint_seconds);
  v("loss", o.loss); v("loss_scale", o.loss_scale); v("quantile", o.quantile); v("mirror", o.mirror);
  v("rank_weight", o.rank_weight); v("rank_margin", o.rank_margin); v("rank_temperature", o.rank_temperature);
  v("state_group", o.state_group);
}
template <class V> void visit(PlannerOptions& o, V& v) {
  v("samples", o.samples); v("noise_std", o.noise_std); v("smoothing", o.smoothing);
  v("gamma", o.gamma); v("gamma_reference_samples", o.gamma_reference_samples); v("iterations", o.iterations); v("seed", o.seed); v("allow_reverse", o.allow_reverse);
  v("escape_samples", o.escape_samples);
}
template <class V> void visit(RewardOptions& o, V& v) {
  v("alpha", o.alpha); v("beta", o.beta); v("sigma", o.sigma); v("form", o.form);
  v("max_exponent", o.max_exponent); v("goal_lower_clip", o.goal_lower_clip);
  v("ensemble_kappa", o.ensemble_kappa); v("unseen_weight", o.unseen_weight);
  v("unseen_self_radius", o.unseen_self_radius); v("neighbour_radius", o.neighbour_radius);
  v("path_floor", o.path_floor);
}
template <class V> void visit(NavigatorOptions& o, V& v) {
  v("max_image_age", o.max_image_age); v("goal_radius", o.goal_radius); v("stuck_time", o.stuck_time);
  v("stuck_distance", o.stuck_distance); v("recovery_time", o.recovery_time); v("recovery_speed", o.recovery_speed);
  v("retrace_lookahead", o.retrace_lookahead); v("contact_radius", o.contact_radius); v("contact_ahead", o.contact_ahead);
  v("caution_share", o.caution_share); v("caution_speed", o.caution_speed); v("caution_release", o.caution_release);
  v("look_back", o.look_back);
}
template <class V> void visit(SimOptions& o, V& v) {
  v("physics_dt", o.physics_dt); v("camera_rate", o.camera_rate); v("odometry_noise", o.odometry_noise);
  v("odometry_yaw_noise", o.odometry_yaw_noise); v("actuation_noise_v", o.actuation_noise_v);
  v("actuation_noise_omega", o.actuation_noise_omega); v("robot_length", o.robot_length);
  v("robot_width", o.robot_width); v("stuck_time", o.stuck_time); v("stuck_distance", o.stuck_distance);
  v("reset_gap", o.reset_gap); v("reset_clearance", o.reset_clearance); v("view_range", o.view_range);
  v("goal_time_limit", o.goal_time_limit); v("min_goal_distance", o.min_goal_distance);
  v("counterfactual_sequences", o.counterfactual_sequences); v("counterfactual_every", o.counterfactual_every);
  v("counterfactual_smoothing", o.counterfactual_smoothing);
  v("counterfactual_smoothing_points", o.counterfactual_smoothing_points);
  v("counterfactual_favourites", o.counterfactual_favourites);
  v("counterfactual_margin", o.counterfactual_margin);
  v("counterfactual_hard_sequences", o.counterfactual_hard_sequences);
  v("counterfactual_hard_tau", o.counterfactual_hard_tau);
  v("counterfactual_noise_std", o.counterfactual_noise_std);
  v("collection_noise_std", o.collection_noise_std);
  v("oracle_view", o.oracle_view);
}
template <class V> void visit(CameraOptions& o, V& v) {
  v("image_width", o.image_width); v("image_height", o.image_height); v("hfov_deg", o.hfov_deg);
  v("fx", o.fx); v("fy", o.fy); v("cx", o.cx); v("cy", o.cy); v("mount_height", o.mount_height);
  v("pitch_deg", o.pitch_deg); v("mount_forward", o.mount_forward);
}
template <class V> void visit(CalibrateOptions& o, V& v) {
  v("loss", o.loss); v("loss_scale", o.loss_scale); v("min_windows", o.min_windows);
  v("window_stride", o.window_stride); v("fit_gains", o.fit_gains); v("fit_delay", o.fit_delay);
  v("fit_lag", o.fit_lag); v("speed_gain_bounds", o.speed_gain_bounds);
  v("yaw_rate_gain_bounds", o.yaw_rate_gain_bounds); v("delay_bounds", o.delay_bounds);
  v("lag_bounds", o.lag_bounds); v("min_speed", o.min_speed); v("min_turn_rate", o.min_turn_rate);
  v("max_iterations", o.max_iterations); v("lag_history", o.lag_history);
}
template <class V> void visit(ImportOptions& o, V& v) {
  v("odometry_topic", o.odometry_topic); v("command_topic", o.command_topic); v("image_topic", o.image_topic);
  v("odometry_time", o.odometry_time); v("command_time", o.command_time); v("image_time", o.image_time);
  v("max_clock_offset", o.max_clock_offset); v("image_rate", o.image_rate); v("image_width", o.image_width);
  v("image_height", o.image_height); v("start", o.start); v("end", o.end); v("skip_bad_images", o.skip_bad_images);
}
template <class V> void visit(Config& c, V& v) {
  v.section("model", c.model); v.section("label", c.label); v.section("network", c.network);
  v.section("train", c.train); v.section("planner", c.planner); v.section("reward", c.reward);
  v.section("sim", c.sim);
  v.section("navigator", c.navigator); v.section("camera", c.camera);
  v.section("calibrate", c.calibrate);
  v.section("import", c.import);
}

// ---- enums as words ----
const std::map<std::string, ErrorNorm> kErrorNorms{{"pose", ErrorNorm::kPose}, {"position", ErrorNorm::kPosition}};
const std::map<std::string, CommandInterpolation> kInterpolations{
    {"linear", CommandInterpolation::kLinear}, {"hold", CommandInterpolation::kHold}};
const std::map<std::string, TraversabilityForm> kForms{
    {"continuous", TraversabilityForm::kContinuous}, {"paper", TraversabilityForm::kPaper}};

const std::map<std::string, RobustLoss> kLosses{
    {"cauchy", RobustLoss::kCauchy}, {"huber", RobustLoss::kHuber}, {"none", RobustLoss::kNone}};

const std::map<std::string, NetworkOutput> kOutputs{{"paper", NetworkOutput::kPaper},
                                                    {"per_step", NetworkOutput::kPerStep}};
const std::map<std::string, TrainLoss> kTrainLosses{
    {"mse", TrainLoss::kMse}, {"weighted", TrainLoss::kWeighted}, {"quantile", TrainLoss::kQuantile}};

const std::map<std::string, NetworkOutput>& words(NetworkOutput*) { return kOutputs; }
const std::map<std::string, Fc1Weights> kFc1Weights{{"float", Fc1Weights::kFloat}, {"bf16", Fc1Weights::kBf16}};
const std::map<std::string, Fc1Weights>& words(Fc1Weights*) { return kFc1Weights; }
const std::map<std::string, TrainLoss>& words(TrainLoss*) { return kTrainLosses; }
const std::map<std::string, TimeSource> kTimeSources{{"header", TimeSource::kHeader}, {"log", TimeSource::kLog}};
const std::map<std::string, ErrorNorm>& words(ErrorNorm*) { return kErrorNorms; }
const std::map<std::string, TimeSource>& words(TimeSource*) { return kTimeSources; }
const std::map<std::string, RobustLoss>& words(RobustLoss*) { return kLosses; }
const std::map<std::string, OracleView> kOracleViews{
    {"exact", OracleView::kExact}, {"frames", OracleView::kFrames}, {"seen", OracleView::kSeen}};
const std::map<std::string, OracleView>& words(OracleView*) { return kOracleViews; }
const std::map<std::string, CommandInterpolation>& words(CommandInterpolation*) { return kInterpolations; }
const std::map<std::string, TraversabilityForm>& words(TraversabilityForm*) { return kForms; }

template <class E> std::string word(E value) {
  for (const auto& [name, v] : words(static_cast<E*>(nullptr))) if (v == value) return name;
  return "?";
}
template <class E> std::string word_list() {
  std::string out;
  for (const auto& [name, v] : words(static_cast<E*>(nullptr))) out += (out.empty() ? "" : ", ") + name;
  return out;
}

// ---- checks ----
class Checker {
 public:
  explicit Checker(std::string section) : section_(std::move(section)) {}
  void positive(const char* key, double v) { if (!(v > 0)) add(key, "must be > 0, got " + num(v)); }
  void non_negative(const char* key, double v) { if (!(v >= 0)) add(key, "must be >= 0, got " + num(v)); }
  void at_least(const char* key, double v, double lo) {
    if (!(v >= lo)) add(key, "must be >= " + num(lo) + ", got " + num(v));
  }
  void in_range(const char* key, double v, double lo, double hi) {
    if (!(v >= lo && v <= hi)) add(key, "must be in [" + num(lo) + ", " + num(hi) + "], got " + num(v));
  }
  /// (lo, hi]: for shares and factors where lo itself means "nothing" (a zero speed factor, a zero floor).
  void in_half_open(const char* key, double v, double lo, double hi) {
    if (!(v > lo && v <= hi)) add(key, "must be in (" + num(lo) + ", " + num(hi) + "], got " + num(v));
  }
  void finite(const char* key, double v) { if (!std::isfinite(v)) add(key, "must be finite"); }
  void add(const std::string& key, const std::string& message) { problems_.emplace_back(section_ + "." + key, message); }
  std::vector<ConfigProblem> take() { return std::move(problems_); }
  static std::string num(double v) {
    std::ostringstream s;
    s.precision(6);  // never 300 digits
    s << v;
    return s.str();
  }

 private:
  std::string section_;
  std::vector<ConfigProblem> problems_;
};

}  // namespace

std::vector<ConfigProblem> check(const ModelOptions& o) {
  Checker c("model");
  c.in_range("dt", o.dt, 1e-4, 10.0);
  // The planner works in float: a limit like 1e-300 becomes 0 there and every sample is clipped to
  // nothing (issue 14, defect 12).
  c.in_range("v_max", o.v_max, 1e-3, 100.0);
  c.in_range("omega_max", o.omega_max, 1e-3, 100.0);
  c.in_range("speed_gain", o.speed_gain, 0.01, 100.0);
  c.in_range("yaw_rate_gain", o.yaw_rate_gain, 0.01, 100.0);
  c.in_range("delay", o.delay, 0.0, 10.0);
  c.in_range("lag_v", o.lag_v, 0.0, 100.0);
  c.in_range("lag_omega", o.lag_omega, 0.0, 100.0);
  return c.take();
}
std::vector<ConfigProblem> check(const LabelOptions& o) {
  Checker c("label");
  c.in_range("horizon", o.horizon, 1, 10000);
  c.in_range("history_frames", o.history_frames, 1, 64);
  c.in_range("history_spacing", o.history_spacing, 1, 10000);
  c.non_negative("heading_weight", o.heading_weight);
  c.finite("heading_weight", o.heading_weight);
  c.in_range("image_tolerance", o.image_tolerance, 0.0, 10.0);
  c.in_range("max_gap", o.max_gap, 1e-6, 1e6);
  return c.take();
}
std::vector<ConfigProblem> check(const NetworkOptions& o) {
  Checker c("network");
  c.in_range("image_rows", o.image_rows, 1, 4096);
  c.in_range("image_cols", o.image_cols, 1, 4096);
  if (o.conv_channels.empty()) c.add("conv_channels", "must list at least one convolution");
  if (o.conv_kernels.size() != o.conv_channels.size()) c.add("conv_kernels", "must have as many entries as conv_channels");
  if (o.conv_strides.size() != o.conv_channels.size()) c.add("conv_strides", "must have as many entries as conv_channels");
  for (int v : o.conv_channels) if (v < 1 || v > 4096) c.add("conv_channels", "entries must be in [1, 4096]");
  for (int v : o.conv_kernels) if (v < 1 || v > 4096) c.add("conv_kernels", "entries must be in [1, 4096]");
  for (int v : o.conv_strides) if (v < 1 || v > 4096) c.add("conv_strides", "entries must be in [1, 4096]");
  // The convolution stack must leave at least a 1 x 1 map (valid padding).
  if (o.conv_kernels.size() == o.conv_channels.size() && o.conv_strides.size() == o.conv_channels.size()) {
    int rows = o.image_rows, cols = o.image_cols;
    for (std::size_t i = 0; i < o.conv_kernels.size(); ++i) {
      if (o.conv_kernels[i] < 1 || o.conv_strides[i] < 1) break;
      rows = (rows - o.conv_kernels[i]) / o.conv_strides[i] + 1;
      cols = (cols - o.conv_kernels[i]) / o.conv_strides[i] + 1;
      if (rows < 1 || cols < 1) {
        c.add("conv_kernels", "the image (" + std::to_string(o.image_rows) + " x " + std::to_string(o.image_cols) +
                                  ") is too small for convolution " + std::to_string(i + 1));
        break;
      }
    }
  }
  c.in_range("image_fc", o.image_fc, 1, 1 << 16);
  c.in_range("image_embedding", o.image_embedding, 1, 1 << 16);
  c.in_range("init_hidden", o.init_hidden, 1, 1 << 16);
  c.in_range("action_hidden", o.action_hidden, 1, 1 << 16);
  c.in_range("action_embedding", o.action_embedding, 1, 1 << 16);
  c.in_range("lstm_hidden", o.lstm_hidden, 1, 1 << 14);
  for (int v : o.head_hidden) if (v < 1 || v > (1 << 16)) c.add("head_hidden", "entries must be in [1, 65536]");
  c.in_range("leaky_slope", o.leaky_slope, 0.0, 1.0);
  for (std::size_t i = 0; i < o.path_layers.size(); ++i) {
    const int l = o.path_layers[i];
    if (l < 1 || l > static_cast<int>(o.conv_channels.size())) {
      c.add("path_layers", "entries are conv layers 1.." + std::to_string(o.conv_channels.size()) + ", got " +
                               std::to_string(l));
      break;
    }
    if (std::find(o.path_layers.begin(), o.path_layers.begin() + static_cast<std::ptrdiff_t>(i), l) !=
        o.path_layers.begin() + static_cast<std::ptrdiff_t>(i)) {
      c.add("path_layers", "conv layer " + std::to_string(l) + " is listed twice");
      break;
    }
  }
  if (o.path_layers.size() > 16) c.add("path_layers", "at most 16 layers");
  if (o.path_heights.empty() || o.path_heights.size() > 8) c.add("path_heights", "expected 1 to 8 heights");
  for (double h : o.path_heights)
    if (!(h >= -10.0 && h <= 10.0)) {
      c.add("path_heights", "entries must be in [-10, 10] m, got " + Checker::num(h));
      break;
    }
  if (o.path_offsets.empty() || o.path_offsets.size() > 8) c.add("path_offsets", "expected 1 to 8 offsets");
  for (double d : o.path_offsets)
    if (!(d >= -5.0 && d <= 5.0)) {
      c.add("path_offsets", "entries must be in [-5, 5] m, got " + Checker::num(d));
      break;
    }
  if (o.path_heights.size() * o.path_offsets.size() > 16)
    c.add("path_offsets", "at most 16 sampled points per step (offsets x heights)");
  return c.take();
}
std::vector<ConfigProblem> check(const TrainOptions& o) {
  Checker c("train");
  c.in_range("lr", o.lr, 1e-12, 10.0);
  c.in_range("batch", o.batch, 1, 1 << 20);
  c.in_range("epochs", o.epochs, 1, 1 << 20);
  c.in_range("patience", o.patience, 1, 1 << 20);
  c.non_negative("min_delta", o.min_delta);
  c.in_range("val_fraction", o.val_fraction, 0.0, 0.9);
  c.in_range("val_block", o.val_block, 1e-3, 1e9);
  c.in_range("threads", o.threads, 0, 1024);
  c.in_range("checkpoint_seconds", o.checkpoint_seconds, 0.0, 1e9);
  c.in_range("loss_scale", o.loss_scale, 1e-9, 1e9);
  if (!(o.quantile > 0.0 && o.quantile < 1.0)) c.add("quantile", "must be in (0, 1), got " + Checker::num(o.quantile));
  c.in_range("rank_weight", o.rank_weight, 0.0, 1e6);
  c.in_range("rank_margin", o.rank_margin, 0.0, 1e3);
  c.in_range("rank_temperature", o.rank_temperature, 1e-6, 1e3);
  c.in_range("state_group", o.state_group, 0, 1 << 16);
  return c.take();
}
std::vector<ConfigProblem> check(const PlannerOptions& o) {
  Checker c("planner");
  c.in_range("samples", o.samples, 1, 1 << 20);
  // Each of these validated before and broke the planner (issue 14, defect 12): a zero noise never
  // explores and a zero smoothing ignores the samples (the command stays at 0 forever, status ok);
  // a noise beyond float range makes every sample infinite (planner_failed every step).
  if (!(o.noise_std[0] > 0 && o.noise_std[1] > 0 && o.noise_std[0] <= 1000 && o.noise_std[1] <= 1000))
    c.add("noise_std", "entries must be in (0, 1000] (0 never explores, so the command stays where it is; got [" +
                           Checker::num(o.noise_std[0]) + ", " + Checker::num(o.noise_std[1]) + "])");
  if (!(o.smoothing > 0 && o.smoothing <= 1))
    c.add("smoothing", "must be in (0, 1] (0 ignores every sample and keeps the previous command forever), got " +
                           Checker::num(o.smoothing));
  c.in_range("gamma", o.gamma, 0.0, 1e6);
  c.in_range("gamma_reference_samples", o.gamma_reference_samples, 0, 1 << 20);
  c.in_range("iterations", o.iterations, 1, 1000);
  // Escape samples replace drawn ones: at least one sample must stay random, or the planner only
  // ever bends its own mean and never explores speed.
  if (o.escape_samples < 0 || o.escape_samples >= o.samples)
    c.add("escape_samples", "must be in [0, " + std::to_string(o.samples - 1) +
                                "] (samples - 1: at least one sample stays random), got " + std::to_string(o.escape_samples));
  return c.take();
}
std::vector<ConfigProblem> check(const RewardOptions& o) {
  Checker c("reward");
  c.finite("alpha", o.alpha);
  c.non_negative("alpha", o.alpha);
  c.finite("beta", o.beta);
  c.non_negative("sigma", o.sigma);
  c.finite("sigma", o.sigma);
  c.in_range("max_exponent", o.max_exponent, 0.0, 80.0);
  c.in_range("ensemble_kappa", o.ensemble_kappa, 0.0, 1e6);
  c.in_range("unseen_weight", o.unseen_weight, 0.0, 1e6);
  c.in_range("unseen_self_radius", o.unseen_self_radius, 0.0, 1e3);
  c.in_range("neighbour_radius", o.neighbour_radius, 0.0, 100.0);
  c.in_half_open("path_floor", o.path_floor, 0.0, 1.0);
  return c.take();
}
std::vector<ConfigProblem> check(const NavigatorOptions& o) {
  Checker c("navigator");
  c.in_range("stuck_time", o.stuck_time, 0.0, 3600.0);
  c.in_range("stuck_distance", o.stuck_distance, 0.0, 100.0);
  c.in_range("recovery_time", o.recovery_time, 0.0, 60.0);
  c.in_range("recovery_speed", o.recovery_speed, 0.0, 100.0);
  c.in_range("retrace_lookahead", o.retrace_lookahead, 0.0, 20.0);
  c.in_range("contact_radius", o.contact_radius, 0.0, 20.0);
  c.in_range("contact_ahead", o.contact_ahead, -20.0, 20.0);
  c.in_range("caution_share", o.caution_share, 0.0, 1.0);
  c.in_range("caution_release", o.caution_release, 0.0, 100.0);
  c.in_range("look_back", o.look_back, 0.0, 60.0);
  c.in_half_open("caution_speed", o.caution_speed, 0.0, 1.0);
  c.positive("max_image_age", o.max_image_age);
  c.finite("max_image_age", o.max_image_age);
  c.positive("goal_radius", o.goal_radius);
  c.finite("goal_radius", o.goal_radius);
  return c.take();
}
std::vector<ConfigProblem> check(const SimOptions& o) {
  Checker c("sim");
  c.in_range("physics_dt", o.physics_dt, 1e-4, 1.0);
  c.in_range("camera_rate", o.camera_rate, 0.1, 1000.0);
  c.in_range("odometry_noise", o.odometry_noise, 0.0, 10.0);
  c.in_range("odometry_yaw_noise", o.odometry_yaw_noise, 0.0, 3.0);
  c.in_range("actuation_noise_v", o.actuation_noise_v, 0.0, 10.0);
  c.in_range("actuation_noise_omega", o.actuation_noise_omega, 0.0, 10.0);
  c.in_range("robot_length", o.robot_length, 0.05, 20.0);
  c.in_range("robot_width", o.robot_width, 0.05, 20.0);
  c.in_range("stuck_time", o.stuck_time, 0.1, 3600.0);
  c.in_range("stuck_distance", o.stuck_distance, 0.0, 100.0);
  c.in_range("reset_gap", o.reset_gap, 0.0, 3600.0);
  c.in_range("reset_clearance", o.reset_clearance, 0.0, 100.0);
  c.in_range("view_range", o.view_range, 1.0, 10000.0);
  c.in_range("goal_time_limit", o.goal_time_limit, 1.0, 1e6);
  c.in_range("min_goal_distance", o.min_goal_distance, 0.0, 1e4);
  c.in_range("counterfactual_sequences", o.counterfactual_sequences, 0, 4096);
  c.in_range("counterfactual_every", o.counterfactual_every, 1, 100000);
  c.in_range("counterfactual_smoothing", o.counterfactual_smoothing, 0.0, 5.0);
  c.in_range("counterfactual_smoothing_points", o.counterfactual_smoothing_points, 2, 65);
  c.in_range("counterfactual_favourites", o.counterfactual_favourites, 0, 4096);
  c.in_range("counterfactual_margin", o.counterfactual_margin, 0.0, 1.0);
  c.in_range("counterfactual_hard_sequences", o.counterfactual_hard_sequences, 0, 4096);
  c.in_range("counterfactual_hard_tau", o.counterfactual_hard_tau, 0.0, 100.0);
  // A noise std pair that may be left unset: both 0 (take the planner's) or both a valid std.
  const auto unset_or_std = [&c](const char* key, const std::array<double, 2>& n) {
    const bool off = n[0] == 0 && n[1] == 0;
    if (!off && !(n[0] > 0 && n[1] > 0 && n[0] <= 1000 && n[1] <= 1000))
      c.add(key, std::string("entries must both be 0 (the planner's noise_std) or both in (0, 1000] (got [") +
                     Checker::num(n[0]) + ", " + Checker::num(n[1]) + "])");
  };
  unset_or_std("counterfactual_noise_std", o.counterfactual_noise_std);
  unset_or_std("collection_noise_std", o.collection_noise_std);
  return c.take();
}
std::vector<ConfigProblem> check(const CameraOptions& o) {
  Checker c("camera");
  c.in_range("image_width", o.image_width, 1, 16384);
  c.in_range("image_height", o.image_height, 1, 16384);
  c.in_range("hfov_deg", o.hfov_deg, 1.0, 179.0);
  c.non_negative("fx", o.fx); c.non_negative("fy", o.fy);
  c.non_negative("cx", o.cx); c.non_negative("cy", o.cy);
  c.in_range("mount_height", o.mount_height, 0.01, 100.0);
  c.in_range("pitch_deg", o.pitch_deg, -89.0, 89.0);
  c.finite("mount_forward", o.mount_forward);
  return c.take();
}
std::vector<ConfigProblem> check(const CalibrateOptions& o) {
  Checker c("calibrate");
  c.in_range("loss_scale", o.loss_scale, 1e-6, 1e3);
  c.in_range("min_windows", o.min_windows, 1, 1 << 30);
  c.in_range("window_stride", o.window_stride, 1, 1 << 20);
  auto bounds = [&](const char* key, const std::array<double, 2>& b, double lo, double hi) {
    if (!(b[0] >= lo && b[1] <= hi && b[0] < b[1]))
      c.add(key, "must be [lower, upper] with " + Checker::num(lo) + " <= lower < upper <= " + Checker::num(hi) +
                     ", got [" + Checker::num(b[0]) + ", " + Checker::num(b[1]) + "]");
  };
  // The same ranges as model: accepts, so a fitted model always loads.
  bounds("speed_gain_bounds", o.speed_gain_bounds, 0.01, 100.0);
  bounds("yaw_rate_gain_bounds", o.yaw_rate_gain_bounds, 0.01, 100.0);
  bounds("delay_bounds", o.delay_bounds, 0.0, 10.0);
  // A fitted lag must stay > 0: the lag's discretisation exp(-dt / T) is undefined at T = 0.
  bounds("lag_bounds", o.lag_bounds, 1e-6, 100.0);
  c.non_negative("min_speed", o.min_speed);
  c.finite("min_speed", o.min_speed);
  c.non_negative("min_turn_rate", o.min_turn_rate);
  c.finite("min_turn_rate", o.min_turn_rate);
  c.in_range("max_iterations", o.max_iterations, 1, 100000);
  c.in_range("lag_history", o.lag_history, 0, 100000);
  return c.take();
}

std::vector<ConfigProblem> check(const ImportOptions& o) {
  Checker c("import");
  if (o.odometry_topic.empty()) c.add("odometry_topic", "must name a topic");
  if (o.command_topic.empty()) c.add("command_topic", "must name a topic");
  c.in_range("max_clock_offset", o.max_clock_offset, 0.0, 1e9);
  c.in_range("image_rate", o.image_rate, 0.0, 1e4);
  c.in_range("image_width", o.image_width, 0, 16384);
  c.in_range("image_height", o.image_height, 0, 16384);
  if ((o.image_width == 0) != (o.image_height == 0)) c.add("image_width", "image_width and image_height must both be 0 or both be > 0");
  c.in_range("start", o.start, 0.0, 1e12);
  c.in_range("end", o.end, 0.0, 1e12);
  if (o.end > 0 && !(o.end > o.start)) c.add("end", "must be 0 (to the end) or > start (" + Checker::num(o.start) + "), got " + Checker::num(o.end));
  return c.take();
}

std::vector<ConfigProblem> check_simulation(const Config& cfg) {
  std::vector<ConfigProblem> all = check(cfg.sim);
  // A reset must split the run for the labeler, so that no labeled window spans the jump.
  if (!(cfg.sim.reset_gap > cfg.label.max_gap))
    all.emplace_back("sim.reset_gap", "must exceed label.max_gap (" + Checker::num(cfg.label.max_gap) + "), got " +
                                          Checker::num(cfg.sim.reset_gap));
  return all;
}

std::vector<ConfigProblem> check(const Config& cfg) {
  std::vector<ConfigProblem> all;
  auto append = [&](std::vector<ConfigProblem> p) { all.insert(all.end(), p.begin(), p.end()); };
  append(check(cfg.model)); append(check(cfg.label)); append(check(cfg.network)); append(check(cfg.train));
  append(check_simulation(cfg));
  append(check(cfg.planner)); append(check(cfg.reward)); append(check(cfg.navigator)); append(check(cfg.camera));
  append(check(cfg.calibrate));
  append(check(cfg.import));
  return all;
}

void throw_first_problem(const std::vector<ConfigProblem>& problems) {
  if (!problems.empty()) throw Error({"", 0, 0, problems.front().first}, problems.front().second);
}

void validate(const Config& c) { throw_first_problem(check(c)); }

std::string to_string(ErrorNorm v) { return word(v); }
std::string to_string(CommandInterpolation v) { return word(v); }
std::string to_string(TraversabilityForm v) { return word(v); }
std::string to_string(RobustLoss v) { return word(v); }
std::string to_string(NetworkOutput v) { return word(v); }
std::string to_string(Fc1Weights v) { return word(v); }
std::string to_string(TrainLoss v) { return word(v); }
std::string to_string(OracleView v) { return word(v); }
std::string to_string(TimeSource v) { return word(v); }

// ---- YAML reading ----
namespace {

SourceLocation at(const std::string& file, const YAML::Node& node, const std::string& field) {
  return io::yaml_location(file, node, field);
}

std::string describe(const YAML::Node& node) {
  if (node.IsScalar()) return "'" + node.Scalar() + "'";
  if (node.IsSequence()) return "a list";
  if (node.IsMap()) return "a mapping";
  return "nothing";
}

class Reader {
 public:
  Reader(const std::string& file, const YAML::Node& node, std::string section)
      : file_(file), node_(node), section_(std::move(section)) {}

  void operator()(const char* key, double& out) {
    if (auto n = get(key)) out = scalar_double(n, key);
  }
  void operator()(const char* key, int& out) {
    if (auto n = get(key)) {
      const double v = scalar_double(n, key);
      if (v != std::floor(v) || std::fabs(v) > std::numeric_limits<int>::max())
        throw Error(at(file_, n, name(key)), "expected an integer, got " + describe(n));
      out = static_cast<int>(v);
    }
  }
  void operator()(const char* key, std::uint64_t& out) {
    if (auto n = get(key)) {
      const double v = scalar_double(n, key);
      if (v != std::floor(v) || v < 0 || v > 9.007199254740992e15)
        throw Error(at(file_, n, name(key)), "expected a non-negative integer, got " + describe(n));
      out = static_cast<std::uint64_t>(v);
    }
  }
  void operator()(const char* key, bool& out) {
    if (auto n = get(key)) {
      const std::string s = n.IsScalar() ? n.Scalar() : "";
      if (s == "true" || s == "yes" || s == "on") out = true;
      else if (s == "false" || s == "no" || s == "off") out = false;
      else throw Error(at(file_, n, name(key)), "expected true or false, got " + describe(n));
    }
  }
  void operator()(const char* key, std::vector<int>& out) {
    if (auto n = get(key)) {
      if (!n.IsSequence()) throw Error(at(file_, n, name(key)), "expected a list of integers, got " + describe(n));
      std::vector<int> values;
      for (const auto& item : n) {
        const double v = scalar_double(item, key);
        // Checked before the cast: 1e10 does not fit an int (issue 14, defect 13).
        if (v != std::floor(v) || std::fabs(v) > std::numeric_limits<int>::max())
          throw Error(at(file_, item, name(key)), "expected an integer, got " + describe(item));
        values.push_back(static_cast<int>(v));
      }
      out = values;
    }
  }
  void operator()(const char* key, std::vector<double>& out) {
    if (auto n = get(key)) {
      if (!n.IsSequence()) throw Error(at(file_, n, name(key)), "expected a list of numbers, got " + describe(n));
      std::vector<double> values;
      for (const auto& item : n) values.push_back(scalar_double(item, key));
      out = values;
    }
  }
  void operator()(const char* key, std::string& out) {
    if (auto n = get(key)) {
      if (!n.IsScalar()) throw Error(at(file_, n, name(key)), "expected a text value, got " + describe(n));
      out = n.Scalar();
    }
  }
  void operator()(const char* key, std::array<double, 2>& out) {
    if (auto n = get(key)) {
      if (!n.IsSequence() || n.size() != 2)
        throw Error(at(file_, n, name(key)), "expected a list of two numbers, got " + describe(n));
      out = {scalar_double(n[0], key), scalar_double(n[1], key)};
    }
  }
  template <class E, class = std::enable_if_t<std::is_enum_v<E>>>
  void operator()(const char* key, E& out) {
    if (auto n = get(key)) {
      const auto& table = words(static_cast<E*>(nullptr));
      auto it = n.IsScalar() ? table.find(n.Scalar()) : table.end();
      if (it == table.end())
        throw Error(at(file_, n, name(key)), "expected one of " + word_list<E>() + ", got " + describe(n));
      out = it->second;
    }
  }

  /// Rejects keys that no field claimed.
  void finish() const {
    for (const auto& kv : node_) {
      const std::string key = kv.first.Scalar();
      if (seen_.count(key)) continue;
      // Earlier versions had a second horizon key that had to equal label.horizon.
      if (name(key.c_str()) == "planner.horizon")
        throw Error(at(file_, kv.first, "planner.horizon"),
                    "unknown key: the horizon is label.horizon, one key for the labels, the network and the planner");
      throw Error(at(file_, kv.first, name(key.c_str())), "unknown key");
    }
  }
  /// Where a key's value is, for range errors found after reading.
  SourceLocation location_of(const std::string& key) const {
    const YAML::Node n = node_[key];
    if (n) return at(file_, n, section_ + "." + key);
    return at(file_, node_, section_ + "." + key);
  }

 private:
  std::string name(const char* key) const { return section_ + "." + key; }
  YAML::Node get(const char* key) {
    seen_.insert(key);
    YAML::Node n = node_[key];
    if (!n || n.IsNull()) return YAML::Node(YAML::NodeType::Undefined);
    return n;
  }
  double scalar_double(const YAML::Node& n, const char* key) const {
    if (!n.IsScalar()) throw Error(at(file_, n, name(key)), "expected a number, got " + describe(n));
    const std::string& s = n.Scalar();
    char* end = nullptr;
    const double v = std::strtod(s.c_str(), &end);
    if (s.empty() || end != s.c_str() + s.size() || !std::isfinite(v))
      throw Error(at(file_, n, name(key)), "expected a finite number, got " + describe(n));
    return v;
  }

  const std::string& file_;
  YAML::Node node_;
  std::string section_;
  std::set<std::string> seen_;
};

class ConfigReader {
 public:
  ConfigReader(const std::string& file, const YAML::Node& root) : file_(file), root_(root) {}
  template <class Options> void section(const char* name, Options& options) {
    sections_.insert(name);
    const YAML::Node node = root_[name];
    if (!node || node.IsNull()) return;
    if (!node.IsMap()) throw Error(at(file_, node, name), "expected a mapping of keys to values");
    Reader reader(file_, node, name);
    visit(options, reader);
    reader.finish();
    const auto problems = check(options);
    if (!problems.empty()) {
      const std::string key = problems.front().first.substr(std::string(name).size() + 1);
      throw Error(reader.location_of(key), problems.front().second);
    }
  }
  void finish() const {
    for (const auto& kv : root_) {
      const std::string key = kv.first.Scalar();
      // `fit:` is mepnav-calibrate's informational record (standard deviations, tau before and
      // after) written next to `model:`; accepted so that model.yaml works as --config, never read.
      if (key == "fit") continue;
      if (!sections_.count(key)) throw Error(at(file_, kv.first, key), "unknown section");
    }
  }

 private:
  const std::string& file_;
  YAML::Node root_;
  std::set<std::string> sections_;
};

class Writer {
 public:
  explicit Writer(YAML::Emitter& out) : out_(out) {}
  template <class Options> void section(const char* name, Options& options) {
    out_ << YAML::Key << name << YAML::Value << YAML::BeginMap;
    visit(options, *this);
    out_ << YAML::EndMap;
  }
  void operator()(const char* key, double v) { out_ << YAML::Key << key << YAML::Value << YAML::Precision(17) << v; }
  void operator()(const char* key, int v) { out_ << YAML::Key << key << YAML::Value << v; }
  void operator()(const char* key, std::uint64_t v) { out_ << YAML::Key << key << YAML::Value << v; }
  void operator()(const char* key, bool v) { out_ << YAML::Key << key << YAML::Value << v; }
  void operator()(const char* key, const std::string& v) {
    out_ << YAML::Key << key << YAML::Value << YAML::DoubleQuoted << v;
  }
  void operator()(const char* key, const std::vector<int>& v) {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << v;
  }
  void operator()(const char* key, const std::vector<double>& v) {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << YAML::Precision(17) << v;
  }
  void operator()(const char* key, const std::array<double, 2>& v) {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq << v[0] << v[1] << YAML::EndSeq;
  }
  template <class E, class = std::enable_if_t<std::is_enum_v<E>>>
  void operator()(const char* key, E v) { out_ << YAML::Key << key << YAML::Value << word(v); }

 private:
  YAML::Emitter& out_;
};

}  // namespace

Config parse_config(const std::string& yaml_text, const std::string& name, const Config& base) {
  YAML::Node root = io::load_yaml(yaml_text, name);
  Config config = base;
  if (!root || root.IsNull()) return config;
  if (!root.IsMap()) throw Error(at(name, root, ""), "expected a mapping of sections (model:, label:, ...)");
  ConfigReader reader(name, root);
  visit(config, reader);
  reader.finish();
  const auto problems = check(config);  // cross-section rules
  if (!problems.empty()) {
    const std::string& key = problems.front().first;
    const std::string section = key.substr(0, key.find('.'));
    YAML::Node node = root[section];
    SourceLocation where = node ? at(name, node, key) : SourceLocation{name, 0, 0, key};
    if (node && node.IsMap() && node[key.substr(section.size() + 1)]) where = at(name, node[key.substr(section.size() + 1)], key);
    throw Error(where, problems.front().second);
  }
  return config;
}

Config load_config(const std::string& path, const Config& base) {
  std::ifstream in(path);
  if (!in) throw Error({path}, "cannot open config file (missing or unreadable)");
  std::ostringstream text;
  text << in.rdbuf();
  return parse_config(text.str(), path, base);
}

Config load_config_or_default(const std::string& path, const Config& base) {
  return path.empty() ? base : load_config(path, base);
}

std::string to_json(const NetworkOptions& o) {
  struct JsonWriter {
    nlohmann::json out = nlohmann::json::object();
    void operator()(const char* key, int v) { out[key] = v; }
    void operator()(const char* key, double v) { out[key] = v; }
    void operator()(const char* key, const std::vector<int>& v) { out[key] = v; }
    void operator()(const char* key, const std::vector<double>& v) { out[key] = v; }
    void operator()(const char* key, NetworkOutput v) { out[key] = word(v); }
    void operator()(const char* key, Fc1Weights v) { out[key] = word(v); }
  } writer;
  NetworkOptions copy = o;
  visit(copy, writer);
  // Without path features the JSON is the paper network's as before they existed (weights files
  // written then, and the PyTorch twin, have neither key).
  if (o.path_layers.empty()) {
    writer.out.erase("path_layers");
    writer.out.erase("path_heights");
  }
  // The centre line alone is how path features were before path_offsets existed: such weights
  // files have no key, and still load.
  if (o.path_layers.empty() || o.path_offsets == std::vector<double>{0.0}) writer.out.erase("path_offsets");
  // How the planner stores fc1's weights says nothing about the trained network: never recorded,
  // so that one weights file serves either setting (and files from before the key load unchanged).
  writer.out.erase("fc1_weights");
  return writer.out.dump();
}

std::string to_yaml(const Config& c) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  Writer writer(out);
  Config copy = c;
  visit(copy, writer);
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

}  // namespace mepnav
