// ModelErrorNet forward/backward (float and double), weights files, and the ErrorPredictor adapter.
#include "mepnav/nn/model_error_net.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>

#include "mepnav/camera.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/csv.hpp"
#include "mepnav/nn/ensemble.hpp"
#include "mepnav/nn/image_input.hpp"
#include "mepnav/nn/look_back.hpp"

namespace mepnav::nn {

namespace {

/// Columns per block of the per-step head in planning (sequence_branch): wide_product's own column
/// step for the head's 64-deep first layer (24576 / 64), so both cut the columns alike.
constexpr int kPlanningHeadBlock = 384;

void check_shape(const NetworkShape& s) {
  auto problems = check(s.network);
  if (s.horizon < 1) problems.push_back({"label.horizon", "must be >= 1"});
  if (s.history_frames < 1) problems.push_back({"label.history_frames", "must be >= 1"});
  if (!(s.v_max > 0) || !std::isfinite(s.v_max)) problems.push_back({"model.v_max", "must be > 0"});
  if (!(s.omega_max > 0) || !std::isfinite(s.omega_max)) problems.push_back({"model.omega_max", "must be > 0"});
  if (!(s.dt > 0) || !std::isfinite(s.dt)) problems.push_back({"model.dt", "must be > 0"});
  if (!problems.empty()) {
    std::string key = problems.front().first;
    if (key.find('.') == std::string::npos) key = "network." + key;
    throw Error(SourceLocation{"", 0, 0, key}, problems.front().second);
  }
}

// Portable uniform in [0, 1): std::uniform_real_distribution is implementation-defined.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

template <class Scalar>
ModelErrorNet<Scalar>::ModelErrorNet(const NetworkShape& shape)
    : shape_(shape), per_step_(shape.network.output == NetworkOutput::kPerStep) {
  check_shape(shape_);
  const auto& n = shape_.network;
  int channels = input_channels(), rows = n.image_rows, cols = n.image_cols;
  image_size_ = flatten_size(channels, rows, cols);
  for (std::size_t l = 0; l < n.conv_channels.size(); ++l) {
    convs_.emplace_back(layout_, "conv" + std::to_string(l + 1), channels, n.conv_channels[l], n.conv_kernels[l],
                        n.conv_strides[l], rows, cols);
    channels = convs_.back().out_channels;
    rows = convs_.back().out_rows;
    cols = convs_.back().out_cols;
  }
  const int flat = static_cast<int>(flatten_size(channels, rows, cols));
  fc1_ = Linear<Scalar>(layout_, "fc1", flat, n.image_fc);
  fc2_ = Linear<Scalar>(layout_, "fc2", n.image_fc, n.image_embedding);
  init1_ = Linear<Scalar>(layout_, "init1", n.image_embedding, n.init_hidden);
  init2_ = Linear<Scalar>(layout_, "init2", n.init_hidden, 2 * n.lstm_hidden);
  // Path features (docs/network.md, "Path features"): 4 pose rows, then per height, per listed layer,
  // its channels and an in-view flag.
  action_inputs_ = 2;
  if (!n.path_layers.empty()) {
    action_inputs_ += 4;
    for (int l : n.path_layers) {
      path_layers_.push_back(l - 1);  // check() keeps them in 1..K
      // Valid, strided convolutions: output (c, r) is centred on input (s c + (k-1)/2, s r + (k-1)/2),
      // so layer k maps u to (u - (k_k - 1) / 2) / s_k; compose layers 1..l once here.
      double scale = 1, offset = 0;
      for (std::size_t k = 0; k < static_cast<std::size_t>(l); ++k) {
        const auto& c = convs_[k];
        scale /= c.stride;
        offset = (offset - 0.5 * (c.kernel - 1)) / c.stride;
      }
      path_scale_.push_back(scale);
      path_offset_.push_back(offset);
    }
    for (double offset : n.path_offsets)
      for (double height : n.path_heights) path_points_.emplace_back(offset, height);
    for (std::size_t h = 0; h < path_points_.size(); ++h)
      for (int l : path_layers_) action_inputs_ += convs_[static_cast<std::size_t>(l)].out_channels + 1;
    const PinholeCamera camera(shape_.camera);  // throws on bad camera options
    const double sx = static_cast<double>(n.image_cols) / camera.width();
    const double sy = static_cast<double>(n.image_rows) / camera.height();
    fx_ = camera.fx() * sx;
    fy_ = camera.fy() * sy;
    cx_ = (camera.cx() + 0.5) * sx - 0.5;
    cy_ = (camera.cy() + 0.5) * sy - 0.5;
    sin_pitch_ = std::sin(camera.pitch());
    cos_pitch_ = std::cos(camera.pitch());
    mount_height_ = camera.mount_height();
    mount_forward_ = camera.mount_forward();
  }
  act1_ = Linear<Scalar>(layout_, "act1", action_inputs_, n.action_hidden);
  act2_ = Linear<Scalar>(layout_, "act2", n.action_hidden, n.action_embedding);
  lstm_ = Lstm<Scalar>(layout_, "lstm", n.action_embedding, n.lstm_hidden);
  // paper: the head sees [h_1; ...; h_H]; per_step: one h_t at a time.
  int in = per_step_ ? n.lstm_hidden : shape_.horizon * n.lstm_hidden;
  for (std::size_t i = 0; i <= n.head_hidden.size(); ++i) {
    const int out = i < n.head_hidden.size() ? n.head_hidden[i] : 1;
    head_.emplace_back(layout_, "head" + std::to_string(i + 1), in, out);
    in = out;
  }
  params_.assign(layout_.size(), Scalar(0));
  update_inference_weights();
}

template <class Scalar>
void ModelErrorNet<Scalar>::initialize(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const std::string last_head = "head" + std::to_string(head_.size()) + ".";
  for (const auto& p : layout_.entries()) {
    Scalar* w = params_.data() + p.offset;
    if (ends_with(p.name, ".bias") || p.name.rfind("lstm.bias", 0) == 0) {
      std::fill(w, w + p.size, Scalar(0));
      continue;
    }
    // He for layers followed by a (leaky) ReLU, Xavier for linear outputs and the LSTM.
    const bool he = p.name.rfind("conv", 0) == 0 || p.name.rfind("fc1.", 0) == 0 ||
                    p.name.rfind("init1.", 0) == 0 || p.name.rfind("act1.", 0) == 0 ||
                    (p.name.rfind("head", 0) == 0 && p.name.rfind(last_head, 0) != 0);
    const double bound = he ? std::sqrt(6.0 / p.fan_in) : std::sqrt(6.0 / (p.fan_in + p.fan_out));
    for (std::size_t i = 0; i < p.size; ++i) w[i] = static_cast<Scalar>((2.0 * uniform01(rng) - 1.0) * bound);
  }
  parameters_version_.value.fetch_add(1, std::memory_order_relaxed);
  update_inference_weights();
}

template <class Scalar>
bool ModelErrorNet<Scalar>::fc1_in_bf16() const {
  return std::is_same<Scalar, float>::value && shape_.network.fc1_weights == Fc1Weights::kBf16;
}

template <class Scalar>
void ModelErrorNet<Scalar>::update_inference_weights() {
  if constexpr (std::is_same<Scalar, float>::value) {
    if (fc1_in_bf16()) fc1_bf16_.assign(params_.data() + fc1_.weight, fc1_.out, fc1_.in);
  }
  fc1_bf16_version_ = parameters_version_.value.load(std::memory_order_relaxed);
}

template <class Scalar>
void ModelErrorNet<Scalar>::reserve(int B, Workspace& ws, bool training) const {
  // Eigen's resize is a no-op when the size does not change, so a warmed-up workspace never allocates.
  const int T = shape_.horizon, Hd = shape_.network.lstm_hidden;
  const auto& n = shape_.network;
  ws.batch = B;
  ws.training = training;
  ws.act_in.resize(action_inputs_, T * B);
  if (path_features()) ws.path_uv.resize(2 * static_cast<Eigen::Index>(path_points_.size() * path_layers_.size()), T * B);
  ws.act1.resize(n.action_hidden, T * B);
  ws.act2.resize(n.action_embedding, T * B);
  ws.hs.resize(Hd, (T + 1) * B);
  ws.cs.resize(Hd, (T + 1) * B);
  ws.gates.resize(4 * Hd, T * B);
  // The per-step head runs on all H*B LSTM outputs at once (time-major columns, like the LSTM's).
  const int head_cols = per_step_ ? T * B : B;
  if (per_step_) ws.step_out.resize(T, B);
  else ws.head_in.resize(T * Hd, B);
  ws.head.resize(head_.size());
  // Planning with per-step outputs: the hidden head layers hold one column block (sequence_branch),
  // the last one all H*B outputs.
  const bool blocked = per_step_ && !training;
  for (std::size_t i = 0; i < head_.size(); ++i) {
    const bool last = i + 1 == head_.size();
    ws.head[i].resize(head_[i].out, blocked && !last ? std::min<int>(kPlanningHeadBlock, head_cols) : head_cols);
  }
  if (!training) return;
  ws.d_head.resize(head_.size());
  for (std::size_t i = 0; i < head_.size(); ++i) ws.d_head[i].resize(head_[i].out, head_cols);
  if (!per_step_) ws.d_head_in.resize(T * Hd, B);
  ws.d_lstm_out.resize(Hd, T * B);
  ws.dgates.resize(4 * Hd, T * B);
  ws.dh_run.resize(Hd, B);
  ws.dc_run.resize(Hd, B);
  ws.dh0.resize(Hd, B);
  ws.dc0.resize(Hd, B);
  ws.d_act2.resize(n.action_embedding, T * B);
  ws.d_act1.resize(n.action_hidden, T * B);
  ws.d_act_in.resize(action_inputs_, T * B);
  ws.d_path_map.resize(path_layers_.size());
}

namespace {

// One bilinear sample of a (rows, cols) map at (u, v) (column, row; pixel centres at integers), zero
// outside the map (PyTorch grid_sample with align_corners and zero padding). Calls f(index, weight)
// for each of the up to four corners inside the map.
template <class F> void bilinear_corners(double u, double v, int rows, int cols, F&& f) {
  if (!(u > -1.0 && u < cols && v > -1.0 && v < rows)) return;  // also NaN
  const double x0 = std::floor(u), y0 = std::floor(v);
  const double ax = u - x0, ay = v - y0;
  const int ix = static_cast<int>(x0), iy = static_cast<int>(y0);
  const double w[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
  const int dx[4] = {0, 1, 0, 1}, dy[4] = {0, 0, 1, 1};
  for (int k = 0; k < 4; ++k) {
    const int x = ix + dx[k], y = iy + dy[k];
    if (x >= 0 && x < cols && y >= 0 && y < rows && w[k] != 0.0) f(y * cols + x, w[k]);
  }
}

}  // namespace

template <class Scalar>
void ModelErrorNet<Scalar>::path_inputs(int N, bool per_sample_maps, Workspace& ws) const {
  const int T = shape_.horizon;
  const double dt = shape_.dt, length = shape_.v_max * T * dt;
  const std::size_t heights = path_points_.size(), layers = path_layers_.size();
  for (int n = 0; n < N; ++n) {
    const Eigen::Index map_col = per_sample_maps ? ws.image_of_sample[static_cast<std::size_t>(n)] : 0;
    double x = 0, y = 0, yaw = 0;  // the robot frame at the image's time (Eq. 2 from the origin)
    for (int t = 0; t < T; ++t) {
      const Eigen::Index j = static_cast<Eigen::Index>(t) * N + n;
      const double v = static_cast<double>(ws.act_in(0, j)) * shape_.v_max;
      const double omega = static_cast<double>(ws.act_in(1, j)) * shape_.omega_max;
      x += dt * v * std::cos(yaw);
      y += dt * v * std::sin(yaw);
      yaw += dt * omega;
      Eigen::Index row = 2;
      ws.act_in(row++, j) = static_cast<Scalar>(x / length);
      ws.act_in(row++, j) = static_cast<Scalar>(y / length);
      ws.act_in(row++, j) = static_cast<Scalar>(std::cos(yaw));
      ws.act_in(row++, j) = static_cast<Scalar>(std::sin(yaw));
      for (std::size_t h = 0; h < heights; ++h) {
        // The point, path_offsets to the left of the path, in the optical frame (camera.hpp: x_c
        // right, y_c down, z_c forward).
        const double lateral = path_points_[h].first;
        const double px = x - lateral * std::sin(yaw) - mount_forward_, py = y + lateral * std::cos(yaw);
        const double pz = path_points_[h].second - mount_height_;
        const double xc = -py, yc = -sin_pitch_ * px - cos_pitch_ * pz, zc = cos_pitch_ * px - sin_pitch_ * pz;
        const bool in_front = zc > 1e-3;
        double u = in_front ? fx_ * xc / zc + cx_ : std::numeric_limits<double>::quiet_NaN();
        double w = in_front ? fy_ * yc / zc + cy_ : std::numeric_limits<double>::quiet_NaN();
        for (std::size_t li = 0; li < layers; ++li) {
          const auto l = static_cast<std::size_t>(path_layers_[li]);
          const double ul = u * path_scale_[li] + path_offset_[li], vl = w * path_scale_[li] + path_offset_[li];
          const auto& conv = convs_[l];
          const Eigen::Index uv_row = 2 * static_cast<Eigen::Index>(h * layers + li);
          ws.path_uv(uv_row, j) = ul;
          ws.path_uv(uv_row + 1, j) = vl;
          const int plane = conv.out_rows * conv.out_cols;
          const Scalar* map = ws.conv_out[l].col(map_col).data();
          for (int c = 0; c < conv.out_channels; ++c) ws.act_in(row + c, j) = Scalar(0);
          bilinear_corners(ul, vl, conv.out_rows, conv.out_cols, [&](int index, double weight) {
            for (int c = 0; c < conv.out_channels; ++c)
              ws.act_in(row + c, j) += static_cast<Scalar>(weight) * map[static_cast<std::size_t>(c) * plane + index];
          });
          row += conv.out_channels;
          const bool in_view = ul >= 0 && ul <= conv.out_cols - 1 && vl >= 0 && vl <= conv.out_rows - 1;
          ws.act_in(row++, j) = in_view ? Scalar(1) : Scalar(0);
        }
      }
    }
  }
}

template <class Scalar>
void ModelErrorNet<Scalar>::path_backward(int B, Workspace& ws) const {
  const int T = shape_.horizon;
  const std::size_t heights = path_points_.size(), layers = path_layers_.size();
  for (std::size_t li = 0; li < layers; ++li) {
    const auto l = static_cast<std::size_t>(path_layers_[li]);
    ws.d_path_map[li].setZero(static_cast<Eigen::Index>(convs_[l].output_size()), ws.image_batch);
  }
  for (int b = 0; b < B; ++b)
    for (int t = 0; t < T; ++t) {
      const Eigen::Index j = static_cast<Eigen::Index>(t) * B + b;
      Eigen::Index row = 6;
      for (std::size_t h = 0; h < heights; ++h)
        for (std::size_t li = 0; li < layers; ++li) {
          const auto& conv = convs_[static_cast<std::size_t>(path_layers_[li])];
          const Eigen::Index uv_row = 2 * static_cast<Eigen::Index>(h * layers + li);
          const int plane = conv.out_rows * conv.out_cols;
          Scalar* d_map = ws.d_path_map[li].col(ws.image_of_sample[static_cast<std::size_t>(b)]).data();
          bilinear_corners(ws.path_uv(uv_row, j), ws.path_uv(uv_row + 1, j), conv.out_rows, conv.out_cols, [&](int index, double weight) {
                             for (int c = 0; c < conv.out_channels; ++c)
                               d_map[static_cast<std::size_t>(c) * plane + index] +=
                                   static_cast<Scalar>(weight) * ws.d_act_in(row + c, j);
                           });
          row += conv.out_channels + 1;
        }
    }
}

template <class Scalar>
void ModelErrorNet<Scalar>::image_branch(const Scalar* images, int B, Workspace& ws, bool inference) const {
  const Scalar* p = params_.data();
  std::size_t cols_size = 0;
  for (const auto& c : convs_) cols_size = std::max(cols_size, c.workspace_size());
  ws.cols.resize(static_cast<Eigen::Index>(cols_size), 1);
  ws.conv_out.resize(convs_.size());
  for (std::size_t l = 0; l < convs_.size(); ++l)
    ws.conv_out[l].resize(static_cast<Eigen::Index>(convs_[l].output_size()), B);
  ws.fc1.resize(fc1_.out, B);
  ws.fc2.resize(fc2_.out, B);
  ws.init1.resize(init1_.out, B);
  ws.init2.resize(init2_.out, B);
  // The direct convolutions' packed weights, once for the B samples (the same values as the per-call
  // packing of Conv2d::forward, so the same bits).
  ws.conv_packed.resize(convs_.size());
  for (std::size_t l = 0; l < convs_.size(); ++l) {
    if constexpr (std::is_same<Scalar, float>::value) {
      if (convs_[l].direct()) {
        ws.conv_packed[l].resize(static_cast<Eigen::Index>(convs_[l].packed_weights_size()), 1);
        convs_[l].pack_direct_weights(p, ws.conv_packed[l].data());
        continue;
      }
    }
    ws.conv_packed[l].resize(0, 1);
  }
  for (int b = 0; b < B; ++b) {
    const Scalar* x = images + static_cast<std::size_t>(b) * image_size_;
    for (std::size_t l = 0; l < convs_.size(); ++l) {
      Scalar* y = ws.conv_out[l].col(b).data();
      convs_[l].forward(p, x, y, ws.cols.data(), ws.conv_packed[l].size() ? ws.conv_packed[l].data() : nullptr);
      relu_inplace(y, convs_[l].output_size());
      x = y;
    }
  }
  bool fc1_done = false;
  if constexpr (std::is_same<Scalar, float>::value) {
    if (inference && fc1_in_bf16()) {
      // The planning path's fc1 reads half the bytes (its weights are 9.2 MB of float for the default
      // network, read once per image: memory-bound); same bias, added after the product as forward does.
      for (int b = 0; b < B; ++b) bf16_matvec(fc1_bf16_, ws.conv_out.back().col(b).data(), ws.fc1.col(b).data());
      ws.fc1.colwise() += Eigen::Map<const VectorX<Scalar>>(p + fc1_.bias, fc1_.out);
      fc1_done = true;
    }
  }
  if (!fc1_done) fc1_.forward(p, ws.conv_out.back(), ws.fc1);
  relu_inplace(ws.fc1);
  fc2_.forward(p, ws.fc1, ws.fc2);
  init1_.forward(p, ws.fc2, ws.init1);
  relu_inplace(ws.init1);
  init2_.forward(p, ws.init1, ws.init2);
}

template <class Scalar>
void ModelErrorNet<Scalar>::sequence_branch(int N, Workspace& ws, Scalar* tau) const {
  const Scalar* p = params_.data();
  const int T = shape_.horizon, Hd = shape_.network.lstm_hidden;
  act1_.forward(p, ws.act_in, ws.act1);
  relu_inplace(ws.act1);
  act2_.forward(p, ws.act1, ws.act2);
  lstm_.forward(p, ws.act2, T, N, ws.hs, ws.cs, ws.gates, &ws.lstm_packed, /*keep_gates=*/ws.training);
  const Scalar slope = static_cast<Scalar>(shape_.network.leaky_slope);
  if (per_step_) {
    // The head on every LSTM output: columns N..(T+1)N-1 of hs are h_1..h_T of all sequences, already
    // time-major and contiguous, so head1 reads them in place. e~_{t+1} of sequence n is column t*N + n.
    const Eigen::Index columns = static_cast<Eigen::Index>(T) * N;
    const auto lstm_out = ws.hs.middleCols(N, columns);
    // LeakyReLU as max(x, slope x), which equals it for 0 <= slope <= 1 (network.leaky_slope's range)
    // and vectorises: these are H times the paper head's activations.
    auto leaky = [slope](auto&& m) { m.array() = m.array().max(slope * m.array()); };
    if (ws.training) {
      // Training keeps every layer's H*B outputs for the backward pass.
      for (std::size_t i = 0; i < head_.size(); ++i) {
        if (i == 0) head_[i].forward(p, lstm_out, ws.head[i]);
        else head_[i].forward(p, ws.head[i - 1], ws.head[i]);
        if (i + 1 < head_.size()) leaky(ws.head[i]);
      }
    } else {
      // Planning keeps nothing for a backward pass, so the whole head runs over one block of
      // kPlanningHeadBlock columns at a time: the hidden layers' blocks (64 x 384 floats = 96 KB for
      // the default head) stay in cache from one layer to the next, where the full (64, H*N) output
      // (1.3 MB at H = 40, N = 128) went out to memory and back for the activation and again for the
      // next layer. A column's arithmetic does not depend on the others' (wide_product blocks the
      // columns itself), so the outputs are the same bits as unblocked.
      for (Eigen::Index c0 = 0; c0 < columns; c0 += kPlanningHeadBlock) {
        const Eigen::Index cb = std::min<Eigen::Index>(kPlanningHeadBlock, columns - c0);
        for (std::size_t i = 0; i < head_.size(); ++i) {
          const bool last = i + 1 == head_.size();
          auto out = last ? ws.head[i].middleCols(c0, cb) : ws.head[i].leftCols(cb);
          if (i == 0) head_[i].forward(p, lstm_out.middleCols(c0, cb), out);
          else head_[i].forward(p, ws.head[i - 1].leftCols(cb), out);
          if (!last) leaky(out);
        }
      }
    }
    // tau~ = max_t e~_t (Eq. 1: tau is the largest per-step deviation).
    const Scalar* e = ws.head.back().data();
    Eigen::Map<Eigen::Array<Scalar, Eigen::Dynamic, 1>> out(tau, N);
    out = Eigen::Map<const Eigen::Array<Scalar, Eigen::Dynamic, 1>>(e, N);
    for (int t = 1; t < T; ++t)
      out = out.max(Eigen::Map<const Eigen::Array<Scalar, Eigen::Dynamic, 1>>(e + static_cast<std::size_t>(t) * N, N));
    for (int t = 0; t < T; ++t)
      ws.step_out.row(t) = Eigen::Map<const Eigen::Matrix<Scalar, 1, Eigen::Dynamic>>(e + static_cast<std::size_t>(t) * N, N);
    return;
  }
  // The head sees the H outputs of one sequence concatenated in time order (paper: "we flatten the
  // output of the LSTM into a single feature vector").
  for (int t = 0; t < T; ++t)
    ws.head_in.middleRows(static_cast<Eigen::Index>(t) * Hd, Hd) =
        ws.hs.middleCols(static_cast<Eigen::Index>(t + 1) * N, N);
  for (std::size_t i = 0; i < head_.size(); ++i) {
    head_[i].forward(p, i == 0 ? ws.head_in : ws.head[i - 1], ws.head[i]);
    if (i + 1 < head_.size()) leaky_relu_inplace(ws.head[i].data(), static_cast<std::size_t>(ws.head[i].size()), slope);
  }
  for (int j = 0; j < N; ++j) tau[j] = ws.head.back()(0, j);
}

template <class Scalar>
void ModelErrorNet<Scalar>::forward(const Scalar* images, const Scalar* actions, int B, Workspace& ws,
                                    Scalar* tau) const {
  ws.image_of_sample.resize(static_cast<std::size_t>(std::max(B, 0)));
  for (int b = 0; b < B; ++b) ws.image_of_sample[static_cast<std::size_t>(b)] = b;
  forward_histories(images, B, /*identity=*/true, actions, B, ws, tau);
}

template <class Scalar>
void ModelErrorNet<Scalar>::forward(const Scalar* images, int U, const int* image_of_sample, const Scalar* actions,
                                    int B, Workspace& ws, Scalar* tau) const {
  if (U < 0 || U > B || (B > 0 && U == 0))
    throw std::invalid_argument("ModelErrorNet::forward: " + std::to_string(U) + " image histories for " +
                                std::to_string(B) + " samples (need 1..B)");
  ws.image_of_sample.resize(static_cast<std::size_t>(B));
  bool identity = U == B;
  for (int b = 0; b < B; ++b) {
    const int u = image_of_sample[b];
    if (u < 0 || u >= U)
      throw std::invalid_argument("ModelErrorNet::forward: sample " + std::to_string(b) + " refers to image history " +
                                  std::to_string(u) + ", outside [0, " + std::to_string(U) + ")");
    ws.image_of_sample[static_cast<std::size_t>(b)] = u;
    identity = identity && u == b;
  }
  forward_histories(images, U, identity, actions, B, ws, tau);
}

template <class Scalar>
void ModelErrorNet<Scalar>::forward_histories(const Scalar* images, int U, bool identity, const Scalar* actions, int B,
                                              Workspace& ws, Scalar* tau) const {
  const int T = shape_.horizon, Hd = shape_.network.lstm_hidden;
  reserve(B, ws, true);
  ws.image_batch = U;
  ws.images_identity = identity;
  image_branch(images, U, ws);
  if (identity) {
    ws.hs.leftCols(B) = ws.init2.topRows(Hd);
    ws.cs.leftCols(B) = ws.init2.bottomRows(Hd);
  } else {
    // Every sample's LSTM starts from its history's (h0, c0) (paper: the image branch's output
    // initialises the LSTM), so samples of one history start alike.
    for (int b = 0; b < B; ++b) {
      const Eigen::Index u = ws.image_of_sample[static_cast<std::size_t>(b)];
      ws.hs.col(b) = ws.init2.col(u).head(Hd);
      ws.cs.col(b) = ws.init2.col(u).tail(Hd);
    }
  }
  const Scalar inv_v = static_cast<Scalar>(1.0 / shape_.v_max), inv_w = static_cast<Scalar>(1.0 / shape_.omega_max);
  for (int b = 0; b < B; ++b)
    for (int t = 0; t < T; ++t) {
      const Scalar* a = actions + (static_cast<std::size_t>(b) * T + t) * 2;
      ws.act_in(0, t * B + b) = a[0] * inv_v;
      ws.act_in(1, t * B + b) = a[1] * inv_w;
    }
  if (path_features()) path_inputs(B, /*per_sample_maps=*/true, ws);
  sequence_branch(B, ws, tau);
}

template <class Scalar>
void ModelErrorNet<Scalar>::backward(const Scalar* images, const Scalar* d_outputs, Workspace& ws, Scalar* grad,
                                     bool want_input_gradients) const {
  const Scalar* p = params_.data();
  const int B = ws.batch, T = shape_.horizon, Hd = shape_.network.lstm_hidden;
  const Scalar slope = static_cast<Scalar>(shape_.network.leaky_slope);
  const std::size_t K = head_.size();
  if (per_step_) {
    // d_outputs[b*T + t] = dL/de~_{t+1} of sample b -> column t*B + b of the last head layer.
    for (int b = 0; b < B; ++b)
      for (int t = 0; t < T; ++t) ws.d_head[K - 1](0, t * B + b) = d_outputs[static_cast<std::size_t>(b) * T + t];
    const auto lstm_out = ws.hs.middleCols(B, static_cast<Eigen::Index>(T) * B);
    for (std::size_t i = K; i-- > 0;) {
      if (i > 0) {
        head_[i].accumulate_gradients(ws.head[i - 1], ws.d_head[i], grad);
        head_[i].input_gradient(p, ws.d_head[i], ws.d_head[i - 1]);
        leaky_relu_backward_inplace(ws.head[i - 1].data(), ws.d_head[i - 1].data(),
                                    static_cast<std::size_t>(ws.head[i - 1].size()), slope);
      } else {
        head_[i].accumulate_gradients(lstm_out, ws.d_head[i], grad);
        head_[i].input_gradient(p, ws.d_head[i], ws.d_lstm_out);  // already in the LSTM's (Hd, T*B) layout
      }
    }
  } else {
    for (int j = 0; j < B; ++j) ws.d_head[K - 1](0, j) = d_outputs[j];
    for (std::size_t i = K; i-- > 0;) {
      const Mat& x = i == 0 ? ws.head_in : ws.head[i - 1];
      head_[i].accumulate_gradients(x, ws.d_head[i], grad);
      if (i > 0) {
        head_[i].input_gradient(p, ws.d_head[i], ws.d_head[i - 1]);
        leaky_relu_backward_inplace(ws.head[i - 1].data(), ws.d_head[i - 1].data(),
                                    static_cast<std::size_t>(ws.head[i - 1].size()), slope);
      } else {
        head_[i].input_gradient(p, ws.d_head[i], ws.d_head_in);
      }
    }
    for (int t = 0; t < T; ++t)
      ws.d_lstm_out.middleCols(static_cast<Eigen::Index>(t) * B, B) =
          ws.d_head_in.middleRows(static_cast<Eigen::Index>(t) * Hd, Hd);
  }
  lstm_.backward(p, ws.act2, T, B, ws.hs, ws.cs, ws.gates, ws.d_lstm_out, grad, ws.dgates, ws.dh_run, ws.dc_run,
                 &ws.d_act2, ws.dh0, ws.dc0);
  act2_.accumulate_gradients(ws.act1, ws.d_act2, grad);
  act2_.input_gradient(p, ws.d_act2, ws.d_act1);
  relu_backward_inplace(ws.act1.data(), ws.d_act1.data(), static_cast<std::size_t>(ws.act1.size()));
  act1_.accumulate_gradients(ws.act_in, ws.d_act1, grad);
  if (want_input_gradients || path_features()) act1_.input_gradient(p, ws.d_act1, ws.d_act_in);
  if (path_features()) path_backward(B, ws);

  // The image branch's side runs over the U histories: a shared history collects the (h0, c0)
  // gradients of all its samples (the sum, since each sample's loss is a function of the same h0, c0).
  const int U = ws.image_batch;
  ws.d_init2.resize(init2_.out, U);
  if (ws.images_identity) {
    ws.d_init2.topRows(Hd) = ws.dh0;
    ws.d_init2.bottomRows(Hd) = ws.dc0;
  } else {
    ws.d_init2.setZero();
    for (int b = 0; b < B; ++b) {
      const Eigen::Index u = ws.image_of_sample[static_cast<std::size_t>(b)];
      ws.d_init2.col(u).head(Hd) += ws.dh0.col(b);
      ws.d_init2.col(u).tail(Hd) += ws.dc0.col(b);
    }
  }
  ws.d_init1.resize(init1_.out, U);
  ws.d_fc2.resize(fc2_.out, U);
  ws.d_fc1.resize(fc1_.out, U);
  ws.d_flat.resize(fc1_.in, U);
  init2_.accumulate_gradients(ws.init1, ws.d_init2, grad);
  init2_.input_gradient(p, ws.d_init2, ws.d_init1);
  relu_backward_inplace(ws.init1.data(), ws.d_init1.data(), static_cast<std::size_t>(ws.init1.size()));
  init1_.accumulate_gradients(ws.fc2, ws.d_init1, grad);
  init1_.input_gradient(p, ws.d_init1, ws.d_fc2);
  fc2_.accumulate_gradients(ws.fc1, ws.d_fc2, grad);
  fc2_.input_gradient(p, ws.d_fc2, ws.d_fc1);
  relu_backward_inplace(ws.fc1.data(), ws.d_fc1.data(), static_cast<std::size_t>(ws.fc1.size()));
  fc1_.accumulate_gradients(ws.conv_out.back(), ws.d_fc1, grad);
  fc1_.input_gradient(p, ws.d_fc1, ws.d_flat);

  const std::size_t L = convs_.size();
  ws.d_conv.resize(L);
  std::size_t cols_size = 0;
  for (const auto& c : convs_) cols_size = std::max(cols_size, c.workspace_size());
  ws.dcols.resize(static_cast<Eigen::Index>(cols_size), 1);
  for (std::size_t l = 0; l + 1 < L; ++l)
    ws.d_conv[l].resize(static_cast<Eigen::Index>(convs_[l].output_size()), U);
  if (want_input_gradients) ws.d_image.resize(static_cast<Eigen::Index>(image_size_), U);
  // dL/d(ReLU map of layer l) also has the path samples' share (path_backward).
  auto add_path_gradient = [&](std::size_t l, Mat& d_map) {
    for (std::size_t li = 0; li < path_layers_.size(); ++li)
      if (static_cast<std::size_t>(path_layers_[li]) == l) d_map += ws.d_path_map[li];
  };
  Mat* d = &ws.d_flat;
  add_path_gradient(L - 1, *d);
  relu_backward_inplace(ws.conv_out[L - 1].data(), d->data(), static_cast<std::size_t>(d->size()));
  for (std::size_t l = L; l-- > 0;) {
    for (int b = 0; b < U; ++b) {
      const Scalar* x = l == 0 ? images + static_cast<std::size_t>(b) * image_size_ : ws.conv_out[l - 1].col(b).data();
      Scalar* dx = l > 0 ? ws.d_conv[l - 1].col(b).data() : (want_input_gradients ? ws.d_image.col(b).data() : nullptr);
      convs_[l].backward(p, x, d->col(b).data(), grad, dx, ws.cols.data(), ws.dcols.data());
    }
    if (l > 0) {
      d = &ws.d_conv[l - 1];
      add_path_gradient(l - 1, *d);
      relu_backward_inplace(ws.conv_out[l - 1].data(), d->data(), static_cast<std::size_t>(d->size()));
    }
  }
}

template <class Scalar>
void ModelErrorNet<Scalar>::encode_image(const Scalar* image, Workspace& ws) const {
  if (fc1_in_bf16() && fc1_bf16_version_ != parameters_version_.value.load(std::memory_order_relaxed))
    throw Error("ModelErrorNet::encode_image: the parameters changed after fc1's bf16 copy was made "
                "(network.fc1_weights: bf16); call update_inference_weights() first");
  image_branch(image, 1, ws, /*inference=*/true);
  ws.h0c0 = ws.init2.col(0);
}

template <class Scalar>
void ModelErrorNet<Scalar>::predict_sequences(
    const Eigen::Ref<const Eigen::Array<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& v,
    const Eigen::Ref<const Eigen::Array<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& omega, Workspace& ws,
    Scalar* tau) const {
  const int N = static_cast<int>(v.rows()), T = shape_.horizon, Hd = shape_.network.lstm_hidden;
  reserve(N, ws, false);
  if (ws.h0c0.size() != 2 * Hd) ws.h0c0.setZero(2 * Hd);
  ws.hs.leftCols(N) = ws.h0c0.head(Hd).replicate(1, N);
  ws.cs.leftCols(N) = ws.h0c0.tail(Hd).replicate(1, N);
  const Scalar inv_v = static_cast<Scalar>(1.0 / shape_.v_max), inv_w = static_cast<Scalar>(1.0 / shape_.omega_max);
  for (int t = 0; t < T; ++t) {
    ws.act_in.row(0).segment(static_cast<Eigen::Index>(t) * N, N) = v.col(t).matrix().transpose() * inv_v;
    ws.act_in.row(1).segment(static_cast<Eigen::Index>(t) * N, N) = omega.col(t).matrix().transpose() * inv_w;
  }
  if (path_features()) path_inputs(N, /*per_sample_maps=*/false, ws);
  sequence_branch(N, ws, tau);
}

template class ModelErrorNet<float>;
template class ModelErrorNet<double>;

// ---------------------------------------------------------------------------------------------------

namespace {

constexpr const char* kFormat = "mepnav.model_error_net";

// The camera as the path features use it, for __metadata__.camera (written and checked only with
// path features: other networks do not depend on the camera).
std::string camera_json(const CameraOptions& c) {
  return nlohmann::json{{"image_width", c.image_width}, {"image_height", c.image_height}, {"hfov_deg", c.hfov_deg},
                        {"fx", c.fx}, {"fy", c.fy}, {"cx", c.cx}, {"cy", c.cy}, {"mount_height", c.mount_height},
                        {"pitch_deg", c.pitch_deg}, {"mount_forward", c.mount_forward}}
      .dump();
}

void check_metadata(const NetworkShape& shape, const std::string& file,
                    const std::map<std::string, std::string>& meta) {
  auto it = meta.find("format");
  if (it == meta.end() || it->second != kFormat) return;  // not ours (e.g. PyTorch's): shapes decide
  auto get = [&](const std::string& key) -> const std::string& {
    auto f = meta.find(key);
    if (f == meta.end())
      throw Error(SourceLocation{file, 0, 0, "__metadata__." + key}, "missing in a mepnav weights file");
    return f->second;
  };
  auto as_number = [&](const std::string& key) {
    const std::string& s = get(key);
    try {
      std::size_t used = 0;
      double v = std::stod(s, &used);
      if (used != s.size()) throw std::invalid_argument(s);
      return v;
    } catch (const std::exception&) {
      throw Error(SourceLocation{file, 0, 0, "__metadata__." + key}, "is not a number: '" + s + "'");
    }
  };
  auto expect_int = [&](const std::string& key, int want, const std::string& config_key) {
    const double got = as_number(key);
    if (got != want)
      throw Error(SourceLocation{file, 0, 0, "__metadata__." + key},
                  "the weights were trained with " + key + " " + io::format_double(got) + " but " + config_key +
                      " is " + std::to_string(want));
  };
  auto expect_real = [&](const std::string& key, double want, const std::string& config_key) {
    const double got = as_number(key);
    if (std::abs(got - want) > 1e-9 * std::max(1.0, std::abs(want)))
      throw Error(SourceLocation{file, 0, 0, "__metadata__." + key},
                  "the weights were trained with " + key + " " + io::format_double(got) + " but " + config_key +
                      " is " + io::format_double(want) + " (actions are divided by it inside the network)");
  };
  expect_int("horizon", shape.horizon, "label.horizon");
  expect_int("history_frames", shape.history_frames, "label.history_frames");
  expect_real("v_max", shape.v_max, "model.v_max");
  expect_real("omega_max", shape.omega_max, "model.omega_max");
  // dt since session 6: absent in older files (and then not checked). A network trained at one dt
  // predicts the error of H steps of THAT length; planning at another would be silently wrong.
  if (meta.count("dt")) {
    const double got = as_number("dt");
    if (std::abs(got - shape.dt) > 1e-9 * std::max(1.0, std::abs(shape.dt)))
      throw Error(SourceLocation{file, 0, 0, "__metadata__.dt"},
                  "the weights were trained with dt " + io::format_double(got) + " s but model.dt is " +
                      io::format_double(shape.dt) + " s (the network predicts the error over H steps of dt)");
  }
  nlohmann::json stored;
  try {
    stored = nlohmann::json::parse(get("network"));
  } catch (const nlohmann::json::exception& e) {
    throw Error(SourceLocation{file, 0, 0, "__metadata__.network"}, std::string("is not valid JSON: ") + e.what());
  }
  const nlohmann::json want = nlohmann::json::parse(to_json(shape.network));
  // The output form first, with its own message: files written before network.output existed have
  // no "output" entry and hold the paper head.
  {
    const std::string want_output = to_string(shape.network.output);
    const std::string got_output = !stored.contains("output")      ? std::string("paper")
                                   : stored["output"].is_string() ? stored["output"].get<std::string>()
                                                                   : stored["output"].dump();
    if (got_output != want_output)
      throw Error(SourceLocation{file, 0, 0, "__metadata__.network"},
                  "the weights were trained with network.output " + got_output + " but the configuration has " +
                      "network.output " + want_output + " (the head's input width and outputs differ)");
  }
  // Path features next (absent = none): their heights mean nothing without them.
  {
    const nlohmann::json none = nlohmann::json::array();
    const nlohmann::json& want_layers = want.contains("path_layers") ? want["path_layers"] : none;
    const nlohmann::json& got_layers = stored.contains("path_layers") ? stored["path_layers"] : none;
    if (want_layers != got_layers)
      throw Error(SourceLocation{file, 0, 0, "__metadata__.network"},
                  "the weights were trained with network.path_layers = " + got_layers.dump() +
                      " but the configuration has " + want_layers.dump() + " (the action branch's inputs differ)");
  }
  for (auto w = want.begin(); w != want.end(); ++w) {
    if (w.key() == "output") continue;
    if (!stored.contains(w.key()) || stored[w.key()] != w.value())
      throw Error(SourceLocation{file, 0, 0, "__metadata__.network"},
                  "the weights were trained with network." + w.key() + " = " +
                      (stored.contains(w.key()) ? stored[w.key()].dump() : std::string("(absent)")) +
                      " but the configuration has " + w.value().dump());
  }
  // After the network options, so that a file without path features says so first.
  if (!shape.network.path_layers.empty()) {
    const std::string want = camera_json(shape.camera);
    const std::string& got = get("camera");
    if (got != want)
      throw Error(SourceLocation{file, 0, 0, "__metadata__.camera"},
                  "the weights were trained with camera " + got + " but the configuration has " + want +
                      " (the path features project the path into the frame with it)");
  }
}

}  // namespace

std::map<std::string, std::string> weights_metadata(const NetworkShape& shape) {
  std::map<std::string, std::string> m{{"format", kFormat},
          {"format_version", "1"},
          {"network", to_json(shape.network)},
          {"horizon", std::to_string(shape.horizon)},
          {"history_frames", std::to_string(shape.history_frames)},
          {"v_max", io::format_double(shape.v_max)},
          {"omega_max", io::format_double(shape.omega_max)}};
  m["dt"] = io::format_double(shape.dt);
  if (!shape.network.path_layers.empty()) m["camera"] = camera_json(shape.camera);
  return m;
}

void add_parameters(const ModelErrorNet<float>& net, SafetensorsFile& contents, const std::string& prefix) {
  for (const auto& p : net.layout().entries()) {
    SafetensorsTensor t;
    t.shape = p.shape;
    t.data.assign(net.parameters().begin() + static_cast<std::ptrdiff_t>(p.offset),
                  net.parameters().begin() + static_cast<std::ptrdiff_t>(p.offset + p.size));
    contents.tensors[prefix + p.name] = std::move(t);
  }
}

void save_weights(const ModelErrorNet<float>& net, const std::string& path,
                  const std::map<std::string, std::string>& extra_metadata) {
  SafetensorsFile f;
  f.has_metadata = true;
  f.metadata = weights_metadata(net.shape());
  for (const auto& [k, v] : extra_metadata) f.metadata[k] = v;
  add_parameters(net, f);
  write_safetensors(path, f);
}

void assign_parameters(ModelErrorNet<float>& net, const std::string& file, const SafetensorsFile& contents,
                       const std::string& prefix) {
  if (prefix.empty()) check_metadata(net.shape(), file, contents.metadata);
  for (const auto& p : net.layout().entries()) {
    auto it = contents.tensors.find(prefix + p.name);
    if (it == contents.tensors.end())
      throw Error(SourceLocation{file, 0, 0, prefix + p.name},
                  "missing tensor (the configured network needs shape " + shape_to_string(p.shape) + ")");
    if (it->second.shape != p.shape) {
      std::string hint;
      if (p.name == "head1.weight" && net.per_step())
        hint = " (with network.output per_step its second dimension is network.lstm_hidden = " +
               std::to_string(net.shape().network.lstm_hidden) + "; with paper it is label.horizon x lstm_hidden)";
      else if (p.name == "head1.weight")
        hint = " (with network.output paper its second dimension is label.horizon x network.lstm_hidden = " +
               std::to_string(net.horizon()) + " x " + std::to_string(net.shape().network.lstm_hidden) +
               "; with per_step it is lstm_hidden)";
      else if (p.name == "conv1.weight")
        hint = " (its second dimension is 3 x label.history_frames = " + std::to_string(net.input_channels()) + ")";
      else if (p.name == "fc1.weight")
        hint = " (its second dimension is the flattened output of the last convolution for a " +
               std::to_string(net.shape().network.image_rows) + " x " + std::to_string(net.shape().network.image_cols) +
               " image)";
      throw Error(SourceLocation{file, 0, 0, prefix + p.name},
                  "shape " + shape_to_string(it->second.shape) + " does not match the configured network's " +
                      shape_to_string(p.shape) + hint);
    }
  }
  for (const auto& [name, t] : contents.tensors) {
    if (name.compare(0, prefix.size(), prefix) != 0) {
      if (prefix.empty()) throw Error(SourceLocation{file, 0, 0, name}, "unexpected tensor");
      continue;
    }
    if (!net.layout().find(name.substr(prefix.size())))
      throw Error(SourceLocation{file, 0, 0, name},
                  "unexpected tensor: the configured network has no parameter of this name");
  }
  for (const auto& p : net.layout().entries()) {
    const auto& t = contents.tensors.at(prefix + p.name);
    std::copy(t.data.begin(), t.data.end(), net.parameters().begin() + static_cast<std::ptrdiff_t>(p.offset));
  }
  net.update_inference_weights();
}

std::map<std::string, std::string> load_weights(ModelErrorNet<float>& net, const std::string& path) {
  const SafetensorsFile f = read_safetensors(path);
  assign_parameters(net, path, f);
  return f.metadata;
}

void read_action_sequences(const std::string& path, int horizon, Eigen::ArrayXXf& v, Eigen::ArrayXXf& omega) {
  const io::CsvTable table = io::CsvTable::read(path);
  const std::string extra = "v_" + std::to_string(horizon);
  if (table.has_column(extra))
    throw Error(SourceLocation{path, 1, static_cast<int>(table.column(extra)) + 1, extra},
                "the sequences are longer than the network's horizon " + std::to_string(horizon) +
                    " (label.horizon)");
  // A header alone used to print nothing and exit 0 (issue 14, defect 11).
  if (table.rows() == 0) throw Error(SourceLocation{path}, "no action sequences: the file has a header but no rows");
  const auto rows = static_cast<Eigen::Index>(table.rows());
  v.resize(rows, horizon);
  omega.resize(rows, horizon);
  for (int t = 0; t < horizon; ++t) {
    const std::size_t cv = table.column("v_" + std::to_string(t));
    const std::size_t cw = table.column("omega_" + std::to_string(t));
    for (Eigen::Index r = 0; r < rows; ++r) {
      // Finite in double but not in float (1e300) would become inf in the network.
      for (const std::size_t c : {cv, cw}) {
        const double value = table.number(static_cast<std::size_t>(r), c);
        if (!(std::fabs(value) <= static_cast<double>(std::numeric_limits<float>::max())))
          throw Error(SourceLocation{path, table.line(static_cast<std::size_t>(r)), static_cast<int>(c) + 1,
                                     table.header()[c]},
                      "value " + table.text(static_cast<std::size_t>(r), c) + " is outside the range of float");
        (c == cv ? v : omega)(r, t) = static_cast<float>(value);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------------

ModelErrorPredictor::ModelErrorPredictor(std::shared_ptr<const ModelErrorNet<float>> net) : net_(std::move(net)) {
  const auto& n = net_->shape().network;
  frames_u8_.resize(static_cast<std::size_t>(net_->history_frames()) * 3 * n.image_rows * n.image_cols);
  input_.assign(net_->image_size(), 0.0f);
  // Until the first image history arrives the network sees a mid-grey image (all zeros after
  // normalisation), so predict() is defined and never throws.
  net_->encode_image(input_.data(), ws_);
}

void ModelErrorPredictor::set_image_history(const std::vector<cv::Mat>& frames) {
  const int F = net_->history_frames();
  if (static_cast<int>(frames.size()) != F)
    throw Error("ModelErrorPredictor::set_image_history: expected " + std::to_string(F) +
                " images (label.history_frames), got " + std::to_string(frames.size()));
  const auto& n = net_->shape().network;
  const std::size_t frame_size = static_cast<std::size_t>(3) * n.image_rows * n.image_cols;
  std::vector<const std::uint8_t*> ptrs(static_cast<std::size_t>(F));
  for (int i = 0; i < F; ++i) {
    preprocess_frame(frames[static_cast<std::size_t>(i)], n.image_rows, n.image_cols, frames_u8_.data() + i * frame_size);
    ptrs[static_cast<std::size_t>(i)] = frames_u8_.data() + i * frame_size;
  }
  frames_to_input(ptrs.data(), F, n.image_rows, n.image_cols, input_.data());
  net_->encode_image(input_.data(), ws_);
  have_image_ = true;
}

void ModelErrorPredictor::predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) {
  if (v.cols() != net_->horizon() || omega.cols() != net_->horizon() || v.rows() != omega.rows())
    throw Error("ModelErrorPredictor::predict: v and omega must both be (N, " + std::to_string(net_->horizon()) +
                "), got (" + std::to_string(v.rows()) + ", " + std::to_string(v.cols()) + ") and (" +
                std::to_string(omega.rows()) + ", " + std::to_string(omega.cols()) + ")");
  if (tau.size() != v.rows()) tau.resize(v.rows());
  if (v.rows() == 0) return;
  net_->predict_sequences(v, omega, ws_, tau.data());
}

}  // namespace mepnav::nn

namespace mepnav {

namespace {

/// One weights file read and checked against the configuration; the network is shared (const) by
/// every predictor built on it (each predictor keeps its own workspace).
std::shared_ptr<const nn::ModelErrorNet<float>> load_one_network(const std::string& weights_path, const Config& config) {
  nn::NetworkShape shape = nn::NetworkShape::from_config(config);
  std::shared_ptr<nn::ModelErrorNet<float>> net;
  try {
    net = std::make_shared<nn::ModelErrorNet<float>>(shape);
  } catch (const Error& e) {
    throw Error(SourceLocation{weights_path, 0, 0, e.where().field}, "invalid network configuration: " + e.message());
  }
  nn::load_weights(*net, weights_path);
  return net;
}

}  // namespace

std::vector<std::string> split_weights_list(const std::string& list) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = list.find(',', start);
    std::string item = list.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    const auto first = item.find_first_not_of(" \t"), last = item.find_last_not_of(" \t");
    item = first == std::string::npos ? std::string() : item.substr(first, last - first + 1);
    if (item.empty())
      throw Error(SourceLocation{"", 0, 0, "--weights"},
                  "empty entry in the list of weights files '" + list + "' (expected FILE or FILE,FILE,...)");
    out.push_back(item);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

std::unique_ptr<ErrorPredictor> load_error_predictor(const std::string& weights_path, const Config& config) {
  if (weights_path.find(',') == std::string::npos) return load_error_predictor(std::vector<std::string>{weights_path}, config);
  return load_error_predictor(split_weights_list(weights_path), config);
}

std::unique_ptr<ErrorPredictor> load_error_predictor(const std::vector<std::string>& weights_paths,
                                                     const Config& config) {
  if (weights_paths.empty()) throw Error(SourceLocation{"", 0, 0, "--weights"}, "no weights file given");
  std::vector<std::shared_ptr<const nn::ModelErrorNet<float>>> nets;
  for (const auto& path : weights_paths) nets.push_back(load_one_network(path, config));
  auto one_view = [&]() -> std::unique_ptr<ErrorPredictor> {
    if (nets.size() == 1) return std::make_unique<nn::ModelErrorPredictor>(nets.front());
    std::vector<std::unique_ptr<ErrorPredictor>> members;
    for (const auto& net : nets) members.push_back(std::make_unique<nn::ModelErrorPredictor>(net));
    return std::make_unique<nn::EnsemblePredictor>(std::move(members), config.reward.ensemble_kappa);
  };
  // navigator.look_back: a second view on the same loaded networks, with its own workspaces, keeps
  // the old images' features while the current view encodes the new ones.
  if (config.navigator.look_back > 0) return std::make_unique<nn::LookBackPredictor>(one_view(), one_view());
  return one_view();
}

}  // namespace mepnav
