// ModelErrorNet: the paper's model-error network tau~_theta(I, u) (Polevoy et al. 2022, Fig. 3,
// "Model Error Prediction"), forward and backward in Eigen, with PyTorch's parameter names and layouts.
// docs/network.md specifies it layer by layer (and lists the equivalent PyTorch module).
//
//   image (3*(m+1), rows, cols) -> convK(ReLU) ... -> flatten -> fc1, ReLU -> fc2
//        -> init1, ReLU -> init2 -> [h0 (first lstm_hidden), c0 (last lstm_hidden)]
//   actions u_t = (v_t / v_max, omega_t / omega_max), t = 0..H-1 -> act1, ReLU -> act2 -> LSTM(h0, c0)
//   -> the H LSTM outputs concatenated in time order -> head1, LeakyReLU -> ... -> headK -> tau~ (1 value)
//
// network.output: paper is the head above (Fig. 3). per_step applies the same head layers to each LSTM
// output h_t separately (head1 takes lstm_hidden inputs), giving e~_t, t = 1..H, the predicted per-step
// deviations of Eq. 1 (LSTM step t consumes u_{t-1}); the predicted model error is tau~ = max_t e~_t,
// as tau = max_t e_t (Eq. 1). The per-step head runs as ONE batch of H*B columns per layer.
//
// network.path_layers (mepnav's, off by default; docs/network.md, "Path features") widens the action
// branch's input: u_t is joined by the pose after step t of the canonical path (Eq. 7 with unit gains,
// no delay: x/L, y/L, cos yaw, sin yaw in the robot frame at the image's time, L = v_max H dt) and,
// for each (path_offsets, path_heights) pair and each listed conv layer, that layer's ReLU map sampled
// bilinearly where the point that far to the left of the path's step, at that height, projects into the CURRENT frame (the pinhole
// camera of camera.hpp; zero outside the map) plus an in-view flag. The network thus reads the image
// where each candidate goes instead of having to learn where that is.
//
// Two forward paths share every layer:
//  * the training / per-sample path: B samples, each with its own image and action sequence;
//  * the planning path (ErrorPredictor): the image branch once per history (encode_image), then N action
//    sequences as one batch sharing h0, c0 (predict_sequences). No allocation once warmed up for N.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "mepnav/config.hpp"
#include "mepnav/nn/bf16.hpp"
#include "mepnav/nn/error_predictor.hpp"
#include "mepnav/nn/layers.hpp"
#include "mepnav/nn/safetensors.hpp"

namespace mepnav::nn {

/// The sizes a network is built from: network options plus horizon, history and the action scales
/// (all stored in a weights file's __metadata__).
struct NetworkShape {
  NetworkOptions network;
  int horizon = 20;          ///< H (label.horizon)
  int history_frames = 2;    ///< m+1 (label.history_frames)
  double v_max = 0.8;        ///< m/s (model.v_max); actions are divided by it inside the net
  double omega_max = 1.0;    ///< rad/s (model.omega_max)
  double dt = 0.1;           ///< s (model.dt): H x dt is the horizon in time; the path features' step
  CameraOptions camera;      ///< the frames' camera (camera:); used by the path features only

  static NetworkShape from_config(const Config& c) {
    NetworkShape s;
    s.network = c.network;
    s.horizon = c.label.horizon;
    s.history_frames = c.label.history_frames;
    s.v_max = c.model.v_max;
    s.omega_max = c.model.omega_max;
    s.dt = c.model.dt;
    s.camera = c.camera;
    return s;
  }
};

template <class Scalar>
class ModelErrorNet {
 public:
  using Mat = MatrixX<Scalar>;

  /// All activations of one forward pass of B samples (or N sequences), kept for backward. Buffers are
  /// Eigen-allocated (aligned the same way in every workspace, so that every thread's arithmetic is
  /// bit-identical) and only reallocated when the batch size changes.
  struct Workspace {
    int batch = 0;                       ///< B (training) or N (planning) of the last forward
    bool training = false;               ///< last forward was forward() (gates kept for backward)
    /// U, the image histories of the last forward (U = B unless samples shared them) and, for each of
    /// its B samples, the column of its history in the image branch's matrices (0..U-1)
    int image_batch = 0;
    std::vector<int> image_of_sample;
    bool images_identity = true;         ///< U = B and image_of_sample[b] = b
    /// per conv layer: (C*rows*cols, U), column = one image history (CHW)
    std::vector<Mat> conv_out;
    Mat cols, dcols;                     ///< im2col workspaces (largest layer)
    /// per conv layer with Conv2d::direct(): its weights as pack_direct_weights() packs them, once per
    /// image_branch call (empty for the others)
    std::vector<Mat> conv_packed;
    Mat fc1, fc2, init1, init2;          ///< (width, U)
    /// act_in: (action_inputs(), H*B), column t*B + b (time-major): rows 0-1 the normalised u_t, then
    /// the path features (path_features()); act1, act2: (act widths, H*B), the same columns
    Mat act_in, act1, act2;
    /// path features: (2 * heights * layers, H*B), per column the (column, row) coordinates of each
    /// height's point in each listed layer's map, height-major; NaN when behind the camera
    Eigen::MatrixXd path_uv;
    std::vector<Mat> d_path_map;         ///< per listed layer, dL/d(its ReLU map) via the path samples
    Mat hs, cs, gates;                   ///< LSTM, see Lstm<Scalar>
    VectorX<Scalar> lstm_packed;         ///< LSTM weights packed for its fused step (Lstm::pack)
    Mat head_in;                         ///< paper: (H*lstm_hidden, B), column b = [h_1; ...; h_H] of sample b
    /// per head layer output: paper (width, B), last (1, B); per_step (width, H*B), column t*B + b =
    /// step t+1 of sample b (time-major, as the LSTM's), last (1, H*B)
    std::vector<Mat> head;
    Mat step_out;                        ///< per_step: (H, B), element (t, b) = e~_{t+1} of sample b
    // backward
    Mat d_head_in, d_lstm_out, dgates, dh_run, dc_run, dh0, dc0, d_act2, d_act1;
    Mat d_init2, d_init1, d_fc2, d_fc1, d_flat;
    std::vector<Mat> d_head, d_conv;
    Mat d_act_in, d_image;               ///< input gradients (only with want_input_gradients)
    // planning
    VectorX<Scalar> h0c0;                ///< output of init2 for the last encoded image (2*lstm_hidden)
  };

  explicit ModelErrorNet(const NetworkShape& shape);

  const NetworkShape& shape() const { return shape_; }
  int horizon() const { return shape_.horizon; }
  int history_frames() const { return shape_.history_frames; }
  /// 3 * history_frames channels, image_rows x image_cols.
  int input_channels() const { return 3 * shape_.history_frames; }
  /// Scalars of one image sample: input_channels * image_rows * image_cols.
  std::size_t image_size() const { return image_size_; }
  /// network.output is per_step (else paper).
  bool per_step() const { return per_step_; }
  /// Head outputs per sample K: 1 (paper: tau~) or H (per_step: e~_1..e~_H).
  int outputs_per_sample() const { return per_step_ ? shape_.horizon : 1; }
  /// The head outputs of the last forward / predict_sequences on ws: (K, B) column-major, column b =
  /// sample b (paper: (1, B) = tau~; per_step: (H, B), element (t, b) = e~_{t+1}), i.e. element
  /// [b * K + k] of the data. These are what the training loss compares with the targets (tau, or
  /// e_1..e_H of labels.csv) and what backward's d_outputs refers to.
  const Mat& outputs(const Workspace& ws) const { return per_step_ ? ws.step_out : ws.head.back(); }
  /// network.path_layers is not empty.
  bool path_features() const { return !path_layers_.empty(); }
  /// Rows of the action branch's input per step: 2 (u_t) + path feature rows: 4 (pose) + for each
  /// height, for each listed layer, its channels + 1 (in-view flag).
  int action_inputs() const { return action_inputs_; }

  const ParameterLayout& layout() const { return layout_; }
  /// All parameters, flat, in layout() order, each tensor in PyTorch's row-major layout. The
  /// non-const access counts as a change of the parameters: with network.fc1_weights: bf16 the
  /// planning path then refuses to run until update_inference_weights() has re-made its copy.
  std::vector<Scalar>& parameters() {
    parameters_version_.value.fetch_add(1, std::memory_order_relaxed);
    return params_;
  }
  const std::vector<Scalar>& parameters() const { return params_; }

  /// Re-makes the planning path's copies of the parameters from parameters(): with
  /// network.fc1_weights: bf16 (ModelErrorNet<float> only) fc1.weight rounded to bfloat16 (Bf16Matrix,
  /// bf16.hpp), 4.6 MB for the default network; nothing otherwise. initialize(), assign_parameters()
  /// and load_weights() call it; call it after changing parameters() by other means.
  void update_inference_weights();
  /// The planning path (encode_image) multiplies by a bf16 copy of fc1's weights
  /// (network.fc1_weights: bf16, float networks only); forward() and backward() never do.
  bool fc1_in_bf16() const;
  /// That copy (empty unless fc1_in_bf16()).
  const Bf16Matrix& fc1_bf16() const { return fc1_bf16_; }

  /// Seeded initialisation: He (Kaiming) uniform for layers followed by (leaky) ReLU, Xavier (Glorot)
  /// uniform for the others and the LSTM, biases zero. Same seed -> same weights on any machine (the
  /// random numbers come from std::mt19937_64 mapped to [0, 1) by hand, not from a std distribution).
  void initialize(std::uint64_t seed);

  /// Training / per-sample forward for B samples.
  ///   images:  B x C x rows x cols, NCHW contiguous, already normalised (image_input.hpp);
  ///   actions: B x H x 2 raw commands (v m/s, omega rad/s), element [(b*H + t)*2 + {0, 1}];
  ///   tau:     B predicted model errors tau~ (metres): paper the head's output, per_step max_t e~_t.
  /// The head outputs themselves (e~_t for per_step) are in outputs(ws) afterwards.
  void forward(const Scalar* images, const Scalar* actions, int B, Workspace& ws, Scalar* tau) const;

  /// The same for B samples that share U <= B image histories (train.state_group: a state's executed
  /// sequence and its counterfactuals have one image history, so the image branch runs once for all
  /// of them, and backward sums their gradients into it before the CNN's backward pass).
  ///   images:          U x C x rows x cols, NCHW contiguous, as above;
  ///   image_of_sample: B values in [0, U): sample b's history is image image_of_sample[b];
  ///   actions, tau:    B samples, as above.
  /// With U = B and image_of_sample[b] = b this is forward() above, bit for bit. Throws
  /// std::invalid_argument for an index outside [0, U).
  void forward(const Scalar* images, int U, const int* image_of_sample, const Scalar* actions, int B, Workspace& ws,
               Scalar* tau) const;

  /// Backward of the last forward(ws). images: the same pointer (U histories) the forward got.
  /// d_outputs: dL/d(head outputs), K = outputs_per_sample() values
  /// per sample in the layout of outputs(ws) (element [b * K + k]; paper: dL/dtau~ of sample b).
  /// ADDS dL/dtheta into grad (layout().size()). With want_input_gradients, also fills ws.d_image
  /// (image_size(), U: a shared history gets the sum over its samples) and ws.d_act_in (action_inputs(), H*B, time-major; rows 0-1 w.r.t. the
  /// NORMALISED actions, divide by v_max / omega_max for raw units; with path features these rows
  /// leave out the actions' effect through the path, which moves the sampled points).
  void backward(const Scalar* images, const Scalar* d_outputs, Workspace& ws, Scalar* grad,
                bool want_input_gradients = false) const;

  /// Planning path, step 1: the image branch on one history (image_size() scalars, normalised CHW),
  /// stores h0, c0 in ws. With fc1_in_bf16(), fc1's product uses the bf16 copy (bf16_matvec: the
  /// rounded weights times the float input, accumulated in float) and throws mepnav::Error if the
  /// parameters changed since update_inference_weights().
  void encode_image(const Scalar* image, Workspace& ws) const;
  /// Planning path, step 2: N sequences sharing the last encoded h0, c0, as one batch.
  ///   v, omega: (N, H) column-major, element (i, t) = command t of sequence i (raw units);
  ///   tau: N outputs tau~ (per_step: max_t e~_t; the e~_t are in outputs(ws)). Allocates only when N
  ///   differs from the last call (a warm workspace never does).
  void predict_sequences(const Eigen::Ref<const Eigen::Array<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& v,
                         const Eigen::Ref<const Eigen::Array<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& omega,
                         Workspace& ws, Scalar* tau) const;

 private:
  // -> ws.init2; inference: encode_image's call (fc1 in bf16 with fc1_in_bf16())
  void image_branch(const Scalar* images, int B, Workspace& ws, bool inference = false) const;
  void sequence_branch(int N, Workspace& ws, Scalar* tau) const;        // ws.act_in, hs/cs block 0 set
  void reserve(int B, Workspace& ws, bool training) const;
  // Both forward()s past their map: U histories, ws.image_of_sample already holds the B samples' map
  // (identity: it is 0..B-1 with U = B).
  void forward_histories(const Scalar* images, int U, bool identity, const Scalar* actions, int B, Workspace& ws,
                         Scalar* tau) const;
  // Path features: fills ws.act_in rows 2.. from rows 0-1 (the N sequences' actions) and the listed
  // layers' maps in ws.conv_out: sample n reads map column ws.image_of_sample[n] (per_sample_maps,
  // training) or column 0 (planning: one image for all sequences).
  void path_inputs(int N, bool per_sample_maps, Workspace& ws) const;
  // Backward of path_inputs for B samples: ws.d_act_in's path rows -> ws.d_path_map (map, U), each
  // sample into its history's column.
  void path_backward(int B, Workspace& ws) const;

  NetworkShape shape_;
  ParameterLayout layout_;
  std::vector<Scalar> params_;
  std::size_t image_size_ = 0;
  bool per_step_ = false;
  int action_inputs_ = 2;
  std::vector<int> path_layers_;        ///< 0-based conv layer indices
  /// Per listed layer: image coordinate u -> layer coordinate u * path_scale_ + path_offset_ (the
  /// composition of conv layers 1..l's centring maps, the same for rows and columns).
  std::vector<double> path_scale_, path_offset_;
  /// (lateral offset m, height m) of each sampled point, offsets outer, heights inner.
  std::vector<std::pair<double, double>> path_points_;
  // The camera as the network image sees it: intrinsics scaled from the camera's image to
  // image_cols x image_rows (pixel centres kept: u_net = (u + 0.5) cols / width - 0.5).
  double fx_ = 1, fy_ = 1, cx_ = 0, cy_ = 0, sin_pitch_ = 0, cos_pitch_ = 1, mount_height_ = 0, mount_forward_ = 0;
  std::vector<Conv2d<Scalar>> convs_;
  Linear<Scalar> fc1_, fc2_, init1_, init2_, act1_, act2_;
  Lstm<Scalar> lstm_;
  std::vector<Linear<Scalar>> head_;
  // Counts non-const parameters() calls. Atomic because several threads take parameters() at once
  // (the trainer's Adam threads, each for its range); copied by value with the net.
  struct ChangeCounter {
    std::atomic<std::uint64_t> value{0};
    ChangeCounter() = default;
    ChangeCounter(const ChangeCounter& other) : value(other.value.load(std::memory_order_relaxed)) {}
    ChangeCounter& operator=(const ChangeCounter& other) {
      value.store(other.value.load(std::memory_order_relaxed), std::memory_order_relaxed);
      return *this;
    }
  };
  Bf16Matrix fc1_bf16_;                  ///< fc1.weight in bf16 (fc1_in_bf16() only)
  ChangeCounter parameters_version_;
  std::uint64_t fc1_bf16_version_ = 0;   ///< parameters_version_ when fc1_bf16_ was made
};

extern template class ModelErrorNet<float>;
extern template class ModelErrorNet<double>;

// ---------------------------------------------------------------------------------------------------
// Weights files (safetensors, docs/network.md "Weights file").

/// The __metadata__ a mepnav weights file carries: "format" = "mepnav.model_error_net", "network"
/// (NetworkOptions as JSON), "horizon", "history_frames", "v_max", "omega_max", "dt" (since session
/// 6; checked against model.dt when present), with path features "camera" (CameraOptions as JSON),
/// and any extra entries (the trainer adds "training", a JSON string).
std::map<std::string, std::string> weights_metadata(const NetworkShape& shape);

/// Writes the network's parameters (atomically) under their PyTorch names, F32, with weights_metadata
/// plus extra_metadata.
void save_weights(const ModelErrorNet<float>& net, const std::string& path,
                  const std::map<std::string, std::string>& extra_metadata = {});

/// Loads parameters into net. Checks every tensor's presence and shape against the network the net
/// was built for, rejects extra tensors, and if the file has mepnav __metadata__, checks that horizon,
/// history_frames, v_max, omega_max and every network option agree (network.output absent from an
/// older file's metadata means paper). A PyTorch-written file (no __metadata__) is accepted
/// when names and shapes match. Throws mepnav::Error naming the file and the tensor or key.
/// Returns the file's __metadata__.
std::map<std::string, std::string> load_weights(ModelErrorNet<float>& net, const std::string& path);

/// The checks of load_weights on an already parsed file, then copies the tensors named prefix + NAME
/// into net (the checkpoint keeps several parameter sets in one file under prefixes; with a non-empty
/// prefix, tensors with other prefixes are ignored). `file` is used in error messages.
void assign_parameters(ModelErrorNet<float>& net, const std::string& file, const SafetensorsFile& contents,
                       const std::string& prefix = "");
/// The parameters as safetensors tensors named prefix + NAME.
void add_parameters(const ModelErrorNet<float>& net, SafetensorsFile& contents, const std::string& prefix = "");

/// Reads action sequences for prediction: a CSV with one sequence per row and the header
/// v_0,omega_0,...,v_{H-1},omega_{H-1} (m/s, rad/s; columns found by name, other columns ignored).
/// Fills v, omega as (rows, H) column-major. Throws mepnav::Error naming file, line and column for a
/// missing column, a bad number, or a v_H column (a sequence longer than the network's horizon).
void read_action_sequences(const std::string& path, int horizon, Eigen::ArrayXXf& v, Eigen::ArrayXXf& omega);

// ---------------------------------------------------------------------------------------------------
/// mepnav::ErrorPredictor backed by ModelErrorNet<float> (the planner's view of the network).
class ModelErrorPredictor : public ErrorPredictor {
 public:
  explicit ModelErrorPredictor(std::shared_ptr<const ModelErrorNet<float>> net);
  int horizon() const override { return net_->horizon(); }
  int history_frames() const override { return net_->history_frames(); }
  /// Preprocesses with nn::preprocess_frame + nn::frames_to_input (image_input.hpp), then runs the
  /// image branch once.
  void set_image_history(const std::vector<cv::Mat>& frames) override;
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override;
  const ModelErrorNet<float>& net() const { return *net_; }
  /// The head outputs of the last predict(): net().outputs() of its workspace, (K, N) column-major
  /// (per_step: element (t, i) = e~_{t+1} of sequence i; paper: (1, N) = tau~).
  const MatrixX<float>& outputs() const { return net_->outputs(ws_); }

 private:
  std::shared_ptr<const ModelErrorNet<float>> net_;
  ModelErrorNet<float>::Workspace ws_;
  std::vector<std::uint8_t> frames_u8_;
  std::vector<float> input_;
  bool have_image_ = false;
};

}  // namespace mepnav::nn

namespace mepnav {

/// Loads a weights file (mepnav- or PyTorch-written safetensors) for the network described by config
/// (network:, label.horizon, label.history_frames, model.v_max / omega_max). Throws mepnav::Error
/// naming the file (and tensor or key) when it cannot be read or does not fit the configuration.
/// weights_path may be a comma-separated list of files (the CLIs' --weights A,B,C): see the overload
/// below. A single file (no comma) gives exactly the one network's predictor.
std::unique_ptr<ErrorPredictor> load_error_predictor(const std::string& weights_path, const Config& config);

/// One file: the network's predictor (nn::ModelErrorPredictor). Several: an nn::EnsemblePredictor over
/// them (include/mepnav/nn/ensemble.hpp), tau~ = mean + reward.ensemble_kappa * population std over the
/// members. Every file must fit the configuration; an error names the file.
std::unique_ptr<ErrorPredictor> load_error_predictor(const std::vector<std::string>& weights_paths,
                                                     const Config& config);

/// "a.safetensors,b.safetensors" -> {"a.safetensors", "b.safetensors"} (spaces around entries removed).
/// Throws mepnav::Error (field --weights) for an empty entry.
std::vector<std::string> split_weights_list(const std::string& list);

}  // namespace mepnav
