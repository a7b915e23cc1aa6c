// The part a robot stack links: planner + error predictor + image history, called once per control
// period. command() never throws: every failure becomes a stop command (v = omega = 0) with a status
// saying why (design brief, "Errors").
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstddef>
#include <iterator>
#include <deque>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "mepnav/config.hpp"
#include "mepnav/model/dubins.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/plan/mppi.hpp"
#include "mepnav/plan/rewards.hpp"

namespace mepnav {

/// The entry nearest `target` among [first, last), sorted by ascending time `->first` (a pair's
/// first: seconds); a tie goes to the later entry; last if the range is empty. The one rule by which
/// Navigator picks its history frames and the view-limited oracle (sim/oracle.hpp) the same frames.
template <class It>
It nearest_in_time(It first, It last, double target) {
  auto it = std::lower_bound(first, last, target, [](const auto& item, double value) { return item.first < value; });
  if (it == first) return it;
  if (it == last || target - std::prev(it)->first < it->first - target) --it;
  return it;
}

enum class NavStatus {
  kOk,                 ///< a planned command
  kGoalReached,        ///< within navigator.goal_radius of the goal: stop
  kNoImages,           ///< a predictor is set but no image has been pushed
  kStaleImages,        ///< the newest image is older than navigator.max_image_age
  kIncompleteHistory,  ///< no buffered image near one of the history times t - k n dt
  kInvalidState,       ///< NaN or infinite state or time
  kInvalidGoal,        ///< NaN or infinite goal
  kPredictorFailed,    ///< the predictor threw (message says what)
  kPlannerFailed,      ///< no sample had a finite reward, or the reward threw, or a non-finite command
  kRecovering,         ///< stuck (navigator.stuck_time): backing up; v < 0 is a command to execute
};
std::string to_string(NavStatus s);

struct NavCommand {
  double v = 0;      ///< m/s
  double omega = 0;  ///< rad/s
  NavStatus status = NavStatus::kOk;
  std::string message;  ///< empty when status is kOk
  bool ok() const { return status == NavStatus::kOk; }
  /// A command to send to the motors: planned (ok) or a stuck recovery. Every other status is a stop.
  bool drive() const { return status == NavStatus::kOk || status == NavStatus::kRecovering; }
};

class Navigator {
 public:
  using Planner = MppiPlanner<DubinsModelf, CompositeReward>;

  /// predictor may be null: then the planner uses the goal reward alone and images are not needed.
  /// Throws mepnav::Error when the config is invalid or the predictor's horizon or number of frames
  /// disagree with label.horizon / label.history_frames (construction is not the control loop).
  Navigator(const Config& config, std::unique_ptr<ErrorPredictor> predictor);

  /// Buffers a camera image taken at time t (seconds, same clock as command()). The image is copied.
  /// Out-of-order times are inserted in order. Returns false, and counts the rejection, for an empty
  /// image, one that is not 8-bit with 1, 3 or 4 channels, or a non-finite t. Never throws.
  bool push_image(double t, const cv::Mat& image) noexcept;

  /// The command for time t from state (x, y, yaw) toward goal (x, y), world frame. Never throws.
  /// With a predictor, the image history is frame k = the buffered image nearest to
  /// t - k * label.history_spacing * model.dt for k = 0..m (current first); it must lie within
  /// navigator.max_image_age of that time, and the newest image within max_image_age of t.
  NavCommand command(double t, const Eigen::Vector3d& state, const Eigen::Vector2d& goal) noexcept;

  /// Clears the planner (mean, previous action, seed) and the image buffer.
  void reset();

  Planner& planner() { return planner_; }
  const Planner& planner() const { return planner_; }
  /// The reward, to add terms (e.g. an ObstaclePenaltyReward) before the first command().
  CompositeReward& reward() { return planner_.reward(); }
  ErrorPredictor* predictor() const { return predictor_.get(); }
  const Config& config() const { return config_; }

  std::size_t buffered_images() const { return images_.size(); }
  std::size_t rejected_images() const { return rejected_images_; }
  /// Stuck recoveries started since construction (navigator.stuck_time > 0).
  std::size_t recoveries() const { return recoveries_; }
  /// The remembered contact discs (navigator.contact_radius > 0), world/odometry frame, oldest
  /// first; at most kMaxContacts (the oldest is forgotten). reset() clears them.
  const std::vector<Circle>& contacts() const { return contacts_; }
  static constexpr std::size_t kMaxContacts = 16;
  /// navigator.caution_share > 0: the speed cap (m/s) the next plan samples under, from the share of
  /// rough samples in the plans so far (docs/planner.md, "Caution"); model.v_max when off.
  double speed_cap() const { return caution_cap_; }
  /// Times of the frames the last successful predictor call used, current first.
  const std::vector<double>& history_times() const { return history_times_; }
  /// The history frames (same order) of the last successful predictor call.
  const std::vector<cv::Mat>& history_frames() const { return history_; }
  /// navigator.look_back > 0: k = round(look_back / model.dt) control periods (else 0), whether the
  /// last plan scored its candidates from the view of t - k dt too (false until a history of that
  /// time and the k commands sent since exist: after construction, reset() or a gap), and that view's
  /// frame times (current-first).
  int look_back_steps() const { return look_back_steps_; }
  bool looked_back() const { return looked_back_; }
  const std::vector<double>& past_history_times() const { return past_times_; }

 private:
  NavCommand stop(NavStatus status, std::string message);
  NavStatus select_history(double t, std::string& message);
  /// The frames nearest t - k * history_spacing * dt (k = 0..m) into frames / times; false with a
  /// message when one has no buffered image within navigator.max_image_age.
  bool nearest_frames(double t, std::vector<cv::Mat>& frames, std::vector<double>& times, std::string& message) const;
  /// navigator.look_back: hands the predictor the view of t - k dt and the commands sent since, or
  /// switches its past view off when either is missing.
  void set_past_view(double t);
  NavCommand plan_command(double t, const Eigen::Vector3d& state, const Eigen::Vector2d& goal) noexcept;
  /// The stuck test of navigator.stuck_time (docs/planner.md, "Stuck recovery").
  bool held(double t, const Eigen::Vector2d& position) const;
  /// navigator.retrace_lookahead: records the driven path, and the recovery's yaw rate back along it.
  void extend_trail(const Eigen::Vector2d& position);
  double retrace_omega(const Eigen::Vector3d& state);
  /// navigator.caution_share: the cap for the next plan from the plan just made at time t.
  void update_caution(double t);

  Config config_;
  std::unique_ptr<ErrorPredictor> predictor_;
  Planner planner_;
  std::deque<std::pair<double, cv::Mat>> images_;  // sorted by time
  std::vector<cv::Mat> history_;
  std::vector<double> history_times_;
  std::size_t rejected_images_ = 0;
  // Stuck detection: the recent planned steps (time, position, planned speed) over the last
  // stuck_time; a stop or a reset clears them.
  struct PlannedStep {
    double t;
    Eigen::Vector2d position;
    double v;
  };
  std::deque<PlannedStep> pushing_;
  double recover_until_ = -1e300;
  std::size_t recoveries_ = 0;
  std::vector<Circle> contacts_;
  // navigator.retrace_lookahead > 0: positions the robot planned from, kTrailSpacing apart, oldest
  // first, as far back as a recovery can use; a recovery consumes them from the newest end.
  std::deque<Eigen::Vector2d> trail_;
  static constexpr double kTrailSpacing = 0.05;  ///< m
  // Where recoveries began (at most kMaxContacts, oldest first): a robot held again within
  // kRepeatHoldRadius (about the robot's length) of one backs up straight instead of retracing.
  std::vector<Eigen::Vector2d> holds_;
  static constexpr double kRepeatHoldRadius = 1.0;  ///< m
  bool retracing_ = false;
  ObstaclePenaltyReward* contact_term_ = nullptr;  ///< owned by the planner's reward; null when off
  // navigator.caution_share > 0 (docs/planner.md, "Caution"): the cap for the next plan and the time
  // of the last plan (caution_started_ once there was one); the tau~ above which a sample counts as
  // rough is the traversability term's threshold_tau() (beta / eta, Eq. 5).
  TraversabilityReward* traversability_term_ = nullptr;  ///< owned by the planner's reward; null without a predictor
  double caution_cap_ = 0;
  double caution_time_ = 0;
  bool caution_started_ = false;
  // navigator.look_back (docs/planner.md, "Look back"): the commands returned (time, v, omega; every
  // status, a stop as zeros), oldest first, back to just before t - look_back; the old view's frames.
  struct SentCommand {
    double t, v, omega;
  };
  std::deque<SentCommand> sent_;
  int look_back_steps_ = 0;
  bool looked_back_ = false;
  std::vector<cv::Mat> past_history_;
  std::vector<double> past_times_;
  Eigen::ArrayXf prefix_v_, prefix_omega_;
};

}  // namespace mepnav
