#include <gtest/gtest.h>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "test_support.hpp"

namespace mepnav {
namespace {

std::string error_of(const std::string& yaml) {
  return test::error_of([&] { parse_config(yaml, "mepnav.yaml"); });
}

// A configuration recorded before a key existed (to_yaml of the defaults without that key's line,
// as an older results.json holds it) reads back as today's defaults.
void expect_recorded_without_reads_the_same(const std::string& line) {
  const std::string now = to_yaml(Config{});
  const auto at = now.find(line);
  ASSERT_NE(at, std::string::npos) << now;
  const std::string recorded_before_the_key = now.substr(0, at) + now.substr(at + line.size());
  EXPECT_EQ(to_yaml(parse_config(recorded_before_the_key)), now);
}

TEST(Config, DefaultsAreThePapers) {
  const Config c;
  EXPECT_DOUBLE_EQ(c.model.dt, 0.1);
  EXPECT_DOUBLE_EQ(c.model.v_max, 0.8);
  EXPECT_EQ(c.label.horizon, 20);
  EXPECT_EQ(c.label.history_frames, 2);
  EXPECT_EQ(c.planner.samples, 128);
  EXPECT_DOUBLE_EQ(c.planner.noise_std[0], 0.5);
  EXPECT_DOUBLE_EQ(c.planner.gamma, 50.0);
  EXPECT_EQ(c.planner.escape_samples, 0);  // all N drawn, as in the paper
  EXPECT_DOUBLE_EQ(c.reward.beta, 0.1);
  EXPECT_DOUBLE_EQ(c.reward.sigma, 10.0);
  EXPECT_TRUE(check(c).empty());
}

TEST(Config, ReadsKeysAndKeepsOtherDefaults) {
  const Config c = parse_config("label: {horizon: 30, error_norm: position}\nplanner:\n  noise_std: [0.2, 0.4]\n");
  EXPECT_EQ(c.label.horizon, 30);
  EXPECT_EQ(c.label.error_norm, ErrorNorm::kPosition);
  EXPECT_DOUBLE_EQ(c.planner.noise_std[1], 0.4);
  EXPECT_EQ(c.label.history_spacing, 10);
}

// A file over another base (the simulator commands' defaults): named keys replace, others stay.
TEST(Config, FileOverABaseReplacesOnlyTheKeysItNames) {
  Config base;
  base.label.horizon = 40;
  base.sim.counterfactual_sequences = 8;
  const Config c = parse_config("label:\n  history_spacing: 5\nsim: {counterfactual_sequences: 0}\n", "x.yaml", base);
  EXPECT_EQ(c.label.horizon, 40);
  EXPECT_EQ(c.label.history_spacing, 5);
  EXPECT_EQ(c.sim.counterfactual_sequences, 0);
  EXPECT_EQ(parse_config("", "empty.yaml", base).label.horizon, 40);
}

TEST(Config, EmptyFileGivesDefaults) { EXPECT_EQ(parse_config("").label.horizon, 20); }

TEST(Config, UnknownKeyNamesKeyAndLine) {
  EXPECT_EQ(error_of("label:\n  horizn: 3\n"), "mepnav.yaml:2:3: field 'label.horizn': unknown key");
}

TEST(Config, UnknownSection) {
  EXPECT_EQ(error_of("labels: {horizon: 3}\n"), "mepnav.yaml:1:1: field 'labels': unknown section");
}

TEST(Config, WrongType) {
  EXPECT_EQ(error_of("label:\n  horizon: abc\n"),
            "mepnav.yaml:2:12: field 'label.horizon': expected a finite number, got 'abc'");
  EXPECT_EQ(error_of("label:\n  horizon: 2.5\n"),
            "mepnav.yaml:2:12: field 'label.horizon': expected an integer, got '2.5'");
  EXPECT_EQ(error_of("label:\n  error_norm: l1\n"),
            "mepnav.yaml:2:15: field 'label.error_norm': expected one of pose, position, got 'l1'");
  EXPECT_EQ(error_of("model: 3\n"), "mepnav.yaml:1:8: field 'model': expected a mapping of keys to values");
}

TEST(Config, OutOfRange) {
  EXPECT_EQ(error_of("model:\n  v_max: -1\n"), "mepnav.yaml:2:10: field 'model.v_max': must be in [0.001, 100], got -1");
  EXPECT_EQ(error_of("sim:\n  counterfactual_smoothing: -0.1\n"),
            "mepnav.yaml:2:29: field 'sim.counterfactual_smoothing': must be in [0, 5], got -0.1");
  EXPECT_EQ(error_of("sim:\n  counterfactual_smoothing_points: 1\n"),
            "mepnav.yaml:2:36: field 'sim.counterfactual_smoothing_points': must be in [2, 65], got 1");
  EXPECT_EQ(error_of("navigator:\n  contact_radius: -1\n"),
            "mepnav.yaml:2:19: field 'navigator.contact_radius': must be in [0, 20], got -1");
  EXPECT_EQ(error_of("sim:\n  counterfactual_favourites: -2\n"),
            "mepnav.yaml:2:30: field 'sim.counterfactual_favourites': must be in [0, 4096], got -2");
  EXPECT_EQ(error_of("sim:\n  counterfactual_noise_std: [0.3, 0]\n"),
            "mepnav.yaml:2:29: field 'sim.counterfactual_noise_std': entries must both be 0 (the planner's noise_std) or "
            "both in (0, 1000] (got [0.3, 0])");
  EXPECT_EQ(error_of("sim:\n  collection_noise_std: [0, -0.5]\n"),
            "mepnav.yaml:2:25: field 'sim.collection_noise_std': entries must both be 0 (the planner's noise_std) or "
            "both in (0, 1000] (got [0, -0.5])");
  EXPECT_EQ(error_of("planner:\n  escape_samples: 128\n"),
            "mepnav.yaml:2:19: field 'planner.escape_samples': must be in [0, 127] (samples - 1: at least one sample "
            "stays random), got 128");
  // One horizon key (label.horizon); the planner key of earlier versions is refused with a pointer.
  EXPECT_EQ(error_of("label: {horizon: 10}\nplanner: {horizon: 20}\n"),
            "mepnav.yaml:2:11: field 'planner.horizon': unknown key: the horizon is label.horizon, one key for the "
            "labels, the network and the planner");
}

TEST(Config, SyntaxError) {
  EXPECT_NE(error_of("label: [1, 2\n").find("mepnav.yaml:"), std::string::npos);
  EXPECT_NE(error_of("label: [1, 2\n").find("YAML syntax error"), std::string::npos);
}

TEST(Config, MissingFile) {
  try {
    load_config("/nonexistent/mepnav.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "/nonexistent/mepnav.yaml: cannot open config file (missing or unreadable)");
  }
}

TEST(Config, YamlRoundTrip) {
  Config c;
  c.model.speed_gain = 0.93;
  c.label.command_interpolation = CommandInterpolation::kHold;
  c.network.head_hidden = {8, 4, 2};
  c.train.seed = 12345;
  c.reward.form = TraversabilityForm::kPaper;
  c.planner.allow_reverse = true;
  c.planner.escape_samples = 9;
  c.network.path_layers = {3, 1};
  c.network.path_heights = {0.0, 0.6, 0.1 + 0.2};  // 0.30000000000000004 survives the text
  c.network.path_offsets = {-0.35, 0.0, 0.35};
  const Config back = parse_config(to_yaml(c));
  EXPECT_EQ(to_yaml(back), to_yaml(c));
  EXPECT_DOUBLE_EQ(back.model.speed_gain, 0.93);
  EXPECT_EQ(back.label.command_interpolation, CommandInterpolation::kHold);
  EXPECT_EQ(back.network.head_hidden, (std::vector<int>{8, 4, 2}));
  EXPECT_EQ(back.train.seed, 12345u);
  EXPECT_TRUE(back.planner.allow_reverse);
  EXPECT_EQ(back.planner.escape_samples, 9);
  EXPECT_EQ(back.network.path_layers, (std::vector<int>{3, 1}));
  EXPECT_EQ(back.network.path_heights, (std::vector<double>{0.0, 0.6, 0.1 + 0.2}));
  EXPECT_EQ(back.network.path_offsets, (std::vector<double>{-0.35, 0.0, 0.35}));
}

TEST(Config, PathFeatureKeysAreChecked) {
  auto expect = [](const std::string& yaml, const std::string& field_and_message) {
    const std::string e = error_of(yaml);
    EXPECT_EQ(e.rfind("mepnav.yaml:2:", 0), 0u) << e;  // file and line of the key
    EXPECT_CONTAINS(e, field_and_message);
  };
  expect("network:\n  path_layers: [4]\n", "field 'network.path_layers': entries are conv layers 1..3, got 4");
  expect("network:\n  path_layers: [2, 2]\n", "field 'network.path_layers': conv layer 2 is listed twice");
  expect("network:\n  path_heights: []\n", "field 'network.path_heights': expected 1 to 8 heights");
  expect("network:\n  path_heights: [0, 20]\n", "field 'network.path_heights': entries must be in [-10, 10] m, got 20");
  expect("network:\n  path_heights: [0, abc]\n", "field 'network.path_heights': expected a finite number, got 'abc'");
  expect("network:\n  path_offsets: []\n", "field 'network.path_offsets': expected 1 to 8 offsets");
  expect("network:\n  path_offsets: [0, 6]\n", "field 'network.path_offsets': entries must be in [-5, 5] m, got 6");
  expect("network:\n  path_offsets: [-0.3, -0.2, -0.1, 0, 0.1, 0.2, 0.3, 0.4]\n  path_heights: [0, 0.3, 0.6]\n",
         "field 'network.path_offsets': at most 16 sampled points per step (offsets x heights)");
  EXPECT_EQ(parse_config("network:\n  path_layers: [2, 3]\n").network.path_layers, (std::vector<int>{2, 3}));
  // Without path features the weights file's network JSON is the one from before they existed.
  EXPECT_EQ(to_json(NetworkOptions{}).find("path_"), std::string::npos);
  NetworkOptions with;
  with.path_layers = {2};
  EXPECT_NE(to_json(with).find("\"path_heights\":[0.0,0.6],\"path_layers\":[2]"), std::string::npos) << to_json(with);
  // The centre line alone (path_offsets [0]) is the JSON from before path_offsets existed.
  EXPECT_EQ(to_json(with).find("path_offsets"), std::string::npos) << to_json(with);
  with.path_offsets = {-0.3, 0.3};
  EXPECT_NE(to_json(with).find("\"path_offsets\":[-0.3,0.3]"), std::string::npos) << to_json(with);
}

// network.fc1_weights (the planning path's storage of fc1.weight): a word, refused with its place
// when it is not one; never in a weights file's network JSON (the weights are float either way); and
// a configuration recorded before the key existed (an experiment's results.json, which --resume and
// --trained re-read with parse_config and write again with to_yaml) still reads as the same one.
TEST(Config, Fc1WeightsKey) {
  EXPECT_EQ(Config{}.network.fc1_weights, Fc1Weights::kFloat);
  EXPECT_EQ(parse_config("network:\n  fc1_weights: bf16\n").network.fc1_weights, Fc1Weights::kBf16);
  EXPECT_EQ(parse_config("network:\n  fc1_weights: float\n").network.fc1_weights, Fc1Weights::kFloat);
  EXPECT_EQ(error_of("network:\n  fc1_weights: fp16\n"),
            "mepnav.yaml:2:16: field 'network.fc1_weights': expected one of bf16, float, got 'fp16'");
  EXPECT_EQ(error_of("network:\n  fc1_weights: [bf16]\n"),
            "mepnav.yaml:2:16: field 'network.fc1_weights': expected one of bf16, float, got a list");
  NetworkOptions bf16;
  bf16.fc1_weights = Fc1Weights::kBf16;
  EXPECT_EQ(to_json(bf16), to_json(NetworkOptions{}));
  EXPECT_EQ(to_json(bf16).find("fc1"), std::string::npos) << to_json(bf16);

  expect_recorded_without_reads_the_same("  fc1_weights: float\n");
  Config c;
  const std::string now = to_yaml(c);
  c.network.fc1_weights = Fc1Weights::kBf16;
  EXPECT_NE(to_yaml(c), now);  // bf16 changes predictions: a recorded float run is another configuration
  EXPECT_EQ(to_yaml(parse_config(to_yaml(c))), to_yaml(c));
}

// sim.oracle_view (the view-limited oracle arm): a word, refused with its place when it is not one,
// and a configuration recorded before the key existed reads as the exact oracle's.
TEST(Config, OracleViewKey) {
  EXPECT_EQ(Config{}.sim.oracle_view, OracleView::kExact);
  EXPECT_EQ(parse_config("sim:\n  oracle_view: frames\n").sim.oracle_view, OracleView::kFrames);
  EXPECT_EQ(parse_config("sim:\n  oracle_view: seen\n").sim.oracle_view, OracleView::kSeen);
  EXPECT_EQ(error_of("sim:\n  oracle_view: camera\n"),
            "mepnav.yaml:2:16: field 'sim.oracle_view': expected one of exact, frames, seen, got 'camera'");
  expect_recorded_without_reads_the_same("  oracle_view: exact\n");
  Config c;
  c.sim.oracle_view = OracleView::kSeen;
  EXPECT_EQ(parse_config(to_yaml(c)).sim.oracle_view, OracleView::kSeen);
  EXPECT_EQ(to_string(OracleView::kFrames), "frames");
}

TEST(Config, NetworkTooSmallForConvolutions) {
  NetworkOptions o;
  o.image_rows = 8;
  const auto problems = check(o);
  ASSERT_FALSE(problems.empty());
  EXPECT_EQ(problems.front().first, "network.conv_kernels");
}

}  // namespace
}  // namespace mepnav
