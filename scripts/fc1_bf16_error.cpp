// fc1_bf16_error: what network.fc1_weights: bf16 does to a trained network's predictions on real
// candidate sequences (docs/performance.md, "Issue 15, session 19"). Loads one weights file twice,
// with fc1_weights float and bf16, runs both through the planning path (one image branch per image
// history, all of that history's sequences as one batch, as the planner does) on every sample of the
// given datasets, and prints max and mean |delta tau~| (and the same for e~_t with per_step outputs,
// each against the labels, and how often the lowest-tau~ candidate of an image history changes),
// over all samples and over the trainer's validation split (Dataset::split(train.val_fraction,
// train.seed), the samples a training on exactly these directories held out).
//
//   fc1_bf16_error --weights W.safetensors --dataset DIR [--dataset DIR ...] [--config mepnav.yaml]
//
// The datasets' image caches are neither read nor written (the images are decoded), so that the tool
// leaves the directories as it found them. Not installed; built with the tools.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/error.hpp"
#include "mepnav/nn/image_input.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/train/dataset.hpp"

namespace {

struct Stats {
  std::size_t count = 0;
  double max_abs = 0, sum_abs = 0, sum_sq = 0;
  double sum_value = 0;  // sum of |reference|, for scale
  void add(double reference, double other) {
    const double d = std::abs(other - reference);
    ++count;
    max_abs = std::max(max_abs, d);
    sum_abs += d;
    sum_sq += d * d;
    sum_value += std::abs(reference);
  }
  void print(const char* what) const {
    if (count == 0) return;
    std::printf("  %-34s n = %zu: max |delta| %.3g m, mean %.3g m, rms %.3g m (mean |reference| %.4g m)\n", what,
                count, max_abs, sum_abs / count, std::sqrt(sum_sq / count), sum_value / count);
  }
};

struct Summary {
  Stats tau, steps, err_float, err_bf16;
  std::size_t states = 0;
  std::size_t states_with_choice = 0;  ///< image histories with more than one sequence
  std::size_t choice_changed = 0;      ///< of which the lowest-tau~ sequence differs between the two
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"max and mean |delta tau~| between network.fc1_weights float and bf16 on datasets", "fc1_bf16_error"};
  std::string weights, config_path;
  std::vector<std::string> datasets;
  app.add_option("--weights", weights, "weights file (safetensors)")->required();
  app.add_option("--dataset", datasets, "dataset directory (labels.csv); repeat for several")->required();
  app.add_option("--config", config_path, "mepnav.yaml the weights were trained with; defaults when omitted");
  CLI11_PARSE(app, argc, argv);
  try {
    mepnav::Config config = mepnav::load_config_or_default(config_path);
    config.network.fc1_weights = mepnav::Fc1Weights::kFloat;
    mepnav::Config bf16_config = config;
    bf16_config.network.fc1_weights = mepnav::Fc1Weights::kBf16;
    using Net = mepnav::nn::ModelErrorNet<float>;
    Net plain(mepnav::nn::NetworkShape::from_config(config)), bf16(mepnav::nn::NetworkShape::from_config(bf16_config));
    mepnav::nn::load_weights(plain, weights);
    mepnav::nn::load_weights(bf16, weights);

    mepnav::train::DatasetOptions options = mepnav::train::DatasetOptions::from_config(config);
    options.cache = false;
    const auto data = mepnav::train::Dataset::load(datasets, options);
    const auto split = data.split(config.train.val_fraction, config.train.seed);
    std::vector<char> validation(data.size(), 0);
    for (std::size_t i : split.validation) validation[i] = 1;

    // One group per image history (the executed sequence and its counterfactuals share one).
    std::map<std::vector<std::size_t>, std::vector<std::size_t>> by_history;
    const int F = data.history_frames(), T = data.horizon();
    for (std::size_t i = 0; i < data.size(); ++i) {
      std::vector<std::size_t> key(static_cast<std::size_t>(F));
      for (int f = 0; f < F; ++f) key[static_cast<std::size_t>(f)] = data.image_index(i, f);
      by_history[key].push_back(i);
    }
    Summary all, held_out;
    std::vector<float> input(plain.image_size());
    std::vector<const std::uint8_t*> frames(static_cast<std::size_t>(F));
    Net::Workspace ws_plain, ws_bf16;
    for (const auto& [key, samples] : by_history) {
      for (int f = 0; f < F; ++f) frames[static_cast<std::size_t>(f)] = data.frame(samples.front(), f);
      mepnav::nn::frames_to_input(frames.data(), F, data.rows(), data.cols(), input.data());
      const auto N = static_cast<Eigen::Index>(samples.size());
      Eigen::ArrayXXf v(N, T), omega(N, T);
      for (Eigen::Index n = 0; n < N; ++n)
        for (int t = 0; t < T; ++t) {
          v(n, t) = data.actions(samples[static_cast<std::size_t>(n)])[t * 2];
          omega(n, t) = data.actions(samples[static_cast<std::size_t>(n)])[t * 2 + 1];
        }
      std::vector<float> tau_plain(samples.size()), tau_bf16(samples.size());
      plain.encode_image(input.data(), ws_plain);
      plain.predict_sequences(v, omega, ws_plain, tau_plain.data());
      bf16.encode_image(input.data(), ws_bf16);
      bf16.predict_sequences(v, omega, ws_bf16, tau_bf16.data());
      bool any_held_out = false;
      for (std::size_t n = 0; n < samples.size(); ++n) {
        const std::size_t i = samples[n];
        for (Summary* s : {&all, validation[i] ? &held_out : nullptr}) {
          if (!s) continue;
          s->tau.add(tau_plain[n], tau_bf16[n]);
          s->err_float.add(data.tau(i), tau_plain[n]);
          s->err_bf16.add(data.tau(i), tau_bf16[n]);
          if (plain.per_step())
            for (int t = 0; t < T; ++t)
              s->steps.add(plain.outputs(ws_plain)(t, static_cast<Eigen::Index>(n)),
                           bf16.outputs(ws_bf16)(t, static_cast<Eigen::Index>(n)));
        }
        any_held_out = any_held_out || validation[i];
      }
      // The sequence a greedy planner would pick among this history's candidates.
      const bool choice = samples.size() > 1;
      const bool changed = std::min_element(tau_plain.begin(), tau_plain.end()) - tau_plain.begin() !=
                           std::min_element(tau_bf16.begin(), tau_bf16.end()) - tau_bf16.begin();
      for (Summary* s : {&all, any_held_out ? &held_out : nullptr}) {
        if (!s) continue;
        ++s->states;
        s->states_with_choice += choice;
        s->choice_changed += choice && changed;
      }
    }
    std::printf("%s on %zu samples (%zu image histories, %zu counterfactual) of %zu dataset(s); network "
                "fc1 %d -> %d, output %s\n",
                weights.c_str(), data.size(), all.states, data.counterfactual_count(), datasets.size(),
                static_cast<int>(plain.layout().find("fc1.weight")->shape[1]), plain.shape().network.image_fc,
                mepnav::to_string(plain.shape().network.output).c_str());
    for (const auto& [name, s] : {std::pair<const char*, const Summary*>{"all samples", &all},
                                  {"validation split", &held_out}}) {
      std::printf("%s (%zu image histories):\n", name, s->states);
      s->tau.print("tau~ bf16 - float");
      s->steps.print("e~_t bf16 - float (every step)");
      s->err_float.print("float tau~ - label tau");
      s->err_bf16.print("bf16 tau~ - label tau");
      std::printf("  lowest-tau~ sequence of an image history differs in %zu of %zu histories with several\n",
                  s->choice_changed, s->states_with_choice);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fc1_bf16_error: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
