// mepnav-predict: one image history + action sequences -> predicted model error tau~, one per line,
// through the planner's batched path (ErrorPredictor). docs/network.md.
#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "mepnav/io/image_file.hpp"
#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/nn/model_error_net.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Predict the model error tau~ of action sequences from an image history, one value per line",
               "mepnav-predict"};
  std::string weights, actions, config_path;
  std::vector<std::string> images;
  app.add_option("--weights", weights,
                 "weights file (safetensors, from mepnav-train or PyTorch); several, comma-separated, for an "
                 "ensemble (mean + reward.ensemble_kappa x spread)")
      ->required();
  app.add_option("--images", images, "the image history, current first (label.history_frames files)")->required();
  app.add_option("--actions", actions, "CSV, one sequence per row, header v_0,omega_0,...,v_{H-1},omega_{H-1}")
      ->required();
  app.add_option("--config", config_path, "mepnav.yaml (network:, label:, model:); defaults when omitted");
  bool steps = false;
  app.add_flag("--steps", steps,
               "network.output per_step: print e~_1..e~_H of each sequence, comma-separated, instead of tau~");

  return mepnav::cli::run(app, argc, argv, [&] {
    const mepnav::Config config = mepnav::load_config_or_default(config_path);
    if (static_cast<int>(images.size()) != config.label.history_frames)
      throw mepnav::Error("--images: expected " + std::to_string(config.label.history_frames) +
                          " images (label.history_frames, current first), got " + std::to_string(images.size()));
    auto predictor = mepnav::load_error_predictor(weights, config);
    std::vector<cv::Mat> frames;
    for (const auto& path : images) {
      std::string problem;
      cv::Mat m = mepnav::io::read_image_file(path, cv::IMREAD_COLOR, problem);  // no libpng line on stderr
      if (m.empty())
        throw mepnav::Error(mepnav::SourceLocation{path}, "cannot read image (missing or not decodable): " + problem);
      frames.push_back(m);
    }
    predictor->set_image_history(frames);
    Eigen::ArrayXXf v, omega;
    mepnav::nn::read_action_sequences(actions, predictor->horizon(), v, omega);
    Eigen::ArrayXf tau;
    predictor->predict(v, omega, tau);
    if (steps) {
      const auto* single = dynamic_cast<const mepnav::nn::ModelErrorPredictor*>(predictor.get());
      if (!single || !single->net().per_step())
        throw mepnav::Error(mepnav::SourceLocation{"", 0, 0, "--steps"},
                            "needs one network with network.output per_step");
      const auto& e = single->outputs();
      for (Eigen::Index i = 0; i < e.cols(); ++i)
        for (Eigen::Index t = 0; t < e.rows(); ++t)
          std::printf("%.9g%c", static_cast<double>(e(t, i)), t + 1 < e.rows() ? ',' : '\n');
      return;
    }
    for (Eigen::Index i = 0; i < tau.size(); ++i) std::printf("%.9g\n", static_cast<double>(tau[i]));
  });
}
