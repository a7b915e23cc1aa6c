// The network's building blocks, forward and backward, templated on Scalar (float for use, double for
// the central-difference gradient checks in tests/test_nn_layers.cpp).
//
// Parameters do not live in the layers. A network owns ONE flat array of all its parameters (and one
// flat array of the same size per gradient buffer); a ParameterLayout names every tensor in it with
// its PyTorch name, shape and offset, and a layer stores only offsets into that array. This is what
// makes multi-threaded training simple (each worker accumulates into its own gradient array; the arrays
// are summed in a fixed order), makes Adam key its state by parameter NAME (never by address), and makes
// a safetensors file a direct copy of the array, since every tensor is stored in PyTorch's layout
// (row-major, [out, in] for Linear, [out, in, kh, kw] for Conv2d).
//
// Batches: for the fully connected and LSTM layers an activation batch is an Eigen column-major matrix
// whose COLUMN is one sample (MiniDNN's convention), so a layer is one GEMM over the whole batch. For
// Conv2d one sample is a contiguous channels-first (C, rows, cols) block (one sample of PyTorch's NCHW).
//
// Determinism: no reduction here depends on a buffer's address (bias gradients are summed column by
// column or with plain loops in a fixed order), so the same inputs give bit-identical gradients in any
// thread's workspace.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace mepnav::nn {

template <class Scalar> using MatrixX = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;  // column-major
template <class Scalar> using RowMatrixX = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <class Scalar> using VectorX = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

/// One named tensor inside a network's flat parameter array.
struct ParameterInfo {
  std::string name;                 ///< PyTorch name, e.g. "conv1.weight", "lstm.weight_hh_l0"
  std::vector<std::int64_t> shape;  ///< PyTorch shape, row-major (last index fastest)
  std::size_t offset = 0;           ///< first element in the flat array
  std::size_t size = 0;             ///< product of shape
  double fan_in = 0, fan_out = 0;   ///< for initialisation
};

/// The names, shapes and offsets of all parameters, in the order they were added.
class ParameterLayout {
 public:
  std::size_t add(const std::string& name, std::vector<std::int64_t> shape, double fan_in = 0, double fan_out = 0) {
    ParameterInfo p;
    p.name = name;
    p.shape = std::move(shape);
    p.size = 1;
    for (auto d : p.shape) p.size *= static_cast<std::size_t>(d);
    p.offset = total_;
    p.fan_in = fan_in;
    p.fan_out = fan_out;
    total_ += p.size;
    entries_.push_back(std::move(p));
    return entries_.back().offset;
  }
  const std::vector<ParameterInfo>& entries() const { return entries_; }
  /// Total number of scalars.
  std::size_t size() const { return total_; }
  /// nullptr when no tensor has this name.
  const ParameterInfo* find(const std::string& name) const {
    for (const auto& e : entries_) if (e.name == name) return &e;
    return nullptr;
  }

 private:
  std::vector<ParameterInfo> entries_;
  std::size_t total_ = 0;
};

/// "[256, 16]"
inline std::string shape_to_string(const std::vector<std::int64_t>& shape) {
  std::string s = "[";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

/// Sum of n values in an order that depends only on n (16 interleaved partial sums, then in index
/// order), never on the address: vectorisable and still bit-identical in every thread's buffer.
template <class Scalar> Scalar fixed_order_sum(const Scalar* x, int n) {
  constexpr int kLanes = 16;
  Scalar acc[kLanes] = {};
  int i = 0;
  for (; i + kLanes <= n; i += kLanes)
    for (int j = 0; j < kLanes; ++j) acc[j] += x[i + j];
  Scalar s = 0;
  for (int j = 0; j < kLanes; ++j) s += acc[j];
  for (; i < n; ++i) s += x[i];
  return s;
}

/// y = W x for wide x (many columns), without heap allocation: Eigen packs its GEMM blocks on the
/// stack only below its 128 KB limit and on the heap above it, and its block depth grows as the
/// column count shrinks. So a wide product is cut into column slices of at most 24576 / depth columns,
/// and a deep one (depth > 320, e.g. head1's H x hidden = 1280) into depth slices of 160 that are
/// accumulated; every packed block then stays under 96 KB and the warm planning path does not
/// allocate (tested). Products of at most 16 columns (training chunks) go to Eigen unchanged.
template <class Lhs, class Rhs, class Dst>
void wide_product(const Lhs& W, const Rhs& x, Dst& y) {
  const Eigen::Index cols = x.cols(), depth = W.cols();
  if (cols <= 16) {
    y.noalias() = W * x;
    return;
  }
  const Eigen::Index kd = depth > 320 ? 160 : depth;
  const Eigen::Index step = std::max<Eigen::Index>(16, 24576 / std::max<Eigen::Index>(kd, 1));
  for (Eigen::Index j = 0; j < cols; j += step) {
    const Eigen::Index n = std::min(step, cols - j);
    auto yj = y.middleCols(j, n);
    for (Eigen::Index k = 0; k < depth; k += kd) {
      const Eigen::Index d = std::min(kd, depth - k);
      if (k == 0) yj.noalias() = W.middleCols(k, d) * x.block(k, j, d, n);
      else yj.noalias() += W.middleCols(k, d) * x.block(k, j, d, n);
    }
  }
}

// ---------------------------------------------------------------------------------------------------
/// y = W x + b (PyTorch nn.Linear). Parameters "<name>.weight" [out, in] row-major, "<name>.bias" [out].
template <class Scalar>
struct Linear {
  using Mat = MatrixX<Scalar>;
  using ConstRowMap = Eigen::Map<const RowMatrixX<Scalar>>;
  using RowMap = Eigen::Map<RowMatrixX<Scalar>>;
  int in = 0, out = 0;
  std::size_t weight = 0, bias = 0;  ///< offsets into the parameter array

  Linear() = default;
  Linear(ParameterLayout& layout, const std::string& name, int in_features, int out_features)
      : in(in_features), out(out_features) {
    weight = layout.add(name + ".weight", {out, in}, in, out);
    bias = layout.add(name + ".bias", {out}, in, out);
  }

  /// x: (in, B), y: (out, B), column-major, column = sample.
  void forward(const Scalar* params, const Eigen::Ref<const Mat>& x, Eigen::Ref<Mat> y) const {
    ConstRowMap W(params + weight, out, in);
    Eigen::Map<const VectorX<Scalar>> b(params + bias, out);
    wide_product(W, x, y);
    y.colwise() += b;
  }
  /// Adds dL/dW = dy x^T and dL/db = sum over columns of dy into grad (same layout as params).
  /// x: (in, B) the forward input; dy: (out, B) = dL/dy.
  void accumulate_gradients(const Eigen::Ref<const Mat>& x, const Eigen::Ref<const Mat>& dy, Scalar* grad) const {
    RowMap gW(grad + weight, out, in);
    Eigen::Map<VectorX<Scalar>> gb(grad + bias, out);
    gW.noalias() += dy * x.transpose();
    for (Eigen::Index j = 0; j < dy.cols(); ++j) gb += dy.col(j);
  }
  /// dx = W^T dy: (in, B).
  void input_gradient(const Scalar* params, const Eigen::Ref<const Mat>& dy, Eigen::Ref<Mat> dx) const {
    ConstRowMap W(params + weight, out, in);
    dx.noalias() = W.transpose() * dy;
  }
};

// ---------------------------------------------------------------------------------------------------
// Element-wise activations, in place. Backward uses the forward OUTPUT y (y > 0 iff x > 0 for ReLU and
// for LeakyReLU with a positive slope), so the pre-activation need not be kept.

template <class Derived> void relu_inplace(Eigen::DenseBase<Derived>& x) {
  x.derived() = x.derived().cwiseMax(typename Derived::Scalar(0));
}
template <class Scalar> void relu_inplace(Scalar* x, std::size_t n) {
  Eigen::Map<VectorX<Scalar>> m(x, static_cast<Eigen::Index>(n));
  relu_inplace(m);
}
/// dy <- dy * (y > 0)
template <class Scalar> void relu_backward_inplace(const Scalar* y, Scalar* dy, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) if (!(y[i] > Scalar(0))) dy[i] = Scalar(0);
}
/// y = x for x > 0, slope * x otherwise (PyTorch LeakyReLU, default slope 0.01).
template <class Scalar> void leaky_relu_inplace(Scalar* x, std::size_t n, Scalar slope) {
  for (std::size_t i = 0; i < n; ++i) if (!(x[i] > Scalar(0))) x[i] *= slope;
}
template <class Scalar> void leaky_relu_backward_inplace(const Scalar* y, Scalar* dy, std::size_t n, Scalar slope) {
  for (std::size_t i = 0; i < n; ++i) if (!(y[i] > Scalar(0))) dy[i] *= slope;
}

/// Flatten is free: a Conv2d output sample is a contiguous (C, rows, cols) block, which read in memory
/// order IS PyTorch's torch.flatten(x, 1) order (channel, row, col); B such blocks back to back are the
/// (C*rows*cols, B) column-major matrix a Linear layer takes. This function only documents and checks it.
inline std::size_t flatten_size(int channels, int rows, int cols) {
  return static_cast<std::size_t>(channels) * static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols);
}

// ---------------------------------------------------------------------------------------------------
/// 2-D convolution, "valid" padding (none), square kernel, equal stride in both directions, as
/// PyTorch nn.Conv2d(in, out, k, stride). Parameters "<name>.weight" [out, in, k, k], "<name>.bias" [out].
/// Computed as im2col + one GEMM per sample: the column matrix is (in*k*k) x (out_rows*out_cols),
/// row-major, row r = (c, ki, kj) in that order (so the weight, read row-major as (out, in*k*k), is
/// its left factor unchanged), column = output position (row-major over the output map).
template <class Scalar>
struct Conv2d {
  using ConstRowMap = Eigen::Map<const RowMatrixX<Scalar>>;
  using RowMap = Eigen::Map<RowMatrixX<Scalar>>;
  int in_channels = 0, out_channels = 0, kernel = 1, stride = 1;
  int in_rows = 0, in_cols = 0, out_rows = 0, out_cols = 0;
  std::size_t weight = 0, bias = 0;

  Conv2d() = default;
  Conv2d(ParameterLayout& layout, const std::string& name, int in_ch, int out_ch, int k, int s, int rows, int cols)
      : in_channels(in_ch), out_channels(out_ch), kernel(k), stride(s), in_rows(rows), in_cols(cols) {
    out_rows = (rows - k) / s + 1;
    out_cols = (cols - k) / s + 1;
    if (rows < k || cols < k) throw std::invalid_argument("Conv2d " + name + ": input smaller than the kernel");
    const double fan = static_cast<double>(in_ch) * k * k;
    weight = layout.add(name + ".weight", {out_ch, in_ch, k, k}, fan, static_cast<double>(out_ch) * k * k);
    bias = layout.add(name + ".bias", {out_ch}, fan, static_cast<double>(out_ch) * k * k);
  }
  std::size_t input_size() const { return flatten_size(in_channels, in_rows, in_cols); }
  std::size_t output_size() const { return flatten_size(out_channels, out_rows, out_cols); }
  int patch() const { return in_channels * kernel * kernel; }
  int positions() const { return out_rows * out_cols; }
  /// Scalars of the im2col workspace.
  std::size_t columns_size() const { return static_cast<std::size_t>(patch()) * positions(); }

  /// x: one sample (in_channels, in_rows, in_cols) contiguous; cols: columns_size() scalars.
  void im2col(const Scalar* x, Scalar* cols) const {
    // Strides 1 and 2 get loops with a compile-time stride, which the compiler vectorises (the
    // profile showed the runtime-stride gather as the largest cost outside the GEMMs).
    if (stride == 1) im2col_impl<1>(x, cols);
    else if (stride == 2) im2col_impl<2>(x, cols);
    else im2col_impl<0>(x, cols);
  }
  /// dx += col2im(dcols): the adjoint of im2col.
  void col2im_add(const Scalar* dcols, Scalar* dx) const {
    if (stride == 1) col2im_impl<1>(dcols, dx);
    else if (stride == 2) col2im_impl<2>(dcols, dx);
    else col2im_impl<0>(dcols, dx);
  }

  /// x: one sample (in, in_rows, in_cols); y: (out, out_rows, out_cols), both contiguous channels-first.
  /// cols: workspace of columns_size().
  void forward(const Scalar* params, const Scalar* x, Scalar* y, Scalar* cols) const {
    im2col(x, cols);
    ConstRowMap W(params + weight, out_channels, patch());
    ConstRowMap C(cols, patch(), positions());
    RowMap Y(y, out_channels, positions());
    Y.noalias() = W * C;
    const Scalar* b = params + bias;
    for (int o = 0; o < out_channels; ++o) Y.row(o).array() += b[o];
  }
  /// One sample: adds dL/dW, dL/db into grad; if dx is not null, writes dL/dx (input_size()).
  /// x: the forward input; dy: dL/dy (out, out_rows, out_cols). cols, dcols: workspaces of columns_size()
  /// (dcols only used when dx is not null).
  void backward(const Scalar* params, const Scalar* x, const Scalar* dy, Scalar* grad, Scalar* dx, Scalar* cols,
                Scalar* dcols) const {
    im2col(x, cols);  // recomputed: cheaper than keeping (in*k*k) x positions per sample
    ConstRowMap C(cols, patch(), positions());
    ConstRowMap dY(dy, out_channels, positions());
    RowMap gW(grad + weight, out_channels, patch());
    gW.noalias() += dY * C.transpose();
    Scalar* gb = grad + bias;
    const int P = positions();
    for (int o = 0; o < out_channels; ++o) gb[o] += fixed_order_sum(dy + static_cast<std::size_t>(o) * P, P);
    if (dx) {
      ConstRowMap W(params + weight, out_channels, patch());
      RowMap dC(dcols, patch(), positions());
      dC.noalias() = W.transpose() * dY;
      std::fill(dx, dx + input_size(), Scalar(0));
      col2im_add(dcols, dx);
    }
  }

 private:
  // S = compile-time stride, 0 = use the runtime stride.
  template <int S>
  void im2col_impl(const Scalar* x, Scalar* cols) const {
    const int s = S ? S : stride;
    const int P = positions();
    for (int c = 0; c < in_channels; ++c)
      for (int ki = 0; ki < kernel; ++ki)
        for (int kj = 0; kj < kernel; ++kj) {
          Scalar* row = cols + (static_cast<std::size_t>((c * kernel + ki) * kernel + kj)) * P;
          const Scalar* plane = x + static_cast<std::size_t>(c) * in_rows * in_cols;
          for (int oy = 0; oy < out_rows; ++oy) {
            const Scalar* src = plane + static_cast<std::size_t>(oy * s + ki) * in_cols + kj;
            Scalar* dst = row + oy * out_cols;
            for (int ox = 0; ox < out_cols; ++ox) dst[ox] = src[ox * s];
          }
        }
  }
  template <int S>
  void col2im_impl(const Scalar* dcols, Scalar* dx) const {
    const int s = S ? S : stride;
    const int P = positions();
    for (int c = 0; c < in_channels; ++c)
      for (int ki = 0; ki < kernel; ++ki)
        for (int kj = 0; kj < kernel; ++kj) {
          const Scalar* row = dcols + (static_cast<std::size_t>((c * kernel + ki) * kernel + kj)) * P;
          Scalar* plane = dx + static_cast<std::size_t>(c) * in_rows * in_cols;
          for (int oy = 0; oy < out_rows; ++oy) {
            Scalar* dst = plane + static_cast<std::size_t>(oy * s + ki) * in_cols + kj;
            const Scalar* src = row + oy * out_cols;
            for (int ox = 0; ox < out_cols; ++ox) dst[ox * s] += src[ox];
          }
        }
  }
};

// ---------------------------------------------------------------------------------------------------
/// One-layer LSTM with PyTorch's equations and gate order (nn.LSTM, num_layers=1, batch_first or not):
///   [i; f; g; o] = W_ih x_t + b_ih + W_hh h_{t-1} + b_hh     (rows 0..H-1 = i, H..2H-1 = f, ...)
///   i, f, o = sigmoid(.), g = tanh(.);  c_t = f * c_{t-1} + i * g;  h_t = o * tanh(c_t).
/// Parameters "<name>.weight_ih_l0" [4H, I], "<name>.weight_hh_l0" [4H, H], "<name>.bias_ih_l0" [4H],
/// "<name>.bias_hh_l0" [4H].
///
/// Sequences are batched with the batch in the fast dimension, time-major in blocks of N columns:
///   x:      (I, T*N),     column t*N + n = input of sequence n at step t;
///   hs, cs: (H, (T+1)*N), block 0 (columns 0..N-1) = h0 / c0 (set by the caller), block t+1 = h_t / c_t;
///   gates:  (4H, T*N),    post-activation [i; f; g; o] of step t in block t (kept for backward).
/// The input projection W_ih x + b is ONE GEMM over all T*N columns; each step is one (4H x H) * (H x N)
/// GEMM for the four gates of all N sequences at once.
template <class Scalar>
struct Lstm {
  using Mat = MatrixX<Scalar>;
  using ConstRowMap = Eigen::Map<const RowMatrixX<Scalar>>;
  using RowMap = Eigen::Map<RowMatrixX<Scalar>>;
  int input = 0, hidden = 0;
  std::size_t weight_ih = 0, weight_hh = 0, bias_ih = 0, bias_hh = 0;

  Lstm() = default;
  Lstm(ParameterLayout& layout, const std::string& name, int input_size, int hidden_size)
      : input(input_size), hidden(hidden_size) {
    const int G = 4 * hidden_size;
    weight_ih = layout.add(name + ".weight_ih_l0", {G, input_size}, input_size, hidden_size);
    weight_hh = layout.add(name + ".weight_hh_l0", {G, hidden_size}, hidden_size, hidden_size);
    bias_ih = layout.add(name + ".bias_ih_l0", {G}, input_size, hidden_size);
    bias_hh = layout.add(name + ".bias_hh_l0", {G}, hidden_size, hidden_size);
  }

  /// hs, cs block 0 must hold h0, c0. Sizes: see the struct comment; hs, cs, gates must be preallocated.
  void forward(const Scalar* params, const Eigen::Ref<const Mat>& x, int T, int N, Eigen::Ref<Mat> hs,
               Eigen::Ref<Mat> cs, Eigen::Ref<Mat> gates) const {
    const int H = hidden;
    ConstRowMap Wih(params + weight_ih, 4 * H, input);
    ConstRowMap Whh(params + weight_hh, 4 * H, H);
    Eigen::Map<const VectorX<Scalar>> bih(params + bias_ih, 4 * H), bhh(params + bias_hh, 4 * H);
    wide_product(Wih, x, gates);
    // Two broadcasts of mapped vectors: a broadcast of the expression (bih + bhh) would be evaluated
    // into a heap temporary, and the planning path must not allocate.
    gates.colwise() += bih;
    gates.colwise() += bhh;
    for (int t = 0; t < T; ++t) {
      auto G = gates.middleCols(static_cast<Eigen::Index>(t) * N, N);
      G.noalias() += Whh * hs.middleCols(static_cast<Eigen::Index>(t) * N, N);
      auto ifo_i = G.topRows(2 * H).array();
      ifo_i = ifo_i.logistic();
      G.middleRows(2 * H, H).array() = G.middleRows(2 * H, H).array().tanh();
      G.bottomRows(H).array() = G.bottomRows(H).array().logistic();
      auto c_prev = cs.middleCols(static_cast<Eigen::Index>(t) * N, N).array();
      auto c = cs.middleCols(static_cast<Eigen::Index>(t + 1) * N, N).array();
      c = G.middleRows(H, H).array() * c_prev + G.topRows(H).array() * G.middleRows(2 * H, H).array();
      hs.middleCols(static_cast<Eigen::Index>(t + 1) * N, N).array() = G.bottomRows(H).array() * c.tanh();
    }
  }

  /// Backpropagation through time.
  ///   dh:    (H, T*N), block t = dL/dh_t from the layers above (h_t for t = 1..T; NOT including h0);
  ///   dgates: workspace (4H, T*N); dh_run, dc_run: workspaces (H, N);
  ///   dx:    if not null, (I, T*N) receives dL/dx;
  ///   dh0, dc0: (H, N) receive dL/dh0, dL/dc0.
  /// Adds parameter gradients into grad.
  void backward(const Scalar* params, const Eigen::Ref<const Mat>& x, int T, int N, const Eigen::Ref<const Mat>& hs,
                const Eigen::Ref<const Mat>& cs, const Eigen::Ref<const Mat>& gates, const Eigen::Ref<const Mat>& dh,
                Scalar* grad, Eigen::Ref<Mat> dgates, Eigen::Ref<Mat> dh_run, Eigen::Ref<Mat> dc_run, Mat* dx,
                Eigen::Ref<Mat> dh0, Eigen::Ref<Mat> dc0) const {
    const int H = hidden;
    ConstRowMap Wih(params + weight_ih, 4 * H, input);
    ConstRowMap Whh(params + weight_hh, 4 * H, H);
    dh_run.setZero();
    dc_run.setZero();
    for (int t = T - 1; t >= 0; --t) {
      const Eigen::Index b = static_cast<Eigen::Index>(t) * N;
      auto G = gates.middleCols(b, N).array();
      auto gi = G.topRows(H), gf = G.middleRows(H, H), gg = G.middleRows(2 * H, H), go = G.bottomRows(H);
      auto c_prev = cs.middleCols(b, N).array();
      auto tc = cs.middleCols(b + N, N).array().tanh().eval();
      dh_run += dh.middleCols(b, N);
      auto dhv = dh_run.array();
      auto dc = dc_run.array();
      dc += dhv * go * (Scalar(1) - tc * tc);
      auto dG = dgates.middleCols(b, N).array();
      dG.topRows(H) = dc * gg * gi * (Scalar(1) - gi);
      dG.middleRows(H, H) = dc * c_prev * gf * (Scalar(1) - gf);
      dG.middleRows(2 * H, H) = dc * gi * (Scalar(1) - gg * gg);
      dG.bottomRows(H) = dhv * tc * go * (Scalar(1) - go);
      dc *= gf;  // dL/dc_{t-1}
      dh_run.noalias() = Whh.transpose() * dgates.middleCols(b, N);  // dL/dh_{t-1} from this step
    }
    dh0 = dh_run;
    dc0 = dc_run;
    RowMap gWih(grad + weight_ih, 4 * H, input);
    RowMap gWhh(grad + weight_hh, 4 * H, H);
    Eigen::Map<VectorX<Scalar>> gbih(grad + bias_ih, 4 * H), gbhh(grad + bias_hh, 4 * H);
    gWih.noalias() += dgates * x.transpose();
    gWhh.noalias() += dgates * hs.leftCols(static_cast<Eigen::Index>(T) * N).transpose();
    for (Eigen::Index j = 0; j < dgates.cols(); ++j) {
      gbih += dgates.col(j);
      gbhh += dgates.col(j);
    }
    if (dx) dx->noalias() = Wih.transpose() * dgates;
  }
};

// ---------------------------------------------------------------------------------------------------
/// Mean squared error over n predictions (paper, "Model Error Prediction": L = 1/N sum (tau - tau~)^2).
/// If dpred is not null, writes dL/dpred = 2 (pred - target) / n.
template <class Scalar>
double mse_loss(const Scalar* pred, const Scalar* target, std::size_t n, Scalar* dpred = nullptr) {
  double s = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(pred[i]) - static_cast<double>(target[i]);
    s += d * d;
    if (dpred) dpred[i] = static_cast<Scalar>(2.0 * d / static_cast<double>(n));
  }
  return n ? s / static_cast<double>(n) : 0.0;
}

}  // namespace mepnav::nn
