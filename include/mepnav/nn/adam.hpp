// Adam (Kingma & Ba 2015, PyTorch's torch.optim.Adam without weight decay or amsgrad).
// Its moment estimates are keyed by parameter NAME (the ParameterLayout's PyTorch name), never by
// address: two networks, a reloaded network or a network whose arrays were reallocated all find their
// state (the bug the design brief notes in MiniDNN's and tiny-dnn's optimisers).
#pragma once

#include <Eigen/Core>

#include <algorithm>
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
    begin_step(layout);
    update_range(layout, params, &grad, 1, 0, layout.size());
  }

  /// The same update split for threads: begin_step once (state, step counts, bias corrections), then
  /// update_range over ranges of the flat array that together cover [0, layout.size()) exactly once,
  /// in any order and on any threads. Every element's arithmetic is the same whatever the split, so
  /// the result is bit-identical with any number of threads.
  void begin_step(const ParameterLayout& layout) {
    prepared_.clear();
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
      prepared_.push_back({&s, p.offset, p.size, static_cast<float>(options_.lr / c1),
                           static_cast<float>(1.0 / std::sqrt(c2))});
    }
  }

  /// Updates the elements [begin, end) of the flat parameter array from the element-wise sum of
  /// `count` gradient arrays (layout order), summed in index order: g = ((grads[0] + grads[1]) + ...),
  /// the fixed-order reduction of the trainer's per-chunk gradients fused into the update (one pass
  /// over memory instead of a summed copy and a second pass). Vectorised (Eigen arrays: sqrt and
  /// division are IEEE-exact, so the result equals the scalar loop's for the same expression order).
  void update_range(const ParameterLayout& layout, float* params, const float* const* grads, int count,
                    std::size_t begin, std::size_t end) {
    (void)layout;
    constexpr std::size_t kBlock = 2048;  // 8 KB per array: the summed block stays in L1
    alignas(64) float sum[kBlock];
    const float b1 = static_cast<float>(options_.beta1), b2 = static_cast<float>(options_.beta2);
    const float eps = static_cast<float>(options_.eps);
    for (const Prepared& t : prepared_) {
      const std::size_t lo = std::max(begin, t.offset), hi = std::min(end, t.offset + t.size);
      for (std::size_t i = lo; i < hi; i += kBlock) {
        const auto n = static_cast<Eigen::Index>(std::min(kBlock, hi - i));
        const float* g0 = grads[0] + i;
        if (count > 1) {
          Eigen::Map<Eigen::ArrayXf> acc(sum, n);
          acc = Eigen::Map<const Eigen::ArrayXf>(g0, n) + Eigen::Map<const Eigen::ArrayXf>(grads[1] + i, n);
          for (int c = 2; c < count; ++c) acc += Eigen::Map<const Eigen::ArrayXf>(grads[c] + i, n);
          g0 = sum;
        }
        Eigen::Map<const Eigen::ArrayXf> g(g0, n);
        Eigen::Map<Eigen::ArrayXf> m(t.state->m.data() + (i - t.offset), n), v(t.state->v.data() + (i - t.offset), n);
        Eigen::Map<Eigen::ArrayXf> w(params + i, n);
        m = b1 * m + (1.0f - b1) * g;
        v = b2 * v + (1.0f - b2) * g * g;
        w -= t.step_size * m / (v.sqrt() * t.inv_sqrt_c2 + eps);
      }
    }
  }

  const AdamOptions& options() const { return options_; }
  /// Per-name state (for checkpoints); assigning it restores an optimiser exactly.
  std::map<std::string, State>& state() { return state_; }
  const std::map<std::string, State>& state() const { return state_; }

 private:
  struct Prepared {  // one tensor of the step begun by begin_step
    State* state;
    std::size_t offset, size;
    float step_size, inv_sqrt_c2;
  };
  AdamOptions options_;
  std::map<std::string, State> state_;
  std::vector<Prepared> prepared_;
};

}  // namespace mepnav::nn
