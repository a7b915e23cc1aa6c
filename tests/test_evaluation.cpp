// The evaluation protocol (evaluate, summarise, the arm and seed parsers) on small worlds: the same
// results with 1 and 2 threads, figures in evaluation.json / evaluation.md that match the attempts,
// paired pairing with training seeds, and the CLI.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <utility>

#include "mepnav/error.hpp"
#include "mepnav/experiment/evaluation.hpp"
#include "mepnav/random.hpp"
#include "nn_test_config.hpp"
#include "test_support.hpp"

namespace {

namespace ex = mepnav::experiment;

// A 7 m course with a shrub on its line at 3.5 m: goal-only drives into it; the oracle with a 4 s
// horizon (label.horizon 40, a named arm with a configuration override) drives around it. (With the
// paper's 2 s the oracle turns too late and hits it too, issue 11 finding 2.)
const char* kBlockedWorld = R"(
bounds: [-6, -6, 12, 6]
start: [0, 0, 0]
obstacles:
  - {type: shrub, center: [3.5, 0.1], radius: 0.5, height: 1.0}
regions: {train: [-5, -5, 11, 5]}
waypoints: [[7, 0], [7, 3]]
)";

mepnav::Config small_config() {
  mepnav::Config c;
  c.camera.image_width = 32;
  c.camera.image_height = 24;
  c.planner.samples = 32;
  return c;
}

std::string read(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

ex::EvaluationRequest blocked_request(int threads) {
  ex::EvaluationRequest r;
  r.config = small_config();
  r.arms = {ex::standard_arm("goal-only"), ex::parse_arm("oracle-h40=oracle:label.horizon=40", r.config)};
  r.course_seeds = {0, 1};
  r.course.time_limit_s = 25;
  r.course.picture_every_s = 0;
  r.seed = 3;
  r.threads = threads;
  r.bootstrap_resamples = 2000;
  return r;
}

TEST(Evaluate, SameResultsWithOneAndTwoThreadsAndFiguresInTheReports) {
  const auto world = mepnav::sim::World::parse(kBlockedWorld, "blocked.yaml");
  mepnav::test::TempDir one, two;
  const auto r1 = ex::evaluate(world, blocked_request(1), one.path());
  const auto r2 = ex::evaluate(world, blocked_request(2), two.path());
  EXPECT_EQ(r1.threads, 1);
  EXPECT_EQ(r2.threads, 2);

  // Order: arm, then course seed; the same simulator seed across arms for a course seed.
  ASSERT_EQ(r1.attempts.size(), 4u);
  EXPECT_EQ(r1.attempts[0].arm, "goal-only");
  EXPECT_EQ(r1.attempts[0].course_seed, 0u);
  EXPECT_EQ(r1.attempts[1].course_seed, 1u);
  EXPECT_EQ(r1.attempts[2].arm, "oracle-h40");
  EXPECT_EQ(r1.attempts[2].method, "oracle");
  EXPECT_EQ(r1.attempts[0].result.seed, mepnav::mix_seed(3, 1000));
  EXPECT_EQ(r1.attempts[2].result.seed, r1.attempts[0].result.seed);
  EXPECT_EQ(r1.attempts[3].result.seed, r1.attempts[1].result.seed);
  EXPECT_NE(r1.attempts[0].result.seed, r1.attempts[1].result.seed);

  // 1 and 2 threads: every attempt and every figure identical (wall times and the thread count aside).
  auto strip = [](const std::filesystem::path& dir) {
    auto j = nlohmann::json::parse(read(dir / "evaluation.json"));
    j.erase("wall_s");
    j.erase("threads");
    for (auto& a : j["attempts"]) a.erase("wall_s");
    return j;
  };
  EXPECT_EQ(strip(one.path()).dump(1), strip(two.path()).dump(1));
  for (std::size_t i = 0; i < r1.attempts.size(); ++i) {
    EXPECT_EQ(ex::to_json(r1.attempts[i].result), ex::to_json(r2.attempts[i].result)) << i;
    EXPECT_EQ(read(one / (r1.attempts[i].dir + "/trajectory.csv")), read(two / (r2.attempts[i].dir + "/trajectory.csv")))
        << i;
  }

  // The first obstacle is the shrub; its far edge is 3.5 + 0.5 = 4 m along the first leg.
  EXPECT_EQ(r1.first_obstacle.index, 0);
  EXPECT_NEAR(r1.first_obstacle.along_m, 4.0, 1e-12);
  // The 4 s oracle detours and finishes; goal-only meets the shrub (the scenario the protocol exists for).
  for (int i : {2, 3}) {
    EXPECT_TRUE(r1.attempts[i].result.success) << i;
    EXPECT_TRUE(r1.attempts[i].past_first_obstacle) << i;
  }
  for (int i : {0, 1}) {
    EXPECT_FALSE(r1.attempts[i].result.success) << i;
    EXPECT_GE(r1.attempts[i].result.collisions, 1) << i;
    EXPECT_FALSE(r1.attempts[i].past_first_obstacle) << i;
    EXPECT_LT(r1.attempts[i].first_leg_progress_m, 4.0) << i;
    EXPECT_GT(r1.attempts[i].first_leg_progress_m, 2.0) << i;  // drove up to it
  }

  // Summaries recomputed from the attempts.
  ASSERT_EQ(r1.arms.size(), 2u);
  EXPECT_EQ(r1.reference, "goal-only");  // no learned arm: the first
  for (std::size_t k = 0; k < 2; ++k) {
    const auto& s = r1.arms[k];
    int successes = 0, past = 0;
    double collisions = 0, waypoints = 0;
    for (const auto& a : r1.attempts)
      if (a.arm == s.arm) {
        successes += a.result.success;
        past += a.past_first_obstacle;
        collisions += a.result.collisions;
        waypoints += a.result.waypoints_reached;
      }
    EXPECT_EQ(s.attempts, 2);
    EXPECT_EQ(s.successes, successes);
    EXPECT_EQ(s.past_first_obstacle, past);
    EXPECT_DOUBLE_EQ(s.collisions_mean, collisions / 2);
    EXPECT_DOUBLE_EQ(s.waypoints_mean, waypoints / 2);
    const auto w = ex::wilson_interval(successes, 2);
    EXPECT_DOUBLE_EQ(s.success_interval.lower, w.lower);
    EXPECT_DOUBLE_EQ(s.success_interval.upper, w.upper);
  }
  // The oracle against goal-only: 2 pairs, both discordant in the oracle's favour: p = 2 / 4 = 0.5.
  EXPECT_EQ(r1.arms[1].pairs, 2);
  EXPECT_EQ(r1.arms[1].paired.only_a, 2);
  EXPECT_EQ(r1.arms[1].paired.only_b, 0);
  EXPECT_DOUBLE_EQ(r1.arms[1].mcnemar_p, 0.5);

  // evaluation.json carries the same figures; evaluation.md the formatted ones.
  const auto j = nlohmann::json::parse(read(one / "evaluation.json"));
  ASSERT_EQ(j["attempts"].size(), 4u);
  ASSERT_EQ(j["arms"].size(), 2u);
  EXPECT_EQ(j["arms"][1]["arm"], "oracle-h40");
  EXPECT_EQ(j["arms"][1]["successes"], 2);
  EXPECT_DOUBLE_EQ(j["arms"][1]["paired"]["mcnemar_p"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(j["arms"][0]["success_wilson95"][1].get<double>(), r1.arms[0].success_interval.upper);
  EXPECT_DOUBLE_EQ(j["arms"][0]["collisions_mean"].get<double>(), r1.arms[0].collisions_mean);
  EXPECT_EQ(j["attempts"][2]["result"]["success"], true);
  EXPECT_EQ(j["attempts"][0]["result"]["collisions"], r1.attempts[0].result.collisions);
  EXPECT_EQ(j["first_obstacle"]["index"], 0);
  const std::string md = read(one / "evaluation.md");
  // 2/2 successes: Wilson [z^2/(2+z^2), 1] = [0.34, 1.00]; 0/2: [0, 2/(2+z^2)] = [0.00, 0.66].
  EXPECT_NE(md.find("| oracle-h40 (oracle) | 2 | 2/2 [0.34-1.00] | 0.00 [0.00-0.00] | 2.00 of 2 | 2/2 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| goal-only | 2 | 0/2 [0.00-0.66] |"), std::string::npos) << md;
  EXPECT_NE(md.find("2 / 0, p = 0.500 (2 pairs)"), std::string::npos) << md;
  EXPECT_NE(md.find("more than 4.0 m along the line"), std::string::npos) << md;
  for (const auto& a : r1.attempts) EXPECT_TRUE(std::filesystem::exists(one / (a.dir + "/course.json"))) << a.dir;
}

// Training seeds: the schedule runs once per seed without its course step, its final weights drive
// the learned arm; the arm without weights runs once per course seed and pairs with both.
std::string tiny_world_path() { return (mepnav::test::source_dir() / "worlds/tiny.yaml").string(); }

// Training seeds 0 and 1 on worlds/tiny.yaml with a tiny network: no pretraining world, so a
// training is the grassland explore (step 0) and one on-policy iteration (step 1); learned and
// goal-only on course seed 0.
ex::EvaluationRequest tiny_training_request() {
  ex::EvaluationRequest r;
  r.config = mepnav::test::tiny_network_config();
  r.config.camera.image_width = 16;
  r.config.camera.image_height = 12;
  r.config.train.epochs = 2;
  r.config.planner.samples = 16;
  r.arms = {ex::standard_arm("learned"), ex::standard_arm("goal-only")};
  r.course_seeds = {0};
  r.train_seeds = {0, 1};
  r.schedule.world = tiny_world_path();
  r.schedule.explore_minutes = 0.25;
  r.schedule.iterations = 1;
  r.schedule.iteration_minutes = 0.25;
  r.course.time_limit_s = 10;
  r.course.picture_every_s = 0;
  r.threads = 2;
  r.bootstrap_resamples = 200;
  return r;
}

TEST(Evaluate, TrainsPerTrainingSeedThenEvaluatesTheWeights) {
  const auto world = mepnav::sim::World::load(tiny_world_path());
  mepnav::test::TempDir tmp;
  ex::EvaluationRequest r = tiny_training_request();
  std::ostringstream progress;
  r.progress = &progress;
  const auto result = ex::evaluate(world, r, tmp.path());
  ASSERT_EQ(result.trainings.size(), 2u);
  for (const auto& t : result.trainings) {
    EXPECT_TRUE(std::filesystem::exists(tmp / t.weights)) << t.weights;
    EXPECT_FALSE(std::filesystem::exists(tmp / (t.dir + "/course"))) << "the schedule's course step ran";
  }
  EXPECT_NE(read(tmp / result.trainings[0].weights), read(tmp / result.trainings[1].weights));
  ASSERT_EQ(result.attempts.size(), 3u);  // learned x 2 training seeds, goal-only once
  EXPECT_EQ(result.attempts[0].weights_from, "train seed 0");
  EXPECT_EQ(result.attempts[1].weights_from, "train seed 1");
  EXPECT_EQ(result.attempts[1].dir, "attempts/learned/train1_seed0");
  EXPECT_EQ(result.attempts[2].train_seed, -1);
  for (const auto& a : result.attempts) EXPECT_EQ(a.result.seed, result.attempts[0].result.seed);
  // The learned attempts ran the network (the shadow oracle's agreement is only measured for them).
  EXPECT_TRUE(std::isfinite(result.attempts[0].result.oracle_rank_correlation));
  EXPECT_EQ(result.reference, "learned");
  EXPECT_EQ(result.arms[1].pairs, 2);
  EXPECT_NE(progress.str().find("[train seed 1] experiment:"), std::string::npos) << progress.str();
  const std::string md = read(tmp / "evaluation.md");
  EXPECT_NE(md.find("## Success per training seed"), std::string::npos) << md;
  EXPECT_NE(md.find("| 1 | 0 |"), std::string::npos) << md;  // the row of training seed 1, course seed 0

  // --resume: each training's results.json lists all its steps, so none runs again; the attempts
  // run again and come out the same.
  ex::EvaluationRequest resumed = r;
  resumed.resume = true;
  std::ostringstream resumed_progress;
  resumed.progress = &resumed_progress;
  const auto continued = ex::evaluate(world, resumed, tmp.path());
  EXPECT_EQ(resumed_progress.str().find("training on"), std::string::npos) << resumed_progress.str();
  EXPECT_NE(resumed_progress.str().find("[train seed 1] experiment: grassland/iter_1: kept"), std::string::npos)
      << resumed_progress.str();
  ASSERT_EQ(continued.attempts.size(), result.attempts.size());
  for (std::size_t i = 0; i < result.attempts.size(); ++i)
    EXPECT_EQ(ex::to_json(continued.attempts[i].result), ex::to_json(result.attempts[i].result)) << i;

  // --drop-training-data: the same trainings and attempts, the runs and datasets gone after each
  // training; --resume then takes the dropped trainings as finished, and experiment --resume refuses them.
  {
    mepnav::test::TempDir tmp_drop;
    ex::EvaluationRequest dropping = r;
    dropping.drop_training_data = true;
    std::ostringstream drop_progress;
    dropping.progress = &drop_progress;
    const auto dropped = ex::evaluate(world, dropping, tmp_drop.path());
    EXPECT_NE(drop_progress.str().find("training seed 1: dropped its runs and datasets"), std::string::npos)
        << drop_progress.str();
    for (const auto& t : dropped.trainings) {
      const auto dir = tmp_drop / t.dir;
      EXPECT_TRUE(std::filesystem::exists(dir / ex::kTrainingDataDropped));
      EXPECT_TRUE(std::filesystem::exists(dir / "results.json"));
      EXPECT_TRUE(std::filesystem::exists(tmp_drop / t.weights));
      for (const char* gone : {"grassland/explore/run", "grassland/explore/dataset", "grassland/iter_1/run",
                               "grassland/iter_1/dataset"})
        EXPECT_FALSE(std::filesystem::exists(dir / gone)) << gone;
      EXPECT_TRUE(std::filesystem::exists(dir / "grassland/explore/weights.safetensors"));
      EXPECT_TRUE(std::filesystem::exists(dir / "grassland/iter_1/train_log.csv"));
    }
    ASSERT_EQ(dropped.attempts.size(), result.attempts.size());
    for (std::size_t i = 0; i < result.attempts.size(); ++i)
      EXPECT_EQ(ex::to_json(dropped.attempts[i].result), ex::to_json(result.attempts[i].result)) << i;
    std::ostringstream again_progress;
    dropping.resume = true;
    dropping.progress = &again_progress;
    const auto again = ex::evaluate(world, dropping, tmp_drop.path());
    EXPECT_NE(again_progress.str().find("training seed 0 kept (finished, its data dropped)"), std::string::npos)
        << again_progress.str();
    EXPECT_EQ(again_progress.str().find("experiment:"), std::string::npos) << again_progress.str();
    for (std::size_t i = 0; i < result.attempts.size(); ++i)
      EXPECT_EQ(ex::to_json(again.attempts[i].result), ex::to_json(result.attempts[i].result)) << i;
    ex::ExperimentOptions resumed_schedule = r.schedule;
    resumed_schedule.resume = true;
    resumed_schedule.seed = 0;
    resumed_schedule.course_seeds = {};
    mepnav::Config seeded = r.config;
    seeded.train.seed = 0;
    try {
      ex::run_experiment(seeded, resumed_schedule, tmp_drop / "train_seed_0", nullptr);
      ADD_FAILURE() << "experiment --resume continued a dropped experiment";
    } catch (const mepnav::Error& e) {
      EXPECT_CONTAINS(std::string(e.what()), "training_data_dropped.txt");
      EXPECT_CONTAINS(std::string(e.what()), "runs and datasets were dropped");
    }
    EXPECT_THROW(ex::drop_training_data(tmp_drop / "attempts"), mepnav::Error);  // not an experiment
  }

  // --trained: an experiment of the same schedule with its course step (course seed, time limit and
  // retraining of its own) stands in for training seed 1. Its grassland weights are the ones evaluate
  // trains, bit for bit, so its attempts come out the same, and only training seed 0 is trained.
  {
    ex::ExperimentOptions with_course = r.schedule;
    with_course.seed = 1;
    with_course.course_seeds = {5};
    with_course.baselines = {};
    with_course.course.time_limit_s = 8;
    mepnav::Config seeded = r.config;
    seeded.train.seed = 1;
    seeded.train.threads = 2;  // the weights do not depend on it
    mepnav::test::TempDir experiment_dir;
    ex::run_experiment(seeded, with_course, experiment_dir.path(), nullptr);
    ASSERT_TRUE(std::filesystem::exists(experiment_dir / "course"));
    ex::EvaluationRequest reused = r;
    reused.trained = {experiment_dir.path()};
    std::ostringstream reused_progress;
    reused.progress = &reused_progress;
    mepnav::test::TempDir tmp6;
    const auto taken = ex::evaluate(world, reused, tmp6.path());
    ASSERT_EQ(taken.trainings.size(), 2u);
    EXPECT_TRUE(taken.trainings[0].reused_from.empty());
    EXPECT_TRUE(std::filesystem::equivalent(taken.trainings[1].reused_from,
                                            experiment_dir / "grassland/iter_1/weights.safetensors"));
    EXPECT_EQ(read(tmp6 / taken.trainings[1].weights), read(experiment_dir / "grassland/iter_1/weights.safetensors"));
    EXPECT_NE(reused_progress.str().find("[train seed 0] experiment:"), std::string::npos) << reused_progress.str();
    EXPECT_EQ(reused_progress.str().find("[train seed 1] experiment:"), std::string::npos) << reused_progress.str();
    ASSERT_EQ(taken.attempts.size(), result.attempts.size());
    for (std::size_t i = 0; i < result.attempts.size(); ++i)
      EXPECT_EQ(ex::to_json(taken.attempts[i].result), ex::to_json(result.attempts[i].result)) << i;
    const auto json = nlohmann::json::parse(read(tmp6 / "evaluation.json"));
    EXPECT_EQ(json["trainings"][1]["reused_from"], taken.trainings[1].reused_from);
    EXPECT_FALSE(json["trainings"][0].contains("reused_from"));
    const std::string md = read(tmp6 / "evaluation.md");
    EXPECT_CONTAINS(md, "one training seed's weights taken from the experiments that trained them");
    EXPECT_CONTAINS(md, "| 1 | `" + taken.trainings[1].reused_from + "` |");
    EXPECT_EQ(md.find("| 0 | `"), std::string::npos);  // seed 0 was trained here
    // Checked before anything runs: a seed the evaluation does not train, the same directory twice,
    // another configuration, an unfinished experiment.
    mepnav::test::TempDir tmp7;
    ex::EvaluationRequest bad = reused;
    bad.progress = nullptr;
    bad.train_seeds = {0, 2};
    EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, tmp7.path()); }),
                    "training seed 1 is not one of --train-seeds");
    bad = reused;
    bad.progress = nullptr;
    bad.trained = {experiment_dir.path(), experiment_dir.path()};
    EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, tmp7.path()); }), "given twice");
    bad = reused;
    bad.progress = nullptr;
    bad.config.train.lr *= 2;
    EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, tmp7.path()); }),
                    "--trained with another configuration");
    bad = reused;
    bad.progress = nullptr;
    bad.schedule.iterations = 2;
    EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, tmp7.path()); }),
                    "--trained with another schedule");
    mepnav::test::TempDir unfinished;
    auto recorded = nlohmann::json::parse(read(experiment_dir / "results.json"));
    recorded["grassland"].erase(recorded["grassland"].size() - 1);
    std::ofstream(unfinished / "results.json") << recorded.dump();
    bad = reused;
    bad.progress = nullptr;
    bad.trained = {unfinished.path()};
    EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, tmp7.path()); }),
                    "the experiment's training is not finished (0 of 0 pretraining and 1 of 2 grassland steps");
    EXPECT_FALSE(std::filesystem::exists(tmp7 / "train_seed_0"));
  }

  // The same weights given as a file: the same attempt, bit for bit.
  ex::EvaluationRequest given = r;
  given.train_seeds.clear();
  given.weights = (tmp / result.trainings[0].weights).string();
  given.arms = {ex::standard_arm("learned")};
  given.progress = nullptr;
  mepnav::test::TempDir tmp2;
  const auto again = ex::evaluate(world, given, tmp2.path());
  ASSERT_EQ(again.attempts.size(), 1u);
  EXPECT_EQ(again.attempts[0].weights_from, "given");
  EXPECT_EQ(again.attempts[0].dir, "attempts/learned/given_seed0");
  EXPECT_EQ(ex::to_json(again.attempts[0].result), ex::to_json(result.attempts[0].result));
  // Ensembles: --train-seeds 0,1 --ensemble 2 is one ensemble of the two trainings, the same
  // attempt as the two files given as a comma-separated --weights.
  ex::EvaluationRequest ensemble = r;
  ensemble.arms = {ex::standard_arm("learned")};
  ensemble.ensemble = 2;
  ensemble.progress = nullptr;
  mepnav::test::TempDir tmp4;
  const auto grouped = ex::evaluate(world, ensemble, tmp4.path());
  ASSERT_EQ(grouped.trainings.size(), 2u);
  ASSERT_EQ(grouped.attempts.size(), 1u);
  EXPECT_EQ(grouped.attempts[0].weights_from, "train seeds 0,1");
  EXPECT_EQ(grouped.attempts[0].train_seed, 0);
  const std::string grouped_md = read(tmp4 / "evaluation.md");
  EXPECT_NE(grouped_md.find("## Success per ensemble\n\n| arm | train seeds 0,1 |\n| --- | --- |\n| learned | "),
            std::string::npos) << grouped_md;
  ex::EvaluationRequest both = given;
  both.weights = (tmp4 / grouped.trainings[0].weights).string() + "," + (tmp4 / grouped.trainings[1].weights).string();
  mepnav::test::TempDir tmp5;
  const auto pair = ex::evaluate(world, both, tmp5.path());
  EXPECT_EQ(ex::to_json(pair.attempts[0].result), ex::to_json(grouped.attempts[0].result));
  EXPECT_NE(ex::to_json(pair.attempts[0].result), ex::to_json(result.attempts[0].result));  // not one member alone
  ensemble.train_seeds = {0, 1, 2};
  EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, ensemble, tmp5.path()); }), "groups of 2");
  // A weights file that does not exist fails before any attempt runs.
  given.weights = (tmp2 / "missing.safetensors").string();
  mepnav::test::TempDir tmp3;
  EXPECT_THROW(ex::evaluate(world, given, tmp3.path()), mepnav::Error);
  EXPECT_FALSE(std::filesystem::exists(tmp3 / "attempts/learned/given_seed0"));
}

// --ensemble-collection: each member's navigate step drives with the ensemble of both members'
// weights of the step before; the explore step is the same as without it, the on-policy step is not.
TEST(Evaluate, EnsembleCollectionDrivesEveryMembersCollectionWithTheEnsemble) {
  const auto world = mepnav::sim::World::load(tiny_world_path());
  ex::EvaluationRequest r = tiny_training_request();
  r.arms = {ex::standard_arm("learned")};
  r.ensemble = 2;
  mepnav::test::TempDir own_dir, joint_dir;
  const auto own = ex::evaluate(world, r, own_dir.path());
  ex::EvaluationRequest joint = r;
  joint.ensemble_collection = true;
  std::ostringstream progress;
  joint.progress = &progress;
  const auto together = ex::evaluate(world, joint, joint_dir.path());
  ASSERT_EQ(together.trainings.size(), 2u);
  ASSERT_EQ(together.attempts.size(), 1u);
  EXPECT_EQ(together.attempts[0].weights_from, "train seeds 0,1");
  EXPECT_CONTAINS(progress.str(), "ensemble collection: step 2 of 2 done for every training");
  EXPECT_EQ(nlohmann::json::parse(read(joint_dir / "evaluation.json"))["options"]["ensemble_collection"], true);
  EXPECT_EQ(nlohmann::json::parse(read(own_dir / "evaluation.json"))["options"]["ensemble_collection"], false);
  EXPECT_CONTAINS(read(joint_dir / "evaluation.md"), "each member's on-policy data collected by its ensemble");
  const std::string ensemble_of_explores[2] = {
      "grassland/explore/weights.safetensors,../train_seed_1/grassland/explore/weights.safetensors",
      "../train_seed_0/grassland/explore/weights.safetensors,grassland/explore/weights.safetensors"};
  for (int m = 0; m < 2; ++m) {
    const std::string dir = "train_seed_" + std::to_string(m);
    const auto recorded = nlohmann::json::parse(read(joint_dir / dir / "results.json"));
    EXPECT_EQ(recorded["options"]["driving_ensemble"], nlohmann::json::array({0, 1}));
    ASSERT_EQ(recorded["grassland"].size(), 2u);
    EXPECT_EQ(recorded["grassland"][0]["weights_used"], "none");
    EXPECT_EQ(recorded["grassland"][1]["weights_used"], ensemble_of_explores[m]);
    EXPECT_FALSE(nlohmann::json::parse(read(own_dir / dir / "results.json"))["options"].contains("driving_ensemble"));
    // Step 0 explores, the same either way; step 1 drove with the ensemble instead of one network.
    EXPECT_EQ(read(joint_dir / dir / "grassland/explore/weights.safetensors"),
              read(own_dir / dir / "grassland/explore/weights.safetensors"));
    EXPECT_NE(read(joint_dir / dir / "grassland/iter_1/dataset/labels.csv"),
              read(own_dir / dir / "grassland/iter_1/dataset/labels.csv"));
    EXPECT_EQ(joint_dir / together.trainings[static_cast<std::size_t>(m)].weights,
              joint_dir / dir / "grassland/iter_1/weights.safetensors");
  }
  EXPECT_NE(ex::to_json(together.attempts[0].result), ex::to_json(own.attempts[0].result));

  // --resume keeps every step (no training runs) and gives the same attempt.
  ex::EvaluationRequest resumed = joint;
  resumed.resume = true;
  std::ostringstream resumed_progress;
  resumed.progress = &resumed_progress;
  const auto again = ex::evaluate(world, resumed, joint_dir.path());
  EXPECT_EQ(resumed_progress.str().find("training on"), std::string::npos) << resumed_progress.str();
  EXPECT_EQ(ex::to_json(again.attempts[0].result), ex::to_json(together.attempts[0].result));

  // A member cannot be continued as an experiment of its own, nor stand in for a training without
  // the option (its data are not what its own weights would have collected).
  ex::ExperimentOptions alone = r.schedule;
  alone.resume = true;
  alone.seed = 0;
  mepnav::Config seeded = r.config;
  seeded.train.seed = 0;
  seeded.train.threads = 1;
  const std::string refused =
      mepnav::test::error_of([&] { ex::run_experiment(seeded, alone, joint_dir / "train_seed_0", nullptr); });
  EXPECT_CONTAINS(refused, "options.driving_ensemble");
  EXPECT_CONTAINS(refused, "drove with the ensemble of training seeds [0,1], now its own weights");
  ex::EvaluationRequest stand_in = r;
  stand_in.trained = {joint_dir / "train_seed_0"};
  mepnav::test::TempDir unused;
  EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, stand_in, unused.path()); }),
                  "--trained with another schedule");
  // Bad requests, before anything runs.
  ex::EvaluationRequest bad = joint;
  bad.progress = nullptr;
  bad.ensemble = 1;
  EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, unused.path()); }), "needs --ensemble K >= 2");
  bad = joint;
  bad.progress = nullptr;
  bad.trained = {own_dir / "train_seed_1"};
  EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, unused.path()); }), "not with --trained");
  bad = joint;
  bad.progress = nullptr;
  bad.train_seeds = {0, 0};
  EXPECT_CONTAINS(mepnav::test::error_of([&] { ex::evaluate(world, bad, unused.path()); }), "a training seed twice");
  EXPECT_FALSE(std::filesystem::exists(unused / "train_seed_0"));
}

// Pairing with training seeds: a learned arm's attempt (t, s) meets the baseline's attempt of seed s.
TEST(Summarise, PairsLearnedTrainingSeedsWithTheBaselineOfTheSameCourseSeed) {
  std::vector<ex::AttemptRecord> attempts;
  auto add = [&](const std::string& arm, std::int64_t t, std::uint64_t s, bool ok, int collisions) {
    ex::AttemptRecord a;
    a.arm = arm;
    a.method = arm == "base" ? "goal-only" : "learned";
    a.train_seed = t;
    a.course_seed = s;
    a.result.success = ok;
    a.result.collisions = collisions;
    a.result.waypoints_total = 5;
    a.result.waypoints_reached = ok ? 5 : 1;
    a.result.time_s = ok ? 100 : 50;
    a.result.path_length_m = ok ? 70 : 10;
    attempts.push_back(a);
  };
  // Course seeds 0..3; the baseline succeeds on seed 3 only.
  for (std::uint64_t s = 0; s < 4; ++s) add("base", -1, s, s == 3, 1);
  // Learned, training seed 0: succeeds on 0, 1, 2, fails 3; training seed 1: succeeds on 0, 1, 2, 3.
  for (std::uint64_t s = 0; s < 4; ++s) add("learned", 0, s, s != 3, 0);
  for (std::uint64_t s = 0; s < 4; ++s) add("learned", 1, s, true, s == 0 ? 2 : 0);
  const std::vector<ex::Arm> arms{ex::standard_arm("learned"), {"base", "goal-only", std::nullopt}};
  const auto sums = ex::summarise(arms, attempts, "learned", 1000, 0);
  ASSERT_EQ(sums.size(), 2u);
  const auto& learned = sums[0];
  EXPECT_EQ(learned.attempts, 8);
  EXPECT_EQ(learned.successes, 7);
  EXPECT_DOUBLE_EQ(learned.collisions_mean, 2.0 / 8);
  EXPECT_TRUE(std::isnan(learned.mcnemar_p));  // the reference
  EXPECT_DOUBLE_EQ(learned.success_time_mean_s, 100.0);
  EXPECT_DOUBLE_EQ(learned.time_mean_s, (7 * 100.0 + 50) / 8);
  EXPECT_DOUBLE_EQ(learned.waypoints_mean, (7 * 5.0 + 1) / 8);
  const auto& base = sums[1];
  EXPECT_EQ(base.attempts, 4);
  EXPECT_EQ(base.successes, 1);
  // Pairs (t, s): 8. Base only: (t0, s3) -> 1. Learned only: (t0, s0..2), (t1, s0..2) -> 6. Both: (t1, s3).
  // McNemar: b = 1, c = 6, n = 7: p = 2 (1 + 7) / 128 = 0.125.
  EXPECT_EQ(base.pairs, 8);
  EXPECT_EQ(base.paired.only_a, 1);
  EXPECT_EQ(base.paired.only_b, 6);
  EXPECT_EQ(base.paired.both, 1);
  EXPECT_EQ(base.paired.neither, 0);
  EXPECT_DOUBLE_EQ(base.mcnemar_p, 0.125);
  EXPECT_DOUBLE_EQ(base.success_time_mean_s, 100.0);
  EXPECT_DOUBLE_EQ(base.collisions_interval.lower, 1.0);  // every attempt had one collision
  EXPECT_DOUBLE_EQ(base.collisions_interval.upper, 1.0);
}

// evaluation.md and evaluation.json of summarised attempts, as evaluate writes them.
std::pair<std::string, nlohmann::json> written(const std::vector<ex::AttemptRecord>& attempts,
                                               const std::vector<ex::ArmSummary>& sums, const std::vector<ex::Arm>& arms,
                                               const std::string& reference) {
  ex::EvaluationResult result;
  result.reference = reference;
  result.attempts = attempts;
  result.arms = sums;
  ex::EvaluationRequest request;
  request.arms = arms;
  return {result.to_markdown(request), nlohmann::json::parse(result.to_json(request))};
}

// n attempts of a standard arm (arm = method) on a five-waypoint course, everything else default.
std::vector<ex::AttemptRecord> blank_attempts(const std::string& arm, int n) {
  std::vector<ex::AttemptRecord> attempts(static_cast<std::size_t>(n));
  for (auto& a : attempts) {
    a.arm = arm;
    a.method = arm;
    a.result.waypoints_total = 5;
  }
  return attempts;
}

// The shadow oracle pooled over an arm's attempts: contacts pooled, the other two medians over attempts;
// an arm without a shadow log (a baseline) has none and no row in evaluation.md.
TEST(Summarise, PoolsTheShadowOracleOverAnArmsAttempts) {
  std::vector<ex::AttemptRecord> attempts = blank_attempts("learned", 3);
  attempts[0].result.collisions = 2;
  attempts[0].result.contact_favourite_tau = {0.1, 0.3};
  attempts[0].result.contact_favourite_oracle_tau = {1.0, 2.0};
  attempts[0].result.oracle_rank_correlation = 0.4;
  attempts[0].result.oracle_favourite_tau = 0.10;
  attempts[1].result.collisions = 2;  // one of them without shadow records before it
  attempts[1].result.contact_favourite_tau = {0.2};
  attempts[1].result.contact_favourite_oracle_tau = {0.5};
  attempts[1].result.oracle_rank_correlation = 0.6;
  attempts[1].result.oracle_favourite_tau = 0.20;
  attempts[2].result.oracle_rank_correlation = 0.9;  // no contact
  attempts[2].result.oracle_favourite_tau = 0.15;
  ex::AttemptRecord base;
  base.arm = "goal-only";
  base.method = "goal-only";
  base.result.collisions = 5;
  attempts.push_back(base);
  const std::vector<ex::Arm> arms{ex::standard_arm("learned"), ex::standard_arm("goal-only")};
  const auto sums = ex::summarise(arms, attempts, "learned", 100, 0);
  EXPECT_EQ(sums[0].shadow_contacts, 3);
  EXPECT_DOUBLE_EQ(sums[0].contact_favourite_tau_median, 0.2);         // 0.1 0.2 0.3
  EXPECT_DOUBLE_EQ(sums[0].contact_favourite_oracle_tau_median, 1.0);  // 0.5 1.0 2.0
  EXPECT_DOUBLE_EQ(sums[0].rank_correlation_median, 0.6);              // 0.4 0.6 0.9
  EXPECT_DOUBLE_EQ(sums[0].favourite_tau_median, 0.15);                // 0.10 0.15 0.20
  EXPECT_EQ(sums[1].shadow_contacts, 0);
  EXPECT_TRUE(std::isnan(sums[1].rank_correlation_median));
  EXPECT_TRUE(std::isnan(sums[1].contact_favourite_tau_median));
  const auto [md, j] = written(attempts, sums, arms, "learned");
  EXPECT_CONTAINS(md, "## Shadow oracle");
  EXPECT_CONTAINS(md, "| learned | 4 (3) | 0.20 | 1.00 | 0.60 | 0.150 |");
  EXPECT_EQ(md.find("| goal-only | 5"), std::string::npos);
  EXPECT_EQ(j["arms"][0]["shadow"]["contacts"], 3);
  EXPECT_TRUE(j["arms"][1]["shadow"]["rank_correlation_median"].is_null());
}

// What the camera showed of the touched obstacles (CourseResult::contact_obstacles and
// contact_last_drawn_s) pooled over an arm's attempts, by hand: within the history's 1.5 s (the
// boundary included), only earlier, never, no obstacle found; an arm without records has no row.
TEST(Summarise, CountsWhatTheCameraShowedOfTheTouchedObstacles) {
  std::vector<ex::AttemptRecord> attempts = blank_attempts("oracle", 2);
  attempts[0].result.collisions = 3;
  attempts[0].result.collision_times_s = {10, 20, 30};
  attempts[0].result.contact_obstacles = {4, 4, -1};
  attempts[0].result.contact_last_drawn_s = {0.0, 1.5, -1};
  attempts[1].result.collisions = 2;
  attempts[1].result.collision_times_s = {5, 6};
  attempts[1].result.contact_obstacles = {7, 2};
  attempts[1].result.contact_last_drawn_s = {1.6, -1};
  ex::AttemptRecord base;
  base.arm = "goal-only";
  base.method = "goal-only";
  base.result.collisions = 5;  // a result written before the records: counted as a collision only
  attempts.push_back(base);
  const std::vector<ex::Arm> arms{ex::standard_arm("oracle"), ex::standard_arm("goal-only")};
  const auto sums = ex::summarise(arms, attempts, "oracle", 100, 0);
  EXPECT_EQ(sums[0].contacts_recorded, 5);
  EXPECT_EQ(sums[0].contacts_shown_recently, 2);
  EXPECT_EQ(sums[0].contacts_shown_earlier, 1);
  EXPECT_EQ(sums[0].contacts_never_shown, 1);
  EXPECT_EQ(sums[0].contacts_unidentified, 1);
  EXPECT_EQ(sums[1].contacts_recorded, 0);
  const auto [md, j] = written(attempts, sums, arms, "oracle");
  EXPECT_CONTAINS(md, "## What the camera showed of the touched obstacles");
  EXPECT_CONTAINS(md, "| oracle | 5 | 2 | 1 | 1 | 1 |");
  EXPECT_EQ(md.find("| goal-only | 0 |"), std::string::npos);
  EXPECT_EQ(j["arms"][0]["contacts_shown"]["recently"], 2);
  EXPECT_EQ(j["arms"][1]["contacts_shown"]["recorded"], 0);
}

TEST(EvaluationParsing, Seeds) {
  EXPECT_EQ(ex::parse_seed_list("0-3", "--seeds"), (std::vector<std::uint64_t>{0, 1, 2, 3}));
  EXPECT_EQ(ex::parse_seed_list("0,1,2", "--seeds"), (std::vector<std::uint64_t>{0, 1, 2}));
  EXPECT_EQ(ex::parse_seed_list("5-6,9", "--seeds"), (std::vector<std::uint64_t>{5, 6, 9}));
  EXPECT_EQ(ex::parse_seed_list("7", "--seeds"), (std::vector<std::uint64_t>{7}));
  for (const char* bad : {"", "3-1", "a", "1,,2", "-1", "1,1", "1-2,2"}) {
    try {
      ex::parse_seed_list(bad, "--seeds");
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const mepnav::Error& e) {
      EXPECT_NE(std::string(e.what()).find("--seeds"), std::string::npos) << e.what();
    }
  }
}

TEST(EvaluationParsing, ArmsWithConfigOverrides) {
  mepnav::Config base;
  base.planner.samples = 64;
  const auto plain = ex::parse_arm("o2=oracle", base);
  EXPECT_EQ(plain.name, "o2");
  EXPECT_EQ(plain.method, "oracle");
  EXPECT_FALSE(plain.config.has_value());
  // Inline keys over the base: the base's other values stay.
  const auto n = ex::parse_arm("oracle-n256=oracle:planner.samples=256,reward.alpha=2", base);
  ASSERT_TRUE(n.config.has_value());
  EXPECT_EQ(n.config->planner.samples, 256);
  EXPECT_DOUBLE_EQ(n.config->reward.alpha, 2.0);
  EXPECT_EQ(n.config->label.horizon, base.label.horizon);
  // label.horizon is the planner's horizon too (4 s at dt 0.1).
  const auto h = ex::parse_arm("oracle-h40=oracle:label.horizon=40", base);
  ASSERT_TRUE(h.config.has_value());
  EXPECT_EQ(h.config->label.horizon, 40);
  EXPECT_EQ(h.config->planner.samples, 64);
  // From a file.
  mepnav::test::TempDir tmp;
  {
    std::ofstream f(tmp / "h.yaml");
    f << "planner:\n  samples: 16\n";
  }
  const auto f = ex::parse_arm("g16=geometric:" + (tmp / "h.yaml").string(), base);
  ASSERT_TRUE(f.config.has_value());
  EXPECT_EQ(f.config->planner.samples, 16);
  // Errors name the flag, or the key.
  auto message = [&](const std::string& spec) {
    try {
      ex::parse_arm(spec, base);
    } catch (const mepnav::Error& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message("oracle").find("--arm"), std::string::npos);
  EXPECT_NE(message("x=teleport").find("teleport"), std::string::npos);
  EXPECT_NE(message("x=oracle:planner.nope=3").find("planner.nope"), std::string::npos);
  EXPECT_NE(message("x=oracle:planner.samples=-3").find("planner.samples"), std::string::npos);
  EXPECT_NE(message("x=oracle:" + (tmp / "missing.yaml").string()).find("missing.yaml"), std::string::npos);
  EXPECT_THROW(ex::standard_arm("teleport"), mepnav::Error);
}

TEST(EvaluationParsing, BadRequests) {
  const auto world = mepnav::sim::World::parse(kBlockedWorld, "blocked.yaml");
  mepnav::test::TempDir tmp;
  auto r = blocked_request(1);
  r.arms.push_back(ex::standard_arm("learned"));  // neither weights nor training seeds
  EXPECT_THROW(ex::evaluate(world, r, tmp.path()), mepnav::Error);
  r = blocked_request(1);
  r.arms.push_back(ex::standard_arm("goal-only"));  // twice
  EXPECT_THROW(ex::evaluate(world, r, tmp.path()), mepnav::Error);
  r = blocked_request(1);
  r.course_seeds.clear();
  EXPECT_THROW(ex::evaluate(world, r, tmp.path()), mepnav::Error);
  r = blocked_request(1);
  r.reference = "learned";
  EXPECT_THROW(ex::evaluate(world, r, tmp.path()), mepnav::Error);
}

TEST(FirstObstacle, GrasslandsFirstShrub) {
  // The grassland course's first leg runs from (0, 0) to (-3.6, 15.4); the shrub at (-1.6, 7.0),
  // r 0.7, lies on it: projection (-1.6 * -3.6 + 7 * 15.4) / |(-3.6, 15.4)| = 113.56 / 15.815 = 7.181 m,
  // far edge 7.881 m.
  const auto world = mepnav::sim::World::load((mepnav::test::source_dir() / "worlds/grassland.yaml").string());
  const auto f = ex::first_obstacle(world, 0.5);
  ASSERT_GE(f.index, 0);
  EXPECT_NEAR(world.obstacles()[std::size_t(f.index)].center.x(), -1.6, 1e-9);
  EXPECT_NEAR(f.along_m, 7.881, 1e-3);
  EXPECT_NEAR(ex::first_leg_progress(world, {{0, 0}, {-1.6, 7.0}, {5, 1}}), 7.181, 1e-3);
}

TEST(EvaluateCli, TwoSeedsAndAnError) {
  mepnav::test::TempDir tmp;
  const std::string exe = (mepnav::test::tools_dir() / "mepnav-sim").string();
  const std::string world = (mepnav::test::source_dir() / "worlds/tiny.yaml").string();
  std::string out;
  ASSERT_EQ(mepnav::test::run_command(exe + " evaluate --world " + world + " --arms goal-only --seeds 0-1 --time-limit 15" +
                                          " --threads 2 --out " + (tmp / "e").string(),
                                      &out),
            0)
      << out;
  EXPECT_NE(out.find("\"attempts\":2"), std::string::npos) << out;
  const auto j = nlohmann::json::parse(read(tmp / "e/evaluation.json"));
  EXPECT_EQ(j["attempts"].size(), 2u);
  EXPECT_EQ(j["options"]["time_limit_s"], 15.0);
  EXPECT_TRUE(std::filesystem::exists(tmp / "e/evaluation.md"));
  EXPECT_NE(mepnav::test::run_command(exe + " evaluate --world " + world + " --arms oracle --seeds 3-1 --out " +
                                          (tmp / "f").string(),
                                      &out),
            0);
  EXPECT_NE(out.find("--seeds"), std::string::npos) << out;
}

}  // namespace
