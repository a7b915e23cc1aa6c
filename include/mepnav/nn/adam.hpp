// Adam (Kingma & Ba 2015, PyTorch's torch.optim.Adam without weight decay or amsgrad).
// Its moment estimates are keyed by parameter NAME (the ParameterLayout's PyTorch name), never by
// address: two networks, a reloaded network or a network whose arrays were reallocated all find their
// state (the bug the design brief notes in MiniDNN's and tiny-dnn's optimisers).
#pragma once

#include <cmath>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "mepnav/nn/layers.hpp"

namespace mepnav::nn {

struct AdamOptions {
  double lr = 1e-4;  ///< train.lr (paper)
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
};

class Adam {
 public:
  /// Moments of one tensor (same size and layout as the tensor) and its step count.
  struct State {
    std::vector<float> m, v;
    std::int64_t step = 0;
  };

  explicit Adam(AdamOptions options = {}) : options_(options) {}

  /// One update of every tensor of `layout` in params (flat array, layout order) from grad (same
  /// layout, dL/dparams). Creates a tensor's state (zeros) on first sight; throws std::invalid_argument
  /// if a name's stored state has another size.
  void step(const ParameterLayout& layout, float* params, const float* grad) {
    for (const auto& p : layout.entries()) {
      State& s = state_[p.name];
      if (s.m.empty() && p.size) {
        s.m.assign(p.size, 0.0f);
        s.v.assign(p.size, 0.0f);
      }
      if (s.m.size() != p.size)
        throw std::invalid_argument("Adam: state for '" + p.name + "' has " + std::to_string(s.m.size()) +
                                    " values, the parameter " + std::to_string(p.size));
      ++s.step;
      const double c1 = 1.0 - std::pow(options_.beta1, static_cast<double>(s.step));
      const double c2 = 1.0 - std::pow(options_.beta2, static_cast<double>(s.step));
      // PyTorch's form: p -= lr / c1 * m / (sqrt(v) / sqrt(c2) + eps)
      const float step_size = static_cast<float>(options_.lr / c1);
      const float inv_sqrt_c2 = static_cast<float>(1.0 / std::sqrt(c2));
      const float b1 = static_cast<float>(options_.beta1), b2 = static_cast<float>(options_.beta2);
      const float eps = static_cast<float>(options_.eps);
      float* w = params + p.offset;
      const float* g = grad + p.offset;
      float* m = s.m.data();
      float* v = s.v.data();
      for (std::size_t i = 0; i < p.size; ++i) {
        m[i] = b1 * m[i] + (1.0f - b1) * g[i];
        v[i] = b2 * v[i] + (1.0f - b2) * g[i] * g[i];
        w[i] -= step_size * m[i] / (std::sqrt(v[i]) * inv_sqrt_c2 + eps);
      }
    }
  }

  const AdamOptions& options() const { return options_; }
  /// Per-name state (for checkpoints); assigning it restores an optimiser exactly.
  std::map<std::string, State>& state() { return state_; }
  const std::map<std::string, State>& state() const { return state_; }

 private:
  AdamOptions options_;
  std::map<std::string, State> state_;
};

}  // namespace mepnav::nn
