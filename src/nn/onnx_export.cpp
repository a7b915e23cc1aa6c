#include "mepnav/nn/onnx_export.hpp"

#include <onnx/checker.h>
#include <onnx/onnx_pb.h>

#include <cstdint>
#include <string>
#include <vector>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"

namespace mepnav::nn {

namespace {

// Builds the graph node by node; every name is unique and says which layer it belongs to.
class GraphBuilder {
 public:
  GraphBuilder(onnx::GraphProto* graph, const SafetensorsFile& params) : g_(graph), params_(params) {}

  // A parameter of the network as an initializer (PyTorch layout = ONNX layout, row-major).
  std::string parameter(const std::string& name) {
    const SafetensorsTensor& p = info(name);
    return tensor(name, p.shape, p.data);
  }
  std::string tensor(const std::string& name, const std::vector<std::int64_t>& shape, const std::vector<float>& values) {
    onnx::TensorProto* t = g_->add_initializer();
    t->set_name(name);
    t->set_data_type(onnx::TensorProto::FLOAT);
    for (auto d : shape) t->add_dims(d);
    // raw_data: little-endian floats (every platform mepnav builds for), compact for large tensors
    t->set_raw_data(std::string(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float)));
    return name;
  }
  std::string int64s(const std::string& name, const std::vector<std::int64_t>& values) {
    onnx::TensorProto* t = g_->add_initializer();
    t->set_name(name);
    t->set_data_type(onnx::TensorProto::INT64);
    t->add_dims(static_cast<std::int64_t>(values.size()));
    for (auto v : values) t->add_int64_data(v);
    return name;
  }
  onnx::NodeProto* node(const std::string& op, const std::vector<std::string>& inputs, const std::string& output) {
    onnx::NodeProto* n = g_->add_node();
    n->set_op_type(op);
    n->set_name(output);
    for (const auto& i : inputs) n->add_input(i);
    n->add_output(output);
    return n;
  }
  static void attribute(onnx::NodeProto* n, const std::string& name, std::int64_t v) {
    auto* a = n->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::INT);
    a->set_i(v);
  }
  static void attribute(onnx::NodeProto* n, const std::string& name, float v) {
    auto* a = n->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::FLOAT);
    a->set_f(v);
  }
  static void attribute(onnx::NodeProto* n, const std::string& name, const std::vector<std::int64_t>& v) {
    auto* a = n->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::INTS);
    for (auto x : v) a->add_ints(x);
  }
  static void attribute(onnx::NodeProto* n, const std::string& name, const std::string& v) {
    auto* a = n->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::STRING);
    a->set_s(v);
  }
  const SafetensorsTensor& info(const std::string& name) const {
    auto it = params_.tensors.find(name);
    if (it == params_.tensors.end()) throw Error("ONNX export: the network has no parameter '" + name + "'");
    return it->second;
  }
  // y = x W^T + b for a 2-D x (Gemm, transB = 1: W stays in PyTorch's [out, in] layout).
  std::string gemm(const std::string& x, const std::string& layer) {
    auto* n = node("Gemm", {x, parameter(layer + ".weight"), parameter(layer + ".bias")}, layer);
    attribute(n, "transB", std::int64_t{1});
    return layer;
  }
  // y = x (W diag(1 / input_scale))^T + b over the last axis of an N-D x (MatMul with the scaled W^T
  // stored, then Add). input_scale empty: no scaling.
  std::string linear_last_axis(const std::string& x, const std::string& layer, const std::vector<double>& input_scale = {}) {
    const SafetensorsTensor& w = info(layer + ".weight");
    const float* data = w.data.data();
    const std::int64_t out = w.shape[0], in = w.shape[1];
    std::vector<float> wt(static_cast<std::size_t>(in * out));
    for (std::int64_t o = 0; o < out; ++o)
      for (std::int64_t i = 0; i < in; ++i)
        wt[static_cast<std::size_t>(i * out + o)] =
            input_scale.empty() ? data[o * in + i]
                                : static_cast<float>(data[o * in + i] / input_scale[static_cast<std::size_t>(i)]);
    const std::string mm = node("MatMul", {x, tensor(layer + ".weight_t", {in, out}, wt)}, layer + "/matmul")->output(0);
    return node("Add", {mm, parameter(layer + ".bias")}, layer)->output(0);
  }
  std::string relu(const std::string& x) { return node("Relu", {x}, x + "/relu")->output(0); }
  std::string leaky(const std::string& x, float slope) {
    auto* n = node("LeakyRelu", {x}, x + "/leaky_relu");
    attribute(n, "alpha", slope);
    return n->output(0);
  }

 private:
  onnx::GraphProto* g_;
  const SafetensorsFile& params_;
};

void add_input(onnx::GraphProto* g, const std::string& name, const std::vector<std::int64_t>& dims,
               const std::string& dynamic_first = "") {
  auto* v = g->add_input();
  v->set_name(name);
  auto* t = v->mutable_type()->mutable_tensor_type();
  t->set_elem_type(onnx::TensorProto::FLOAT);
  for (std::size_t i = 0; i < dims.size(); ++i) {
    auto* d = t->mutable_shape()->add_dim();
    if (i == 0 && !dynamic_first.empty()) d->set_dim_param(dynamic_first);
    else d->set_dim_value(dims[i]);
  }
}

// PyTorch / mepnav gate blocks i, f, g, o -> ONNX's i, o, f, c: block k of the result is block
// kFromTorch[k] of the source.
constexpr int kFromTorch[4] = {0, 3, 1, 2};

std::vector<float> onnx_gate_order(const float* src, std::int64_t hidden, std::int64_t cols) {
  std::vector<float> out(static_cast<std::size_t>(4 * hidden * cols));
  for (int k = 0; k < 4; ++k)
    for (std::int64_t r = 0; r < hidden; ++r)
      for (std::int64_t c = 0; c < cols; ++c)
        out[static_cast<std::size_t>((k * hidden + r) * cols + c)] = src[(kFromTorch[k] * hidden + r) * cols + c];
  return out;
}

}  // namespace

std::string onnx_model_bytes(const ModelErrorNet<float>& net, const OnnxExportOptions& options) {
  if (options.per_step)
    throw Error("ONNX export: a ModelErrorNet has the paper's head; export a per_step network from its tensors");
  SafetensorsFile tensors;
  add_parameters(net, tensors);
  return onnx_model_bytes(net.shape(), tensors, "<network>", options);
}

std::string onnx_model_bytes(const NetworkShape& shape, const SafetensorsFile& tensors, const std::string& source,
                             const OnnxExportOptions& options) {
  // 13..17: Slice takes its axes as an input (>= 10), ReduceMax its axes as an attribute (< 18).
  if (options.opset < 13 || options.opset > 17)
    throw Error("ONNX export: opset " + std::to_string(options.opset) + " is not supported (13 to 17)");
  const NetworkOptions& n = shape.network;
  if (!n.path_layers.empty())
    throw Error(SourceLocation{source, 0, 0, "network.path_layers"},
                "ONNX export: the path features (sampling the conv maps along each path) are not exported");
  {
    // The tensors the network needs: ModelErrorNet's layout, with head1 per the head form.
    const ModelErrorNet<float> layout_only(shape);
    for (const auto& p : layout_only.layout().entries()) {
      std::vector<std::int64_t> want = p.shape;
      // head1's input width says the head form (S2): H x lstm_hidden (paper) or lstm_hidden (per_step),
      // whatever form the layout was built for.
      if (p.name == "head1.weight") want[1] = options.per_step ? n.lstm_hidden : shape.horizon * n.lstm_hidden;
      auto it = tensors.tensors.find(p.name);
      if (it == tensors.tensors.end())
        throw Error(SourceLocation{source, 0, 0, p.name}, "missing tensor (the configured network needs shape " +
                                                              shape_to_string(want) + ")");
      if (it->second.shape != want)
        throw Error(SourceLocation{source, 0, 0, p.name},
                    "shape " + shape_to_string(it->second.shape) + " but the configured network" +
                        (options.per_step ? " (network.output per_step)" : "") + " needs " + shape_to_string(want));
    }
    for (const auto& [name, t] : tensors.tensors)
      if (!layout_only.layout().find(name))
        throw Error(SourceLocation{source, 0, 0, name}, "unexpected tensor (not a parameter of the configured network)");
  }
  const std::int64_t H = shape.horizon, hidden = n.lstm_hidden, E = n.action_embedding;

  onnx::ModelProto model;
  model.set_ir_version(onnx::IR_VERSION);
  model.set_producer_name(options.producer);
  model.set_doc_string("mepnav model-error network tau~(I, u) (Polevoy et al. 2022, Fig. 3); docs/scaling.md");
  auto* opset = model.add_opset_import();
  opset->set_domain("");
  opset->set_version(options.opset);
  auto add_meta = [&](const std::string& k, const std::string& v) {
    auto* p = model.add_metadata_props();
    p->set_key(k);
    p->set_value(v);
  };
  for (const auto& [k, v] : weights_metadata(shape)) add_meta(k, v);
  add_meta("output", options.per_step ? "per_step" : "paper");

  onnx::GraphProto* g = model.mutable_graph();
  g->set_name("mepnav_model_error_net");
  add_input(g, "images", {1, 3 * shape.history_frames, n.image_rows, n.image_cols});
  add_input(g, "actions", {0, H, 2}, "N");
  GraphBuilder b(g, tensors);

  // ---- image branch: once per history ----
  std::string x = "images";
  for (std::size_t k = 0; k < n.conv_channels.size(); ++k) {
    const std::string layer = "conv" + std::to_string(k + 1);
    auto* c = b.node("Conv", {x, b.parameter(layer + ".weight"), b.parameter(layer + ".bias")}, layer);
    GraphBuilder::attribute(c, "kernel_shape", std::vector<std::int64_t>{n.conv_kernels[k], n.conv_kernels[k]});
    GraphBuilder::attribute(c, "strides", std::vector<std::int64_t>{n.conv_strides[k], n.conv_strides[k]});
    GraphBuilder::attribute(c, "pads", std::vector<std::int64_t>{0, 0, 0, 0});
    x = b.relu(layer);
  }
  auto* flat = b.node("Flatten", {x}, "flatten");  // (channel, row, col) order, as mepnav's fc1 expects
  GraphBuilder::attribute(flat, "axis", std::int64_t{1});
  x = b.relu(b.gemm("flatten", "fc1"));
  x = b.gemm(x, "fc2");
  x = b.relu(b.gemm(x, "init1"));
  const std::string h0c0 = b.gemm(x, "init2");  // [1, 2 hidden]: h0 = first half, c0 = second
  const std::string one_axis = b.int64s("axis_1", {1});
  const std::string h0 = b.node("Slice", {h0c0, b.int64s("h0/starts", {0}), b.int64s("h0/ends", {hidden}), one_axis},
                                "h0")->output(0);
  const std::string c0 = b.node("Slice", {h0c0, b.int64s("c0/starts", {hidden}), b.int64s("c0/ends", {2 * hidden}),
                                          one_axis}, "c0")->output(0);
  // The N sequences share the history's state: broadcast [1, hidden] to [1, N, hidden].
  b.node("Shape", {"actions"}, "actions/shape");
  b.node("Slice", {"actions/shape", b.int64s("n/starts", {0}), b.int64s("n/ends", {1})}, "n");
  auto* concat = b.node("Concat", {b.int64s("one", {1}), "n", b.int64s("hidden", {hidden})}, "state_shape");
  GraphBuilder::attribute(concat, "axis", std::int64_t{0});
  // [1, hidden] -> [1, 1, hidden] first: OpenCV's importer folds a constant Expand only between inputs
  // of the same rank (a 2-D input came out with the wrong shape for its LSTM).
  const std::string zero_axis = b.int64s("axis_0", {0});
  const std::string h0_3d = b.node("Unsqueeze", {h0, zero_axis}, "h0/3d")->output(0);
  const std::string c0_3d = b.node("Unsqueeze", {c0, zero_axis}, "c0/3d")->output(0);
  const std::string initial_h = b.node("Expand", {h0_3d, "state_shape"}, "initial_h")->output(0);
  const std::string initial_c = b.node("Expand", {c0_3d, "state_shape"}, "initial_c")->output(0);

  // ---- action branch: the network normalises the raw commands itself. act1(u / s) = (W diag(1/s)) u + b:
  // the scales are folded into act1's weights (a broadcast Div over the last axis is beyond OpenCV 4.6's
  // importer, and the graph is one node shorter); the result differs from mepnav's by float rounding only.
  x = b.relu(b.linear_last_axis("actions", "act1", {shape.v_max, shape.omega_max}));
  x = b.linear_last_axis(x, "act2");  // [N, H, E]
  auto* tr = b.node("Transpose", {x}, "lstm/input");  // ONNX LSTM (layout 0): [H, N, E]
  GraphBuilder::attribute(tr, "perm", std::vector<std::int64_t>{1, 0, 2});

  const std::string W = b.tensor("lstm/W", {1, 4 * hidden, E}, onnx_gate_order(b.info("lstm.weight_ih_l0").data.data(), hidden, E));
  const std::string R =
      b.tensor("lstm/R", {1, 4 * hidden, hidden}, onnx_gate_order(b.info("lstm.weight_hh_l0").data.data(), hidden, hidden));
  std::vector<float> bias = onnx_gate_order(b.info("lstm.bias_ih_l0").data.data(), hidden, 1);
  const std::vector<float> bias_hh = onnx_gate_order(b.info("lstm.bias_hh_l0").data.data(), hidden, 1);
  bias.insert(bias.end(), bias_hh.begin(), bias_hh.end());
  const std::string B = b.tensor("lstm/B", {1, 8 * hidden}, bias);
  auto* lstm = b.node("LSTM", {"lstm/input", W, R, B, "", initial_h, initial_c}, "lstm/Y");  // [H, 1, N, hidden]
  GraphBuilder::attribute(lstm, "hidden_size", hidden);
  GraphBuilder::attribute(lstm, "direction", std::string("forward"));

  // [H, 1, N, hidden] -> [H, N, hidden] (a Reshape, not Squeeze: OpenCV 4.6 reads Squeeze's axes only as
  // the attribute of opsets < 13)
  x = b.node("Reshape", {"lstm/Y", b.int64s("lstm/Y/shape", {H, -1, hidden})}, "lstm/Y/squeezed")->output(0);
  auto* back = b.node("Transpose", {x}, "lstm/outputs");                       // [N, H, hidden]
  GraphBuilder::attribute(back, "perm", std::vector<std::int64_t>{1, 0, 2});
  const int layers = static_cast<int>(n.head_hidden.size()) + 1;
  auto add_output = [&](const std::string& name, bool with_steps) {
    auto* out = g->add_output();
    out->set_name(name);
    auto* t = out->mutable_type()->mutable_tensor_type();
    t->set_elem_type(onnx::TensorProto::FLOAT);
    t->mutable_shape()->add_dim()->set_dim_param("N");
    if (with_steps) t->mutable_shape()->add_dim()->set_dim_value(H);
  };
  if (!options.per_step) {
    // paper: row j = [h_1, ..., h_H] of sequence j (mepnav's head_in), then the head -> [N, 1] -> [N]
    x = b.node("Reshape", {"lstm/outputs", b.int64s("head/in_shape", {-1, H * hidden})}, "head/in")->output(0);
    for (int k = 1; k <= layers; ++k) {
      x = b.gemm(x, "head" + std::to_string(k));
      if (k < layers) x = b.leaky(x, static_cast<float>(n.leaky_slope));
    }
    b.node("Reshape", {x, b.int64s("tau_shape", {-1})}, "tau");
    add_output("tau", false);
  } else {
    // per_step: the head over the last axis of [N, H, hidden] -> [N, H, 1] -> "steps" [N, H] -> max
    x = "lstm/outputs";
    for (int k = 1; k <= layers; ++k) {
      x = b.linear_last_axis(x, "head" + std::to_string(k));
      if (k < layers) x = b.leaky(x, static_cast<float>(n.leaky_slope));
    }
    b.node("Reshape", {x, b.int64s("steps_shape", {-1, H})}, "steps");
    auto* max = b.node("ReduceMax", {"steps"}, "tau");
    GraphBuilder::attribute(max, "axes", std::vector<std::int64_t>{1});
    GraphBuilder::attribute(max, "keepdims", std::int64_t{0});
    add_output("tau", false);
    add_output("steps", true);
  }

  try {
    onnx::checker::check_model(model);
  } catch (const std::exception& e) {
    throw Error(std::string("ONNX export: the checker rejects the graph: ") + e.what());
  }
  std::string bytes;
  if (!model.SerializeToString(&bytes)) throw Error("ONNX export: protobuf serialisation failed (model over 2 GB?)");
  return bytes;
}

void export_onnx(const ModelErrorNet<float>& net, const std::string& path, const OnnxExportOptions& options) {
  io::write_file_atomically(path, onnx_model_bytes(net, options), true);
}

void export_onnx(const NetworkShape& shape, const SafetensorsFile& tensors, const std::string& source,
                 const std::string& path, const OnnxExportOptions& options) {
  io::write_file_atomically(path, onnx_model_bytes(shape, tensors, source, options), true);
}

}  // namespace mepnav::nn
