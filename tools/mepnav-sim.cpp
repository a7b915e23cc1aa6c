// mepnav-sim: the terrain simulator (docs/simulator.md).
//   mepnav-sim run    --world W --driver explore|navigate [--weights W] [--region NAME] --minutes M --out RUN_DIR [--seed S]
//                     [--counterfactual K [--counterfactual-every N]]
//   mepnav-sim render --world W --pose x,y,yaw --out FRAME.png [--seed S]
//   mepnav-sim map    --world W --out MAP.png [--scale PX_PER_M]
//   mepnav-sim course --world W --weights W|none --method learned|goal-only|geometric|oracle --out DIR [--seed S]
//   mepnav-sim experiment [--quick] --out DIR [--seed S] [--worlds DIR]   (docs/experiment.md)
// Each subcommand is one small function below, registered in main(); add new ones the same way.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "cli_common.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/sim/counterfactual.hpp"
#include "mepnav/sim/course.hpp"
#include "mepnav/sim/experiment.hpp"
#include "mepnav/sim/map.hpp"
#include "mepnav/sim/renderer.hpp"
#include "mepnav/sim/simulation.hpp"
#include "mepnav/sim/world.hpp"

namespace {

using namespace mepnav;

struct Common {
  std::string world;
  std::string config;
  std::uint64_t seed = 0;
};

void add_common(CLI::App* sub, Common& c) {
  sub->add_option("--world", c.world, "world file (YAML, docs/simulator.md)")->required();
  sub->add_option("--config", c.config, "mepnav.yaml (model:, camera:, sim:, planner: ...); defaults if omitted");
  sub->add_option("--seed", c.seed, "seed: same seed, same run")->default_val(0);
}

struct RunArgs {
  Common common;
  std::string driver = "explore";
  std::string weights;
  std::string region;
  double minutes = 1.0;
  std::string out;
  sim::CounterfactualRecorder::Options counterfactual;
};

void run_cmd(const RunArgs& a) {
  const Config config = load_config_or_default(a.common.config);
  const sim::World world = sim::World::load(a.common.world);
  const sim::Rect region = sim::driver_region(world, a.region);
  if (!(a.minutes > 0)) throw Error({"", 0, 0, "--minutes"}, "must be > 0");
  std::unique_ptr<sim::Driver> driver;
  if (a.driver == "explore") {
    if (!a.weights.empty()) throw Error({"", 0, 0, "--weights"}, "the explore driver takes no weights");
    driver = std::make_unique<sim::ExploreDriver>(world, region, config.model, a.common.seed);
  } else if (a.driver == "navigate") {
    std::unique_ptr<ErrorPredictor> predictor;
    if (!a.weights.empty() && a.weights != "none") predictor = load_error_predictor(a.weights, config);
    driver = std::make_unique<sim::NavigateDriver>(world, region, config, std::move(predictor), a.common.seed);
  } else {
    throw Error({"", 0, 0, "--driver"}, "expected explore or navigate, got '" + a.driver + "'");
  }
  sim::Simulation simulation(world, config, a.common.seed);
  std::unique_ptr<sim::CounterfactualRecorder> counterfactuals;
  if (a.counterfactual.sequences > 0) {
    counterfactuals = std::make_unique<sim::CounterfactualRecorder>(config, a.counterfactual, a.common.seed);
    simulation.set_counterfactual_recorder(counterfactuals.get());
  }
  std::ostringstream notes;
  notes << "weights: \"" << (a.weights.empty() ? "none" : a.weights) << "\"\n"
        << "region: \"" << (a.region.empty() ? "bounds" : a.region) << "\"\n";
  simulation.start_log(a.out, notes.str());
  const auto summary = simulation.run(*driver, a.minutes, [&](const sim::RunSummary& s) {
    std::cerr << "mepnav-sim: " << a.driver << " " << s.minutes << "/" << a.minutes << " min, goals " << s.goals_reached
              << ", collisions " << s.collisions << ", resets " << s.resets << "\n";
  });
  simulation.finish_log(summary);
  std::cout << summary.to_json() << std::endl;
}

struct RenderArgs {
  Common common;
  std::string pose;
  std::string out;
};

void render_cmd(const RenderArgs& a) {
  const Config config = load_config_or_default(a.common.config);
  const sim::World world = sim::World::load(a.common.world);
  double x, y, yaw;
  char tail;
  if (std::sscanf(a.pose.c_str(), "%lf,%lf,%lf%c", &x, &y, &yaw, &tail) != 3)
    throw Error({"", 0, 0, "--pose"}, "expected x,y,yaw (metres, metres, radians), got '" + a.pose + "'");
  sim::Renderer renderer(world, config.camera, sim::mix_seed(a.common.seed, 3), config.sim.view_range);
  cv::Mat frame;
  renderer.render(Eigen::Vector3d(x, y, yaw), frame);
  io::write_image_atomically(a.out, frame);
  std::cout << "{\"out\":\"" << a.out << "\",\"width\":" << frame.cols << ",\"height\":" << frame.rows << "}" << std::endl;
}

struct MapArgs {
  Common common;
  std::string out;
  double scale = 20.0;
};

void map_cmd(const MapArgs& a) {
  const sim::World world = sim::World::load(a.common.world);
  if (!(a.scale > 0)) throw Error({"", 0, 0, "--scale"}, "must be > 0");
  const cv::Mat map = sim::render_map(world, a.scale);
  io::write_image_atomically(a.out, map);
  std::cout << "{\"out\":\"" << a.out << "\",\"width\":" << map.cols << ",\"height\":" << map.rows
            << ",\"obstacles\":" << world.obstacles().size() << ",\"patches\":" << world.patches().size() << "}" << std::endl;
}

struct CourseArgs {
  Common common;
  std::string weights = "none";
  std::string method = "learned";
  std::string out;
  double time_limit = 600.0;
};

void course_cmd(const CourseArgs& a) {
  const Config config = load_config_or_default(a.common.config);
  const sim::World world = sim::World::load(a.common.world);
  sim::CourseRequest req;
  req.method = a.method;
  req.weights = a.weights;
  req.out = a.out;
  req.seed = a.common.seed;
  req.options.time_limit_s = a.time_limit;
  req.progress = [](const sim::CourseResult& c, double t) {
    std::cerr << "mepnav-sim course: " << c.method << " t=" << t << " s, waypoints " << c.waypoints_reached << "/"
              << c.waypoints_total << ", collisions " << c.collisions << "\n";
  };
  const sim::CourseResult r = sim::run_course(world, config, req);
  std::cout << r.to_json() << std::endl;
}

struct ExperimentArgs {
  std::string config;
  std::uint64_t seed = 0;
  bool quick = false;
  bool small_network = false;
  std::string out;
  std::string worlds;
};

void experiment_cmd(const ExperimentArgs& a) {
  Config config = load_config_or_default(a.config);
  const std::string worlds = a.worlds.empty() ? std::string("worlds") : a.worlds;
  sim::ExperimentOptions options = a.quick ? sim::quick_schedule(worlds) : sim::full_schedule(worlds);
  if (a.quick || a.small_network) sim::apply_quick_config(config);
  options.seed = a.seed;
  const auto result = sim::run_experiment(config, options, a.out, &std::cerr);
  std::cout << "{\"out\":\"" << a.out << "\",\"report\":\"" << a.out << "/report.md\",\"wall_s\":" << result.wall_s
            << "}" << std::endl;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"mepnav-sim: terrain simulator with an RGB camera; writes run logs (docs/simulator.md)", "mepnav-sim"};
  app.require_subcommand(1);

  RunArgs run;
  auto* run_sub = app.add_subcommand("run", "drive a simulated robot and write one run log");
  add_common(run_sub, run.common);
  run_sub->add_option("--driver", run.driver, "explore (scripted random driving) or navigate (Navigator, random goals)")
      ->check(CLI::IsMember({"explore", "navigate"}))->default_val("explore");
  run_sub->add_option("--weights", run.weights, "navigate: weights.safetensors, or none for the goal reward alone");
  run_sub->add_option("--region", run.region, "a region of the world to drive (and pick goals) in; default: the bounds");
  run_sub->add_option("--minutes", run.minutes, "simulated minutes")->required();
  run_sub->add_option("--out", run.out, "run directory to write")->required();
  run_sub->add_option("--counterfactual", run.counterfactual.sequences,
                      "K: also write counterfactuals.csv, K candidate sequences with their exact tau per recorded "
                      "step (docs/data-format.md)")
      ->check(CLI::NonNegativeNumber)->default_val(0);
  run_sub->add_option("--counterfactual-every", run.counterfactual.every,
                      "record counterfactuals every N control steps")
      ->check(CLI::PositiveNumber)->default_val(10);

  RenderArgs render;
  auto* render_sub = app.add_subcommand("render", "render one camera frame");
  add_common(render_sub, render.common);
  render_sub->add_option("--pose", render.pose, "robot pose x,y,yaw (m, m, rad)")->required();
  render_sub->add_option("--out", render.out, "image file (.png or .jpg)")->required();

  MapArgs map;
  auto* map_sub = app.add_subcommand("map", "draw the world from above with regions and waypoints");
  map_sub->add_option("--world", map.common.world, "world file")->required();
  map_sub->add_option("--out", map.out, "image file (.png)")->required();
  map_sub->add_option("--scale", map.scale, "pixels per metre")->default_val(20.0);

  CourseArgs course;
  auto* course_sub = app.add_subcommand("course", "drive the world's waypoint course once and score it (course.json)");
  add_common(course_sub, course.common);
  course_sub->add_option("--weights", course.weights, "learned: weights.safetensors; none for the baselines")->default_val("none");
  course_sub->add_option("--method", course.method, "learned | goal-only | geometric | oracle (tau from the simulator itself: an upper bound)")
      ->check(CLI::IsMember({"learned", "goal-only", "geometric", "oracle"}))->default_val("learned");
  course_sub->add_option("--out", course.out, "output directory")->required();
  course_sub->add_option("--time-limit", course.time_limit, "seconds before the attempt fails")->default_val(600.0);

  ExperimentArgs experiment;
  auto* experiment_sub = app.add_subcommand("experiment", "the paper's schedule: pretrain, on-policy loop, course, baselines");
  experiment_sub->add_flag("--quick", experiment.quick, "fewer minutes, smaller network and images (<= 10 min)");
  experiment_sub->add_flag("--small-network", experiment.small_network,
                           "the quick run's network, images and epochs with the full schedule's minutes");
  experiment_sub->add_option("--out", experiment.out, "output directory (results.json, report.md)")->required();
  experiment_sub->add_option("--seed", experiment.seed, "base seed")->default_val(0);
  experiment_sub->add_option("--config", experiment.config, "mepnav.yaml; defaults if omitted");
  experiment_sub->add_option("--worlds", experiment.worlds, "directory with trees.yaml and grassland.yaml; default: ./worlds (run from the repository root)");

  return mepnav::cli::run(app, argc, argv, [&] {
    if (run_sub->parsed()) run_cmd(run);
    else if (render_sub->parsed()) render_cmd(render);
    else if (map_sub->parsed()) map_cmd(map);
    else if (course_sub->parsed()) course_cmd(course);
    else if (experiment_sub->parsed()) experiment_cmd(experiment);
  });
}
