// safetensors: round trip, one test per kind of bad file (asserting the message), a hand-built
// "PyTorch-style" file without __metadata__ that loads into the network.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "mepnav/error.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/safetensors.hpp"
#include "nn_test_config.hpp"
#include "test_support.hpp"

namespace {

using namespace mepnav;
using namespace mepnav::nn;

void expect_parse_error(const std::string& bytes, const std::string& needle, const std::string& field = "") {
  try {
    parse_safetensors(bytes, "bad.safetensors");
    FAIL() << "no error, expected: " << needle;
  } catch (const Error& e) {
    EXPECT_NE(e.message().find(needle), std::string::npos) << e.what();
    EXPECT_EQ(e.where().file, "bad.safetensors");
    EXPECT_EQ(e.where().field, field) << e.what();
  }
}

TEST(Safetensors, RoundTrip) {
  SafetensorsFile f;
  f.tensors["b"] = {{2, 3}, {1, 2, 3, 4, 5, 6}};
  f.tensors["a"] = {{1}, {-0.5f}};
  f.tensors["empty"] = {{0, 4}, {}};
  f.metadata["k"] = "v";
  f.has_metadata = true;
  const std::string bytes = serialize_safetensors(f);
  // Header length is a multiple of 8 (data aligned), little-endian.
  std::uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(bytes[i]);
  EXPECT_EQ(n % 8, 0u);
  EXPECT_EQ(bytes.size(), 8 + n + 4 * 7);
  const auto g = parse_safetensors(bytes, "x");
  ASSERT_EQ(g.tensors.size(), 3u);
  EXPECT_EQ(g.tensors.at("b").shape, (std::vector<std::int64_t>{2, 3}));
  EXPECT_EQ(g.tensors.at("b").data, (std::vector<float>{1, 2, 3, 4, 5, 6}));
  EXPECT_EQ(g.tensors.at("a").data, (std::vector<float>{-0.5f}));
  EXPECT_TRUE(g.tensors.at("empty").data.empty());
  EXPECT_EQ(g.metadata.at("k"), "v");
  EXPECT_TRUE(g.has_metadata);
  // The header is plain safetensors JSON.
  const auto j = nlohmann::json::parse(bytes.substr(8, n));
  EXPECT_EQ(j["b"]["dtype"], "F32");
  EXPECT_EQ(j["b"]["data_offsets"][1].get<int>() - j["b"]["data_offsets"][0].get<int>(), 24);
}

TEST(Safetensors, TooShort) { expect_parse_error("abc", "fewer than the 8-byte header length"); }

TEST(Safetensors, HeaderLengthBeyondFile) {
  std::string bytes = test::safetensors_file_bytes("{}", "");
  bytes[0] = 100;
  expect_parse_error(bytes, "header length 100 exceeds the 2 bytes");
}

TEST(Safetensors, HeaderNotJson) { expect_parse_error(test::safetensors_file_bytes("{\"a\": ", ""), "header is not valid JSON"); }

TEST(Safetensors, HeaderNotObject) { expect_parse_error(test::safetensors_file_bytes("[1, 2]", ""), "not a JSON object"); }

TEST(Safetensors, UnsupportedDtype) {
  expect_parse_error(test::safetensors_file_bytes(R"({"w": {"dtype": "F16", "shape": [2], "data_offsets": [0, 4]}})", "abcd"),
                     "dtype 'F16' is not supported", "w");
}

TEST(Safetensors, MissingKey) {
  expect_parse_error(test::safetensors_file_bytes(R"({"w": {"dtype": "F32", "shape": [1]}})", "abcd"), "has no 'data_offsets'", "w");
}

TEST(Safetensors, BadShape) {
  expect_parse_error(test::safetensors_file_bytes(R"({"w": {"dtype": "F32", "shape": [-1], "data_offsets": [0, 4]}})", "abcd"),
                     "shape must be an array of non-negative integers", "w");
}

TEST(Safetensors, OffsetsOutOfRange) {
  expect_parse_error(test::safetensors_file_bytes(R"({"w": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}})", test::float_bytes({1})),
                     "run past the end of the data (4 bytes", "w");
}

TEST(Safetensors, OffsetsReversed) {
  expect_parse_error(test::safetensors_file_bytes(R"({"w": {"dtype": "F32", "shape": [0], "data_offsets": [4, 0]}})", test::float_bytes({1})),
                     "begin > end", "w");
}

TEST(Safetensors, SizeDisagreesWithShape) {
  expect_parse_error(test::safetensors_file_bytes(R"({"w": {"dtype": "F32", "shape": [3], "data_offsets": [0, 8]}})", test::float_bytes({1, 2})),
                     "span 8 bytes but shape [3] of F32 needs 12", "w");
}

TEST(Safetensors, OverlappingTensors) {
  expect_parse_error(test::safetensors_file_bytes(R"({"a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]},
                                 "b": {"dtype": "F32", "shape": [2], "data_offsets": [4, 12]}})",
                              test::float_bytes({1, 2, 3})),
                     "data overlaps tensor 'a'", "b");
}

TEST(Safetensors, MetadataValueNotString) {
  expect_parse_error(test::safetensors_file_bytes(R"({"__metadata__": {"epochs": 3}})", ""), "value must be a string", "__metadata__.epochs");
}

TEST(Safetensors, MissingFile) {
  try {
    read_safetensors("/nonexistent/w.safetensors");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "/nonexistent/w.safetensors: cannot open weights file");
  }
}

// A file as safetensors.torch.save_file(model.state_dict(), path) writes it: the same names, no
// __metadata__, tensors in whatever order, header not padded.
std::string pytorch_style_file(const ModelErrorNet<float>& net, const std::string& drop = "",
                               const std::string& add = "", const std::string& reshape = "") {
  nlohmann::json header = nlohmann::json::object();
  std::string data;
  const auto& entries = net.layout().entries();
  for (auto it = entries.rbegin(); it != entries.rend(); ++it) {  // reverse order on purpose
    if (it->name == drop) continue;
    auto shape = it->shape;
    if (it->name == reshape) shape = {static_cast<std::int64_t>(it->size)};
    const std::size_t begin = data.size();
    data.append(reinterpret_cast<const char*>(net.parameters().data() + it->offset), 4 * it->size);
    header[it->name] = {{"dtype", "F32"}, {"shape", shape}, {"data_offsets", {begin, data.size()}}};
  }
  if (!add.empty()) {
    const std::size_t begin = data.size();
    data += test::float_bytes({1});
    header[add] = {{"dtype", "F32"}, {"shape", {1}}, {"data_offsets", {begin, data.size()}}};
  }
  return test::safetensors_file_bytes(header.dump(), data);
}

void write(const std::filesystem::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary) << bytes;
}

TEST(Safetensors, PyTorchStyleFileWithoutMetadataLoads) {
  test::TempDir dir;
  const Config cfg = test::tiny_network_config();
  ModelErrorNet<float> src(NetworkShape::from_config(cfg));
  src.initialize(21);
  write(dir / "torch.safetensors", pytorch_style_file(src));
  ModelErrorNet<float> dst(NetworkShape::from_config(cfg));
  const auto meta = load_weights(dst, (dir / "torch.safetensors").string());
  EXPECT_TRUE(meta.empty());
  EXPECT_EQ(src.parameters(), dst.parameters());
  // and through the planner's factory
  EXPECT_NO_THROW(load_error_predictor((dir / "torch.safetensors").string(), cfg));
}

void expect_load_error(const std::filesystem::path& p, const Config& cfg, const std::string& needle,
                       const std::string& field) {
  ModelErrorNet<float> net(NetworkShape::from_config(cfg));
  try {
    load_weights(net, p.string());
    FAIL() << "no error, expected " << needle;
  } catch (const Error& e) {
    EXPECT_NE(e.message().find(needle), std::string::npos) << e.what();
    EXPECT_EQ(e.where().file, p.string());
    EXPECT_EQ(e.where().field, field);
  }
}

TEST(Safetensors, MissingTensor) {
  test::TempDir dir;
  const Config cfg = test::tiny_network_config();
  ModelErrorNet<float> src(NetworkShape::from_config(cfg));
  write(dir / "w.safetensors", pytorch_style_file(src, "lstm.bias_hh_l0"));
  expect_load_error(dir / "w.safetensors", cfg, "missing tensor (the configured network needs shape [12])",
                    "lstm.bias_hh_l0");
}

TEST(Safetensors, ExtraTensor) {
  test::TempDir dir;
  const Config cfg = test::tiny_network_config();
  ModelErrorNet<float> src(NetworkShape::from_config(cfg));
  write(dir / "w.safetensors", pytorch_style_file(src, "", "head4.weight"));
  expect_load_error(dir / "w.safetensors", cfg, "unexpected tensor", "head4.weight");
}

TEST(Safetensors, WrongShape) {
  test::TempDir dir;
  const Config cfg = test::tiny_network_config();
  ModelErrorNet<float> src(NetworkShape::from_config(cfg));
  write(dir / "w.safetensors", pytorch_style_file(src, "", "", "act1.weight"));
  expect_load_error(dir / "w.safetensors", cfg, "shape [10] does not match the configured network's [5, 2]",
                    "act1.weight");
}

TEST(Safetensors, PyTorchFileForAnotherHorizonIsExplained) {
  test::TempDir dir;
  Config cfg = test::tiny_network_config();
  ModelErrorNet<float> src(NetworkShape::from_config(cfg));
  write(dir / "w.safetensors", pytorch_style_file(src));
  cfg.label.horizon = 6;
  expect_load_error(dir / "w.safetensors", cfg, "label.horizon x network.lstm_hidden = 6 x 3", "head1.weight");
}

}  // namespace
