// The seam between the planner and the network: what MPPI needs from a model-error predictor,
// tau~_theta(I, u) in the paper ("Problem Formulation"). ModelErrorNet implements it; tests use stubs.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace cv { class Mat; }

namespace mepnav {

class ErrorPredictor {
 public:
  virtual ~ErrorPredictor() = default;

  /// H: the number of actions per sequence the predictor expects.
  virtual int horizon() const = 0;
  /// m + 1: the number of images in a history.
  virtual int history_frames() const = 0;

  /// Runs the per-history part once per control step (the network's image branch). frames holds
  /// history_frames() images, current first, each 8-bit 3-channel BGR as cv::imread returns it,
  /// of any size (resized internally). Throws mepnav::Error on a wrong count or type.
  virtual void set_image_history(const std::vector<cv::Mat>& frames) = 0;

  /// Predicted model error for N sequences against the last image history, in one batch.
  ///   v, omega: (N, H), element (i, t) = command t of sequence i, in m/s and rad/s (unnormalised);
  ///             column-major, so the batch is the contiguous dimension.
  ///   tau:      (N), metres (the unit of the labels).
  /// Must not allocate once warmed up for a given N; must not throw for finite inputs.
  virtual void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) = 0;

  /// Look-back (navigator.look_back; docs/planner.md, "Look back"): whether set_past_view() is used.
  /// Only nn::LookBackPredictor (mepnav/nn/look_back.hpp) and wrappers around one say true.
  virtual bool looks_back() const { return false; }
  /// The image history of k control periods ago (current-first, as set_image_history) and the k
  /// commands sent since, oldest first (v, omega: k values each, m/s and rad/s, 1 <= k < H). An empty
  /// frames vector switches the past view off until the next call. Ignored unless looks_back().
  virtual void set_past_view(const std::vector<cv::Mat>& frames, const Eigen::ArrayXf& v, const Eigen::ArrayXf& omega) {
    (void)frames, (void)v, (void)omega;
  }
};

}  // namespace mepnav
