// mepnav-export / nn::export_onnx: the ONNX graph is structurally what nn/onnx_export.hpp says (opset,
// inputs with a dynamic N, one LSTM op with its gates in ONNX's order i, o, f, c) and OpenCV's dnn
// module, an ONNX implementation independent of mepnav, predicts what mepnav predicts (max relative
// error <= 1e-5) for the default and the quick network.
//
// OpenCV 4.6 (Debian 12) cannot import the whole graph: its ONNX importer takes the LSTM's initial_h /
// initial_c only as constant initializers ("Blob initial_h not found in const blobs"), while here they
// are computed from the image. So the test cuts the exported graph at that edge, unchanged otherwise:
// part A (every node the image branch needs, up to init2's output [1, 2 hidden]) runs in cv::dnn; its
// output becomes a constant of part B (every other node: Slice, Shape, Expand, the action layers, the
// LSTM op, the head), which runs in cv::dnn too. If a later OpenCV imports the whole graph, the test
// runs it whole instead (and says so).
#include <gtest/gtest.h>
#include <onnx/onnx_pb.h>
#include <onnx/shape_inference/implementation.h>
#include <opencv2/dnn.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/nn/image_input.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/onnx_export.hpp"
#include "mepnav/experiment/experiment.hpp"
#include "test_support.hpp"

namespace {

using mepnav::nn::ModelErrorNet;

double max_relative_error(const std::vector<float>& ours, const std::vector<float>& ref) {
  double diff = 0, scale = 1e-12;
  for (std::size_t i = 0; i < ref.size(); ++i) {
    diff = std::max(diff, std::abs(double(ours[i]) - double(ref[i])));
    scale = std::max(scale, std::abs(double(ref[i])));
  }
  return diff / scale;
}

onnx::ModelProto parse(const std::string& bytes) {
  onnx::ModelProto m;
  EXPECT_TRUE(m.ParseFromString(bytes));
  return m;
}

std::string serialize(const onnx::ModelProto& m) {
  std::string s;
  m.SerializeToString(&s);
  return s;
}

// Keeps the nodes `keep` says, the initializers they read, and the given inputs / outputs.
using Outputs = std::vector<std::pair<std::string, std::vector<std::int64_t>>>;

onnx::ModelProto subgraph(const onnx::ModelProto& full, const std::vector<bool>& keep,
                          const std::set<std::string>& inputs, const Outputs& outputs) {
  onnx::ModelProto m = full;
  onnx::GraphProto* g = m.mutable_graph();
  g->clear_node();
  g->clear_initializer();
  g->clear_input();
  g->clear_output();
  std::set<std::string> used;
  for (int i = 0; i < full.graph().node_size(); ++i) {
    if (!keep[static_cast<std::size_t>(i)]) continue;
    *g->add_node() = full.graph().node(i);
    for (const auto& in : full.graph().node(i).input()) used.insert(in);
  }
  for (const auto& t : full.graph().initializer())
    if (used.count(t.name())) *g->add_initializer() = t;
  for (const auto& in : full.graph().input())
    if (inputs.count(in.name())) *g->add_input() = in;
  for (const auto& [name, dims] : outputs) {
    auto* out = g->add_output();
    out->set_name(name);
    auto* type = out->mutable_type()->mutable_tensor_type();
    type->set_elem_type(onnx::TensorProto::FLOAT);
    for (auto d : dims) type->mutable_shape()->add_dim()->set_dim_value(d);
  }
  return m;
}

// Part A of the cut described at the top: the nodes init2's output depends on.
std::vector<bool> image_branch_nodes(const onnx::ModelProto& full) {
  const int nodes = full.graph().node_size();
  std::vector<bool> in_a(static_cast<std::size_t>(nodes), false);
  std::set<std::string> needed{"init2"};
  for (int i = nodes - 1; i >= 0; --i) {
    const auto& n = full.graph().node(i);
    if (!std::any_of(n.output().begin(), n.output().end(), [&](const std::string& o) { return needed.count(o) > 0; }))
      continue;
    in_a[static_cast<std::size_t>(i)] = true;
    for (const auto& in : n.input()) needed.insert(in);
  }
  return in_a;
}

// Part B for N sequences: every node not in part A, init2's output a constant, N fixed.
std::string sequence_part(const onnx::ModelProto& full, const std::vector<bool>& in_a, const std::vector<float>& h0c0,
                          int N, const Outputs& outputs) {
  std::vector<bool> in_b(in_a.size());
  for (std::size_t i = 0; i < in_a.size(); ++i) in_b[i] = !in_a[i];
  onnx::ModelProto b = subgraph(full, in_b, {"actions"}, outputs);
  auto* h = b.mutable_graph()->add_initializer();
  h->set_name("init2");
  h->set_data_type(onnx::TensorProto::FLOAT);
  h->add_dims(1);
  h->add_dims(static_cast<std::int64_t>(h0c0.size()));
  h->set_raw_data(std::string(reinterpret_cast<const char*>(h0c0.data()), h0c0.size() * sizeof(float)));
  // cv::dnn works on fixed shapes: N is set for each run (the graph's dynamic N is checked separately).
  b.mutable_graph()->mutable_input(0)->mutable_type()->mutable_tensor_type()->mutable_shape()->mutable_dim(0)->set_dim_value(N);
  return serialize(b);
}

cv::Mat blob(const std::vector<int>& dims, const float* data) {
  cv::Mat m(static_cast<int>(dims.size()), dims.data(), CV_32F);
  std::copy(data, data + m.total(), m.ptr<float>());
  return m;
}

std::vector<float> values(const cv::Mat& m) { return std::vector<float>(m.ptr<float>(), m.ptr<float>() + m.total()); }

struct Fixture {
  explicit Fixture(const mepnav::Config& config, std::uint64_t seed)
      : net(mepnav::nn::NetworkShape::from_config(config)) {
    net.initialize(seed);
    const auto& n = config.network;
    std::mt19937_64 rng(seed);
    for (int f = 0; f < config.label.history_frames; ++f) {
      cv::Mat bgr(n.image_rows + 24, n.image_cols + 32, CV_8UC3);  // camera-sized: resized on the way in
      for (auto it = bgr.begin<cv::Vec3b>(); it != bgr.end<cv::Vec3b>(); ++it)
        *it = cv::Vec3b(rng() % 256, rng() % 256, rng() % 256);
      frames.push_back(bgr);
    }
    std::vector<std::vector<std::uint8_t>> chw(frames.size(), std::vector<std::uint8_t>(3 * n.image_rows * n.image_cols));
    std::vector<const std::uint8_t*> ptrs;
    for (std::size_t f = 0; f < frames.size(); ++f) {
      mepnav::nn::preprocess_frame(frames[f], n.image_rows, n.image_cols, chw[f].data());
      ptrs.push_back(chw[f].data());
    }
    image.resize(net.image_size());
    mepnav::nn::frames_to_input(ptrs.data(), static_cast<int>(ptrs.size()), n.image_rows, n.image_cols, image.data());
  }
  // mepnav's planning path (ModelErrorPredictor) on N random sequences; actions [N, H, 2] row-major.
  std::vector<float> mepnav_tau(int N, std::uint64_t seed, std::vector<float>& actions) {
    const int H = net.horizon();
    std::mt19937_64 rng(seed);
    auto uniform = [&](double lo, double hi) { return lo + (hi - lo) * double(rng() >> 11) / 9007199254740992.0; };
    Eigen::ArrayXXf v(N, H), w(N, H);
    actions.assign(static_cast<std::size_t>(N * H * 2), 0.f);
    for (int i = 0; i < N; ++i)
      for (int t = 0; t < H; ++t) {
        v(i, t) = static_cast<float>(uniform(0, 0.8));
        w(i, t) = static_cast<float>(uniform(-1, 1));
        actions[static_cast<std::size_t>((i * H + t) * 2)] = v(i, t);
        actions[static_cast<std::size_t>((i * H + t) * 2 + 1)] = w(i, t);
      }
    mepnav::nn::ModelErrorPredictor p(std::make_shared<const ModelErrorNet<float>>(net));
    p.set_image_history(frames);
    Eigen::ArrayXf tau;
    p.predict(v, w, tau);
    return std::vector<float>(tau.data(), tau.data() + tau.size());
  }
  ModelErrorNet<float> net;
  std::vector<cv::Mat> frames;
  std::vector<float> image;  // [1, C, rows, cols]
};

mepnav::Config quick_config() {
  mepnav::Config c;
  mepnav::experiment::apply_quick_config(c);
  return c;
}

class OnnxExport : public ::testing::TestWithParam<std::string> {
 protected:
  mepnav::Config config() const { return GetParam() == "quick" ? quick_config() : mepnav::Config{}; }
};

TEST_P(OnnxExport, GraphHasTheDocumentedInterfaceAndOneLstmInOnnxGateOrder) {
  const mepnav::Config c = config();
  Fixture fx(c, 3);
  onnx::ModelProto m = parse(mepnav::nn::onnx_model_bytes(fx.net));
  ASSERT_EQ(m.opset_import_size(), 1);
  EXPECT_GE(m.opset_import(0).version(), 13);
  const auto& g = m.graph();
  ASSERT_EQ(g.input_size(), 2);
  EXPECT_EQ(g.input(0).name(), "images");
  EXPECT_EQ(g.input(1).name(), "actions");
  const auto& a = g.input(1).type().tensor_type().shape();
  ASSERT_EQ(a.dim_size(), 3);
  EXPECT_EQ(a.dim(0).dim_param(), "N");
  EXPECT_EQ(a.dim(1).dim_value(), c.label.horizon);
  EXPECT_EQ(a.dim(2).dim_value(), 2);
  int lstms = 0;
  for (const auto& n : g.node()) lstms += n.op_type() == "LSTM";
  EXPECT_EQ(lstms, 1);

  // W's row blocks: ONNX i, o, f, c = PyTorch blocks 0, 3, 1, 2 (i, f, g, o).
  const auto* wih = fx.net.layout().find("lstm.weight_ih_l0");
  const int hidden = c.network.lstm_hidden, E = c.network.action_embedding;
  const onnx::TensorProto* W = nullptr;
  for (const auto& t : g.initializer()) if (t.name() == "lstm/W") W = &t;
  ASSERT_NE(W, nullptr);
  const float* ow = reinterpret_cast<const float*>(W->raw_data().data());
  const float* tw = fx.net.parameters().data() + wih->offset;
  const int from_torch[4] = {0, 3, 1, 2};
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < hidden * E; j += 7)
      ASSERT_EQ(ow[k * hidden * E + j], tw[from_torch[k] * hidden * E + j]) << "gate block " << k;

  // ONNX's shape inference carries the dynamic N through to the output.
  onnx::shape_inference::InferShapes(m);
  bool found = false;
  for (const auto& v : m.graph().value_info()) {
    if (v.name() != "lstm/Y") continue;
    found = true;
    const auto& s = v.type().tensor_type().shape();
    ASSERT_EQ(s.dim_size(), 4);
    EXPECT_EQ(s.dim(0).dim_value(), c.label.horizon);
    EXPECT_EQ(s.dim(1).dim_value(), 1);
    EXPECT_EQ(s.dim(2).dim_param(), "N");
    EXPECT_EQ(s.dim(3).dim_value(), hidden);
  }
  EXPECT_TRUE(found);
}

TEST_P(OnnxExport, OpenCvDnnPredictsWhatMepnavPredicts) {
  const mepnav::Config c = config();
  Fixture fx(c, 5);
  const std::string bytes = mepnav::nn::onnx_model_bytes(fx.net);
  const onnx::ModelProto full = parse(bytes);
  const int C = fx.net.input_channels(), rows = c.network.image_rows, cols = c.network.image_cols;
  const int H = c.label.horizon, hidden = c.network.lstm_hidden;
  const cv::Mat images = blob({1, C, rows, cols}, fx.image.data());

  bool whole = false;
  try {
    cv::dnn::Net net = cv::dnn::readNetFromONNX(bytes.data(), bytes.size());
    whole = true;
    for (int N : {1, 16, 37}) {
      std::vector<float> actions;
      const auto ref = fx.mepnav_tau(N, 11 + N, actions);
      net.setInput(images, "images");
      net.setInput(blob({N, H, 2}, actions.data()), "actions");
      const double err = max_relative_error(values(net.forward("tau")), ref);
      std::printf("%s network, whole graph in cv::dnn, N = %d: max relative error %.3g\n", GetParam().c_str(), N, err);
      EXPECT_LE(err, 1e-5);
    }
  } catch (const cv::Exception& e) {
    // OpenCV 4.6: exactly this, and nothing else, stops the whole graph.
    EXPECT_NE(std::string(e.what()).find("Blob initial_h not found in const blobs"), std::string::npos) << e.what();
  }
  if (whole) return;

  const std::vector<bool> in_a = image_branch_nodes(full);
  const std::string a_bytes = serialize(subgraph(full, in_a, {"images"}, {{"init2", {1, 2 * hidden}}}));
  cv::dnn::Net part_a = cv::dnn::readNetFromONNX(a_bytes.data(), a_bytes.size());
  part_a.setInput(images, "images");
  const std::vector<float> h0c0 = values(part_a.forward("init2"));
  ModelErrorNet<float>::Workspace ws;
  fx.net.encode_image(fx.image.data(), ws);
  const std::vector<float> ref_h0c0(ws.h0c0.data(), ws.h0c0.data() + ws.h0c0.size());
  const double err_a = max_relative_error(h0c0, ref_h0c0);
  std::printf("%s network, image branch (part A) in cv::dnn: max relative error of (h0, c0) %.3g\n",
              GetParam().c_str(), err_a);
  EXPECT_LE(err_a, 1e-5);

  for (int N : {1, 16, 37}) {
    const std::string b_bytes = sequence_part(full, in_a, h0c0, N, {{"tau", {N}}});
    cv::dnn::Net part_b = cv::dnn::readNetFromONNX(b_bytes.data(), b_bytes.size());
    std::vector<float> actions;
    const auto ref = fx.mepnav_tau(N, 11 + N, actions);
    part_b.setInput(blob({N, H, 2}, actions.data()), "actions");
    const std::vector<float> tau = values(part_b.forward("tau"));
    ASSERT_EQ(tau.size(), ref.size());
    const double err = max_relative_error(tau, ref);
    float lo = *std::min_element(ref.begin(), ref.end()), hi = *std::max_element(ref.begin(), ref.end());
    std::printf("%s network, parts A + B in cv::dnn, N = %d: max relative error %.3g (tau~ in [%.4g, %.4g])\n",
                GetParam().c_str(), N, err, lo, hi);
    EXPECT_LE(err, 1e-5);
    if (N > 1) EXPECT_GT(hi - lo, 1e-4f) << "sequences must differ for the check to mean anything";
  }
}

INSTANTIATE_TEST_SUITE_P(Networks, OnnxExport, ::testing::Values("default", "quick"));

// network.output per_step (SPEC-SHARED S2): the head on each LSTM output h_t, tau~ = max_t. The reference
// is mepnav's own LSTM outputs (the planning path's head_in) through the head layers written out here.
TEST(OnnxExportPerStep, OpenCvDnnPredictsTheHeadOnEveryLstmOutput) {
  const mepnav::Config c = quick_config();
  Fixture fx(c, 9);
  const auto& n = c.network;
  const int H = c.label.horizon, hidden = n.lstm_hidden;
  mepnav::nn::SafetensorsFile tensors;
  mepnav::nn::add_parameters(fx.net, tensors);
  auto& head1 = tensors.tensors.at("head1.weight");
  head1.shape = {n.head_hidden[0], hidden};
  head1.data.resize(static_cast<std::size_t>(n.head_hidden[0] * hidden));
  std::mt19937_64 rng(4);
  const double bound = std::sqrt(6.0 / hidden);
  for (float& w : head1.data) w = static_cast<float>(bound * (2.0 * double(rng() >> 11) / 9007199254740992.0 - 1.0));

  mepnav::nn::OnnxExportOptions options;
  options.per_step = true;
  const onnx::ModelProto full = parse(mepnav::nn::onnx_model_bytes(fx.net.shape(), tensors, "per_step", options));
  ASSERT_EQ(full.graph().output_size(), 2);
  EXPECT_EQ(full.graph().output(1).name(), "steps");
  const std::vector<bool> in_a = image_branch_nodes(full);
  const std::string a_bytes = serialize(subgraph(full, in_a, {"images"}, {{"init2", {1, 2 * hidden}}}));
  cv::dnn::Net part_a = cv::dnn::readNetFromONNX(a_bytes.data(), a_bytes.size());
  part_a.setInput(blob({1, fx.net.input_channels(), n.image_rows, n.image_cols}, fx.image.data()), "images");
  const std::vector<float> h0c0 = values(part_a.forward("init2"));

  const int N = 16;
  std::vector<float> actions;
  fx.mepnav_tau(N, 21, actions);  // fills actions; the paper head's tau is not used
  Eigen::ArrayXXf v(N, H), w(N, H);
  for (int i = 0; i < N; ++i)
    for (int t = 0; t < H; ++t) {
      v(i, t) = actions[static_cast<std::size_t>((i * H + t) * 2)];
      w(i, t) = actions[static_cast<std::size_t>((i * H + t) * 2 + 1)];
    }
  ModelErrorNet<float>::Workspace ws;
  fx.net.encode_image(fx.image.data(), ws);
  std::vector<float> unused(N);
  fx.net.predict_sequences(v, w, ws, unused.data());
  std::vector<float> ref_steps(static_cast<std::size_t>(N * H)), ref_tau(N, -1e30f);
  const int layers = static_cast<int>(n.head_hidden.size()) + 1;
  for (int j = 0; j < N; ++j)
    for (int t = 0; t < H; ++t) {
      std::vector<double> z(static_cast<std::size_t>(hidden));
      for (int k = 0; k < hidden; ++k) z[static_cast<std::size_t>(k)] = ws.head_in(t * hidden + k, j);
      for (int l = 1; l <= layers; ++l) {
        const auto& W = tensors.tensors.at("head" + std::to_string(l) + ".weight");
        const auto& b = tensors.tensors.at("head" + std::to_string(l) + ".bias");
        std::vector<double> y(static_cast<std::size_t>(W.shape[0]));
        for (std::size_t o = 0; o < y.size(); ++o) {
          double acc = b.data[o];
          for (std::size_t i = 0; i < z.size(); ++i) acc += double(W.data[o * z.size() + i]) * z[i];
          y[o] = (l < layers && acc < 0) ? acc * n.leaky_slope : acc;
        }
        z = y;
      }
      ref_steps[static_cast<std::size_t>(j * H + t)] = static_cast<float>(z[0]);
      ref_tau[static_cast<std::size_t>(j)] = std::max(ref_tau[static_cast<std::size_t>(j)], static_cast<float>(z[0]));
    }

  const std::string b_bytes = sequence_part(full, in_a, h0c0, N, {{"tau", {N}}, {"steps", {N, H}}});
  cv::dnn::Net part_b = cv::dnn::readNetFromONNX(b_bytes.data(), b_bytes.size());
  part_b.setInput(blob({N, H, 2}, actions.data()), "actions");
  std::vector<cv::Mat> outs;
  part_b.forward(outs, std::vector<cv::String>{"tau", "steps"});
  ASSERT_EQ(outs.size(), 2u);
  const double err_tau = max_relative_error(values(outs[0]), ref_tau);
  const double err_steps = max_relative_error(values(outs[1]), ref_steps);
  std::printf("per_step quick network, parts A + B in cv::dnn, N = %d: max relative error tau~ %.3g, e~_t %.3g\n", N,
              err_tau, err_steps);
  EXPECT_LE(err_tau, 1e-5);
  EXPECT_LE(err_steps, 1e-5);
  // the steps differ along the horizon, so the max is a real choice
  EXPECT_GT(std::abs(ref_steps[0] - ref_steps[H - 1]), 1e-4f);

  // paper-shaped tensors for a per_step export: one line naming the tensor
  mepnav::nn::SafetensorsFile paper;
  mepnav::nn::add_parameters(fx.net, paper);
  try {
    mepnav::nn::onnx_model_bytes(fx.net.shape(), paper, "paper.safetensors", options);
    ADD_FAILURE() << "expected an error";
  } catch (const mepnav::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("paper.safetensors"), std::string::npos) << what;
    EXPECT_NE(what.find("head1.weight"), std::string::npos) << what;
    EXPECT_NE(what.find("per_step"), std::string::npos) << what;
  }
}

TEST(OnnxExportPathFeatures, IsRefusedNamingTheOption) {
  // The path features sample the conv maps along each path; the exported graph has no such step, so
  // export says so instead of writing a graph that would predict something else.
  mepnav::Config c;
  c.network.path_layers = {2, 3};
  const mepnav::nn::ModelErrorNet<float> net(mepnav::nn::NetworkShape::from_config(c));
  const std::string e = mepnav::test::error_of([&] { (void)mepnav::nn::onnx_model_bytes(net); });
  EXPECT_CONTAINS(e, "field 'network.path_layers'");
  EXPECT_CONTAINS(e, "the path features (sampling the conv maps along each path) are not exported");
}

TEST(OnnxExportCli, WritesAFileAndRejectsWeightsThatDoNotFit) {
  mepnav::test::TempDir dir;
  const mepnav::Config quick = quick_config();
  ModelErrorNet<float> net(mepnav::nn::NetworkShape::from_config(quick));
  net.initialize(1);
  mepnav::nn::save_weights(net, (dir / "quick.safetensors").string());
  {
    std::ofstream cfg(dir / "quick.yaml");
    cfg << "network: {image_rows: 48, image_cols: 64, conv_channels: [8, 16, 16], image_fc: 64, image_embedding: 32,"
           " init_hidden: 32, lstm_hidden: 32, head_hidden: [32, 16]}\n";
  }
  const std::string tool = (mepnav::test::tools_dir() / "mepnav-export").string();
  std::string out;
  ASSERT_EQ(mepnav::test::run_command(tool + " --weights " + (dir / "quick.safetensors").string() + " --onnx " +
                                          (dir / "quick.onnx").string() + " --config " + (dir / "quick.yaml").string(),
                                      &out), 0) << out;
  const std::string bytes = [&] {
    std::ifstream in(dir / "quick.onnx", std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }();
  EXPECT_EQ(bytes, mepnav::nn::onnx_model_bytes(net));

  // The quick network's weights with the default configuration: one line naming the file and the key.
  EXPECT_EQ(mepnav::test::run_command(tool + " --weights " + (dir / "quick.safetensors").string() + " --onnx " +
                                          (dir / "bad.onnx").string(), &out), 1);
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
  EXPECT_NE(out.find("quick.safetensors"), std::string::npos) << out;
  EXPECT_NE(out.find("network."), std::string::npos) << out;
  EXPECT_FALSE(std::filesystem::exists(dir / "bad.onnx"));
  // The same without mepnav's metadata (as PyTorch writes it): the shape check names the tensor.
  mepnav::nn::SafetensorsFile plain;
  mepnav::nn::add_parameters(net, plain);
  mepnav::nn::write_safetensors((dir / "plain.safetensors").string(), plain);
  EXPECT_EQ(mepnav::test::run_command(tool + " --weights " + (dir / "plain.safetensors").string() + " --onnx " +
                                          (dir / "bad.onnx").string(), &out), 1);
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
  EXPECT_NE(out.find("plain.safetensors"), std::string::npos) << out;
  EXPECT_NE(out.find("conv1.weight"), std::string::npos) << out;
}

}  // namespace
