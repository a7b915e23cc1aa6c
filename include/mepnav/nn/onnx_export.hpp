// ONNX export of the model-error network (docs/scaling.md, "ONNX"), so that a robot can run it on an
// ONNX runtime (ONNX Runtime, TensorRT) instead of mepnav's Eigen code.
//
// The graph is the planner's view (ModelErrorPredictor): one image history and N action sequences that
// share it. It is written with Debian's libonnx protobuf classes and checked with onnx::checker.
//
//   input  "images"  float [1, 3(m+1), rows, cols]: one history, preprocessed as nn/image_input.hpp
//                    (RGB planes, x / 127.5 - 1, current frame first)
//   input  "actions" float [N, H, 2]: raw commands (v m/s, omega rad/s); N is dynamic (dim_param "N")
//   output "tau"     float [N]: tau~, metres
//   output "steps"   float [N, H]: e~_1..e~_H, only with OnnxExportOptions::per_step (SPEC-SHARED S2)
//
//   images -> Conv/Relu x K -> Flatten -> Gemm fc1, Relu -> Gemm fc2 -> Gemm init1, Relu -> Gemm init2
//          -> "h0c0" [1, 2 hidden] -> Slice -> h0, c0 [1, hidden] -> Expand to [1, N, hidden]
//   actions -> MatMul+Add act1 (its weights divided by v_max, omega_max: the normalisation), Relu -> MatMul+Add act2 -> Transpose to
//          [H, N, E] -> one LSTM op (initial state h0, c0) -> Y [H, 1, N, hidden] -> Reshape, Transpose
//          -> Reshape [N, H hidden] ([h_1, ..., h_H] per row, as mepnav) -> Gemm head1, LeakyRelu ... -> "tau"
//
// ONNX's LSTM keeps its gates in the order i, o, f, c (rows of W, R and of each half of B); PyTorch's
// and mepnav's order is i, f, g, o (g = ONNX's c). The exporter permutes the row blocks; B is
// [W_b (4 hidden), R_b (4 hidden)] = [bias_ih, bias_hh], both permuted the same way.
#pragma once

#include <string>

#include "mepnav/nn/model_error_net.hpp"

namespace mepnav::nn {

struct OnnxExportOptions {
  int opset = 13;  ///< ai.onnx opset version, 13 to 17
  std::string producer = "mepnav";
  /// The head form of SPEC-SHARED S2 (`network.output: per_step`): the head layers on each LSTM output
  /// h_t (head1.weight is [head_hidden[0], lstm_hidden]), an extra output "steps" [N, H] = e~_1..e~_H,
  /// and "tau" = max_t e~_t (ReduceMax). false: the paper's head over [h_1, ..., h_H].
  bool per_step = false;
};

/// The network as a serialized ONNX ModelProto (bytes), checked with onnx::checker::check_model.
/// Throws mepnav::Error if the opset is outside 13..17 or the checker rejects the graph. (options.per_step
/// needs the tensor overload below: ModelErrorNet has the paper's head.)
std::string onnx_model_bytes(const ModelErrorNet<float>& net, const OnnxExportOptions& options = {});

/// The same from named tensors (PyTorch names and layouts, e.g. a safetensors file's) for the network of
/// `shape`: every tensor the network needs must be present with its shape (head1 per options.per_step)
/// and no other; otherwise mepnav::Error naming `source` (the file) and the tensor.
std::string onnx_model_bytes(const NetworkShape& shape, const SafetensorsFile& tensors, const std::string& source,
                             const OnnxExportOptions& options = {});

/// Writes onnx_model_bytes to path (atomically). Throws mepnav::Error naming the path on failure.
void export_onnx(const ModelErrorNet<float>& net, const std::string& path, const OnnxExportOptions& options = {});
/// The tensor overload's bytes to path (atomically).
void export_onnx(const NetworkShape& shape, const SafetensorsFile& tensors, const std::string& source,
                 const std::string& path, const OnnxExportOptions& options = {});

}  // namespace mepnav::nn
