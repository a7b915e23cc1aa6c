// Training the model-error network (paper, "Model Error Prediction" and "Training"; issue 3 section 4;
// docs/training.md, "Trainer"): MSE on tau (train.loss: weighted or quantile instead; network.output
// per_step: on every step's e_t), Adam, seeded initialisation, a split by contiguous time
// blocks, at most train.epochs epochs, stop on a plateau of the validation loss, keep the best weights.
//
// Determinism: each mini-batch is cut into fixed chunks of kChunk samples (independent of the thread
// count); each chunk's gradient goes into its own buffer and the buffers are summed in chunk order,
// so the same seed gives bit-identical weights with 1, 2 or N threads.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/train/dataset.hpp"

namespace mepnav::train {

/// One line of train_log.csv.
struct EpochRecord {
  int epoch = 0;              ///< 1-based
  /// Mean over the epoch's mini-batches of the batch's mean loss per element (train.loss: MSE in m^2
  /// by default; elements are the samples' tau, or for network.output per_step their e_1..e_H).
  double train_loss = 0;
  /// The same loss over the validation split (picks the best epoch, drives the plateau rule); the
  /// train loss if the split is empty.
  double validation_loss = 0;
  double seconds = 0;         ///< wall time of the epoch
  /// MSE per element over the validation split (per_step: per-step MSE); if the split is empty, the
  /// running MSE over the epoch's training mini-batches (like train_loss, no extra pass).
  double validation_mse = 0;
  /// MSE of tau~ (per_step: max_t e~_t) against tau over the validation split; if it is empty, the
  /// running figure over the epoch's training mini-batches.
  double validation_tau_mse = 0;
};

struct TrainRequest {
  std::string out;            ///< weights file to write (best-validation weights); beside it:
                              ///< train_log.csv, loss_curve.png and OUT.checkpoint
  std::string init;           ///< optional: start from these weights (on-policy retraining)
  bool resume = false;        ///< continue from OUT.checkpoint exactly (error if there is none)
  std::ostream* progress = nullptr;  ///< progress lines (epoch, batch, loss, samples/s, ETA), e.g. &std::cerr
  /// Called after each epoch (after its checkpoint is written); return false to stop there (as if
  /// interrupted: the checkpoint allows --resume). Tests use it.
  std::function<bool(const EpochRecord&)> after_epoch;
};

struct TrainResult {
  std::vector<EpochRecord> log;      ///< every epoch so far, including those before a resume
  int best_epoch = 0;                ///< 1-based epoch of the weights written to out
  double best_validation_loss = 0;   ///< validation_loss of best_epoch
  double best_validation_mse = 0;    ///< validation_mse of best_epoch
  double best_validation_tau_mse = 0;  ///< validation_tau_mse of best_epoch
  bool plateau_stop = false;         ///< stopped because of the plateau rule (not the epoch limit)
  bool interrupted = false;          ///< after_epoch returned false
  std::size_t train_samples = 0, validation_samples = 0;
  /// MSE per element of the constant-mean predictor on validation: the train mean tau (paper), or per
  /// step the train mean of e_t (per_step).
  double constant_mean_validation_mse = 0;
  double constant_mean_validation_tau_mse = 0;  ///< MSE of predicting the train mean tau on validation
  int threads = 1;                   ///< worker threads used
};

class Trainer {
 public:
  /// Samples per gradient chunk: the unit of work of one thread and of the fixed-order reduction.
  static constexpr int kChunk = 16;

  /// Uses config.train (lr, batch, epochs, patience, min_delta, val_fraction, seed, threads), network:,
  /// label.horizon / history_frames and model.v_max / omega_max.
  explicit Trainer(Config config);

  /// Trains on data. Throws mepnav::Error for an empty dataset or training split, a dataset whose
  /// horizon, history or image size differs from the configuration, --init weights that do not fit
  /// the configuration, a --resume without (or with a mismatching) checkpoint.
  TrainResult train(const Dataset& data, const TrainRequest& request) const;

  /// OUT.checkpoint
  static std::string checkpoint_path(const std::string& out);

 private:
  Config config_;
};

}  // namespace mepnav::train
