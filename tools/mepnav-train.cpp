// mepnav-train: labeled datasets -> model-error network weights (safetensors). docs/training.md.
#include <iostream>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "mepnav/config.hpp"
#include "mepnav/train/dataset.hpp"
#include "mepnav/train/trainer.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Train the model-error network (MSE, Adam, early stop on the validation loss); writes the "
               "best-validation weights, train_log.csv, loss_curve.png and OUT.checkpoint",
               "mepnav-train"};
  std::vector<std::string> data_dirs;
  std::string out, init, config_path;
  bool resume = false;
  app.add_option("--data", data_dirs, "dataset directory written by mepnav-label (labels.csv); repeat for several")
      ->required();
  app.add_option("--out", out, "weights file to write (safetensors)")->required();
  app.add_option("--init", init, "start from these weights instead of a seeded initialisation (on-policy retraining)");
  app.add_flag("--resume", resume, "continue an interrupted run exactly from OUT.checkpoint");
  app.add_option("--config", config_path, "mepnav.yaml (network:, train:, label:, model:); defaults when omitted");

  return mepnav::cli::run(app, argc, argv, [&] {
    if (resume && !init.empty()) throw mepnav::Error("--resume and --init exclude each other");
    const mepnav::Config config = mepnav::load_config_or_default(config_path);
    std::cerr << "mepnav-train: loading " << data_dirs.size() << " dataset(s)\n";
    const auto data = mepnav::train::Dataset::load(data_dirs, config, [](std::size_t done, std::size_t total) {
      std::cerr << "mepnav-train: decoded " << done << "/" << total << " images\n";
    });
    const auto& report = data.load_report();
    std::cerr << "mepnav-train: " << report.images << " distinct images: " << report.cache_hits
              << " from the on-disk cache, " << report.decoded << " decoded\n";
    for (const auto& warning : report.warnings) std::cerr << "mepnav-train: warning: " << warning << "\n";
    mepnav::train::TrainRequest request;
    request.out = out;
    request.init = init;
    request.resume = resume;
    request.progress = &std::cerr;
    const auto result = mepnav::train::Trainer(config).train(data, request);
    std::cout << "trained " << result.log.size() << " epoch(s)" << (result.plateau_stop ? " (plateau stop)" : "")
              << " on " << result.train_samples << " samples, validated on " << result.validation_samples
              << "; best epoch " << result.best_epoch << " validation MSE " << result.best_validation_mse
              << " (constant-mean predictor " << result.constant_mean_validation_mse << ") -> " << out << "\n";
  });
}
