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
  /// in any order and on any threads. For a fixed set of ranges every element's arithmetic is the
  /// same whichever thread runs which range, so the result is bit-identical with any thread count.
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
  /// over memory instead of a summed copy and a second pass). Vectorised with Eigen arrays on aligned
  /// blocks copied into L1 and padded to whole packets: under EIGEN_FAST_MATH Eigen's packet sqrt (a
  /// Newton-refined reciprocal square root) differs from std::sqrt in the last bit, and on unaligned
  /// memory Eigen would send a run-time (address-dependent) head and tail through the scalar path, so
  /// the same inputs could give other bits in another allocation. On the padded blocks every element
  /// takes the packet path: the result depends only on the values.
  void update_range(const ParameterLayout& layout, float* params, const float* const* grads, int count,
                    std::size_t begin, std::size_t end) {
    (void)layout;
    constexpr std::size_t kBlock = 1024;  // 4 KB per array: the four blocks stay in L1
    constexpr Eigen::Index kPad = 16;     // a multiple of every float packet size (SSE 4 ... AVX-512 16)
    alignas(64) float gb[kBlock], mb[kBlock], vb[kBlock], wb[kBlock];
    using Block = Eigen::Map<Eigen::ArrayXf, Eigen::Aligned64>;
    const float b1 = static_cast<float>(options_.beta1), b2 = static_cast<float>(options_.beta2);
    const float eps = static_cast<float>(options_.eps);
    for (const Prepared& t : prepared_) {
      const std::size_t lo = std::max(begin, t.offset), hi = std::min(end, t.offset + t.size);
      for (std::size_t i = lo; i < hi; i += kBlock) {
        const std::size_t n = std::min(kBlock, hi - i);
        const auto np = static_cast<Eigen::Index>((n + kPad - 1) / kPad * kPad);
        float* m = t.state->m.data() + (i - t.offset);
        float* v = t.state->v.data() + (i - t.offset);
        float* w = params + i;
        std::copy(grads[0] + i, grads[0] + i + n, gb);
        for (int c = 1; c < count; ++c)
          for (std::size_t j = 0; j < n; ++j) gb[j] += grads[c][i + j];
        std::copy(m, m + n, mb);
        std::copy(v, v + n, vb);
        std::copy(w, w + n, wb);
        std::fill(gb + n, gb + np, 0.0f);
        std::fill(mb + n, mb + np, 0.0f);
        std::fill(vb + n, vb + np, 0.0f);
        std::fill(wb + n, wb + np, 0.0f);
        Block G(gb, np), M(mb, np), V(vb, np), W(wb, np);
        M = b1 * M + (1.0f - b1) * G;
        V = b2 * V + (1.0f - b2) * G * G;
        W -= t.step_size * M / (V.sqrt() * t.inv_sqrt_c2 + eps);
        std::copy(mb, mb + n, m);
        std::copy(vb, vb + n, v);
        std::copy(wb, wb + n, w);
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
