// mepnav-export: a weights file (mepnav- or PyTorch-written safetensors) -> ONNX, for ONNX Runtime or
// TensorRT on a robot (docs/scaling.md, "ONNX"; the graph is described in nn/onnx_export.hpp).
//   mepnav-export --weights W --onnx OUT.onnx [--config mepnav.yaml] [--opset 13]
#include <nlohmann/json.hpp>

#include <cmath>
#include <iostream>
#include <memory>
#include <string>
#include <tuple>

#include "cli_common.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/onnx_export.hpp"
#include "mepnav/nn/safetensors.hpp"

namespace {

// SPEC-SHARED S2: a file written for network.output per_step (by python/mepnav_torch today) says so in
// __metadata__.output or in the network options it records.
bool written_per_step(const mepnav::nn::SafetensorsFile& f) {
  auto it = f.metadata.find("output");
  if (it != f.metadata.end()) return it->second == "per_step";
  auto net = f.metadata.find("network");
  if (net == f.metadata.end()) return false;
  const auto j = nlohmann::json::parse(net->second, nullptr, false);
  return j.is_object() && j.value("output", std::string("paper")) == "per_step";
}

// For the per_step path (which does not go through load_weights): the metadata that must agree.
void check_scalars(const std::string& file, const mepnav::nn::SafetensorsFile& f, const mepnav::nn::NetworkShape& s) {
  const std::tuple<const char*, const char*, double> want[] = {{"horizon", "label.horizon", s.horizon},
                                                               {"history_frames", "label.history_frames", s.history_frames},
                                                               {"v_max", "model.v_max", s.v_max},
                                                               {"omega_max", "model.omega_max", s.omega_max}};
  for (const auto& [key, config_key, value] : want) {
    auto it = f.metadata.find(key);
    if (it == f.metadata.end()) continue;
    double got = 0;
    try {
      got = std::stod(it->second);
    } catch (const std::exception&) {
      throw mepnav::Error({file, 0, 0, std::string("__metadata__.") + key}, "is not a number: '" + it->second + "'");
    }
    if (std::abs(got - value) > 1e-9 * std::max(1.0, std::abs(value)))
      throw mepnav::Error({file, 0, 0, std::string("__metadata__.") + key},
                          std::string("the weights were trained with ") + key + " " + it->second + " but " +
                              config_key + " is " + mepnav::io::format_double(value));
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Export the model-error network as ONNX: inputs images [1, 3(m+1), rows, cols] and actions "
               "[N, H, 2], output tau [N]",
               "mepnav-export"};
  std::string weights, onnx_path, config_path;
  mepnav::nn::OnnxExportOptions options;
  app.add_option("--weights", weights, "weights file (safetensors, from mepnav-train or PyTorch)")->required();
  app.add_option("--onnx", onnx_path, "ONNX file to write")->required();
  app.add_option("--config", config_path, "mepnav.yaml (network:, label:, model:); defaults when omitted");
  app.add_option("--opset", options.opset, "ai.onnx opset version, 13 to 17 (default 13)")->check(CLI::Range(13, 17));
  return mepnav::cli::run(app, argc, argv, [&] {
    const mepnav::Config config = mepnav::load_config_or_default(config_path);
    const auto shape = mepnav::nn::NetworkShape::from_config(config);
    const mepnav::nn::SafetensorsFile file = mepnav::nn::read_safetensors(weights);
    if (written_per_step(file)) {
      // A per_step network (head on each LSTM output, SPEC-SHARED S2): shapes checked by the exporter.
      options.per_step = true;
      check_scalars(weights, file, shape);
      mepnav::nn::export_onnx(shape, file, weights, onnx_path, options);
    } else {
      mepnav::nn::ModelErrorNet<float> net(shape);
      // Checks names, shapes and metadata against the configuration: mismatching weights are one line
      // naming the file and the tensor or key.
      mepnav::nn::load_weights(net, weights);
      mepnav::nn::export_onnx(net, onnx_path, options);
    }
    std::cerr << "mepnav-export: wrote " << onnx_path << " (opset " << options.opset << ", "
              << (options.per_step ? "per_step" : "paper") << " head)\n";
  });
}
