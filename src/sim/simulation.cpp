#include "mepnav/sim/simulation.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <unistd.h>

#include "mepnav/io/csv.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/log/run_log.hpp"
#include "mepnav/model/angles.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/sim/counterfactual.hpp"

namespace mepnav::sim {

namespace {
const Config& checked(const Config& c) {
  validate(c);
  return c;
}
}  // namespace

std::string RunSummary::to_json() const {
  std::ostringstream s;
  s << "{\"driver\":\"" << driver << "\",\"minutes\":" << io::format_double(std::round(minutes * 1e4) / 1e4)
    << ",\"goals_reached\":" << goals_reached << ",\"goals_given\":" << goals_given
    << ",\"goals_timed_out\":" << goals_timed_out << ",\"collisions\":" << collisions << ",\"resets\":" << resets
    << ",\"boundary_contacts\":" << boundary_contacts << ",\"planner_stops\":" << planner_stops
    << ",\"steps\":" << steps << ",\"frames\":" << frames
    << ",\"distance_m\":" << io::format_double(std::round(distance_m * 1e3) / 1e3) << "}";
  return s.str();
}

Rect driver_region(const World& world, const std::string& name) {
  if (!name.empty()) return world.region(name);
  Rect r = world.bounds();
  r.xmin += 1; r.ymin += 1; r.xmax -= 1; r.ymax -= 1;
  if (!(r.xmin < r.xmax && r.ymin < r.ymax)) r = world.bounds();
  return r;
}

// ---------------------------------------------------------------------------------------------
Simulation::Simulation(const World& world, const Config& config, std::uint64_t seed)
    : world_(world),
      config_(checked(config)),
      seed_(seed),
      robot_(world, config.model, config.sim, seed),
      renderer_(world, config.camera, mix_seed(seed, 3), config.sim.view_range),
      odometry_rng_(mix_seed(seed, 2)) {
  odometry_ = robot_.pose();
}

Simulation::~Simulation() {
  // An unfinished log is abandoned: remove its temporary directory, keep nothing half-written.
  if (logging_) {
    std::error_code ec;
    std::filesystem::remove_all(tmp_dir_, ec);
  }
}

void Simulation::start_log(const std::filesystem::path& out_dir, const std::string& notes_yaml) {
  namespace fs = std::filesystem;
  if (fs::exists(out_dir)) {
    if (!fs::is_directory(out_dir)) throw Error({out_dir.string()}, "the run directory exists and is not a directory");
    if (!fs::is_empty(out_dir) && !fs::exists(out_dir / "run.yaml"))
      throw Error({out_dir.string()}, "the run directory exists, is not empty and is not a run (no run.yaml); refusing to replace it");
  }
  out_dir_ = out_dir;
  fs::path parent = out_dir.parent_path();
  if (parent.empty()) parent = ".";
  fs::create_directories(parent);
  tmp_dir_ = parent / (out_dir.filename().string() + ".partial-" + std::to_string(::getpid()));
  fs::remove_all(tmp_dir_);
  fs::create_directories(tmp_dir_ / "images");
  notes_yaml_ = notes_yaml;
  log_ = RunLog{};
  log_.dir = out_dir;
  logging_ = true;
}

void Simulation::finish_log(const RunSummary& summary) {
  namespace fs = std::filesystem;
  if (!logging_) throw Error("Simulation::finish_log without start_log");
  YAML::Emitter y;
  y.SetDoublePrecision(12);
  y << YAML::BeginMap;
  y << YAML::Key << "source" << YAML::Value << "mepnav-sim";
  y << YAML::Key << "world" << YAML::Value << world_.source();
  y << YAML::Key << "seed" << YAML::Value << seed_;
  y << YAML::Key << "driver" << YAML::Value << summary.driver;
  y << YAML::Key << "robot" << YAML::Value << YAML::BeginMap
    << YAML::Key << "length" << YAML::Value << config_.sim.robot_length
    << YAML::Key << "width" << YAML::Value << config_.sim.robot_width << YAML::EndMap;
  const PinholeCamera& cam = renderer_.camera();
  y << YAML::Key << "camera" << YAML::Value << YAML::BeginMap
    << YAML::Key << "width" << YAML::Value << cam.width() << YAML::Key << "height" << YAML::Value << cam.height()
    << YAML::Key << "fx" << YAML::Value << cam.fx() << YAML::Key << "fy" << YAML::Value << cam.fy()
    << YAML::Key << "cx" << YAML::Value << cam.cx() << YAML::Key << "cy" << YAML::Value << cam.cy()
    << YAML::Key << "mount_height" << YAML::Value << cam.mount_height()
    << YAML::Key << "pitch_deg" << YAML::Value << config_.camera.pitch_deg
    << YAML::Key << "mount_forward" << YAML::Value << cam.mount_forward()
    << YAML::Key << "rate_hz" << YAML::Value << config_.sim.camera_rate << YAML::EndMap;
  y << YAML::Key << "summary" << YAML::Value << YAML::BeginMap
    << YAML::Key << "minutes" << YAML::Value << summary.minutes
    << YAML::Key << "goals_reached" << YAML::Value << summary.goals_reached
    << YAML::Key << "collisions" << YAML::Value << summary.collisions
    << YAML::Key << "resets" << YAML::Value << summary.resets
    << YAML::Key << "boundary_contacts" << YAML::Value << summary.boundary_contacts << YAML::EndMap;
  y << YAML::EndMap;
  std::string text = std::string(y.c_str()) + "\n";
  if (!notes_yaml_.empty()) text += notes_yaml_ + (notes_yaml_.back() == '\n' ? "" : "\n");
  text += "config:\n";
  std::istringstream cfg(to_yaml(config_));
  for (std::string line; std::getline(cfg, line);) text += "  " + line + "\n";
  log_.run_yaml = text;
  write_run_log(log_, tmp_dir_);
  if (counterfactuals_ && counterfactuals_->options().sequences > 0)
    write_counterfactuals(tmp_dir_ / "counterfactuals.csv", counterfactuals_->table());
  std::error_code ec;
  if (fs::exists(out_dir_)) fs::remove_all(out_dir_);
  fs::rename(tmp_dir_, out_dir_, ec);
  if (ec) throw Error({out_dir_.string()}, "cannot move the finished run into place: " + ec.message());
  logging_ = false;
}

StepEvents Simulation::step(Driver& driver) {
  const SimOptions& so = config_.sim;
  // 1. odometry
  const Eigen::Vector3d& p = robot_.pose();
  odometry_ = Eigen::Vector3d(p(0) + odometry_rng_.normal(0, so.odometry_noise),
                              p(1) + odometry_rng_.normal(0, so.odometry_noise),
                              wrap_angle(p(2) + odometry_rng_.normal(0, so.odometry_yaw_noise)));
  if (logging_) log_.odometry.push_back(t_, odometry_(0), odometry_(1), odometry_(2));
  // 2. camera
  if (t_ >= next_image_t_ - 1e-9) {
    renderer_.render(p, image_);
    image_t_ = t_;
    ++frames_;
    next_image_t_ += 1.0 / so.camera_rate;
    if (next_image_t_ <= t_) next_image_t_ = t_ + 1.0 / so.camera_rate;
    if (logging_) {
      char name[32];
      std::snprintf(name, sizeof name, "images/%06zu.png", log_.images.size());
      io::write_image_atomically(tmp_dir_ / name, image_);
      log_.images.push_back(t_, name);
    }
    driver.on_image(t_, image_);
  }
  // 3. command
  Eigen::Vector2d u = driver.command(*this);
  if (!std::isfinite(u(0)) || !std::isfinite(u(1))) u.setZero();
  u(0) = std::clamp(u(0), -config_.model.v_max, config_.model.v_max);
  u(1) = std::clamp(u(1), -config_.model.omega_max, config_.model.omega_max);
  if (logging_) log_.commands.push_back(t_, u(0), u(1));
  if (counterfactuals_) counterfactuals_->on_control_step(steps_, t_, robot_, u);
  // 4. motion
  const StepEvents ev = robot_.step(u(0), u(1));
  ++steps_;
  // The clock is steps * dt + the reset gaps, not a running sum, so that it does not drift.
  t_ = static_cast<double>(steps_) * config_.model.dt + gaps_;
  if (ev.reset) {
    gaps_ += so.reset_gap;
    t_ = static_cast<double>(steps_) * config_.model.dt + gaps_;
    next_image_t_ = t_;
    driver.on_reset(*this);
  }
  return ev;
}

RunSummary Simulation::run(Driver& driver, double minutes, const std::function<void(const RunSummary&)>& progress) {
  RunSummary s;
  s.driver = driver.name();
  const double t_start = t_, t_end = t_ + 60.0 * minutes;
  double next_report = t_start + 60.0;
  auto fill = [&] {
    s.minutes = (t_ - t_start) / 60.0;
    s.collisions = robot_.collisions();
    s.resets = robot_.resets();
    s.boundary_contacts = robot_.boundary_contacts();
    s.steps = steps_;
    s.frames = frames_;
    s.distance_m = robot_.distance_travelled();
    driver.add_counts(s);
  };
  while (t_ < t_end - 1e-9) {
    step(driver);
    if (progress && t_ >= next_report) {
      fill();
      progress(s);
      next_report += 60.0;
    }
  }
  fill();
  return s;
}

// ---------------------------------------------------------------------------------------------
ExploreDriver::ExploreDriver(const World& world, const Rect& region, const ModelOptions& model, std::uint64_t seed,
                             double swerve_fraction)
    : world_(world), region_(region), model_(model), rng_(mix_seed(seed, 4)), swerve_fraction_(swerve_fraction) {}

void ExploreDriver::new_segment(Simulation& sim) {
  const double t = sim.time();
  const double pick = rng_.uniform();
  if (pick < 0.40) {  // wander
    mode_ = Mode::kWander;
    u_ = Eigen::Vector2d(rng_.uniform(0.4, 1.0) * model_.v_max, rng_.uniform(-0.6, 0.6) * model_.omega_max);
    segment_end_ = t + rng_.uniform(1.0, 4.0);
  } else if (pick < 0.50) {  // straight at full speed
    mode_ = Mode::kWander;
    u_ = Eigen::Vector2d(model_.v_max, 0.0);
    segment_end_ = t + rng_.uniform(1.0, 4.0);
  } else if (pick < 0.60) {  // slow, sharp turn
    mode_ = Mode::kWander;
    u_ = Eigen::Vector2d(rng_.uniform(0.0, 0.25) * model_.v_max, (rng_.uniform() < 0.5 ? -1 : 1) * rng_.uniform(0.5, 1.0) * model_.omega_max);
    segment_end_ = t + rng_.uniform(1.0, 3.0);
  } else {  // aim at something: an obstacle (to drive into it or close by) or a terrain patch
    mode_ = Mode::kTarget;
    const auto& obstacles = world_.obstacles();
    const auto& patches = world_.patches();
    const Eigen::Vector2d here = sim.odometry().head<2>();
    struct Candidate {
      Eigen::Vector2d center;
      double radius;  // obstacle radius, 0 for a terrain patch
    };
    std::vector<Candidate> near;
    auto consider = [&](const Eigen::Vector2d& c, double radius) {
      if ((c - here).norm() < 12.0 && region_.contains(c)) near.push_back({c, radius});
    };
    if (rng_.uniform() < 0.5) {
      for (const auto& o : obstacles) consider(o.center, o.radius);
    } else {
      for (const auto& p : patches) {
        if (p.is_circle) consider(p.center, 0.0);
        else if (!p.polygon.empty()) {
          Eigen::Vector2d c(0, 0);
          for (const auto& v : p.polygon) c += v;
          consider(c / static_cast<double>(p.polygon.size()), 0.0);
        }
      }
    }
    swerve_clearance_ = -1;
    if (near.empty()) target_ = Eigen::Vector2d(rng_.uniform(region_.xmin, region_.xmax), rng_.uniform(region_.ymin, region_.ymax));
    else {
      const Candidate& picked = near[static_cast<std::size_t>(rng_.index(static_cast<int>(near.size())))];
      target_ = picked.center;
      // Half of the runs at an obstacle swerve away at the last moment, as a driver avoiding it
      // would: the data then has shrubs close ahead with sequences that miss them (low tau) next
      // to the pushes that hit them (high tau), the contrast the planner's ranking needs.
      if (picked.radius > 0 && rng_.uniform() < swerve_fraction_) {
        swerve_center_ = target_;
        swerve_clearance_ = picked.radius + rng_.uniform(0.6, 2.5);  // from the centre to the robot's front
      }
    }
    // Aim a little to the side sometimes, so that some passes graze or miss.
    target_ += Eigen::Vector2d(rng_.normal(0, 0.5), rng_.normal(0, 0.5));
    segment_end_ = t + rng_.uniform(3.0, 8.0);
    u_ = Eigen::Vector2d(rng_.uniform(0.6, 1.0) * model_.v_max, 0.0);
  }
}

Eigen::Vector2d ExploreDriver::command(Simulation& sim) {
  const double t = sim.time();
  const Eigen::Vector3d x = sim.odometry();
  if (sim.robot().in_contact() && (mode_ == Mode::kWander || mode_ == Mode::kTarget)) {
    // Keep pushing for a while (the data must show what hitting something does), then back off.
    mode_ = Mode::kPush;
    segment_end_ = t + rng_.uniform(0.5, 4.0);
    u_ = Eigen::Vector2d(rng_.uniform(0.5, 1.0) * model_.v_max, rng_.uniform(-0.2, 0.2) * model_.omega_max);
  }
  if (mode_ == Mode::kTarget && swerve_clearance_ > 0 &&
      (swerve_center_ - x.head<2>()).norm() - kHalfLength < swerve_clearance_) {
    // Swerve: a fast turn to a random side for 1-2.5 s (the side may be the wrong one).
    mode_ = Mode::kWander;
    swerve_clearance_ = -1;
    segment_end_ = t + rng_.uniform(1.0, 2.5);
    u_ = Eigen::Vector2d(rng_.uniform(0.5, 1.0) * model_.v_max,
                         (rng_.uniform() < 0.5 ? -1 : 1) * rng_.uniform(0.6, 1.0) * model_.omega_max);
  }
  if (t >= segment_end_) {
    if (mode_ == Mode::kPush) {
      mode_ = Mode::kBackOff;
      segment_end_ = t + rng_.uniform(1.0, 2.0);
      u_ = Eigen::Vector2d(-0.5 * model_.v_max, (rng_.uniform() < 0.5 ? -0.5 : 0.5) * model_.omega_max);
    } else {
      new_segment(sim);
    }
  }
  Eigen::Vector2d u = u_;
  // Back to the region when outside it (or near the world's edge), whatever the mode.
  const Rect& b = world_.bounds();
  const bool outside = !region_.contains(x.head<2>()) || x(0) < b.xmin + 1.5 || x(0) > b.xmax - 1.5 ||
                       x(1) < b.ymin + 1.5 || x(1) > b.ymax - 1.5;
  Eigen::Vector2d aim;
  bool steer = false;
  if (outside && mode_ != Mode::kBackOff && mode_ != Mode::kPush) {
    aim = Eigen::Vector2d(0.5 * (region_.xmin + region_.xmax), 0.5 * (region_.ymin + region_.ymax));
    steer = true;
  } else if (mode_ == Mode::kTarget) {
    aim = target_;
    steer = true;
    if ((target_ - x.head<2>()).norm() < 0.3) segment_end_ = t;  // reached: next segment
  }
  if (steer) {
    const double bearing = std::atan2(aim(1) - x(1), aim(0) - x(0));
    const double err = wrap_angle(bearing - x(2));
    u(1) = std::clamp(1.5 * err, -model_.omega_max, model_.omega_max);
    u(0) = std::fabs(err) > 1.2 ? 0.2 * model_.v_max : std::max(u_(0), 0.5 * model_.v_max);
  }
  return u;
}

void ExploreDriver::on_reset(Simulation& sim) {
  mode_ = Mode::kWander;
  segment_end_ = sim.time();
}

// ---------------------------------------------------------------------------------------------
NavigateDriver::NavigateDriver(const World& world, const Rect& region, const Config& config,
                               std::unique_ptr<ErrorPredictor> predictor, std::uint64_t seed)
    : world_(world),
      region_(region),
      config_(config),
      navigator_(std::make_unique<Navigator>(config, std::move(predictor))),
      rng_(mix_seed(seed, 5)) {}

NavigateDriver::~NavigateDriver() = default;

void NavigateDriver::on_image(double t, const cv::Mat& bgr) { navigator_->push_image(t, bgr); }

void NavigateDriver::new_goal(Simulation& sim) {
  const Eigen::Vector2d here = sim.odometry().head<2>();
  Eigen::Vector2d best = here;
  double best_d = -1;
  // Goals keep 2 m from the world's edge, which is an invisible wall.
  Rect r = region_;
  const Rect& b = world_.bounds();
  r.xmin = std::max(r.xmin, b.xmin + 2); r.ymin = std::max(r.ymin, b.ymin + 2);
  r.xmax = std::min(r.xmax, b.xmax - 2); r.ymax = std::min(r.ymax, b.ymax - 2);
  if (!(r.xmin < r.xmax && r.ymin < r.ymax)) r = region_;
  for (int attempt = 0; attempt < 200; ++attempt) {
    const Eigen::Vector2d g(rng_.uniform(r.xmin, r.xmax), rng_.uniform(r.ymin, r.ymax));
    bool clear = true;
    for (const auto& o : world_.obstacles())
      if ((o.center - g).norm() < o.radius + 0.8) { clear = false; break; }
    if (!clear) continue;
    const double d = (g - here).norm();
    if (d >= config_.sim.min_goal_distance) { best = g; best_d = d; break; }
    if (d > best_d) { best = g; best_d = d; }
  }
  goal_ = best;
  goal_deadline_ = sim.time() + config_.sim.goal_time_limit;
  ++given_;
}

Eigen::Vector2d NavigateDriver::command(Simulation& sim) {
  if (given_ == 0) new_goal(sim);
  const Eigen::Vector3d x = sim.odometry();
  if ((goal_ - x.head<2>()).norm() < config_.navigator.goal_radius) {
    ++reached_;
    new_goal(sim);
  } else if (sim.time() >= goal_deadline_) {
    ++timed_out_;
    new_goal(sim);
  }
  const NavCommand c = navigator_->command(sim.time(), x, goal_);
  if (c.status == NavStatus::kOk) return Eigen::Vector2d(c.v, c.omega);
  ++stops_;
  return Eigen::Vector2d::Zero();
}

void NavigateDriver::on_reset(Simulation& sim) {
  // A human carried the robot: the planner's warm start and the image history are stale.
  navigator_->reset();
  goal_deadline_ = std::max(goal_deadline_, sim.time() + 0.5 * config_.sim.goal_time_limit);
}

void NavigateDriver::add_counts(RunSummary& s) const {
  s.goals_reached = reached_;
  s.goals_given = given_;
  s.goals_timed_out = timed_out_;
  s.planner_stops = stops_;
}

}  // namespace mepnav::sim
