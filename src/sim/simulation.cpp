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
#include "mepnav/sim/counterfactual.hpp"

namespace mepnav::sim {

namespace {
// The sections the simulation uses, checked once (the robot, renderer and drivers use these too).
const Config& checked(const Config& c) {
  for (const auto& problems : {check(c.model), check(c.label), check_simulation(c), check(c.camera)})
    throw_first_problem(problems);
  return c;
}
}  // namespace

// ---------------------------------------------------------------------------------------------
Config collection_config(const Config& config) {
  Config c = config;
  if (config.sim.collection_noise_std[0] > 0) c.planner.noise_std = config.sim.collection_noise_std;
  // Caution (navigator.caution_share) is how a deployed planner drives, not how data is collected:
  // the collecting robot drives uncapped, so a course setting of it leaves the networks unchanged
  // (docs/planner.md, "Caution").
  c.navigator.caution_share = 0.0;
  // Look back (navigator.look_back) likewise: the collecting robot plans from the current view only.
  c.navigator.look_back = 0.0;
  return c;
}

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

Observation Simulation::observation() const {
  Observation o;
  o.t = t_;
  o.odometry = odometry_;
  o.image = image_.empty() ? nullptr : &image_;
  o.image_t = image_t_;
  o.bumper = robot_.in_contact();
  return o;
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
    if (frame_observer_) frame_observer_(t_, renderer_.drawn_obstacles());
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
  Eigen::Vector2d u = driver.command(observation());
  if (!std::isfinite(u(0)) || !std::isfinite(u(1))) u.setZero();
  u(0) = std::clamp(u(0), -config_.model.v_max, config_.model.v_max);
  u(1) = std::clamp(u(1), -config_.model.omega_max, config_.model.omega_max);
  if (logging_) log_.commands.push_back(t_, u(0), u(1));
  if (counterfactuals_) counterfactuals_->on_control_step(steps_, t_, robot_, u, &driver);
  // 4. motion
  const StepEvents ev = robot_.step(u(0), u(1));
  ++steps_;
  // The clock is steps * dt + the reset gaps, not a running sum, so that it does not drift.
  t_ = static_cast<double>(steps_) * config_.model.dt + gaps_;
  if (ev.reset) {
    gaps_ += so.reset_gap;
    t_ = static_cast<double>(steps_) * config_.model.dt + gaps_;
    next_image_t_ = t_;
    driver.on_reset(observation());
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

}  // namespace mepnav::sim
