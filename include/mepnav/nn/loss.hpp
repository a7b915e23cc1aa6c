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
#pragma once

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

}  // namespace mepnav::nn
