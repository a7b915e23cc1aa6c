// Labeled datasets in memory, ready for training (issue 3 section 4; docs/training.md, "Data").
//
// A dataset directory is what mepnav-label writes: labels.csv (one row per sample: the image history,
// the next H commanded actions and the model error tau, paper Eq. 1) plus the images it names. Dataset
// reads one or more such directories, validates every field, decodes and resizes every distinct image
// once (many samples share images: sample k's older frame is sample k-n's current one) and keeps it as
// uint8 planar RGB, and hands out batches in the network's float layout. With DatasetOptions::cache
// the preprocessed images are also kept on disk, one file per dataset directory, so the next
// training run (the on-policy loop retrains on the same data) skips decoding what has not changed.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace mepnav {
struct Config;
}

namespace mepnav::train {

/// What the loader needs to know. from_config takes every value from mepnav.yaml.
struct DatasetOptions {
  int horizon = 20;          ///< H, must equal the number of v_k columns (label.horizon)
  int history_frames = 2;    ///< m+1, must equal the number of image_k columns (label.history_frames)
  int rows = 96;             ///< network.image_rows
  int cols = 128;            ///< network.image_cols
  int threads = 0;           ///< decoding threads (train.threads); 0 = std::thread::hardware_concurrency()
  double val_block = 10.0;   ///< s, split block length (train.val_block)
  /// train.image_cache: read and write each directory's on-disk cache of preprocessed images,
  /// DIR/image_cache_<rows>x<cols>.bin (docs/training.md, "Image cache").
  bool cache = true;
  /// Every labels.csv must have the per-step deviations e_1..e_H (network.output: per_step trains on
  /// them); without this they are read when present and optional.
  bool require_deviations = false;

  static DatasetOptions from_config(const Config& config);
};

/// Progress of the image decoding: called on the loading thread (never concurrently) about every
/// 0.2 s and once at the end with done == total. Anything it throws propagates out of load().
using LoadProgress = std::function<void(std::size_t done, std::size_t total)>;

/// What load() did about images. Problems with the on-disk cache never fail a load (the images are
/// decoded instead); they are listed in `warnings` for the caller to print.
struct LoadReport {
  std::size_t images = 0;      ///< distinct image files
  std::size_t cache_hits = 0;  ///< taken from an on-disk cache
  std::size_t decoded = 0;     ///< decoded and resized now
  std::size_t cache_files_written = 0;
  std::vector<std::string> warnings;  ///< e.g. "ds/image_cache_96x128.bin: cannot write: ..."
};

/// One mini-batch in the network's layout. The network codes against exactly this layout.
struct Batch {
  int size = 0;  ///< B, the number of samples
  /// U <= B, the image histories in `images`: B unless fill_batch shared them (share_images)
  int image_count = 0;
  /// U x C x rows x cols, C = 3 * history_frames; history-major, then channel, then row, then column
  /// (NCHW, contiguous): images[((u * C + c) * rows + y) * cols + x]. Channel c = 3 * f + k is colour
  /// k (0 R, 1 G, 2 B) of history frame f (0 = current). Values x / 127.5 - 1 (nn::frames_to_input).
  std::vector<float> images;
  /// B values: sample b's image history is history image_of_sample[b] of `images` (b without sharing)
  std::vector<int> image_of_sample;
  /// B x H x 2 raw commands: actions[(b * H + t) * 2 + 0] = v_t (m/s), [(b * H + t) * 2 + 1] = omega_t
  /// (rad/s), unnormalised, as in labels.csv.
  std::vector<float> actions;
  /// B targets, metres (tau of labels.csv).
  std::vector<float> tau;
  /// B x H per-step deviations, metres: deviations[b * H + j] = e_{j+1} of sample b (labels.csv's
  /// e_1..e_H, paper Eq. 1 before the max). Empty when the dataset has none (Dataset::has_deviations).
  std::vector<float> deviations;
};

/// A train/validation split: sample indices, each list ascending, disjoint, together all samples.
struct Split {
  std::vector<std::size_t> train;
  std::vector<std::size_t> validation;
  std::size_t blocks = 0;             ///< time blocks in total
  std::size_t validation_blocks = 0;  ///< of which in validation
};

class Dataset {
 public:
  /// Reads each directory's labels.csv and its images. Throws mepnav::Error naming the file, line and
  /// column (or field) for: a missing directory or labels.csv; a labels.csv without samples; a
  /// missing required column (run, segment, t, tau, v_k, omega_k, image_k); an empty, non-numeric or
  /// non-finite number (x0, y0, yaw0 included when present), a negative tau, a segment that is not a
  /// non-negative integer; two executed rows (source not "counterfactual") with the same (run, segment,
  /// t); a horizon (count
  /// of v_0, v_1, ... columns) or history (count of image_0, image_1, ... columns) that differs from
  /// options (both numbers are given); an image that is missing or cannot be decoded (the image path
  /// and the labels.csv line and column that first names it). The optional per-step deviations
  /// e_1..e_H (required with options.require_deviations) must be H columns, each value >= 0, with
  /// tau = max_j e_j; the optional `source` column must be `executed` or `counterfactual`. Extra
  /// columns are ignored.
  static Dataset load(const std::vector<std::string>& directories, const DatasetOptions& options,
                      const LoadProgress& progress = {});
  static Dataset load(const std::vector<std::string>& directories, const Config& config,
                      const LoadProgress& progress = {});

  std::size_t size() const { return tau_.size(); }
  int horizon() const { return horizon_; }
  int history_frames() const { return history_frames_; }
  int rows() const { return rows_; }
  int cols() const { return cols_; }
  int channels() const { return 3 * history_frames_; }
  /// Distinct image files decoded (and held in memory: image_count() * 3 * rows * cols bytes).
  std::size_t image_count() const { return image_paths_.size(); }
  const std::vector<std::string>& image_paths() const { return image_paths_; }
  /// Cache hits, decodes and cache warnings of the load() that made this dataset.
  const LoadReport& load_report() const { return report_; }

  float tau(std::size_t i) const { return tau_[i]; }
  const std::string& run(std::size_t i) const { return run_names_[run_[i]]; }
  int segment(std::size_t i) const { return segment_[i]; }
  double t(std::size_t i) const { return t_[i]; }
  /// Which of load()'s directories sample i came from, and its 1-based line in that labels.csv.
  int source(std::size_t i) const { return source_[i]; }
  int line(std::size_t i) const { return line_[i]; }
  /// H x 2 floats of sample i: [t * 2 + 0] = v_t, [t * 2 + 1] = omega_t.
  const float* actions(std::size_t i) const { return actions_.data() + i * 2 * static_cast<std::size_t>(horizon_); }
  /// History frame f (0 = current) of sample i: 3 x rows x cols uint8, planar RGB (nn::preprocess_frame).
  const std::uint8_t* frame(std::size_t i, int f) const {
    return pixels_.data() + static_cast<std::size_t>(image_[i * history_frames_ + f]) * frame_bytes();
  }
  /// Index into image_paths() of frame f of sample i.
  std::size_t image_index(std::size_t i, int f) const { return image_[i * history_frames_ + f]; }

  /// Every directory's labels.csv has the per-step deviations e_1..e_H.
  bool has_deviations() const { return without_deviations_.empty(); }
  /// The first labels.csv without e_1..e_H (empty when has_deviations()), for error messages.
  const std::string& labels_without_deviations() const { return without_deviations_; }
  /// H floats of sample i: [j] = e_{j+1} (metres); NaN for samples of a labels.csv without them.
  const float* deviations(std::size_t i) const { return deviations_.data() + i * static_cast<std::size_t>(horizon_); }
  /// Sample i is a counterfactual sequence (labels.csv `source` = counterfactual), not an executed one.
  bool counterfactual(std::size_t i) const { return counterfactual_[i] != 0; }
  std::size_t counterfactual_count() const;

  /// Mean tau over a subset (the constant-mean predictor's value); 0 for an empty subset.
  double mean_tau(const std::vector<std::size_t>& indices) const;
  /// Mean squared error of predicting the constant `value` for every sample of the subset.
  double mse_of_constant(const std::vector<std::size_t>& indices, double value) const;
  /// Per step j, the mean of e_{j+1} over a subset (H values; zeros for an empty subset). Needs
  /// has_deviations().
  std::vector<double> mean_deviations(const std::vector<std::size_t>& indices) const;
  /// Mean over the subset's samples and steps of (e_{j+1} - values[j])^2: the constant predictor's
  /// per-step MSE. Needs has_deviations().
  double mse_of_constant_deviations(const std::vector<std::size_t>& indices, const std::vector<double>& values) const;

  /// The train/validation split by contiguous time blocks within each run (docs/training.md, "Split"):
  /// samples are grouped by (run, segment) (across directories: the same run id in two directories is
  /// one run), each group is cut at t_first + j * val_block into blocks [t_first + j B, t_first + (j+1) B),
  /// the blocks of all groups are shuffled with `seed` (std::mt19937_64 and a Fisher-Yates shuffle
  /// written out here, so the result is the same with every standard library), and each block in that
  /// order goes to validation if that brings the validation count closer to round(val_fraction * N).
  /// If that leaves validation empty while val_fraction > 0 and there are at least two blocks, the first
  /// block of the shuffled order goes to validation. Deterministic for a seed; val_fraction in [0, 1).
  Split split(double val_fraction, std::uint64_t seed) const;
  /// The same with an explicit block length in seconds (split() uses options.val_block).
  Split split(double val_fraction, std::uint64_t seed, double block_seconds) const;

  /// Writes samples indices[0..count) into out, in that order. Thread-safe (const, no shared state);
  /// allocates nothing when out's vectors already have the capacity (e.g. from an earlier call with
  /// the same or a larger count). Indices must be < size().
  /// mirror (optional, count flags): where mirror[b] != 0, sample b is written mirrored left-right:
  /// every frame's columns reversed (x -> cols - 1 - x) and every omega_t negated; tau and the
  /// deviations are unchanged (train.mirror, docs/training.md "Mirror augmentation").
  /// share_images: samples with the same frames (every history frame the same image file) and the
  /// same mirror flag share one history in out.images (U <= B, first appearance first;
  /// ModelErrorNet's forward with image_of_sample, train.state_group); else U = B, one per sample.
  void fill_batch(const std::size_t* indices, int count, Batch& out, const std::uint8_t* mirror = nullptr,
                  bool share_images = false) const;

 private:
  std::size_t frame_bytes() const { return 3 * static_cast<std::size_t>(rows_) * static_cast<std::size_t>(cols_); }

  int horizon_ = 0, history_frames_ = 0, rows_ = 0, cols_ = 0;
  double val_block_ = 10.0;
  std::vector<std::string> run_names_;
  std::vector<int> run_;          // per sample, index into run_names_
  std::vector<int> segment_;      // per sample
  std::vector<double> t_;         // per sample, s
  std::vector<float> tau_;        // per sample, m
  std::vector<int> source_;       // per sample, directory index
  std::vector<int> line_;         // per sample, labels.csv line
  std::vector<float> actions_;    // size() x H x 2
  std::vector<float> deviations_; // size() x H: e_1..e_H (NaN where a labels.csv has none)
  std::vector<std::uint8_t> counterfactual_;  // per sample, 0 executed / 1 counterfactual
  std::string without_deviations_;  // first labels.csv without e_1..e_H
  std::vector<std::uint32_t> image_;  // size() x history_frames, indices into image_paths_
  std::vector<std::string> image_paths_;
  std::vector<std::uint8_t> pixels_;  // image_count() x 3 x rows x cols
  LoadReport report_;
};

}  // namespace mepnav::train
