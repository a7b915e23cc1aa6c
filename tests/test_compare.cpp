// mepnav-sim compare / experiment::compare_attempts: two sets of evaluations paired by training
// group and course seed, against figures computed by hand; every bad input named.
#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mepnav/experiment/compare.hpp"
#include "test_support.hpp"

namespace {

using mepnav::experiment::compare_attempts;
using mepnav::experiment::CompareSide;
using mepnav::experiment::read_compare_side;
using mepnav::test::error_of;
using mepnav::test::TempDir;

struct Outcome {
  std::int64_t train_seed;
  int course_seed;
  bool success;
  int collisions;
};

nlohmann::json attempt(const std::string& arm, const Outcome& o) {
  return {{"arm", arm},
          {"train_seed", o.train_seed},
          {"course_seed", o.course_seed},
          {"result", {{"success", o.success}, {"collisions", o.collisions}, {"waypoints_reached", o.success ? 5 : 2},
                      {"waypoints_total", 5}}}};
}

void write_evaluation(const std::filesystem::path& dir, const std::vector<nlohmann::json>& attempts) {
  std::filesystem::create_directories(dir);
  nlohmann::json j{{"attempts", attempts}};
  std::ofstream(dir / "evaluation.json") << j.dump(1);
}

// A: one evaluation that trained two ensembles (first members 0 and 3), course seeds 0-3, and an
// oracle arm beside; B: two planner-only evaluations (given weights, train_seed -1), one per
// ensemble, the second with a fifth course seed that A lacks.
struct Fixture {
  TempDir dir;
  Fixture() {
    std::vector<nlohmann::json> a;
    const std::vector<Outcome> trained = {{0, 0, true, 0}, {0, 1, true, 1}, {0, 2, true, 2}, {0, 3, false, 3},
                                          {3, 0, true, 1}, {3, 1, true, 0}, {3, 2, false, 0}, {3, 3, false, 4}};
    for (const auto& o : trained) a.push_back(attempt("learned", o));
    a.push_back(attempt("oracle", {-1, 0, true, 0}));
    write_evaluation(dir / "trained", a);
    write_evaluation(dir / "ref0", {attempt("learned", {-1, 0, true, 2}), attempt("learned", {-1, 1, false, 2}),
                                    attempt("learned", {-1, 2, false, 2}), attempt("learned", {-1, 3, false, 2})});
    write_evaluation(dir / "ref1", {attempt("learned", {-1, 0, false, 1}), attempt("learned", {-1, 1, true, 1}),
                                    attempt("learned", {-1, 2, true, 1}), attempt("learned", {-1, 3, false, 1}),
                                    attempt("learned", {-1, 4, true, 5})});
  }
  CompareSide a() const { return {{(dir / "trained").string()}, "learned"}; }
  CompareSide b() const { return {{(dir / "ref0").string(), (dir / "ref1").string()}, "learned"}; }
};

TEST(Compare, PairsTrainingGroupsInOrderAndCourseSeeds) {
  Fixture f;
  const auto r = compare_attempts(read_compare_side(f.a()), read_compare_side(f.b()), 2000, 3);
  // Group 0 (ensemble 0 / ref0): A 1,1,1,0 against B 1,0,0,0 -> only A twice. Group 1 (ensemble 3 /
  // ref1): A 1,1,0,0 against B 0,1,1,0 -> only A at seed 0, only B at seed 2. McNemar on 3 / 1:
  // p = 2 (C(4,0) + C(4,1)) / 2^4 = 10 / 16 = 0.625.
  EXPECT_EQ(r.pairs, 8);
  EXPECT_EQ(r.paired.only_a, 3);
  EXPECT_EQ(r.paired.only_b, 1);
  EXPECT_EQ(r.paired.both, 2);     // seed 0 of group 0, seed 1 of group 1
  EXPECT_EQ(r.paired.neither, 2);  // seed 3 of both groups
  EXPECT_DOUBLE_EQ(r.mcnemar_p, 0.625);
  // Collision differences A - B: group 0: 0-2, 1-2, 2-2, 3-2 = -2, -1, 0, 1; group 1: 1-1, 0-1, 0-1,
  // 4-1 = 0, -1, -1, 3; mean (-2 + 1) / 8 = -0.125.
  EXPECT_DOUBLE_EQ(r.collisions_difference, -0.125);
  EXPECT_LE(r.collisions_difference_interval.lower, -0.125);
  EXPECT_GE(r.collisions_difference_interval.upper, -0.125);
  EXPECT_GE(r.collisions_difference_interval.lower, -2.0);  // inside the differences' range
  EXPECT_LE(r.collisions_difference_interval.upper, 3.0);
  // The sides over all their attempts: A 5/8, collisions 11 / 8; B 4/9 (seed 4 has no partner but
  // counts for B itself), collisions (8 + 4 + 5) / 9.
  EXPECT_EQ(r.a.successes, 5);
  EXPECT_EQ(r.a.attempts, 8);
  EXPECT_DOUBLE_EQ(r.a.collisions_mean, 11.0 / 8);
  EXPECT_EQ(r.b.successes, 4);
  EXPECT_EQ(r.b.attempts, 9);
  EXPECT_DOUBLE_EQ(r.b.collisions_mean, 17.0 / 9);
  EXPECT_EQ(r.unpaired_a, 0);
  EXPECT_EQ(r.unpaired_b, 1);
  // The oracle arm of A's file is another arm: not read.
  for (const auto& x : r.attempts_a) EXPECT_GE(x.train_seed, 0);
  // Swapping the sides swaps the discordant counts and negates the difference.
  const auto s = compare_attempts(read_compare_side(f.b()), read_compare_side(f.a()), 2000, 3);
  EXPECT_EQ(s.paired.only_a, 1);
  EXPECT_EQ(s.paired.only_b, 3);
  EXPECT_DOUBLE_EQ(s.collisions_difference, 0.125);
  EXPECT_EQ(s.unpaired_a, 1);
}

TEST(Compare, BadInputIsNamed) {
  Fixture f;
  CompareSide other = f.a();
  other.arm = "ns03";
  const std::string no_arm = error_of([&] { read_compare_side(other); });
  EXPECT_NE(no_arm.find("trained/evaluation.json"), std::string::npos) << no_arm;
  EXPECT_NE(no_arm.find("no attempt of arm 'ns03' (its arms: learned, oracle)"), std::string::npos) << no_arm;

  const std::string missing = error_of([&] { read_compare_side({{(f.dir / "nothing").string()}, "learned"}); });
  EXPECT_NE(missing.find("nothing/evaluation.json"), std::string::npos) << missing;
  EXPECT_NE(missing.find("cannot open"), std::string::npos) << missing;

  nlohmann::json bad = attempt("learned", {-1, 0, true, 0});
  bad["result"]["success"] = "yes";
  write_evaluation(f.dir / "bad", {attempt("learned", {-1, 1, true, 0}), bad});
  const std::string typed = error_of([&] { read_compare_side({{(f.dir / "bad").string()}, "learned"}); });
  EXPECT_NE(typed.find("attempts[1].result.success"), std::string::npos) << typed;

  write_evaluation(f.dir / "twice", {attempt("learned", {-1, 1, true, 0}), attempt("learned", {-1, 1, false, 0})});
  const std::string twice = error_of([&] { read_compare_side({{(f.dir / "twice").string()}, "learned"}); });
  EXPECT_NE(twice.find("attempts[1].course_seed"), std::string::npos) << twice;
  EXPECT_NE(twice.find("twice"), std::string::npos) << twice;
}

TEST(Compare, CommandPrintsAndWritesTheTable) {
  Fixture f;
  const std::string out = (f.dir / "cmp.md").string();
  std::string text;
  const int rc = mepnav::test::run_command((mepnav::test::tools_dir() / "mepnav-sim").string() + " compare " +
                                               (f.dir / "trained").string() + " " + (f.dir / "ref0").string() + "," +
                                               (f.dir / "ref1").string() + " --out " + out,
                                           &text);
  ASSERT_EQ(rc, 0) << text;
  EXPECT_NE(text.find("| A | 8 | 5/8 ["), std::string::npos) << text;
  EXPECT_NE(text.find("| B | 9 | 4/9 ["), std::string::npos) << text;
  EXPECT_NE(text.find("8 pairs; successes only A / only B 3 / 1"), std::string::npos) << text;
  EXPECT_NE(text.find("collisions A - B -0.12"), std::string::npos) << text;
  EXPECT_NE(text.find("0 attempt(s) of A, 1 of B"), std::string::npos) << text;
  std::ifstream written(out);
  const std::string file((std::istreambuf_iterator<char>(written)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find(file), std::string::npos);
  EXPECT_FALSE(file.empty());

  std::string err;
  EXPECT_NE(mepnav::test::run_command((mepnav::test::tools_dir() / "mepnav-sim").string() + " compare " +
                                          (f.dir / "trained").string() + " " + (f.dir / "ref0").string() + " --arm ns03",
                                      &err),
            0);
  EXPECT_NE(err.find("no attempt of arm 'ns03'"), std::string::npos) << err;
}

}  // namespace
