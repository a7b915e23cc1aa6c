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
  /// the fixed-order reduction of the trainer's per-chunk gradients fused into the update: one
  /// streaming pass that reads the gradients, m, v and the weights and writes m, v and the weights
  /// (no summed copy, no second pass). Every element goes through the same SIMD packet arithmetic,
  /// with unaligned packet loads and stores, and a tensor's last partial packet through a padded
  /// local packet: under EIGEN_FAST_MATH Eigen's packet sqrt (a Newton-refined reciprocal square
  /// root) differs from std::sqrt in the last bit, so a scalar head or tail whose length depended on
  /// the address (as Eigen's own alignment handling on unaligned arrays does) would give other bits
  /// in another allocation. Here the result depends only on the values.
  void update_range(const ParameterLayout& layout, float* params, const float* const* grads, int count,
                    std::size_t begin, std::size_t end) {
    (void)layout;
    using namespace Eigen::internal;
    using Packet = packet_traits<float>::type;
    constexpr std::size_t L = static_cast<std::size_t>(packet_traits<float>::size);
    const Packet b1 = pset1<Packet>(static_cast<float>(options_.beta1));
    const Packet b2 = pset1<Packet>(static_cast<float>(options_.beta2));
    const Packet c1 = pset1<Packet>(1.0f - static_cast<float>(options_.beta1));
    const Packet c2 = pset1<Packet>(1.0f - static_cast<float>(options_.beta2));
    const Packet eps = pset1<Packet>(static_cast<float>(options_.eps));
    for (const Prepared& t : prepared_) {
      const std::size_t lo = std::max(begin, t.offset), hi = std::min(end, t.offset + t.size);
      if (lo >= hi) continue;
      const Packet step = pset1<Packet>(t.step_size), inv = pset1<Packet>(t.inv_sqrt_c2);
      float* m = t.state->m.data() - t.offset;  // indexed by the flat position i
      float* v = t.state->v.data() - t.offset;
      auto update = [&](Packet g, Packet& M, Packet& V, Packet& W) {
        // Explicit FMAs, so that the compiler's contraction cannot treat the two copies of this
        // code (whole packets, the padded tail) differently.
        M = pmadd(c1, g, pmul(b1, M));
        V = pmadd(c2, pmul(g, g), pmul(b2, V));
        W = psub(W, pdiv(pmul(step, M), pmadd(psqrt(V), inv, eps)));
      };
      std::size_t i = lo;
      for (; i + L <= hi; i += L) {
        Packet g = ploadu<Packet>(grads[0] + i);
        for (int c = 1; c < count; ++c) g = padd(g, ploadu<Packet>(grads[c] + i));
        Packet M = ploadu<Packet>(m + i), V = ploadu<Packet>(v + i), W = ploadu<Packet>(params + i);
        update(g, M, V, W);
        pstoreu(m + i, M);
        pstoreu(v + i, V);
        pstoreu(params + i, W);
      }
      if (i < hi) {  // the last partial packet of this range, through padded local packets
        const std::size_t n = hi - i;
        alignas(64) float gb[L] = {}, mb[L] = {}, vb[L] = {}, wb[L] = {};
        for (std::size_t j = 0; j < n; ++j) {
          gb[j] = grads[0][i + j];
          for (int c = 1; c < count; ++c) gb[j] += grads[c][i + j];
          mb[j] = m[i + j];
          vb[j] = v[i + j];
          wb[j] = params[i + j];
        }
        Packet M = pload<Packet>(mb), V = pload<Packet>(vb), W = pload<Packet>(wb);
        update(pload<Packet>(gb), M, V, W);
        pstore(mb, M);
        pstore(vb, V);
        pstore(wb, W);
        for (std::size_t j = 0; j < n; ++j) {
          m[i + j] = mb[j];
          v[i + j] = vb[j];
          params[i + j] = wb[j];
        }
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
