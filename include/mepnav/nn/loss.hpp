// The training loss per element (docs/training.md, "Loss"; issue 11 item 4). The trainer applies it to
// every head output against its target (tau for network.output paper, e_1..e_H for per_step) and
// averages over the batch's elements:  L = (1 / n) sum_i l(p_i, y_i).
//
//   mse       l = (p - y)^2                                  (the paper's L, "Model Error Prediction")
//   weighted  l = (1 + y / s) (p - y)^2,  s = train.loss_scale (m)
//             A target of s metres counts twice a zero target, 10 s eleven times. The weight depends on
//             the target only, so for one input the minimiser is E[w y] / E[w] >= E[y]: rare large
//             errors pull the prediction up instead of drowning in the many small ones.
//   quantile  l = max(q (y - p), (q - 1) (y - p)),  q = train.quantile (pinball loss)
//             The minimiser is the q-quantile of y given the input: above the mean where large errors
//             are more frequent than 1 - q, BELOW it where they are rarer (q = 0.8 ignores errors that
//             occur in fewer than 20% of the cases that look alike; use a higher q for rarer ones).
//             d l / d p is -q (p < y), 1 - q (p > y) and 0 at p = y (a subgradient).
//
// The within-state ranking term (train.rank_weight > 0; docs/training.md, "Ranking loss"), added to
// the element loss for pairs (hi, lo) of samples with the same image history whose labels differ by
// more than the margin, y_hi - y_lo > train.rank_margin:
//   r(p_hi, p_lo) = T softplus((p_lo - p_hi) / T),  T = train.rank_temperature (m)
// r is about p_lo - p_hi when the pair is ordered the wrong way round, falls smoothly to 0 as p_hi
// rises above p_lo by a few T, and its slope is at most 1 in either prediction (metres of loss per
// metre of prediction), so a handful of pairs cannot swamp the element loss.
//   d r / d p_hi = -s,  d r / d p_lo = s,  s = sigmoid((p_lo - p_hi) / T)
#pragma once

#include <cmath>

#include "mepnav/config.hpp"

namespace mepnav::nn {

struct ElementLoss {
  TrainLoss form = TrainLoss::kMse;
  double scale = 0.1;     ///< m, weighted: train.loss_scale
  double quantile = 0.8;  ///< quantile: train.quantile, in (0, 1)

  static ElementLoss from_config(const TrainOptions& t) { return ElementLoss{t.loss, t.loss_scale, t.quantile}; }

  /// l(pred, target); if grad is not null, *grad = d l / d pred.
  /// For mse, value = d * d and grad = 2 * d with d = pred - target, evaluated exactly so (the trainer's
  /// paper recipe stays bit-identical).
  double value(double pred, double target, double* grad) const {
    const double d = pred - target;
    switch (form) {
      case TrainLoss::kWeighted: {
        const double w = 1.0 + target / scale;
        if (grad) *grad = 2.0 * w * d;
        return w * d * d;
      }
      case TrainLoss::kQuantile: {
        const double r = target - pred;
        if (grad) *grad = r > 0 ? -quantile : (r < 0 ? 1.0 - quantile : 0.0);
        return r >= 0 ? quantile * r : (quantile - 1.0) * r;
      }
      case TrainLoss::kMse:
      default:
        if (grad) *grad = 2.0 * d;
        return d * d;
    }
  }
};

/// The ranking term of one ordered pair (see above). weight 0 = off.
struct RankLoss {
  double weight = 0.0;       ///< train.rank_weight
  double margin = 0.05;      ///< m, train.rank_margin
  double temperature = 0.05; ///< m, train.rank_temperature

  static RankLoss from_config(const TrainOptions& t) { return RankLoss{t.rank_weight, t.rank_margin, t.rank_temperature}; }
  bool on() const { return weight > 0; }
  /// Whether labels y_hi > y_lo form a ranked pair (y_hi - y_lo > margin).
  bool ranked(double y_hi, double y_lo) const { return y_hi - y_lo > margin; }
  /// r(p_hi, p_lo), without the weight; if slope is not null, *slope = s = -d r / d p_hi = d r / d p_lo.
  double value(double p_hi, double p_lo, double* slope) const {
    const double x = (p_lo - p_hi) / temperature;
    // softplus(x) = log(1 + e^x) without overflow; sigmoid written to stay finite for any x
    const double softplus = x > 0 ? x + std::log1p(std::exp(-x)) : std::log1p(std::exp(x));
    if (slope) *slope = x >= 0 ? 1.0 / (1.0 + std::exp(-x)) : std::exp(x) / (1.0 + std::exp(x));
    return temperature * softplus;
  }
};

}  // namespace mepnav::nn
