// mepnav.yaml: one file, one section per stage, one plain struct per section. Every default is the
// paper's (Polevoy et al., ICRA 2022, "Canonical Model and Parameter Selection") unless noted;
// docs/configuration.md lists every key. Values are validated in one place (check_* below), whether
// they come from YAML or from code.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace mepnav {

/// `model:` the canonical model x_{t+1} = f(x_t, u_t) (paper Eq. 7, Dubins car) and its limits.
/// The gains, delay and lags are the calibrated extension (docs/calibration.md); their defaults give
/// the paper's model exactly.
struct ModelOptions {
  double dt = 0.1;             ///< s, the paper's time step
  double v_max = 0.8;          ///< m/s, Husky (paper)
  double omega_max = 1.0;      ///< rad/s (paper silent; issue default)
  double speed_gain = 1.0;     ///< k_v: realized speed = k_v * commanded speed
  double yaw_rate_gain = 1.0;  ///< k_omega: realized yaw rate = k_omega * commanded yaw rate
  double delay = 0.0;          ///< s, command delay d (applied to the command stream)
  double lag_v = 0.0;          ///< s, first-order lag time constant of the speed; 0 = no lag
  double lag_omega = 0.0;      ///< s, first-order lag time constant of the yaw rate; 0 = no lag
};

enum class ErrorNorm { kPose, kPosition };
enum class CommandInterpolation { kLinear, kHold };

/// `label:` turning a run log into (image history, actions, tau) samples (paper Eq. 1).
struct LabelOptions {
  /// H: actions u_k..u_{k+H-1}, realized states xhat_k..xhat_{k+H}. The one horizon key: the network
  /// predicts over it and the planner plans over it.
  int horizon = 20;
  int history_frames = 2;     ///< m+1 images: current and m older ones
  int history_spacing = 10;   ///< n: grid steps between history images (10 x 0.1 s = 1 s, paper)
  ErrorNorm error_norm = ErrorNorm::kPose;  ///< pose: sqrt(dx^2+dy^2+(w dyaw)^2); position: sqrt(dx^2+dy^2)
  double heading_weight = 1.0;  ///< w in the pose norm, metres per radian
  CommandInterpolation command_interpolation = CommandInterpolation::kLinear;
  double image_tolerance = 0.05;  ///< s, an image is used for a grid time if at most this far away
  double max_gap = 0.25;          ///< s, a larger gap between samples of any stream splits the run
};

/// What the network's head outputs (docs/network.md, "Output forms"): `paper`, one tau~ from the
/// concatenated LSTM outputs (paper Fig. 3); `per_step`, the same head on every LSTM output h_t, one
/// e~_t per step (the per-step deviations of Eq. 1), tau~ = max_t e~_t.
enum class NetworkOutput { kPaper, kPerStep };

/// How the planning path stores fc1's weights (docs/network.md, "fc1's weights in bf16"): `float`
/// (default), or `bf16`, a copy rounded to bfloat16 that halves the memory the image branch reads
/// per image. Inference only: training, gradients and weights files always use the float weights.
enum class Fc1Weights { kFloat, kBf16 };

/// `network:` the model-error network (paper Fig. 3; docs/network.md). Horizon and number of frames
/// come from `label:` so that data and network always agree.
struct NetworkOptions {
  int image_rows = 96;
  int image_cols = 128;
  std::vector<int> conv_channels{32, 64, 64};  ///< output channels of conv1..convK
  std::vector<int> conv_kernels{5, 3, 3};      ///< square kernel sizes
  std::vector<int> conv_strides{2, 2, 2};      ///< strides; padding is always "valid"
  int image_fc = 256;         ///< fc1 width
  int image_embedding = 128;  ///< fc2 width
  int init_hidden = 128;      ///< init1 width; init2 outputs 2 * lstm_hidden (h0, c0)
  int action_hidden = 16;     ///< act1 width
  int action_embedding = 16;  ///< act2 width = LSTM input size
  int lstm_hidden = 64;
  std::vector<int> head_hidden{64, 32};  ///< head1.., each followed by LeakyReLU; then ->1
  double leaky_slope = 0.01;
  NetworkOutput output = NetworkOutput::kPaper;  ///< paper | per_step (recorded in the weights file)
  /// Path features (mepnav's, not the paper's; docs/network.md, "Path features"): the conv layers
  /// (1-based) whose ReLU maps are sampled, bilinearly, where each step of a candidate's canonical
  /// (Dubins, Eq. 7) path projects into the current frame, at each of path_heights; the samples, an
  /// in-view flag per map and height, and the step's pose join u_t at the action branch's input.
  /// [] = off (the paper's network).
  std::vector<int> path_layers{};
  std::vector<double> path_heights{0.0, 0.6};  ///< m above the ground of the sampled points
  /// m, sideways offsets (to the left of the path's heading) of the sampled points: each step reads
  /// the maps at every (offset, height) pair, so that offsets of about +-half the robot's width
  /// cover its footprint, where a contact happens, not only its centre line. [0] = the centre line.
  std::vector<double> path_offsets{0.0};
  /// float | bf16: the planning path's copy of fc1.weight (Fc1Weights). Not recorded in weights
  /// files (the weights stay float), so any file loads with either value.
  Fc1Weights fc1_weights = Fc1Weights::kFloat;
};

/// The training loss per element (docs/training.md, "Loss"): `mse` (paper), `weighted` (squared
/// error weighted by 1 + target / loss_scale), `quantile` (pinball loss at train.quantile).
enum class TrainLoss { kMse, kWeighted, kQuantile };

/// `train:` the paper's recipe ("Training"): 0.9/0.1 split, at most 20 epochs, stop on a plateau.
struct TrainOptions {
  double lr = 1e-4;
  int batch = 32;
  int epochs = 20;
  int patience = 3;         ///< epochs with |delta val loss| < min_delta before stopping
  double min_delta = 1e-4;
  double val_fraction = 0.1;
  double val_block = 10.0;  ///< s, length of the contiguous time blocks of the train/validation split
  bool image_cache = true;  ///< keep decoded images in <dataset>/image_cache_RxC.bin between runs
  std::uint64_t seed = 0;
  int threads = 0;          ///< 0 = all cores
  /// s: the trainer writes its checkpoint (OUT.checkpoint, 40 MB for the paper's network) and
  /// loss_curve.png after an epoch only when this long has passed since the last checkpoint, and
  /// always after the run's last epoch and when the run is stopped (TrainRequest::after_epoch), so
  /// that a killed process loses at most this much training plus the running epoch. 0 = after every
  /// epoch. Changes no result (docs/training.md, "What one run does").
  double checkpoint_seconds = 60.0;
  TrainLoss loss = TrainLoss::kMse;  ///< mse (paper) | weighted | quantile
  double loss_scale = 0.1;  ///< m, weighted: a target of loss_scale metres weighs twice a zero target
  double quantile = 0.8;    ///< quantile: the level q of the pinball loss, in (0, 1)
  /// Mirror augmentation (docs/training.md, "Mirror augmentation"): each training sample is, with
  /// probability 1/2 per epoch, seen mirrored left-right (every history frame flipped, every omega_t
  /// negated; tau and e_t unchanged, since Dubins geometry and the terrain's physics are mirror
  /// symmetric). Validation samples are never mirrored. false = the paper (no augmentation).
  bool mirror = false;
  /// Within-state ranking loss (docs/training.md, "Ranking loss"; mepnav's, not the paper's): the
  /// samples of one state (the executed sequence and its counterfactuals, which share the image
  /// history) are kept together in the epoch's order, and every pair of them in one chunk whose
  /// labels differ by more than rank_margin adds rank_weight * T * softplus((p_lo - p_hi) / T)
  /// (T = rank_temperature) per sample of the batch to the loss: it pays for predicting the larger
  /// error below the smaller one, which is what the planner's choice between candidates of one state
  /// depends on. 0 = off (the paper's loss alone; the epoch's order is the plain shuffle).
  double rank_weight = 0.0;
  double rank_margin = 0.05;       ///< m: pairs whose labels differ by less are not ranked
  double rank_temperature = 0.05;  ///< m: T, the width of the softplus's bend
  /// State groups (docs/training.md, "State groups"; mepnav's, not the paper's): > 0 = G, the epoch's
  /// order keeps up to G samples of one state (the same image history: the executed sequence and its
  /// counterfactuals) together, groups in shuffled order, and the samples of a chunk that share a
  /// history share one pass of the image branch (forward and backward), which the training's time is
  /// mostly spent in when the simulator's counterfactual labels give a state a dozen samples. 0 = off:
  /// the plain shuffle, each sample its own image pass (the paper's training, bit for bit as before).
  int state_group = 0;
};

/// `planner:` MPPI (PDDM, Nagabandi et al. 2020) with the paper's settings.
struct PlannerOptions {
  int samples = 128;                     ///< N (the horizon H is label.horizon: one key)
  std::array<double, 2> noise_std{0.5, 0.5};  ///< std of (v, omega) noise; paper's covariance diag(0.25, 0.25)
  double smoothing = 0.5;                ///< PDDM beta
  double gamma = 50.0;                   ///< reward weighting factor at N = gamma_reference_samples
  /// gamma follows N (docs/planner.md, "Temperature and N"): the weights use
  /// gamma * N / gamma_reference_samples, which keeps the number of samples that shape the mean about
  /// constant as N grows. 0 = the paper's fixed gamma whatever N. 128 = the paper's N: no change there.
  int gamma_reference_samples = 128;
  int iterations = 1;
  std::uint64_t seed = 0;
  bool allow_reverse = false;            ///< v in [-v_max, v_max] instead of [0, v_max]
  /// Escape samples (mepnav's, not the paper's; docs/planner.md, "Escape samples"): the last
  /// escape_samples of the N samples are not drawn but are the mean sequence mu bent by a constant
  /// turn-rate offset, spread evenly over [-omega_max, omega_max] (one sample: the mean itself), then
  /// filtered and clipped like the others. Gaussian noise around mu keeps every sample near the
  /// current plan, so a danger seen late leaves no candidate that turns away (issue 11's shadow
  /// oracle: half the dangerous steps had none). 0 = the paper (all N drawn).
  int escape_samples = 0;
};

enum class TraversabilityForm { kContinuous, kPaper };

/// `reward:` paper Eqs. 3-6.
struct RewardOptions {
  double alpha = 1.0;   ///< goal reward scale (Eq. 3)
  double beta = 0.1;    ///< traversability bias on eta * tau~ (Eq. 5)
  double sigma = 10.0;  ///< exponential scale (Eq. 5)
  TraversabilityForm form = TraversabilityForm::kContinuous;
  double max_exponent = 30.0;  ///< clamp on sigma (eta tau~ - beta) so nothing overflows
  /// Eq. 4 clips eta R_g below at 0 (paper). false keeps negative progress (upper clip only), so that
  /// samples still rank when the goal is behind the robot (docs/planner.md, "The goal plateau").
  bool goal_lower_clip = true;
  /// Ensembles (several weights files): tau~ = mean + ensemble_kappa * population std over the members.
  double ensemble_kappa = 1.0;
  /// Look before you turn (docs/planner.md, "Unseen ground"): with a predictor, each sample loses
  /// unseen_weight * (share of its H rollout positions outside the current camera's horizontal field
  /// of view, camera.hfov_deg, and farther than unseen_self_radius from the start). The network's
  /// tau~ is only evidence about ground the current frame shows. 0 = the paper (no such term).
  double unseen_weight = 0.0;
  double unseen_self_radius = 0.5;  ///< m, positions this close to the start count as seen
  /// Pessimism toward predicted danger nearby (mepnav's, not the paper's; docs/planner.md,
  /// "Neighbourhood pessimism"): with r > 0, Eq. 5 scores each sample i on
  ///   max(tau~_i, max_j exp(-d_ij^2 / (2 r^2)) max(tau~_j, 0)),  d_ij = max_{t=1..H} ||p_i(t) - p_j(t)||
  /// over the N samples' canonical rollouts, so a path that passes a metre-scale hazard the network
  /// sees only on a neighbouring path is charged for it too. 0 = off (the paper: each sample's own tau~);
  /// off in the simulator too: r = 0.15 m lost successes, 0.3 m added contacts (session 22).
  double neighbour_radius = 0.0;  ///< m
  /// Path-relative error (mepnav's, not the paper's; docs/planner.md, "Path-relative error"): Eq. 5
  /// normalises each sample's tau~ by its own commanded path length instead of the longest possible
  /// one, s_i = tau~_i / max(L_i, path_floor v_max H dt) with L_i = dt sum_t |v_{i,t}|, so that a
  /// slow sequence into a shrub, whose model error is small because it asked for little motion, is
  /// charged like a fast one (session 23: a contact at half the speed is about half the model
  /// error). L_i <= v_max H dt, so 1 = the paper's eta exactly; smaller values charge slow samples
  /// more, down to the floor (a standing sample is not divided by zero). In (0, 1]. The paper's 1 in
  /// the simulator too: 0.5 and 0.25 gave 46/60 and 37/60 against 50/60 (more stuck ends; session 23).
  double path_floor = 1.0;
};

/// `navigator:` the robot-stack control loop.
struct NavigatorOptions {
  double max_image_age = 0.5;  ///< s, stop if the newest image is older than this
  double goal_radius = 0.5;    ///< m, goal reached inside this radius
  /// Stuck recovery (issue 11 item 6; docs/planner.md, "Navigator"): when the planned speed averaged
  /// >= an eighth of model.v_max over stuck_time seconds and the robot moved less than stuck_distance,
  /// back up at recovery_speed for recovery_time seconds, then plan afresh. 0 = off (the paper).
  double stuck_time = 0.0;       ///< s
  double stuck_distance = 0.1;   ///< m
  double recovery_time = 1.5;    ///< s
  double recovery_speed = 0.3;   ///< m/s, the reverse speed while recovering
  /// How the recovery backs up (mepnav's, not the paper's; docs/planner.md, "Stuck recovery"):
  /// 0 = straight back; > 0 = back along the path the robot drove to where it was held (pure pursuit
  /// in reverse with this lookahead, m), which it has just driven through and so is free of what
  /// stops it, where straight back swings the tail into what the robot had turned past. Held again
  /// within 1 m of an earlier hold, it backs up straight (retracing there looped). Off in the
  /// simulator too: 0.70 contacts per attempt against 0.52 on the main course seeds (session 20).
  double retrace_lookahead = 0.0;  ///< m
  /// Contact memory (mepnav's, not the paper's; docs/planner.md, "Contact memory"): with the stuck
  /// recovery on, each recovery also remembers a disc of contact_radius whose centre is contact_ahead
  /// in front of where the robot was held (odometry frame), and the planner's samples whose canonical
  /// rollout enters a remembered disc get the geometric baseline's penalty (-10). The robot then
  /// backs out and plans around what held it instead of into it again. 0 = off.
  double contact_radius = 0.0;   ///< m
  double contact_ahead = 1.0;    ///< m, ahead of the robot's reference point
  /// Caution (mepnav's, not the paper's; docs/planner.md, "Caution"): slow down where the predictor
  /// rates much of what lies ahead as rough. With caution_share > 0, after each plan p = the share of
  /// the N samples whose scored tau~ passes Eq. 5's threshold (eta tau~ > beta; a non-finite tau~
  /// counts as rough), and the next plan samples speeds only up to
  ///   v_cap = v_max (1 - (1 - caution_speed) min(p / caution_share, 1)),
  /// so that the network scores the slow sequences the robot will drive. The cap falls at once and
  /// rises by at most caution_release * v_max per second (no flicker between two speeds). Why: at a
  /// fixed omega_max a slower robot turns on a tighter circle (v / omega_max) and replans more often
  /// per metre, so a shrub seen late can still be turned past. 0 = off (the paper: always [0, v_max]).
  /// The simulator's data collection always drives with it off (sim::collection_config). Off in the
  /// simulator's course too: shares 0.25 and 0.5 gave 2.82 and 1.85 contacts per attempt against
  /// 0.52, because a slow contact is a small model error, so tau~ charges it less (session 23).
  double caution_share = 0.0;
  double caution_speed = 0.5;    ///< fraction of v_max at full caution, in (0, 1]
  double caution_release = 0.5;  ///< 1/s, the cap's largest rise per second as a fraction of v_max
  /// Look back (mepnav's, not the paper's; docs/planner.md, "Look back"): with look_back > 0 the
  /// predictor also scores each candidate from the image history of k = round(look_back / model.dt)
  /// control periods ago, as the k commands sent since followed by the candidate's first H - k, and
  /// the planner sees the larger of the two tau~. Why: the shrub a turning robot swipes with its side
  /// was ahead in the view of a second ago (docs/results.md, "Session 26"). Needs a predictor that
  /// looks back (nn::LookBackPredictor; load_error_predictor builds one) and 1 <= k < label.horizon. 0 = off.
  double look_back = 0.0;  ///< s
};

/// What the oracle arm knows of the rigid obstacles (sim.oracle_view; sim/oracle.hpp): `exact` all of
/// them (the upper bound of the approach), `frames` those drawn in at least one pixel of the image
/// history the network would get (label.history_frames frames label.history_spacing steps apart),
/// `seen` those drawn in any frame since the attempt began (what a robot with a perfect map of its
/// own views would know).
enum class OracleView { kExact, kFrames, kSeen };

/// `sim:` the terrain simulator's robot, sensors and resets (docs/simulator.md). The motion itself
/// is `model:` (gains, delay, lags) with terrain effects from the world file.
struct SimOptions {
  double physics_dt = 0.02;             ///< s, integration substep; model.dt is split into round(dt / physics_dt) substeps
  double camera_rate = 10.0;            ///< Hz, camera frames (paper: 10 Hz)
  double odometry_noise = 0.02;         ///< m, std of GPS-like white noise on the logged x and y
  double odometry_yaw_noise = 0.005;    ///< rad, std of white noise on the logged yaw
  double actuation_noise_v = 0.03;      ///< m/s, std of Gaussian noise on the realized speed
  double actuation_noise_omega = 0.03;  ///< rad/s, std of Gaussian noise on the realized yaw rate
  double robot_length = 0.99;           ///< m, collision box along x (Clearpath Husky)
  double robot_width = 0.67;            ///< m, collision box along y (Clearpath Husky)
  double stuck_time = 3.0;              ///< s, stuck this long (commanded to move, not moving) -> reset
  double stuck_distance = 0.1;          ///< m, "not moving": moved less than this in stuck_time
  double reset_gap = 1.0;               ///< s, time gap a reset leaves in the log; must exceed label.max_gap
  double reset_clearance = 0.3;         ///< m, a reset pose keeps this distance from every obstacle
  double view_range = 40.0;             ///< m, the renderer ignores obstacles farther than this
  double goal_time_limit = 60.0;        ///< s, navigate driver: a new goal after this long
  double min_goal_distance = 4.0;       ///< m, navigate driver: goals are at least this far away
  /// Counterfactual labels (sim/counterfactual.hpp, issue 11 item 5) in the experiment's data
  /// collection: K extra candidate sequences with their exact tau every counterfactual_every control
  /// steps; 0 = off (the paper: executed sequences only). `mepnav-sim run --counterfactual K`
  /// overrides it for one run.
  int counterfactual_sequences = 0;
  int counterfactual_every = 10;        ///< control steps between recorded steps (10 = 1 s at dt 0.1 s)
  /// Path-smoothed counterfactual labels (sim/counterfactual.hpp): 0 = off (each label is the exact
  /// tau of its sequence, a cliff between a sequence that grazes a shrub and its neighbour that
  /// passes it); > 0 = m, the label is Eq. 1's max over j of the mean e_j of the same sequence started
  /// from `counterfactual_smoothing_points` poses shifted sideways evenly across
  /// [-counterfactual_smoothing, +counterfactual_smoothing], a ramp that rises as the path nears contact.
  double counterfactual_smoothing = 0.0;
  int counterfactual_smoothing_points = 5;  ///< shifted start poses (>= 2; odd includes the unshifted one)
  /// The planner's own favourites as counterfactual labels (sim/counterfactual.hpp): at every
  /// recorded step, besides the K sampled sequences, the F candidates of that control step's plan
  /// with the highest MPPI reward (the ones the weighted mean leans on), each with its exact tau.
  /// Only a driver that plans (the on-policy navigate driver) has candidates; the explore driver
  /// records the K sampled ones alone. 0 = off. Why: the planner picks the candidates whose
  /// prediction is lowest, i.e. exactly where the network errs on the low side (docs/results.md).
  int counterfactual_favourites = 0;
  /// Safety margin of the simulator's labels (sim/counterfactual.hpp; mepnav's, not the paper's):
  /// > 0 = m, the probe that computes a counterfactual or favourite label is stopped by the rigid
  /// obstacles as if they were this much larger on every side (at most the clearance the robot
  /// starts with, so that a robot already closer is not held where it stands). The label is then
  /// the model error of a slightly wider robot: a path that passes a shrub closer than the margin is
  /// labelled as touching it. Why: tau does not value clearance, so plans that end in a contact are
  /// near-misses by the exact label itself, and a prediction a few centimetres wrong grazes
  /// (docs/results.md, "Session 11" and "Session 19"). The executed sequences keep their real label;
  /// the oracle and the shadow oracle stay exact. 0 = off; with the protocol, 0.1 and 0.05 m gave more
  /// contacts and fewer successes than the exact labels (docs/results.md, "Session 19").
  double counterfactual_margin = 0.0;
  /// More labels where the exact error is large (sim/counterfactual.hpp; mepnav's, not the paper's):
  /// at a recorded step whose K sampled sequences include one with exact tau >= counterfactual_hard_tau,
  /// E = counterfactual_hard_sequences more are drawn and labelled the same way. Why: what limits the
  /// learned planner is the level of tau~ in the states where a candidate would touch a shrub
  /// (docs/results.md, "Sessions 24-25"); drawing at every state alike gives the action dependence
  /// of those states no more labels than an open field's. 0 = off (the library's and the paper's); the
  /// simulator commands use 16 (experiment::simulator_defaults; over two sets of 27 trainings 0.59
  /// against 1.01 contacts per attempt on the main course seeds, docs/results.md, "Session 27 (fourth
  /// rule)").
  int counterfactual_hard_sequences = 0;
  /// m, the exact tau of a sampled sequence that makes its step a hard one (default 0.32 m: the tau
  /// above which the simulator defaults' Eq. 5 penalises, beta / eta = 0.1 x 0.8 m/s x 4 s).
  double counterfactual_hard_tau = 0.32;
  /// Std of the (v, omega) noise the K counterfactual sequences are sampled with; [0, 0] = the
  /// planner's planner.noise_std (they are sampled the way the planner samples). Why a key of its own:
  /// so that the labels can cover more than a narrowly sampling planner considers (docs/results.md,
  /// "Session 13", where the planner at 0.3 was trained with labels at 0.3 and at 0.5).
  std::array<double, 2> counterfactual_noise_std{0.0, 0.0};
  /// Std of the (v, omega) noise the planner samples with while the simulator collects training
  /// data (the on-policy iterations' navigate driver and `mepnav-sim run`); [0, 0] = planner.noise_std.
  /// The course and every deployment plan with planner.noise_std. Why a key of its own: networks
  /// trained on data collected at the paper's 0.5 touch shrubs far less when the course is driven
  /// at 0.3, while collecting at 0.3 as well costs successes (docs/results.md, "Session 13" and
  /// "Session 14"). The counterfactual draws follow this noise when counterfactual_noise_std is unset.
  std::array<double, 2> collection_noise_std{0.0, 0.0};
  /// The oracle arm's knowledge of the obstacles (OracleView). Why: to measure how many of the
  /// learned planner's contacts a perfect predictor that sees only what the camera showed would make
  /// too (docs/results.md, "Session 30"). Only the oracle arm reads it; the shadow oracle and the
  /// counterfactual labels stay exact. Terrain (grass, mud) stays exact in every mode.
  OracleView oracle_view = OracleView::kExact;
};

/// `camera:` pinhole camera used to render (simulator) and to project trajectories (overlays).
struct CameraOptions {
  int image_width = 128;
  int image_height = 96;
  double hfov_deg = 69.0;      ///< horizontal field of view (RealSense D435i colour)
  double fx = 0.0, fy = 0.0;   ///< pixels; 0 = derive from hfov_deg (square pixels)
  double cx = 0.0, cy = 0.0;   ///< pixels; 0 = image centre
  /// m above the ground. 0.8: a Husky (0.39 m) with a sensor mast; above the simulator's 0.6 m tall
  /// grass, so a shrub ahead stays visible from inside a grass patch (docs/simulator.md, "Camera height").
  double mount_height = 0.8;
  double pitch_deg = 10.0;     ///< downward pitch
  double mount_forward = 0.0;  ///< m ahead of the robot's reference point
};

enum class RobustLoss { kCauchy, kHuber, kNone };

/// `calibrate:` fitting the canonical model's gains, delay and lags to recorded runs with Ceres
/// (docs/calibration.md). Windows are the labeler's (label.horizon steps of model.dt); the values in
/// `model:` are the starting point and the values of the parameters that are not fitted.
struct CalibrateOptions {
  RobustLoss loss = RobustLoss::kCauchy;  ///< robust loss on each window's RMS pose error
  double loss_scale = 0.1;    ///< m, RMS pose error of a window where the robust loss starts to flatten
  int min_windows = 20;       ///< fewer usable windows than this is an error
  int window_stride = 1;      ///< grid steps between window starts (1 = every grid step, as the labeler)
  bool fit_gains = true;      ///< fit speed_gain and yaw_rate_gain (--fit gains)
  bool fit_delay = true;      ///< fit delay (--fit delay)
  bool fit_lag = false;       ///< fit lag_v and lag_omega (--fit lag)
  std::array<double, 2> speed_gain_bounds{0.05, 5.0};    ///< [lower, upper]
  std::array<double, 2> yaw_rate_gain_bounds{0.05, 5.0}; ///< [lower, upper]
  std::array<double, 2> delay_bounds{0.0, 1.0};          ///< s, [lower, upper]
  std::array<double, 2> lag_bounds{0.001, 2.0};          ///< s, [lower, upper] for both lags
  double min_speed = 0.05;      ///< m/s, a window "moves" if its mean |commanded v| is at least this
  double min_turn_rate = 0.05;  ///< rad/s, a window "turns" if its mean |commanded omega| is at least this
  int max_iterations = 100;     ///< Ceres iterations
  int lag_history = 30;         ///< grid steps of commands a lag filter runs over before each window
};

/// Which clock an imported message's time comes from.
enum class TimeSource {
  kHeader,  ///< the message's header stamp (falls back to the log time for types without a header, e.g. Twist)
  kLog,     ///< the time the recorder logged the message
};

/// `import:` turning a ROS bag into a run log (mepnav-import, docs/bags.md). Topics left empty or at
/// their defaults must exist in the bag; image_topic empty = the bag's only image topic.
struct ImportOptions {
  std::string odometry_topic = "/odom";    ///< nav_msgs/Odometry or geometry_msgs/PoseStamped
  std::string command_topic = "/cmd_vel";  ///< geometry_msgs/Twist, TwistStamped or TwistWithCovarianceStamped
  std::string image_topic;                 ///< sensor_msgs/Image or CompressedImage; empty = the only one
  TimeSource odometry_time = TimeSource::kHeader;
  TimeSource command_time = TimeSource::kHeader;
  TimeSource image_time = TimeSource::kHeader;
  /// s: a header stamp further than this from its log time is an error (two clocks that disagree
  /// would misalign the streams); 0 = no check.
  double max_clock_offset = 1.0;
  double image_rate = 0.0;  ///< Hz, keep at most this many frames per second; 0 = every frame
  int image_width = 0;      ///< resize frames to this size; 0 and 0 = keep the recorded size
  int image_height = 0;
  double start = 0.0;       ///< s after the bag's first message (log time): import from here
  double end = 0.0;         ///< s after the bag's first message: import up to here; 0 = to the end
  bool skip_bad_images = false;  ///< count and skip undecodable frames instead of failing
};

/// The whole of mepnav.yaml. Sections and keys not given keep their defaults. A top-level `fit:`
/// section (written by mepnav-calibrate next to `model:`) is informational: accepted and ignored.
struct Config {
  ModelOptions model;
  LabelOptions label;
  NetworkOptions network;
  TrainOptions train;
  PlannerOptions planner;
  RewardOptions reward;
  NavigatorOptions navigator;
  SimOptions sim;
  CameraOptions camera;
  CalibrateOptions calibrate;
  ImportOptions import;
};

/// A problem with one key: ("label.horizon", "must be >= 1, got 0").
using ConfigProblem = std::pair<std::string, std::string>;

// Range checks, the one place where values are validated. Each returns every problem found.
std::vector<ConfigProblem> check(const ModelOptions& o);
std::vector<ConfigProblem> check(const LabelOptions& o);
std::vector<ConfigProblem> check(const NetworkOptions& o);
std::vector<ConfigProblem> check(const TrainOptions& o);
std::vector<ConfigProblem> check(const PlannerOptions& o);
std::vector<ConfigProblem> check(const RewardOptions& o);
std::vector<ConfigProblem> check(const NavigatorOptions& o);
std::vector<ConfigProblem> check(const SimOptions& o);
std::vector<ConfigProblem> check(const CameraOptions& o);
std::vector<ConfigProblem> check(const CalibrateOptions& o);
std::vector<ConfigProblem> check(const ImportOptions& o);
/// sim: plus its cross-section rule (sim.reset_gap > label.max_gap, so a reset splits the run).
std::vector<ConfigProblem> check_simulation(const Config& c);
/// All sections plus the cross-section rules (sim.reset_gap > label.max_gap, ...).
std::vector<ConfigProblem> check(const Config& c);

/// Throws mepnav::Error for the first problem of check(c) (no file location: for configs built in code).
void validate(const Config& c);
/// Throws mepnav::Error for the first of `problems` (nothing if empty): how a component validates
/// just the sections it uses, e.g. throw_first_problem(check(config.model)).
void throw_first_problem(const std::vector<ConfigProblem>& problems);

/// Reads mepnav.yaml over `base` (every key the file names replaces base's value; the others keep
/// base's). Throws mepnav::Error naming file, line, column and key for YAML syntax errors, unknown
/// sections or keys, wrong types and out-of-range values.
Config load_config(const std::string& path, const Config& base = Config{});
/// Same, from text; `name` is used in error messages.
Config parse_config(const std::string& yaml_text, const std::string& name = "<config>", const Config& base = Config{});
/// Loads path over base if path is non-empty, else returns base.
Config load_config_or_default(const std::string& path, const Config& base = Config{});

/// The configuration as YAML text that parse_config reads back to the same values.
std::string to_yaml(const Config& c);

/// The `network:` section as compact JSON (keys sorted), from the same field list as the YAML reader:
/// what a weights file records in __metadata__.network and is checked against on load.
std::string to_json(const NetworkOptions& o);

std::string to_string(ErrorNorm v);
std::string to_string(CommandInterpolation v);
std::string to_string(TraversabilityForm v);
std::string to_string(RobustLoss v);
std::string to_string(NetworkOutput v);
std::string to_string(Fc1Weights v);
std::string to_string(TrainLoss v);
std::string to_string(OracleView v);
std::string to_string(TimeSource v);

}  // namespace mepnav
