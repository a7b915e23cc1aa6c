// mepnav-plan: one MPPI control step from the command line (docs/planner.md, README "mepnav-plan").
//   mepnav-plan --weights W|none --images CURRENT PREVIOUS --state x,y,yaw --goal x,y
//               [--config mepnav.yaml] [--overlay OUT.png] [--seed S] [--steps K]
// Prints one JSON object on stdout: {"v", "omega", "best_reward", "mean_reward", "effective_samples",
// "dropped_samples", "status", "message"}.
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "mepnav/io/image_file.hpp"
#include "mepnav/camera.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/plan/navigator.hpp"
#include "mepnav/plan/overlay.hpp"

namespace {

std::vector<double> parse_numbers(const std::string& text, std::size_t count, const std::string& flag) {
  std::vector<double> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    std::size_t used = 0;
    double v = 0;
    try {
      v = std::stod(item, &used);
    } catch (...) {
      used = 0;
    }
    if (used == 0 || used != item.size() || !std::isfinite(v))
      throw mepnav::Error({"", 0, 0, flag}, "expected " + std::to_string(count) + " comma-separated numbers, got '" + text + "'");
    out.push_back(v);
  }
  if (out.size() != count)
    throw mepnav::Error({"", 0, 0, flag}, "expected " + std::to_string(count) + " comma-separated numbers, got '" + text + "'");
  return out;
}

cv::Mat read_image(const std::string& path) {
  std::string problem;
  cv::Mat m = mepnav::io::read_image_file(path, cv::IMREAD_COLOR, problem);  // no libpng line on stderr
  if (m.empty()) throw mepnav::Error({path, 0, 0, ""}, "cannot read the image (missing or not an image file): " + problem);
  return m;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"One MPPI control step (paper Eqs. 2-6): prints the command and planner statistics as JSON.",
               "mepnav-plan"};
  std::string weights, state_text, goal_text, config_path, overlay_path;
  std::vector<std::string> image_paths;
  std::uint64_t seed = 0;
  bool have_seed = false;
  int steps = 1;
  app.add_option("--weights", weights, "weights file (safetensors) or 'none' for the goal reward alone")->required();
  app.add_option("--images", image_paths,
                 "image history, current first (label.history_frames files; optional with --weights none, "
                 "where only the current one is used, for --overlay)");
  app.add_option("--state", state_text, "robot pose x,y,yaw (m, m, rad; world frame)")->required();
  app.add_option("--goal", goal_text, "goal x,y (m; world frame)")->required();
  app.add_option("--config", config_path, "mepnav.yaml (defaults: the paper's settings)");
  app.add_option("--overlay", overlay_path, "write the sampled (red) and chosen (blue) trajectories over the "
                                            "current image beside a top-down plot (PNG)");
  auto* seed_opt = app.add_option("--seed", seed, "planner seed (default: planner.seed)");
  app.add_option("--steps", steps, "plan this many times from the same state, warm-starting the mean as a robot "
                                   "held still would, and report the last (default 1)")
      ->check(CLI::Range(1, 1000));

  return mepnav::cli::run(app, argc, argv, [&] {
    have_seed = seed_opt->count() > 0;
    mepnav::Config config = mepnav::load_config_or_default(config_path);
    if (have_seed) config.planner.seed = seed;
    const auto s = parse_numbers(state_text, 3, "--state");
    const auto g = parse_numbers(goal_text, 2, "--goal");
    const Eigen::Vector3d state(s[0], s[1], s[2]);
    const Eigen::Vector2d goal(g[0], g[1]);

    std::unique_ptr<mepnav::ErrorPredictor> predictor;
    const bool goal_only = weights == "none";
    if (!goal_only) predictor = mepnav::load_error_predictor(weights, config);
    const std::size_t frames = std::size_t(config.label.history_frames);
    if (!goal_only && image_paths.size() != frames)
      throw mepnav::Error({"", 0, 0, "--images"}, "expected " + std::to_string(frames) +
                                                      " images (label.history_frames), current first; got " +
                                                      std::to_string(image_paths.size()));
    if (goal_only && image_paths.size() > frames)
      throw mepnav::Error({"", 0, 0, "--images"}, "expected at most " + std::to_string(frames) + " images");
    std::vector<cv::Mat> images;
    for (const auto& p : image_paths) images.push_back(read_image(p));

    mepnav::Navigator nav(config, std::move(predictor));
    // The history is given as frames exactly k * history_spacing * dt apart, current at t = 0.
    const double spacing = config.label.history_spacing * config.model.dt;
    for (std::size_t k = 0; k < images.size(); ++k) nav.push_image(-double(k) * spacing, images[k]);
    mepnav::NavCommand command;
    for (int k = 0; k < steps; ++k) command = nav.command(0.0, state, goal);
    if (!command.ok() && command.status != mepnav::NavStatus::kGoalReached)
      throw mepnav::Error("planning stopped (" + mepnav::to_string(command.status) + "): " + command.message);

    const auto& stats = nav.planner().stats();
    const bool planned = command.ok();
    nlohmann::json out;
    out["v"] = command.v;
    out["omega"] = command.omega;
    out["best_reward"] = planned ? stats.best_reward : 0.0f;
    out["mean_reward"] = planned ? stats.mean_reward : 0.0f;
    out["effective_samples"] = planned ? stats.effective_samples : 0.0f;
    out["dropped_samples"] = planned ? stats.dropped_samples : 0;
    out["status"] = mepnav::to_string(command.status);
    out["message"] = command.message;
    std::cout << out.dump() << std::endl;

    if (!overlay_path.empty()) {
      if (!planned) throw mepnav::Error({overlay_path, 0, 0, ""}, "no overlay: the goal is already reached");
      const mepnav::PinholeCamera camera(config.camera);
      const cv::Mat picture =
          mepnav::draw_plan_picture(images.empty() ? cv::Mat() : images[0], camera, nav.planner(), state, goal);
      mepnav::io::write_image_atomically(overlay_path, picture);
      std::cerr << "mepnav-plan: wrote " << overlay_path << " (" << picture.cols << " x " << picture.rows << ")\n";
    }
  });
}
