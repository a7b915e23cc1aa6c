// mepnav-sim: the terrain simulator (docs/simulator.md).
//   mepnav-sim run    --world W --driver explore|navigate [--weights W] [--region NAME] --minutes M --out RUN_DIR [--seed S]
//                     [--counterfactual K [--counterfactual-every N]]
//   mepnav-sim render --world W --pose x,y,yaw --out FRAME.png [--seed S]
//   mepnav-sim map    --world W --out MAP.png [--scale PX_PER_M]
//   mepnav-sim course --world W --weights W|none --method learned|goal-only|geometric|oracle --out DIR [--seed S]
//   mepnav-sim experiment [--quick] --out DIR [--seed S] [--worlds DIR] [--resume]   (docs/experiment.md)
//   mepnav-sim evaluate --world W --out DIR [--weights W | --train-seeds 0,1,2 [--ensemble K] [--quick] [--trained DIR] [--drop-training-data] [--ensemble-collection]] [--arms ...]
//                       [--arm NAME=METHOD:CONFIG] [--seeds 0-19] [--time-limit S] [--threads T]
//   mepnav-sim compare DIR[,DIR...] DIR[,DIR...] [--arm NAME | --arm-a NAME --arm-b NAME] [--out FILE.md]
// Each subcommand is one small function below, registered in main(); add new ones the same way.
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "cli_common.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/experiment/compare.hpp"
#include "mepnav/experiment/evaluation.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include <nlohmann/json.hpp>

#include "mepnav/experiment/course.hpp"
#include "mepnav/experiment/experiment.hpp"
#include "mepnav/random.hpp"
#include "mepnav/sim/counterfactual.hpp"
#include "mepnav/sim/explore_driver.hpp"
#include "mepnav/sim/map.hpp"
#include "mepnav/sim/navigate_driver.hpp"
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
  sim::CounterfactualRecorder::Options counterfactual{-1, -1};  ///< -1: from the config's sim section
};

void run_cmd(const RunArgs& a) {
  // A run collects data: it plans with sim.collection_noise_std when that is set.
  const Config config = sim::collection_config(load_config_or_default(a.common.config));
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
  sim::CounterfactualRecorder::Options co = sim::CounterfactualRecorder::Options::from(config.sim);
  if (a.counterfactual.sequences >= 0) co.sequences = a.counterfactual.sequences;
  if (a.counterfactual.every >= 0) co.every = a.counterfactual.every;
  if (co.sequences > 0) {
    counterfactuals = std::make_unique<sim::CounterfactualRecorder>(config, co, a.common.seed);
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
  sim::Renderer renderer(world, config.camera, mix_seed(a.common.seed, 3), config.sim.view_range);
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

/// The layers under a --config file: the simulator defaults, then (--quick, --small-network) the
/// quick network and training; the file's keys override both, so a quick run can still change, say,
/// the image size or the epochs.
Config simulator_base(bool quick_network) {
  Config c = experiment::simulator_defaults();
  if (quick_network) experiment::apply_quick_config(c);
  return c;
}

void course_cmd(const CourseArgs& a) {
  const Config config = load_config_or_default(a.common.config, experiment::simulator_defaults());
  const sim::World world = sim::World::load(a.common.world);
  experiment::CourseRequest req;
  req.method = *experiment::parse_course_method(a.method);  // CLI11 checked the name
  req.weights = a.weights;
  req.out = a.out;
  req.seed = a.common.seed;
  req.options.time_limit_s = a.time_limit;
  req.progress = [](const experiment::CourseResult& c, double t) {
    std::cerr << "mepnav-sim course: " << to_string(c.method) << " t=" << t << " s, waypoints " << c.waypoints_reached << "/"
              << c.waypoints_total << ", collisions " << c.collisions << "\n";
  };
  const experiment::CourseResult r = experiment::run_course(world, config, req);
  std::cout << to_json(r).dump() << std::endl;
}

/// How `experiment` and `evaluate` change the schedule's shape: --minutes-scale S multiplies every
/// stage's simulated minutes (pretraining, exploration, each on-policy iteration), S in (0, 1000];
/// --iterations N (0-100) and --iteration-minutes M (before the scale; (0, 1000]) replace the grassland
/// stage's number of on-policy iterations and the minutes of each (when given).
struct ScheduleShape {
  double minutes_scale = 1.0;
  std::optional<int> iterations;
  std::optional<double> iteration_minutes;
};

void add_schedule_shape(CLI::App* sub, ScheduleShape& shape) {
  sub->add_option("--minutes-scale", shape.minutes_scale,
                  "every stage's simulated minutes times S (pretraining, exploration, iterations)")
      ->default_val(1.0);
  sub->add_option_function<int>(
      "--iterations", [&shape](const int& n) { shape.iterations = n; },
      "N on-policy grassland iterations instead of the schedule's (5 quick and full)");
  sub->add_option_function<double>(
      "--iteration-minutes", [&shape](const double& m) { shape.iteration_minutes = m; },
      "simulated minutes of each on-policy iteration instead of the schedule's (1.5 quick, 3 full), before "
      "--minutes-scale");
}

/// The training schedule of `experiment` and `evaluate`: quick or full, worlds from `worlds`
/// (default ./worlds), reshaped by `shape` (docs/experiment.md).
experiment::ExperimentOptions training_schedule(bool quick, const std::string& worlds, const ScheduleShape& shape) {
  // Both minute flags take values in (0, 1000]; NaN fails the first test.
  const auto check_minutes = [](const char* flag, double value) {
    if (!(value > 0) || !std::isfinite(value) || value > 1000)
      throw Error({"", 0, 0, flag}, "must be in (0, 1000], got " + std::to_string(value));
  };
  const double scale = shape.minutes_scale;
  check_minutes("--minutes-scale", scale);
  const std::string dir = worlds.empty() ? std::string("worlds") : worlds;
  experiment::ExperimentOptions o = quick ? experiment::quick_schedule(dir) : experiment::full_schedule(dir);
  if (shape.iterations) {
    const int n = *shape.iterations;
    if (n < 0 || n > 100) throw Error({"", 0, 0, "--iterations"}, "must be in [0, 100], got " + std::to_string(n));
    o.iterations = n;
  }
  if (shape.iteration_minutes) {
    check_minutes("--iteration-minutes", *shape.iteration_minutes);
    o.iteration_minutes = *shape.iteration_minutes;
  }
  o.pretrain_minutes *= scale;
  o.explore_minutes *= scale;
  o.iteration_minutes *= scale;
  return o;
}

struct ExperimentArgs {
  std::string config;
  std::uint64_t seed = 0;
  bool quick = false;
  bool small_network = false;
  ScheduleShape shape;
  std::string out;
  std::string worlds;
  bool resume = false;
};

void experiment_cmd(const ExperimentArgs& a) {
  const Config config = load_config_or_default(a.config, simulator_base(a.quick || a.small_network));
  experiment::ExperimentOptions options = training_schedule(a.quick, a.worlds, a.shape);
  options.seed = a.seed;
  options.resume = a.resume;
  const auto result = experiment::run_experiment(config, options, a.out, &std::cerr);
  std::cout << "{\"out\":\"" << a.out << "\",\"report\":\"" << a.out << "/report.md\",\"wall_s\":" << result.wall_s
            << "}" << std::endl;
}

struct EvaluateArgs {
  Common common;
  std::string out;
  std::string weights;
  std::string train_seeds;
  int ensemble = 1;
  bool quick = false;
  bool small_network = false;
  ScheduleShape shape;
  std::string arms = "learned,goal-only,geometric,oracle";
  std::vector<std::string> named_arms;
  std::string seeds = "0-19";
  double time_limit = 0;
  int threads = 0;
  std::string worlds;
  std::string reference;
  bool resume = false;
  bool drop_training_data = false;
  bool ensemble_collection = false;
  std::vector<std::string> trained;
};

/// The non-empty items of a comma-separated list (--arms, compare's directory lists).
std::vector<std::string> split_list(const std::string& list) {
  std::vector<std::string> items;
  std::stringstream in(list);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) items.push_back(item);
  return items;
}

void evaluate_cmd(const EvaluateArgs& a) {
  if (a.quick && a.small_network) throw Error({"", 0, 0, "--small-network"}, "give --quick or --small-network, not both");
  const Config config = load_config_or_default(a.common.config, simulator_base(a.quick || a.small_network));
  const sim::World world = sim::World::load(a.common.world);
  experiment::EvaluationRequest req;
  req.schedule = training_schedule(a.quick, a.worlds, a.shape);
  req.config = config;
  for (const auto& m : split_list(a.arms)) req.arms.push_back(experiment::standard_arm(m));
  for (const auto& spec : a.named_arms) req.arms.push_back(experiment::parse_arm(spec, config));
  req.course_seeds = experiment::parse_seed_list(a.seeds, "--seeds");
  bool weights_needed = false;
  for (const auto& arm : req.arms) weights_needed = weights_needed || arm.uses_weights();
  if (!a.weights.empty() && a.weights != "none") req.weights = a.weights;
  // The default protocol: three training seeds when an arm needs weights and none were given.
  if (!a.train_seeds.empty()) req.train_seeds = experiment::parse_seed_list(a.train_seeds, "--train-seeds");
  else if (weights_needed && req.weights.empty()) req.train_seeds = {0, 1, 2};
  req.ensemble = a.ensemble;
  req.resume = a.resume;
  req.drop_training_data = a.drop_training_data;
  req.ensemble_collection = a.ensemble_collection;
  for (const auto& dir : a.trained) req.trained.emplace_back(dir);
  req.course = req.schedule.course;
  req.course.picture_every_s = 0;  // plan pictures cost render time; course.png and run/ are kept
  if (a.time_limit > 0) req.course.time_limit_s = a.time_limit;
  req.seed = a.common.seed;
  req.threads = a.threads;
  req.reference = a.reference;
  req.progress = &std::cerr;
  const auto r = experiment::evaluate(world, req, a.out);
  std::cout << "{\"out\":\"" << a.out << "\",\"report\":\"" << a.out << "/evaluation.md\",\"attempts\":"
            << r.attempts.size() << ",\"wall_s\":" << r.wall_s << "}" << std::endl;
}

struct CompareArgs {
  std::string a, b, arm = "learned", arm_a, arm_b, out;
};

void compare_cmd(const CompareArgs& c) {
  experiment::CompareSide a{split_list(c.a), c.arm_a.empty() ? c.arm : c.arm_a};
  experiment::CompareSide b{split_list(c.b), c.arm_b.empty() ? c.arm : c.arm_b};
  const auto r = experiment::compare_attempts(experiment::read_compare_side(a), experiment::read_compare_side(b));
  const std::string md = experiment::compare_markdown(r, a, b);
  if (!c.out.empty()) io::write_file_atomically(c.out, md);
  std::cout << md;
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
                      "step (docs/data-format.md); default: sim.counterfactual_sequences of the config (0)")
      ->check(CLI::NonNegativeNumber);
  run_sub->add_option("--counterfactual-every", run.counterfactual.every,
                      "record counterfactuals every N control steps; default: sim.counterfactual_every (10)")
      ->check(CLI::PositiveNumber);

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
  add_schedule_shape(experiment_sub, experiment.shape);
  experiment_sub->add_option("--out", experiment.out, "output directory (results.json, report.md)")->required();
  experiment_sub->add_option("--seed", experiment.seed, "base seed")->default_val(0);
  experiment_sub->add_option("--config", experiment.config, "mepnav.yaml; defaults if omitted");
  experiment_sub->add_flag("--resume", experiment.resume,
                           "continue an interrupted experiment in --out (same options and --config): finished steps "
                           "are kept, the interrupted training continues from its checkpoint");
  experiment_sub->add_option("--worlds", experiment.worlds, "directory with trees.yaml and grassland.yaml; default: ./worlds (run from the repository root)");

  EvaluateArgs evaluate;
  auto* evaluate_sub = app.add_subcommand(
      "evaluate", "the evaluation protocol: every arm over many course seeds (and training seeds); evaluation.json/.md");
  add_common(evaluate_sub, evaluate.common);
  evaluate_sub->add_option("--out", evaluate.out, "output directory (evaluation.json, evaluation.md)")->required();
  evaluate_sub->add_option("--weights", evaluate.weights, "weights.safetensors for the learned arms");
  evaluate_sub->add_option("--train-seeds", evaluate.train_seeds,
                           "train the learned arms' weights with the experiment schedule once per seed, e.g. 0,1,2 "
                           "(default when an arm needs weights and --weights is not given)");
  evaluate_sub->add_option("--ensemble", evaluate.ensemble,
                           "K: the learned arms use ensembles of K networks, the training seeds in consecutive groups "
                           "of K (e.g. --train-seeds 0-8 --ensemble 3: three ensembles); reward.ensemble_kappa applies");
  evaluate_sub->add_flag("--resume", evaluate.resume,
                         "continue the trainings of an interrupted evaluation in --out (experiment --resume for each "
                         "train_seed_T with a results.json); the attempts run again");
  evaluate_sub->add_flag("--drop-training-data", evaluate.drop_training_data,
                         "after each training, delete its simulated runs, datasets and checkpoints (about 260 of a "
                         "quick training's 265 MB), keeping its weights, logs and results.json");
  evaluate_sub->add_flag("--ensemble-collection", evaluate.ensemble_collection,
                         "with --ensemble K: each training's navigate collections drive with its ensemble's current "
                         "weights instead of its own (the trainings run step by step together; docs/experiment.md)");
  evaluate_sub->add_option("--trained", evaluate.trained,
                           "a finished experiment directory (e.g. experiment --quick's --out) whose training stands in "
                           "for its training seed's: its configuration and schedule must be this evaluation's (the same "
                           "weights, bit for bit); repeatable");
  evaluate_sub->add_flag("--quick", evaluate.quick, "the quick schedule and network (apply_quick_config), 300 s limit");
  evaluate_sub->add_flag("--small-network", evaluate.small_network,
                         "train with the full schedule's minutes and the quick network (like experiment --small-network)");
  add_schedule_shape(evaluate_sub, evaluate.shape);
  evaluate_sub->add_option("--arms", evaluate.arms, "comma-separated methods: learned, goal-only, geometric, oracle")
      ->default_val("learned,goal-only,geometric,oracle");
  evaluate_sub->add_option("--arm", evaluate.named_arms,
                           "a named arm NAME=METHOD[:FILE.yaml | :section.key=value,...] (keys over --config); repeatable");
  evaluate_sub->add_option("--seeds", evaluate.seeds, "course seeds, e.g. 0-19 or 0,3,5")->default_val("0-19");
  evaluate_sub->add_option("--time-limit", evaluate.time_limit, "seconds per attempt; default 600 (300 with --quick)");
  evaluate_sub->add_option("--threads", evaluate.threads, "worker threads; 0 = all cores")->default_val(0);
  evaluate_sub->add_option("--worlds", evaluate.worlds, "training: directory with trees.yaml and grassland.yaml; default ./worlds");
  evaluate_sub->add_option("--reference", evaluate.reference, "arm the others are compared with; default learned, else the first");

  CompareArgs compare;
  auto* compare_sub = app.add_subcommand(
      "compare", "pair the attempts of two evaluations (same course seeds, trainings in order): McNemar, collision differences");
  compare_sub->add_option("a", compare.a, "A: evaluate --out directories, comma-separated (their training groups in order)")->required();
  compare_sub->add_option("b", compare.b, "B: the same for the other side")->required();
  compare_sub->add_option("--arm", compare.arm, "the arm to read on both sides")->default_val("learned");
  compare_sub->add_option("--arm-a", compare.arm_a, "A's arm (default --arm)");
  compare_sub->add_option("--arm-b", compare.arm_b, "B's arm (default --arm)");
  compare_sub->add_option("--out", compare.out, "also write the Markdown here (atomically)");

  return mepnav::cli::run(app, argc, argv, [&] {
    if (run_sub->parsed()) run_cmd(run);
    else if (render_sub->parsed()) render_cmd(render);
    else if (map_sub->parsed()) map_cmd(map);
    else if (course_sub->parsed()) course_cmd(course);
    else if (experiment_sub->parsed()) experiment_cmd(experiment);
    else if (evaluate_sub->parsed()) evaluate_cmd(evaluate);
    else if (compare_sub->parsed()) compare_cmd(compare);
  });
}
