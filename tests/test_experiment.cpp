// A short end-to-end on-policy loop (issue 7 section 2): tiny network, tiny images, a few simulated
// minutes on the tiny world; it labels, trains, navigates with the learned weights, runs the course
// and the baselines, and writes results.json and report.md.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <set>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mepnav/error.hpp"
#include "mepnav/experiment/experiment.hpp"
#include "mepnav/label/counterfactuals.hpp"
#include "mepnav/sim/simulation.hpp"
#include "mepnav/train/dataset.hpp"
#include "mepnav/train/trainer.hpp"
#include "nn_test_config.hpp"
#include "test_support.hpp"

namespace {

mepnav::Config tiny_config() {
  mepnav::Config config = mepnav::test::tiny_network_config();
  config.camera.image_width = 16;
  config.camera.image_height = 12;
  config.train.epochs = 2;
  config.train.threads = 2;
  config.planner.samples = 32;
  return config;
}

/// Both stages in worlds/tiny.yaml: two pretraining iterations, explore and one on-policy iteration of
/// `minutes` each, and a course limited to `time_limit_s`.
mepnav::experiment::ExperimentOptions tiny_schedule(double minutes, double time_limit_s) {
  const std::string tiny = (mepnav::test::source_dir() / "worlds/tiny.yaml").string();
  mepnav::experiment::ExperimentOptions o;
  o.pretrain_world = tiny;
  o.world = tiny;
  o.pretrain_iterations = 2;
  o.pretrain_minutes = minutes;
  o.explore_minutes = minutes;
  o.iterations = 1;
  o.iteration_minutes = minutes;
  o.course.time_limit_s = time_limit_s;
  return o;
}

/// The grassland stage alone in worlds/tiny.yaml: explore and `iterations` on-policy iterations of
/// `minutes` each, no pretraining, no course (training only).
mepnav::experiment::ExperimentOptions grassland_only_schedule(double minutes, int iterations) {
  mepnav::experiment::ExperimentOptions o = tiny_schedule(minutes, 10);
  o.pretrain_world.clear();
  o.iterations = iterations;
  o.retrain_after_course = false;
  o.baselines.clear();
  o.course_seeds.clear();
  return o;
}

TEST(Experiment, TinyLoopWritesResultsAndReport) {
  mepnav::test::TempDir tmp;
  const mepnav::Config config = tiny_config();
  mepnav::experiment::ExperimentOptions o = tiny_schedule(0.4, 20);
  o.course.picture_every_s = 10;
  o.course_seeds = {0};
  std::ostringstream progress;
  const auto r = mepnav::experiment::run_experiment(config, o, tmp.path(), &progress);

  ASSERT_EQ(r.pretrain.size(), 2u);
  ASSERT_EQ(r.grassland.size(), 2u);
  EXPECT_EQ(r.pretrain[0].driver, "explore");
  EXPECT_EQ(r.pretrain[1].driver, "navigate");  // with the weights of iteration 1
  EXPECT_EQ(r.grassland[0].driver, "explore");
  EXPECT_EQ(r.grassland[1].driver, "navigate");
  for (const auto* rows : {&r.pretrain, &r.grassland})
    for (const auto& row : *rows) {
      EXPECT_GT(row.samples, 0u);
      EXPECT_NEAR(row.minutes, 0.4, 0.01);
      EXPECT_GT(row.epochs, 0);
      EXPECT_TRUE(std::isfinite(row.validation_loss));
      EXPECT_GT(row.train_samples, 0u);
    }
  // Data accumulates within a stage: the second training uses both iterations.
  EXPECT_NEAR(r.pretrain[1].total_minutes, 0.8, 0.02);
  EXPECT_GT(r.pretrain[1].train_samples + r.pretrain[1].validation_samples,
            r.pretrain[0].train_samples + r.pretrain[0].validation_samples);
  // A grassland navigate iteration hands out goals.
  EXPECT_GE(r.grassland[1].goals_given, 1);

  // learned, learned-retrained, goal-only, geometric, oracle.
  ASSERT_EQ(r.courses.size(), 5u);
  EXPECT_EQ(r.courses[0].attempt, "learned");
  EXPECT_EQ(r.courses[1].attempt, "learned-retrained");
  EXPECT_EQ(r.courses[2].attempt, "goal-only");
  EXPECT_EQ(r.courses[3].attempt, "geometric");
  EXPECT_EQ(r.courses[4].attempt, "oracle");
  // Same seed for every attempt of a seed.
  for (const auto& c : r.courses) EXPECT_EQ(c.result.seed, r.courses[0].result.seed);

  for (const char* f : {"results.json", "report.md", "course_comparison.png", "pretrain/iter_1/weights.safetensors",
                        "pretrain/iter_2/run/run.yaml", "grassland/explore/dataset/labels.csv",
                        "grassland/iter_1/weights.safetensors"})
    EXPECT_TRUE(std::filesystem::exists(tmp / f)) << f;
  for (const auto& c : r.courses) {
    EXPECT_TRUE(std::filesystem::exists(tmp.path() / c.dir / "course.json")) << c.dir;
    EXPECT_TRUE(std::filesystem::exists(tmp.path() / c.dir / "course.png")) << c.dir;
  }

  std::ifstream in(tmp / "results.json");
  const auto j = nlohmann::json::parse(in);
  ASSERT_EQ(j["pretrain"].size(), 2u);
  ASSERT_EQ(j["grassland"].size(), 2u);
  ASSERT_EQ(j["courses"].size(), 5u);
  for (const char* k : {"goals_reached", "collisions", "resets", "minutes", "validation_loss"})
    EXPECT_TRUE(j["grassland"][1].contains(k)) << k;
  for (const char* k : {"method", "success", "waypoints_reached", "waypoints_total", "collisions", "resets", "time_s",
                        "path_length_m"})
    EXPECT_TRUE(j["courses"][0].contains(k)) << k;
  EXPECT_EQ(j["courses"][3]["method"], "geometric");
  // The learned attempts carry their agreement with the oracle; the baselines do not.
  for (int k : {0, 1}) {
    ASSERT_TRUE(j["courses"][k].contains("oracle_rank_correlation")) << k;
    const double rho = j["courses"][k]["oracle_rank_correlation"];
    EXPECT_GE(rho, -1.0);
    EXPECT_LE(rho, 1.0);
    EXPECT_TRUE(std::filesystem::exists(tmp.path() / r.courses[std::size_t(k)].dir / "oracle_agreement.csv"));
  }
  for (int k : {2, 3, 4}) EXPECT_FALSE(j["courses"][k].contains("oracle_rank_correlation")) << k;

  std::ifstream rep(tmp / "report.md");
  std::stringstream report;
  report << rep.rdbuf();
  EXPECT_NE(report.str().find("| iteration | driver |"), std::string::npos);
  EXPECT_NE(report.str().find("learned-retrained"), std::string::npos);
  // Every picture the report links exists.
  const std::string text = report.str();
  int links = 0;
  for (std::size_t at = text.find("]("); at != std::string::npos; at = text.find("](", at + 2)) {
    const std::size_t end = text.find(')', at);
    ASSERT_NE(end, std::string::npos);
    const std::string target = text.substr(at + 2, end - at - 2);
    EXPECT_TRUE(std::filesystem::exists(tmp.path() / target)) << target;
    ++links;
  }
  EXPECT_GE(links, 5);  // comparison + one top-down plot per attempt
  // Progress lines with the step, minutes, goals, collisions and an ETA.
  EXPECT_NE(progress.str().find("ETA"), std::string::npos);
  EXPECT_NE(progress.str().find("grassland iter 1 navigate"), std::string::npos) << progress.str();
}

// Same seed, same tables and course results (wall times aside), with 1 or 2 training threads.
TEST(Experiment, SameSeedSameResults) {
  mepnav::test::TempDir a, b;
  mepnav::experiment::ExperimentOptions o = tiny_schedule(0.3, 15);
  o.course.picture_every_s = 0;
  o.baselines = {mepnav::experiment::CourseMethod::kGeometric};
  o.seed = 7;
  mepnav::Config c1 = tiny_config(), c2 = tiny_config();
  c2.train.threads = 1;
  auto strip = [](nlohmann::json j) {
    j.erase("wall_s");
    j.erase("config_yaml");  // differs in train.threads
    for (auto* rows : {&j["pretrain"], &j["grassland"]})
      for (auto& r : *rows) r.erase("wall_s");
    return j;
  };
  mepnav::experiment::run_experiment(c1, o, a.path(), nullptr);
  mepnav::experiment::run_experiment(c2, o, b.path(), nullptr);
  std::ifstream ia(a / "results.json"), ib(b / "results.json");
  const auto ja = strip(nlohmann::json::parse(ia)), jb = strip(nlohmann::json::parse(ib));
  EXPECT_EQ(ja.dump(1), jb.dump(1));
}

nlohmann::json read_json(const std::filesystem::path& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

// results.json without what may differ between an experiment and its resumed twin: wall times.
nlohmann::json without_wall_times(nlohmann::json j) {
  j.erase("wall_s");
  for (auto* rows : {&j["pretrain"], &j["grassland"]})
    for (auto& r : *rows) r.erase("wall_s");
  return j;
}

// experiment --resume after a "kill" in the middle of grassland iteration 1's training: the kept
// steps are not run again, the interrupted training continues from its checkpoint (epoch 2 of 2),
// and the tables, the weights and the course attempts are those of the run that was not interrupted.
TEST(Experiment, ResumeContinuesAnInterruptedTrainingAndEndsWhereTheWholeRunEnds) {
  namespace fs = std::filesystem;
  mepnav::test::TempDir whole, resumed;
  mepnav::experiment::ExperimentOptions o = tiny_schedule(0.3, 15);
  o.course.picture_every_s = 0;
  o.baselines = {mepnav::experiment::CourseMethod::kGeometric};
  o.seed = 7;
  const mepnav::Config config = tiny_config();
  const auto reference = mepnav::experiment::run_experiment(config, o, whole.path(), nullptr);
  ASSERT_EQ(reference.grassland.size(), 2u);
  ASSERT_EQ(reference.grassland[1].epochs, 2);

  // The state a kill during grassland iteration 1's second epoch leaves: results.json as written
  // after grassland/explore, iteration 1's data collected, its training's checkpoint after epoch 1.
  fs::copy(whole.path(), resumed.path(), fs::copy_options::recursive | fs::copy_options::overwrite_existing);
  nlohmann::json state = read_json(whole / "results.json");
  state["grassland"].erase(1);
  state["courses"] = nlohmann::json::array();
  {
    std::ofstream f(resumed / "results.json");
    f << state.dump(2);
  }
  fs::remove_all(resumed / "course");
  const fs::path iter = resumed / "grassland/iter_1";
  fs::remove(iter / "weights.safetensors");
  fs::remove(iter / "weights.safetensors.checkpoint");
  {
    mepnav::Config c = config;
    const auto data = mepnav::train::Dataset::load(
        {(resumed / "grassland/explore/dataset").string(), (iter / "dataset").string()}, c);
    mepnav::train::TrainRequest part;
    part.out = (iter / "weights.safetensors").string();
    part.init = fs::absolute(resumed / "grassland/explore/weights.safetensors").string();
    part.after_epoch = [](const mepnav::train::EpochRecord& r) { return r.epoch < 1; };
    ASSERT_TRUE(mepnav::train::Trainer(c).train(data, part).interrupted);
    ASSERT_TRUE(fs::exists(iter / "weights.safetensors.checkpoint"));
  }
  // Kept steps must not be run again: a re-run would rebuild their directories (a new run.yaml).
  const auto run_yaml_time = fs::last_write_time(resumed / "pretrain/iter_2/run/run.yaml");
  // The same state as a resume killed while it rebuilt the step leaves it: the checkpoint waiting in
  // OUT/.resume.checkpoint.
  mepnav::test::TempDir moved;
  fs::copy(resumed.path(), moved.path(), fs::copy_options::recursive | fs::copy_options::overwrite_existing);
  fs::rename(moved / "grassland/iter_1/weights.safetensors.checkpoint", moved / ".resume.checkpoint");

  o.resume = true;
  std::ostringstream progress;
  const auto r = mepnav::experiment::run_experiment(config, o, resumed.path(), &progress);
  EXPECT_NE(progress.str().find("grassland/explore: kept"), std::string::npos) << progress.str();
  EXPECT_NE(progress.str().find("continued the interrupted training"), std::string::npos) << progress.str();
  EXPECT_EQ(progress.str().find("pretrain iter 1 explore"), std::string::npos) << progress.str();
  EXPECT_EQ(fs::last_write_time(resumed / "pretrain/iter_2/run/run.yaml"), run_yaml_time);
  ASSERT_EQ(r.grassland.size(), 2u);
  EXPECT_EQ(r.grassland[1].epochs, 2);
  EXPECT_EQ(without_wall_times(read_json(resumed / "results.json")).dump(1),
            without_wall_times(read_json(whole / "results.json")).dump(1));
  // The course attempts drove the same weights: the same paths, point by point.
  ASSERT_EQ(r.courses.size(), reference.courses.size());
  for (std::size_t i = 0; i < r.courses.size(); ++i) {
    ASSERT_EQ(r.courses[i].result.path.size(), reference.courses[i].result.path.size()) << i;
    for (std::size_t k = 0; k < r.courses[i].result.path.size(); ++k)
      ASSERT_EQ(r.courses[i].result.path[k], reference.courses[i].result.path[k]) << i << " " << k;
  }

  std::ostringstream moved_progress;
  mepnav::experiment::run_experiment(config, o, moved.path(), &moved_progress);
  EXPECT_NE(moved_progress.str().find("continued the interrupted training"), std::string::npos) << moved_progress.str();
  EXPECT_FALSE(fs::exists(moved / ".resume.checkpoint"));
  EXPECT_EQ(without_wall_times(read_json(moved / "results.json")).dump(1),
            without_wall_times(read_json(whole / "results.json")).dump(1));

  // A finished experiment resumed again keeps everything (paths read back from trajectory.csv).
  std::ostringstream again;
  const auto all_kept = mepnav::experiment::run_experiment(config, o, resumed.path(), &again);
  EXPECT_EQ(again.str().find("training on"), std::string::npos) << again.str();
  ASSERT_EQ(all_kept.courses.size(), reference.courses.size());
  EXPECT_EQ(all_kept.courses[0].result.path.size(), reference.courses[0].result.path.size());
  EXPECT_EQ(all_kept.courses[0].result.collisions, reference.courses[0].result.collisions);
}

// --resume refuses what it cannot continue, naming the file and the field.
TEST(Experiment, ResumeRefusesAnotherConfigurationScheduleOrNothingToResume) {
  mepnav::test::TempDir tmp, empty;
  mepnav::experiment::ExperimentOptions o = grassland_only_schedule(0.2, 0);
  const mepnav::Config config = tiny_config();
  mepnav::experiment::run_experiment(config, o, tmp.path(), nullptr);
  o.resume = true;
  auto message = [](const mepnav::Config& c, const mepnav::experiment::ExperimentOptions& opt,
                    const std::filesystem::path& out) {
    return mepnav::test::error_of([&] { mepnav::experiment::run_experiment(c, opt, out, nullptr); });
  };
  const std::string nothing = message(config, o, empty.path());
  EXPECT_NE(nothing.find("results.json"), std::string::npos) << nothing;
  EXPECT_NE(nothing.find("nothing to resume"), std::string::npos) << nothing;

  mepnav::Config other = config;
  other.train.lr *= 2;
  const std::string config_change = message(other, o, tmp.path());
  EXPECT_NE(config_change.find("config_yaml"), std::string::npos) << config_change;
  EXPECT_NE(config_change.find("lr"), std::string::npos) << config_change;

  mepnav::experiment::ExperimentOptions longer = o;
  longer.explore_minutes = 0.4;
  const std::string schedule_change = message(config, longer, tmp.path());
  EXPECT_NE(schedule_change.find("options.explore_minutes"), std::string::npos) << schedule_change;

  // What changes no result does not count: other train.threads and train.checkpoint_seconds, and a
  // results.json from a version without the checkpoint_seconds key (its line removed), resume.
  mepnav::Config neutral = config;
  neutral.train.threads = config.train.threads == 1 ? 2 : 1;
  neutral.train.checkpoint_seconds = config.train.checkpoint_seconds + 5;
  EXPECT_NO_THROW(mepnav::experiment::run_experiment(neutral, o, tmp.path(), nullptr));
  {
    nlohmann::json j = read_json(tmp / "results.json");
    std::string yaml = j["config_yaml"].get<std::string>();
    const auto at = yaml.find("checkpoint_seconds:");
    ASSERT_NE(at, std::string::npos) << yaml;
    yaml.erase(yaml.rfind('\n', at) + 1, yaml.find('\n', at) - yaml.rfind('\n', at));
    ASSERT_EQ(yaml.find("checkpoint_seconds"), std::string::npos);
    j["config_yaml"] = yaml;
    std::ofstream f(tmp / "results.json");
    f << j.dump(2);
  }
  EXPECT_NO_THROW(mepnav::experiment::run_experiment(config, o, tmp.path(), nullptr));
  const std::string still = message(other, o, tmp.path());
  EXPECT_NE(still.find("lr"), std::string::npos) << still;

  // A kept step whose data is gone cannot be built on.
  std::filesystem::remove_all(tmp / "grassland/explore/dataset");
  const std::string missing = message(config, o, tmp.path());
  EXPECT_NE(missing.find("grassland[0]"), std::string::npos) << missing;
  EXPECT_NE(missing.find("is missing"), std::string::npos) << missing;
}

}  // namespace

// sim.counterfactual_sequences > 0: every collected run also writes counterfactuals.csv, and the
// datasets the trainings use carry those rows (source = counterfactual) beside the executed ones.
TEST(Experiment, CounterfactualLabelsReachTheDatasets) {
  mepnav::test::TempDir with, without;
  mepnav::Config config = tiny_config();
  const mepnav::experiment::ExperimentOptions o = grassland_only_schedule(0.3, 0);
  const auto plain = mepnav::experiment::run_experiment(config, o, without.path(), nullptr);
  config.sim.counterfactual_sequences = 4;
  config.sim.counterfactual_every = 5;
  const auto cf = mepnav::experiment::run_experiment(config, o, with.path(), nullptr);
  ASSERT_EQ(cf.grassland.size(), 1u);
  EXPECT_TRUE(std::filesystem::exists(with / "grassland/explore/run/counterfactuals.csv"));
  EXPECT_FALSE(std::filesystem::exists(without / "grassland/explore/run/counterfactuals.csv"));
  std::ifstream labels(with / "grassland/explore/dataset/labels.csv");
  std::string line;
  std::size_t executed = 0, counterfactual = 0;
  while (std::getline(labels, line)) {
    if (line.find(",counterfactual") != std::string::npos) ++counterfactual;
    else if (line.find(",executed") != std::string::npos) ++executed;
  }
  EXPECT_GT(executed, 0u);
  // About K per recorded step: 4 rows every 5 control steps, i.e. 0.8 per executed sample (rows
  // near a reset or the end of the run lack an executed sibling and are dropped, counted).
  EXPECT_GT(counterfactual, executed / 2);
  EXPECT_LE(counterfactual, executed);
  // The executed samples are the same data with or without the recorder (its draws have their own
  // generator): same sample count in the plain run.
  EXPECT_EQ(plain.grassland[0].samples, executed);
  EXPECT_EQ(cf.grassland[0].samples, executed + counterfactual);
}

// sim.collection_noise_std: the on-policy runs (explore, and navigate with the iteration's weights)
// sample with it, the planner's noise_std is left for the course. Observed through the recorded
// counterfactuals: the K sampled sequences follow the collecting planner's noise, and the navigate
// run's favourites are its planner's own candidates. Their first actions at one control step are
// u + beta eps, so their spread is about beta times the collecting noise (0.5 x 0.01 here); with
// the planner's 0.5 it would be about 0.25 m/s.
TEST(Experiment, CollectionRunsSampleWithTheCollectionNoise) {
  mepnav::test::TempDir tmp;
  mepnav::Config config = tiny_config();
  config.planner.noise_std = {0.5, 0.5};
  config.sim.collection_noise_std = {0.01, 0.01};
  config.sim.counterfactual_sequences = 4;
  config.sim.counterfactual_favourites = 4;
  config.sim.counterfactual_every = 5;
  const mepnav::experiment::ExperimentOptions o = grassland_only_schedule(0.3, 1);
  const auto r = mepnav::experiment::run_experiment(config, o, tmp.path(), nullptr);
  ASSERT_EQ(r.grassland.size(), 2u);
  ASSERT_EQ(r.grassland[1].driver, "navigate");
  for (const char* run : {"grassland/explore/run", "grassland/iter_1/run"}) {
    const mepnav::CounterfactualTable t =
        mepnav::read_counterfactuals(tmp / run / "counterfactuals.csv", config.label.horizon);
    ASSERT_GT(t.size(), 8u) << run;
    const std::size_t h = static_cast<std::size_t>(t.horizon);
    std::map<double, std::pair<double, double>> range;  // t -> (min, max) of the first v
    for (std::size_t i = 0; i < t.size(); ++i) {
      auto it = range.emplace(t.t[i], std::make_pair(t.v[i * h], t.v[i * h])).first;
      it->second.first = std::min(it->second.first, t.v[i * h]);
      it->second.second = std::max(it->second.second, t.v[i * h]);
    }
    double widest = 0;
    for (const auto& [time, mm] : range) widest = std::max(widest, mm.second - mm.first);
    EXPECT_LT(widest, 0.05) << run;  // 0.5 x 0.01 x a few sigma; about 0.25 per sigma at 0.5
  }
}

// The simulator defaults plan the course with noise 0.3 and collect the training data with the
// paper's 0.5 (session 15): every data-collection run plans exactly as with session 14's defaults
// (planner noise 0.5, no collection key), so the networks trained before the change are the ones the
// defaults train, and only the course's sampling differs.
TEST(Experiment, SimulatorDefaultsCollectWithThePapersNoiseAndPlanTheCourseNarrowly) {
  const mepnav::Config defaults = mepnav::experiment::simulator_defaults();
  mepnav::Config before = defaults;
  before.planner.noise_std = {0.5, 0.5};
  before.sim.collection_noise_std = {0.0, 0.0};
  EXPECT_EQ(defaults.planner.noise_std[0], 0.3);
  EXPECT_EQ(defaults.planner.noise_std[1], 0.3);
  mepnav::Config collecting = mepnav::sim::collection_config(defaults);
  const mepnav::Config collecting_before = mepnav::sim::collection_config(before);
  EXPECT_EQ(collecting.planner.noise_std, collecting_before.planner.noise_std);
  collecting.sim.collection_noise_std = collecting_before.sim.collection_noise_std;  // the key that says so
  EXPECT_EQ(mepnav::to_yaml(collecting), mepnav::to_yaml(collecting_before));
}

// configs/paper.yaml promises the paper's settings for the simulator commands: over
// experiment::simulator_defaults() it must give the library's defaults (which are the paper's) in
// every key that acts. Only keys that are inert once the file has switched their feature off may
// differ. A new simulator default that the file does not undo fails here, naming the key.
TEST(Experiment, PaperConfigUndoesEverySimulatorDefault) {
  const std::string path = (mepnav::test::source_dir() / "configs/paper.yaml").string();
  const mepnav::Config paper = mepnav::load_config(path, mepnav::experiment::simulator_defaults());
  const mepnav::Config library;
  ASSERT_EQ(paper.sim.counterfactual_sequences, 0);
  ASSERT_TRUE(paper.network.path_layers.empty());
  ASSERT_EQ(paper.navigator.stuck_time, 0.0);
  // Inert with the features above off: counterfactual cadence, path feature geometry, recovery length.
  const std::set<std::string> inert = {"sim.counterfactual_every", "network.path_heights", "network.path_offsets",
                                       "navigator.recovery_time"};
  auto lines = [](const mepnav::Config& c) {
    std::map<std::string, std::string> out;
    std::istringstream in(mepnav::to_yaml(c));
    std::string line, section;
    while (std::getline(in, line)) {
      if (line.empty() || line[0] == '#') continue;
      const auto colon = line.find(':');
      if (colon == std::string::npos) continue;
      if (line[0] != ' ') {
        section = line.substr(0, colon);
        continue;
      }
      const auto first = line.find_first_not_of(' ');
      out[section + "." + line.substr(first, colon - first)] = line.substr(colon + 1);
    }
    return out;
  };
  const auto got = lines(paper), want = lines(library);
  ASSERT_GT(want.size(), 50u);  // the dump has every section's keys
  EXPECT_TRUE(got.count("network.output"));
  for (const auto& [key, value] : want) {
    if (inert.count(key)) continue;
    ASSERT_TRUE(got.count(key)) << key;
    EXPECT_EQ(got.at(key), value) << key << ": configs/paper.yaml over the simulator defaults differs from the paper";
  }
}
