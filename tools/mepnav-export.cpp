// mepnav-export: a weights file (mepnav- or PyTorch-written safetensors) -> ONNX, for ONNX Runtime or
// TensorRT on a robot (docs/scaling.md, "ONNX"; the graph is described in nn/onnx_export.hpp).
//   mepnav-export --weights W --onnx OUT.onnx [--config mepnav.yaml] [--opset 13]
#include <iostream>
#include <memory>
#include <string>

#include "cli_common.hpp"
#include "mepnav/config.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/nn/onnx_export.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Export the model-error network as ONNX: inputs images [1, 3(m+1), rows, cols] and actions "
               "[N, H, 2], output tau [N]",
               "mepnav-export"};
  std::string weights, onnx_path, config_path;
  mepnav::nn::OnnxExportOptions options;
  app.add_option("--weights", weights, "weights file (safetensors, from mepnav-train or PyTorch)")->required();
  app.add_option("--onnx", onnx_path, "ONNX file to write")->required();
  app.add_option("--config", config_path, "mepnav.yaml (network:, label:, model:); defaults when omitted");
  app.add_option("--opset", options.opset, "ai.onnx opset version (default 13)")->check(CLI::Range(13, 1000));
  return mepnav::cli::run(app, argc, argv, [&] {
    const mepnav::Config config = mepnav::load_config_or_default(config_path);
    mepnav::nn::ModelErrorNet<float> net(mepnav::nn::NetworkShape::from_config(config));
    // Checks names, shapes and metadata against the configuration: mismatching weights are one line
    // naming the file and the tensor or key.
    mepnav::nn::load_weights(net, weights);
    mepnav::nn::export_onnx(net, onnx_path, options);
    std::cerr << "mepnav-export: wrote " << onnx_path << " (" << net.layout().size() << " parameters, opset "
              << options.opset << ")\n";
  });
}
