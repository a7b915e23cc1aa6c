#include "mepnav/plan/navigator.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <sstream>

#include "mepnav/error.hpp"

namespace mepnav {

std::string to_string(NavStatus s) {
  switch (s) {
    case NavStatus::kOk: return "ok";
    case NavStatus::kGoalReached: return "goal_reached";
    case NavStatus::kNoImages: return "no_images";
    case NavStatus::kStaleImages: return "stale_images";
    case NavStatus::kIncompleteHistory: return "incomplete_history";
    case NavStatus::kInvalidState: return "invalid_state";
    case NavStatus::kInvalidGoal: return "invalid_goal";
    case NavStatus::kPredictorFailed: return "predictor_failed";
    case NavStatus::kPlannerFailed: return "planner_failed";
    case NavStatus::kRecovering: return "recovering";
  }
  return "unknown";
}

namespace {

/// Why a history cannot be chosen before the first image (select_history's kNoImages, and
/// nearest_frames for any other caller).
constexpr const char* kNoImagesYet = "no camera image received yet";

/// The stuck recovery's command (navigator.recovery_speed back, turning at omega), status recovering.
NavCommand backing_up(const NavigatorOptions& nav, double omega, std::string message) {
  NavCommand c;
  c.v = -nav.recovery_speed;
  c.omega = omega;
  c.status = NavStatus::kRecovering;
  c.message = std::move(message);
  return c;
}

// The sections the Navigator uses (the planner, its reward and the network's history), checked once
// here; the others are not its business.
const Config& validated(const Config& c) {
  for (const auto& problems : {check(c.model), check(c.label), check(c.planner), check(c.reward), check(c.navigator)})
    throw_first_problem(problems);
  return c;
}

// Milliseconds for ordinary ages, three significant digits for absurd ones: an image stamped 1e300 s
// ago printed a 300-digit number (issue 14, defect 13).
std::string short_number(double v) {
  std::ostringstream out;
  if (std::fabs(v) < 1e6) out << std::fixed;
  out.precision(3);
  out << v;
  return out.str();
}
std::string seconds(double s) { return short_number(s) + " s"; }

}  // namespace

Navigator::Navigator(const Config& config, std::unique_ptr<ErrorPredictor> predictor)
    : config_(validated(config)),
      predictor_(std::move(predictor)),
      planner_(config_.planner, config_.label.horizon, ControlLimits::from(config_.model, config_.planner.allow_reverse),
               DubinsModel<double>(config_.model).cast<float>(), make_paper_reward(config_, predictor_.get())) {
  if (predictor_ && predictor_->history_frames() != config_.label.history_frames)
    throw Error({"", 0, 0, "label.history_frames"},
                "the predictor expects " + std::to_string(predictor_->history_frames()) + " frames, the config says " +
                    std::to_string(config_.label.history_frames));
  if (config_.navigator.contact_radius > 0 && config_.navigator.stuck_time > 0)
    contact_term_ = planner_.reward().emplace<ObstaclePenaltyReward>(std::vector<Circle>{}, 0.0);
  traversability_term_ = planner_.reward().find<TraversabilityReward>();
  caution_cap_ = config_.model.v_max;
  if (predictor_ && config_.navigator.look_back > 0) {
    // Without a predictor there is no view to look back with (goal-only), so the option is moot there.
    look_back_steps_ = static_cast<int>(std::lround(config_.navigator.look_back / config_.model.dt));
    if (look_back_steps_ < 1 || look_back_steps_ >= config_.label.horizon)
      throw Error({"", 0, 0, "navigator.look_back"},
                  "must be 1 to " + std::to_string(config_.label.horizon - 1) + " control periods of model.dt " +
                      short_number(config_.model.dt) + " s (label.horizon " + std::to_string(config_.label.horizon) +
                      "), got " + short_number(config_.navigator.look_back) + " s");
    if (!predictor_->looks_back())
      throw Error({"", 0, 0, "navigator.look_back"},
                  "needs a predictor that looks back (nn::LookBackPredictor, which load_error_predictor builds "
                  "when navigator.look_back > 0)");
  }
}

bool Navigator::push_image(double t, const cv::Mat& image) noexcept {
  try {
    const int ch = image.channels();
    if (!std::isfinite(t) || image.empty() || image.depth() != CV_8U || !(ch == 1 || ch == 3 || ch == 4)) {
      ++rejected_images_;
      return false;
    }
    auto pos = std::upper_bound(images_.begin(), images_.end(), t,
                                [](double value, const auto& item) { return value < item.first; });
    images_.insert(pos, {t, image.clone()});
    // Keep what a history can still use: m n dt back from the newest, plus the tolerance.
    const double span = (config_.label.history_frames - 1) * config_.label.history_spacing * config_.model.dt +
                        2.0 * config_.navigator.max_image_age + look_back_steps_ * config_.model.dt;
    const double newest = images_.back().first;
    while (images_.size() > 1 && images_.front().first < newest - span) images_.pop_front();
    // A hard cap in case timestamps are wildly spread (a fast camera with a long history).
    while (images_.size() > 4096) images_.pop_front();
    return true;
  } catch (...) {
    ++rejected_images_;
    return false;
  }
}

NavCommand Navigator::stop(NavStatus status, std::string message) {
  // The robot executes the stop, so the next filter starts from (0, 0) (u_{i,-1}, docs/planner.md).
  planner_.set_previous_action(Eigen::Vector2f::Zero());
  pushing_.clear();
  NavCommand c;
  c.status = status;
  c.message = std::move(message);
  return c;
}

NavStatus Navigator::select_history(double t, std::string& message) {
  if (images_.empty()) {
    message = kNoImagesYet;
    return NavStatus::kNoImages;
  }
  const double tolerance = config_.navigator.max_image_age;
  const double newest = images_.back().first;
  if (t - newest > tolerance) {
    message = "the newest image is " + seconds(t - newest) + " old (navigator.max_image_age " + seconds(tolerance) + ")";
    return NavStatus::kStaleImages;
  }
  return nearest_frames(t, history_, history_times_, message) ? NavStatus::kOk : NavStatus::kIncompleteHistory;
}

bool Navigator::nearest_frames(double t, std::vector<cv::Mat>& frames, std::vector<double>& times,
                               std::string& message) const {
  if (images_.empty()) {  // (lower_bound below needs an element to step back to)
    message = kNoImagesYet;
    return false;
  }
  const double tolerance = config_.navigator.max_image_age;
  const int count = config_.label.history_frames;
  const double spacing = config_.label.history_spacing * config_.model.dt;
  frames.resize(count);
  times.resize(count);
  for (int k = 0; k < count; ++k) {
    const double target = t - k * spacing;
    const auto it = nearest_in_time(images_.begin(), images_.end(), target);  // images_ is not empty
    if (std::fabs(it->first - target) > tolerance) {
      message = "no image near t - " + std::to_string(k) + " x " + seconds(spacing) + " (nearest is " +
                seconds(std::fabs(it->first - target)) + " away, navigator.max_image_age " + seconds(tolerance) + ")";
      return false;
    }
    frames[k] = it->second;
    times[k] = it->first;
  }
  return true;
}

void Navigator::set_past_view(double t) {
  looked_back_ = false;
  const double dt = config_.model.dt;
  const int k = look_back_steps_;
  const double past = t - k * dt;
  std::string unused;
  // The command in effect in the middle of each of the k periods since t - k dt (zero-order hold of
  // what command() returned): with a control period of dt these are exactly the k commands sent.
  const bool complete = !sent_.empty() && sent_.front().t <= past + 0.5 * dt &&
                        nearest_frames(past, past_history_, past_times_, unused);
  if (!complete) {
    past_times_.clear();
    predictor_->set_past_view({}, prefix_v_, prefix_omega_);
    return;
  }
  prefix_v_.resize(k);
  prefix_omega_.resize(k);
  std::size_t i = 0;
  for (int j = 0; j < k; ++j) {
    const double middle = past + (j + 0.5) * dt;
    while (i + 1 < sent_.size() && sent_[i + 1].t <= middle) ++i;
    prefix_v_[j] = float(sent_[i].v);
    prefix_omega_[j] = float(sent_[i].omega);
  }
  predictor_->set_past_view(past_history_, prefix_v_, prefix_omega_);
  looked_back_ = true;
}

NavCommand Navigator::command(double t, const Eigen::Vector3d& state, const Eigen::Vector2d& goal) noexcept {
  NavCommand c = plan_command(t, state, goal);
  if (look_back_steps_ > 0 && std::isfinite(t)) {
    try {
      // What was sent, for the look-back prefix; kept back to the one in effect at t - look_back.
      if (!sent_.empty() && t < sent_.back().t) sent_.clear();  // the clock went back: start afresh
      sent_.push_back({t, c.drive() ? c.v : 0.0, c.drive() ? c.omega : 0.0});
      const double oldest = t - look_back_steps_ * config_.model.dt - config_.model.dt;
      while (sent_.size() > 1 && sent_[1].t <= oldest) sent_.pop_front();
    } catch (...) {
      sent_.clear();  // out of memory: the next plans look ahead only until the log refills
    }
  }
  return c;
}

NavCommand Navigator::plan_command(double t, const Eigen::Vector3d& state, const Eigen::Vector2d& goal) noexcept {
  try {
    if (!std::isfinite(t) || !state.allFinite()) return stop(NavStatus::kInvalidState, "state or time is NaN or infinite");
    if (!goal.allFinite()) return stop(NavStatus::kInvalidGoal, "goal is NaN or infinite");
    const double distance = (goal - state.head<2>()).norm();
    if (distance <= config_.navigator.goal_radius) {
      planner_.reset();
      return stop(NavStatus::kGoalReached, "within " + short_number(config_.navigator.goal_radius) + " m of the goal");
    }
    const NavigatorOptions& nav = config_.navigator;
    if (t < recover_until_) return backing_up(nav, retrace_omega(state), "backing up after no progress");
    if (nav.stuck_time > 0 && held(t, state.head<2>())) {
      // Planned forward for stuck_time and did not move: something the predictor did not see holds
      // the robot. Back up, then plan from standstill with a fresh mean sequence.
      pushing_.clear();
      planner_.reset();
      planner_.set_previous_action({float(-nav.recovery_speed), 0.0f});
      recover_until_ = t + nav.recovery_time;
      ++recoveries_;
      if (nav.retrace_lookahead > 0) {
        // Retracing returns the robot to a pose it planned this very approach from; held again near
        // the same place, it would loop (docs/results.md, "Session 20"), so the repeat backs up
        // straight, which leaves it a different pose to plan from.
        const Eigen::Vector2d p = state.head<2>();
        const bool repeat = std::any_of(holds_.begin(), holds_.end(),
                                        [&](const Eigen::Vector2d& h) { return (h - p).norm() < kRepeatHoldRadius; });
        if (holds_.size() == kMaxContacts) holds_.erase(holds_.begin());
        holds_.push_back(p);
        retracing_ = !repeat;
      }
      if (contact_term_) {
        // What held the robot is in front of it (it planned forward and did not move).
        const double yaw = state(2);
        if (contacts_.size() == kMaxContacts) contacts_.erase(contacts_.begin());
        contacts_.push_back({state(0) + nav.contact_ahead * std::cos(yaw), state(1) + nav.contact_ahead * std::sin(yaw),
                             nav.contact_radius});
        contact_term_->set_circles(contacts_);
      }
      return backing_up(nav, retrace_omega(state), "no progress for " + short_number(nav.stuck_time) + " s: backing up");
    }
    if (predictor_) {
      std::string message;
      const NavStatus s = select_history(t, message);
      if (s != NavStatus::kOk) return stop(s, message);
      try {
        predictor_->set_image_history(history_);
      } catch (const std::exception& e) {
        return stop(NavStatus::kPredictorFailed, std::string("set_image_history: ") + e.what());
      }
      if (look_back_steps_ > 0) {
        try {
          set_past_view(t);
        } catch (const std::exception& e) {
          return stop(NavStatus::kPredictorFailed, std::string("set_past_view: ") + e.what());
        }
      }
    }
    Eigen::Vector2f u;
    const bool caution = nav.caution_share > 0 && traversability_term_ != nullptr;
    if (caution) planner_.set_speed_cap(float(caution_cap_));
    try {
      u = planner_.plan(state, goal);
    } catch (const std::exception& e) {
      // Exceptions come from the reward terms, i.e. the predictor in the paper's reward.
      return stop(predictor_ ? NavStatus::kPredictorFailed : NavStatus::kPlannerFailed, e.what());
    }
    const MppiStats& stats = planner_.stats();
    if (!stats.valid)
      return stop(NavStatus::kPlannerFailed,
                  "no sample had a finite reward (" + std::to_string(stats.dropped_samples) + " dropped)");
    if (!u.allFinite()) return stop(NavStatus::kPlannerFailed, "the planned command is not finite");
    if (caution) update_caution(t);
    NavCommand c;
    c.v = u.x();
    c.omega = u.y();
    if (nav.stuck_time > 0) {
      pushing_.push_back({t, state.head<2>(), c.v});
      while (pushing_.size() > 1 && t - pushing_[1].t >= nav.stuck_time) pushing_.pop_front();
      if (nav.retrace_lookahead > 0) extend_trail(state.head<2>());
    }
    return c;
  } catch (const std::exception& e) {
    return stop(NavStatus::kPlannerFailed, std::string("unexpected error: ") + e.what());
  } catch (...) {
    return stop(NavStatus::kPlannerFailed, "unexpected error");
  }
}

void Navigator::extend_trail(const Eigen::Vector2d& position) {
  if (!trail_.empty() && (position - trail_.back()).norm() < kTrailSpacing) return;
  trail_.push_back(position);
  // Keep what a recovery can use: its distance, plus the lookahead beyond its end, plus a margin.
  const NavigatorOptions& nav = config_.navigator;
  const double keep = nav.recovery_speed * nav.recovery_time + 2.0 * nav.retrace_lookahead + 1.0;
  while (trail_.size() > 2 && static_cast<double>(trail_.size() - 2) * kTrailSpacing > keep) trail_.pop_front();
}

double Navigator::retrace_omega(const Eigen::Vector3d& state) {
  const NavigatorOptions& nav = config_.navigator;
  if (nav.retrace_lookahead <= 0 || !retracing_) return 0.0;
  // Pure pursuit in reverse: the target is the newest trail point at least the lookahead away; the
  // ones nearer have been passed (backing up consumes the trail, so a later recovery goes on from here).
  const Eigen::Vector2d p = state.head<2>();
  while (!trail_.empty() && (trail_.back() - p).norm() < nav.retrace_lookahead) trail_.pop_back();
  if (trail_.empty()) return 0.0;  // no path left (just after a reset): straight back
  const Eigen::Vector2d d = trail_.back() - p;
  const double c = std::cos(state(2)), s = std::sin(state(2));
  const double ahead = c * d.x() + s * d.y(), left = -s * d.x() + c * d.y();
  // Reversing at speed u, the arc through the target tangent to the robot's rear has curvature
  // 2 left / |d|^2 seen from the rear, i.e. yaw rate -2 u left / |d|^2 (the tail swings toward
  // the target's side).
  const double omega = -2.0 * nav.recovery_speed * left / std::max(1e-6, ahead * ahead + left * left);
  const double limit = config_.model.omega_max;
  return std::clamp(omega, -limit, limit);
}

bool Navigator::held(double t, const Eigen::Vector2d& position) const {
  // Planned forward, on average at least v_max / 8, for stuck_time, and stayed within stuck_distance
  // of where that began. The mean, not every step: a robot pressed into a shrub plans slowly and
  // unevenly (0.05-0.35 m/s at v_max 1 in the simulator), so a per-step threshold never fired.
  const NavigatorOptions& nav = config_.navigator;
  if (pushing_.empty() || t - pushing_.front().t < nav.stuck_time) return false;
  double mean_v = 0, moved = (position - pushing_.front().position).norm();
  for (const PlannedStep& s : pushing_) {
    mean_v += s.v;
    moved = std::max(moved, (s.position - pushing_.front().position).norm());
  }
  mean_v /= static_cast<double>(pushing_.size());
  return mean_v >= 0.125 * config_.model.v_max && moved < nav.stuck_distance;
}

void Navigator::update_caution(double t) {
  // The share of this plan's samples the predictor rates rough (Eq. 5's threshold; NaN counts).
  const NavigatorOptions& nav = config_.navigator;
  const Eigen::ArrayXf& tau = traversability_term_->last_scored_tau();
  const float threshold = traversability_term_->threshold_tau();
  Eigen::Index rough = 0;
  for (Eigen::Index i = 0; i < tau.size(); ++i) rough += !(tau[i] <= threshold);
  const double share = tau.size() > 0 ? double(rough) / double(tau.size()) : 0.0;
  const double v_max = config_.model.v_max;
  const double target = v_max * (1.0 - (1.0 - nav.caution_speed) * std::min(share / nav.caution_share, 1.0));
  // Falls at once, rises at most caution_release * v_max per second since the last plan.
  if (caution_started_ && target > caution_cap_)
    caution_cap_ = std::min(target, caution_cap_ + nav.caution_release * v_max * std::max(t - caution_time_, 0.0));
  else
    caution_cap_ = target;
  caution_time_ = t;
  caution_started_ = true;
}

void Navigator::reset() {
  caution_cap_ = config_.model.v_max;
  caution_started_ = false;
  planner_.reset();
  pushing_.clear();
  recover_until_ = -1e300;
  images_.clear();
  history_.clear();
  history_times_.clear();
  contacts_.clear();
  trail_.clear();
  holds_.clear();
  retracing_ = false;
  sent_.clear();
  looked_back_ = false;
  past_history_.clear();
  past_times_.clear();
  if (contact_term_) contact_term_->set_circles({});
}

}  // namespace mepnav
