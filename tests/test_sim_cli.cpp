// mepnav-sim end to end: run -> a run log that mepnav-label accepts; render; map; errors.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "test_support.hpp"

namespace {

using mepnav::test::run_command;
using mepnav::test::source_dir;
using mepnav::test::TempDir;
using mepnav::test::tools_dir;

std::string sim() { return (tools_dir() / "mepnav-sim").string(); }
std::string world(const char* name) { return (source_dir() / "worlds" / (std::string(name) + ".yaml")).string(); }

/// The last line of output that parses as a JSON object (stdout's summary; stderr has progress).
nlohmann::json last_json(const std::string& output) {
  std::istringstream in(output);
  nlohmann::json found;
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] != '{') continue;
    try {
      found = nlohmann::json::parse(line);
    } catch (...) {
    }
  }
  return found;
}

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(SimCli, ExploreRunIsARunLogThatMepnavLabelAccepts) {
  const auto label = tools_dir() / "mepnav-label";
  if (!std::filesystem::exists(label)) GTEST_SKIP() << "mepnav-label is not built (" << label << ")";
  TempDir dir;
  std::string out;
  ASSERT_EQ(run_command(sim() + " run --world " + world("tiny") + " --driver explore --region train --minutes 0.5 --seed 3 --out " +
                            (dir / "run").string(),
                        &out),
            0)
      << out;
  const auto summary = last_json(out);
  ASSERT_TRUE(summary.is_object()) << out;
  for (const char* key : {"minutes", "goals_reached", "collisions", "resets"}) EXPECT_TRUE(summary.contains(key)) << key;
  EXPECT_NEAR(summary["minutes"].get<double>(), 0.5, 0.02);
  for (const char* f : {"odometry.csv", "commands.csv", "images.csv", "run.yaml"})
    EXPECT_TRUE(std::filesystem::exists(dir / "run" / f)) << f;
  // No temporary directory is left behind.
  int entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) { (void)e; ++entries; }
  EXPECT_EQ(entries, 1);
  const std::string run_yaml = slurp(dir / "run" / "run.yaml");
  EXPECT_NE(run_yaml.find("seed: 3"), std::string::npos);
  EXPECT_NE(run_yaml.find("tiny.yaml"), std::string::npos);

  ASSERT_EQ(run_command(label.string() + " --log " + (dir / "run").string() + " --out " + (dir / "ds").string(), &out), 0) << out;
  const auto labels = nlohmann::json::parse(slurp(dir / "ds" / "summary.json"));
  // 300 grid times; at most the first second (history) and last 2 s (horizon) of each segment drop.
  const int samples = labels["samples"].get<int>();
  const int resets = summary["resets"].get<int>();
  EXPECT_GE(samples, 300 - 30 * (resets + 1) - 15 * resets);
  EXPECT_LE(samples, 300);
  EXPECT_GT(labels["tau"]["max"].get<double>(), labels["tau"]["min"].get<double>());
}

TEST(SimCli, SameSeedSameRun) {
  TempDir dir;
  std::string a, b;
  const std::string args = " run --world " + world("tiny") + " --minutes 0.2 --seed 11 --out ";
  ASSERT_EQ(run_command(sim() + args + (dir / "a").string(), &a), 0) << a;
  ASSERT_EQ(run_command(sim() + args + (dir / "b").string(), &b), 0) << b;
  EXPECT_EQ(slurp(dir / "a" / "odometry.csv"), slurp(dir / "b" / "odometry.csv"));
  EXPECT_EQ(slurp(dir / "a" / "images" / "000050.png"), slurp(dir / "b" / "images" / "000050.png"));
  // Rerunning into an existing run replaces it.
  ASSERT_EQ(run_command(sim() + " run --world " + world("tiny") + " --minutes 0.1 --seed 12 --out " + (dir / "a").string(), &a), 0) << a;
  EXPECT_NE(slurp(dir / "a" / "odometry.csv"), slurp(dir / "b" / "odometry.csv"));
}

TEST(SimCli, NavigateWithoutWeightsDrivesToGoals) {
  TempDir dir;
  std::string out;
  ASSERT_EQ(run_command(sim() + " run --world " + world("tiny") + " --driver navigate --weights none --minutes 0.5 --seed 2 --out " +
                            (dir / "run").string(),
                        &out),
            0)
      << out;
  const auto summary = last_json(out);
  EXPECT_GE(summary["goals_given"].get<int>(), 1) << out;
  EXPECT_GE(summary["goals_reached"].get<int>(), 1) << out;
  EXPECT_EQ(summary["planner_stops"].get<int>(), 0) << out;
}

TEST(SimCli, RenderAndMap) {
  TempDir dir;
  std::string out;
  ASSERT_EQ(run_command(sim() + " render --world " + world("tiny") + " --pose 0,0,0.6 --out " + (dir / "f.png").string(), &out), 0) << out;
  const cv::Mat f = cv::imread((dir / "f.png").string());
  EXPECT_EQ(f.cols, 128);
  EXPECT_EQ(f.rows, 96);
  ASSERT_EQ(run_command(sim() + " map --world " + world("grassland") + " --scale 5 --out " + (dir / "m.png").string(), &out), 0) << out;
  const cv::Mat m = cv::imread((dir / "m.png").string());
  EXPECT_EQ(m.cols, 60 * 5 + 20);
  EXPECT_EQ(m.rows, 40 * 5 + 20);
}

TEST(SimCli, ErrorsAreOneLineNamingTheProblem) {
  TempDir dir;
  {
    std::ofstream bad(dir / "bad.yaml");
    bad << "bounds: [0, 0, 10, 10]\nstart: [1, 1, 0]\nobstacles:\n  - {type: lava, center: [5, 5], radius: 1}\n";
  }
  std::string out;
  EXPECT_EQ(run_command(sim() + " map --world " + (dir / "bad.yaml").string() + " --out " + (dir / "m.png").string(), &out), 1);
  EXPECT_NE(out.find("bad.yaml:4:12: field 'obstacles[0].type': unknown terrain type 'lava'"), std::string::npos) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
  EXPECT_EQ(run_command(sim() + " render --world " + world("tiny") + " --pose 1,2 --out " + (dir / "f.png").string(), &out), 1);
  EXPECT_NE(out.find("--pose"), std::string::npos) << out;
  EXPECT_EQ(run_command(sim() + " run --world " + world("tiny") + " --region north --minutes 0.1 --out " + (dir / "r").string(), &out), 1);
  EXPECT_NE(out.find("no such region"), std::string::npos) << out;
  EXPECT_FALSE(std::filesystem::exists(dir / "r"));
}

// An evaluate that trains one quick network (training seed 0) in tiny worlds copied into dir/worlds
// and drives one course seed for 2 s: the schedule flags' tests append theirs and --out.
std::string tiny_training_evaluate(const TempDir& dir) {
  std::filesystem::create_directories(dir / "worlds");
  std::filesystem::copy_file(world("tiny"), dir / "worlds" / "trees.yaml");
  std::filesystem::copy_file(world("tiny"), dir / "worlds" / "grassland.yaml");
  return sim() + " evaluate --world " + world("tiny") + " --quick --arms learned --train-seeds 0 --seeds 0" +
         " --time-limit 2 --worlds " + (dir / "worlds").string();
}

// --minutes-scale reaches every stage of the training schedule (the trainings' results.json
// record the minutes they ran), and a bad value is one line naming the flag.
TEST(SimCli, MinutesScaleScalesEveryStageOfTheTrainingSchedule) {
  TempDir dir;
  const std::string base = tiny_training_evaluate(dir);
  std::string out;
  EXPECT_EQ(run_command(base + " --minutes-scale 0 --out " + (dir / "bad").string(), &out), 1);
  EXPECT_NE(out.find("--minutes-scale"), std::string::npos) << out;
  EXPECT_NE(out.find("must be in (0, 1000]"), std::string::npos) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
  EXPECT_FALSE(std::filesystem::exists(dir / "bad"));
  ASSERT_EQ(run_command(base + " --minutes-scale 0.02 --out " + (dir / "ok").string(), &out), 0) << out;
  std::ifstream in(dir / "ok" / "train_seed_0" / "results.json");
  ASSERT_TRUE(in) << out;
  const auto r = nlohmann::json::parse(in);
  // The quick schedule: 1 min per pretraining iteration, 5 min exploring, 1.5 min per iteration.
  EXPECT_NEAR(r["options"]["pretrain_minutes"].get<double>(), 0.02, 1e-12);
  EXPECT_NEAR(r["options"]["explore_minutes"].get<double>(), 0.1, 1e-12);
  EXPECT_NEAR(r["options"]["iteration_minutes"].get<double>(), 0.03, 1e-12);
}

// --iterations and --iteration-minutes replace the grassland stage's shape (the minutes before
// --minutes-scale); bad values are one line naming the flag, and nothing is written.
TEST(SimCli, IterationsAndIterationMinutesReshapeTheGrasslandStage) {
  TempDir dir;
  const std::string base = tiny_training_evaluate(dir) + " --minutes-scale 0.02";
  std::string out;
  for (const std::string bad : {" --iterations 101", " --iterations -1", " --iteration-minutes 0", " --iteration-minutes -2"}) {
    EXPECT_EQ(run_command(base + bad + " --out " + (dir / "bad").string(), &out), 1) << bad;
    const std::string flag = bad.substr(1, bad.find(' ', 1) - 1);
    EXPECT_NE(out.find(flag), std::string::npos) << out;
    EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
    EXPECT_FALSE(std::filesystem::exists(dir / "bad")) << bad;
  }
  ASSERT_EQ(run_command(base + " --iterations 2 --iteration-minutes 2 --out " + (dir / "ok").string(), &out), 0) << out;
  std::ifstream in(dir / "ok" / "train_seed_0" / "results.json");
  ASSERT_TRUE(in) << out;
  const auto r = nlohmann::json::parse(in);
  EXPECT_EQ(r["options"]["iterations"].get<int>(), 2);
  EXPECT_NEAR(r["options"]["iteration_minutes"].get<double>(), 0.04, 1e-12);  // 2 min x 0.02
  EXPECT_NEAR(r["options"]["explore_minutes"].get<double>(), 0.1, 1e-12);     // the rest as the schedule has it
  ASSERT_TRUE(r["grassland"].is_array());
  EXPECT_EQ(r["grassland"].size(), 3u);  // exploring, then the two iterations
}

}  // namespace
