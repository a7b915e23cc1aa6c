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
#include <type_traits>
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
namespace detail {
/// The SIMD packet of float Eigen was compiled for (16 lanes with AVX-512, 8 with AVX, 4 with SSE).
using FloatPacket = Eigen::internal::packet_traits<float>::type;
constexpr int kFloatLanes = Eigen::internal::packet_traits<float>::size;
/// An empty asm that says it changes p: the compiler must hold p in a vector register from here on,
/// so it cannot fold the load of p into each of the instructions that use it (GCC, short of registers
/// in a 24-accumulator tile, re-loaded the same packet once per use: 27 loads for 24 FMAs, more
/// than the load ports sustain). Changes no arithmetic.
template <class P>
inline void keep_in_register(P& p) {
#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
  __asm__("" : "+v"(p));
#else
  (void)p;
#endif
}
}  // namespace detail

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

  /// True when forward() convolves directly (forward_direct: float, stride 2, out_channels a
  /// multiple of 8) instead of im2col + GEMM.
  bool direct() const { return std::is_same<Scalar, float>::value && stride == 2 && out_channels % 8 == 0; }
  /// forward_direct's row width of the de-interleaved input: the output row in whole packets plus the
  /// kernel's reach, so that every packet load stays inside the (zero-padded) row.
  int half_width() const {
    constexpr int L = detail::kFloatLanes;
    const int w = (out_cols + L - 1) / L * L + kernel / 2 + 1;
    return (w + L - 1) / L * L;
  }
  /// Packets of output positions per output row (forward_direct, backward_direct).
  int row_packets() const { return (out_cols + detail::kFloatLanes - 1) / detail::kFloatLanes; }
  /// Scalars of the de-interleaved input (forward_direct and backward_direct).
  std::size_t split_input_size() const {
    return static_cast<std::size_t>(in_channels) * in_rows * 2 * static_cast<std::size_t>(half_width());
  }
  /// The de-interleaved input, then forward_direct's weights packed per 8 output channels, or for
  /// weight_gradient_direct dL/dy with rows zero-padded to whole packets.
  std::size_t direct_scratch_size() const {
    const std::size_t dy = static_cast<std::size_t>(out_channels) * out_rows * row_packets() * detail::kFloatLanes;
    return split_input_size() + std::max(dy, static_cast<std::size_t>(out_channels) * patch());
  }
  /// Scalars of the workspace forward() and backward() take (im2col or forward_direct's scratch).
  std::size_t workspace_size() const { return std::max(columns_size(), direct() ? direct_scratch_size() : 0); }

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
  /// cols: workspace of workspace_size(). packed: null, or (direct() only) the weights as
  /// pack_direct_weights() left them for these params, so that a batch packs them once, not per sample.
  void forward(const Scalar* params, const Scalar* x, Scalar* y, Scalar* cols, const Scalar* packed = nullptr) const {
    if constexpr (std::is_same<Scalar, float>::value) {
      if (direct()) {
        forward_direct(params, x, y, cols, packed);
        return;
      }
    }
    im2col(x, cols);
    ConstRowMap W(params + weight, out_channels, patch());
    ConstRowMap C(cols, patch(), positions());
    RowMap Y(y, out_channels, positions());
    Y.noalias() = W * C;
    const Scalar* b = params + bias;
    for (int o = 0; o < out_channels; ++o) Y.row(o).array() += b[o];
  }
  /// The direct stride-2 forward (float; direct() must hold; scratch: direct_scratch_size() floats).
  /// Every input row is split into its even and odd columns once (scratch), so that the input under
  /// SIMD-width consecutive output positions of one kernel tap is one contiguous packet; a tile of 8
  /// output channels x 3 such packets (of the output map in row-major order, possibly on two rows)
  /// is accumulated in 24 registers over the (c, ki, kj) taps, starting from the bias, and stored
  /// straight into the (out, out_rows, out_cols) output. No column matrix, no GEMM packing: the
  /// im2col matrix of conv1 is 1.7 MB per sample, written and packed again on every forward.
  /// packed: null (the weights are packed into scratch here) or pack_direct_weights()'s output.
  void forward_direct(const float* params, const float* x, float* y, float* scratch,
                      const float* packed = nullptr) const {
    split_input(x, scratch);
    if (!packed) {
      float* own = scratch + split_input_size();
      pack_direct_weights(params, own);
      packed = own;
    }
    if (kernel == 5) forward_tiles<5>(params, scratch, packed, y);
    else if (kernel == 3) forward_tiles<3>(params, scratch, packed, y);
    else forward_tiles<0>(params, scratch, packed, y);
  }
  /// Scalars of pack_direct_weights()'s output.
  std::size_t packed_weights_size() const { return static_cast<std::size_t>(out_channels) * patch(); }
  /// forward_direct's weights per block of 8 output channels, tap-major: packed[(o0 / 8 * K + k) * 8 + j]
  /// = W[o0 + j, k] (K = patch()), so a tap's 8 broadcasts come from one pointer at constant offsets.
  void pack_direct_weights(const float* params, float* packed) const {
    const int K = patch();
    const float* W = params + weight;
    for (int o0 = 0; o0 < out_channels; o0 += 8)
      for (int k = 0; k < K; ++k)
        for (int j = 0; j < 8; ++j)
          packed[(static_cast<std::size_t>(o0 / 8) * K + k) * 8 + j] = W[static_cast<std::size_t>(o0 + j) * K + k];
  }

  /// The de-interleaved input of forward_direct / backward_direct: row r of channel c at scratch +
  /// (c * in_rows + r) * 2 * half_width(), its even columns, zero-padded to half_width(), then its odd.
  void split_input(const float* x, float* scratch) const {
    const int hw = half_width(), ld = 2 * hw;
    for (int c = 0; c < in_channels; ++c)
      for (int r = 0; r < in_rows; ++r) {
        const float* src = x + (static_cast<std::size_t>(c) * in_rows + r) * in_cols;
        float* e = scratch + (static_cast<std::size_t>(c) * in_rows + r) * ld;
        float* o = e + hw;
        const int n2 = in_cols / 2;
        for (int i = 0; i < n2; ++i) {
          e[i] = src[2 * i];
          o[i] = src[2 * i + 1];
        }
        int ne = n2;
        if (in_cols % 2) e[ne++] = src[in_cols - 1];
        std::fill(e + ne, e + hw, 0.0f);
        std::fill(o + n2, o + hw, 0.0f);
      }
  }

  /// The weight gradient of the direct path (float; direct()): gW[o, (c, ki, kj)] += sum over output
  /// positions of dy[o, pos] * x[c, 2 oy + ki, 2 ox + kj], from the same de-interleaved input as
  /// forward_direct and dy copied with rows zero-padded to whole packets (scratch:
  /// direct_scratch_size()). A tile of 8 output channels x 3 taps is accumulated in 24 registers
  /// over all position packets and reduced once (fixed order: the same bits in any buffer). Replaces
  /// im2col + packing + GEMM of the (patch x positions) column matrix in backward.
  void weight_gradient_direct(const float* x, const float* dy, float* grad, float* scratch) const {
    constexpr int L = detail::kFloatLanes;
    split_input(x, scratch);
    const int nv = row_packets(), rowp = nv * L, P = positions();
    float* dyp = scratch + split_input_size();
    for (int o = 0; o < out_channels; ++o)
      for (int oy = 0; oy < out_rows; ++oy) {
        const float* src = dy + static_cast<std::size_t>(o) * P + static_cast<std::size_t>(oy) * out_cols;
        float* dst = dyp + (static_cast<std::size_t>(o) * out_rows + oy) * rowp;
        std::copy(src, src + out_cols, dst);
        std::fill(dst + out_cols, dst + rowp, 0.0f);
      }
    const int K = patch();
    // Output rows in blocks whose dy of 8 channels stays in L1 (32 KB) while all taps sweep over it;
    // each block's sums are added to gW in block order (fixed: the same bits in any buffer).
    const int rows_per_block = std::max(1, 1024 / rowp);
    for (int o0 = 0; o0 < out_channels; o0 += 8)
      for (int y0 = 0; y0 < out_rows; y0 += rows_per_block) {
        const int y1 = std::min(out_rows, y0 + rows_per_block);
        int k = 0;
        for (; k + 3 <= K; k += 3) gradient_tile<3>(dyp, scratch, grad, o0, k, y0, y1);
        if (k + 2 <= K) gradient_tile<2>(dyp, scratch, grad, o0, k, y0, y1), k += 2;
        if (k < K) gradient_tile<1>(dyp, scratch, grad, o0, k, y0, y1);
      }
  }

  /// One sample: adds dL/dW, dL/db into grad; if dx is not null, writes dL/dx (input_size()).
  /// x: the forward input; dy: dL/dy (out, out_rows, out_cols). cols: workspace of workspace_size(),
  /// dcols: of columns_size()
  /// (dcols only used when dx is not null).
  void backward(const Scalar* params, const Scalar* x, const Scalar* dy, Scalar* grad, Scalar* dx, Scalar* cols,
                Scalar* dcols) const {
    ConstRowMap dY(dy, out_channels, positions());
    bool done = false;
    if constexpr (std::is_same<Scalar, float>::value) {
      if (direct()) {
        weight_gradient_direct(x, dy, grad, cols);
        done = true;
      }
    }
    if (!done) {
      im2col(x, cols);  // recomputed: cheaper than keeping (in*k*k) x positions per sample
      ConstRowMap C(cols, patch(), positions());
      RowMap gW(grad + weight, out_channels, patch());
      gW.noalias() += dY * C.transpose();
    }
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
  template <int KS>
  void forward_tiles(const float* params, const float* scratch, const float* packed, float* y) const {
    const int nv = row_packets(), vectors = out_rows * nv;
    for (int o0 = 0; o0 < out_channels; o0 += 8) {
      int v = 0;
      for (; v + 3 <= vectors; v += 3) direct_tile<3, KS>(params, scratch, packed, y, o0, v, nv);
      if (v + 2 <= vectors) direct_tile<2, KS>(params, scratch, packed, y, o0, v, nv), v += 2;
      if (v < vectors) direct_tile<1, KS>(params, scratch, packed, y, o0, v, nv);
    }
  }

  // forward_direct's tile: output channels o0..o0+7, NV packets of output positions starting at
  // packet index v0 (packet v = output row v / nv, columns (v % nv) * L ...). KS: the kernel size
  // at compile time (the tap loop unrolls), 0 = at run time.
  template <int NV, int KS>
  void direct_tile(const float* params, const float* scratch, const float* packed, float* y, int o0, int v0,
                   int nv) const {
    using namespace Eigen::internal;
    using Packet = detail::FloatPacket;
    constexpr int L = detail::kFloatLanes;
    const int hw = half_width(), ld = 2 * hw, K = patch(), P = positions();
    int oy[3], ox[3];
    std::ptrdiff_t off[3];
    for (int i = 0; i < 3; ++i) {
      const int v = v0 + std::min(i, NV - 1);
      oy[i] = v / nv;
      ox[i] = (v % nv) * L;
      off[i] = static_cast<std::ptrdiff_t>(2 * oy[i]) * ld + ox[i];
    }
    const float* wp = packed + static_cast<std::size_t>(o0 / 8) * K * 8;
    const float* b = params + bias + o0;
#define MEPNAV_CONV_ACC(j) Packet a##j##0 = pset1<Packet>(b[j]), a##j##1 = a##j##0, a##j##2 = a##j##0;
    MEPNAV_CONV_ACC(0) MEPNAV_CONV_ACC(1) MEPNAV_CONV_ACC(2) MEPNAV_CONV_ACC(3)
    MEPNAV_CONV_ACC(4) MEPNAV_CONV_ACC(5) MEPNAV_CONV_ACC(6) MEPNAV_CONV_ACC(7)
#undef MEPNAV_CONV_ACC
#define MEPNAV_CONV_FMA(j)                                   \
  {                                                          \
    const Packet w = pset1<Packet>(wp[j]);                   \
    a##j##0 = pmadd(w, x0, a##j##0);                         \
    if constexpr (NV > 1) a##j##1 = pmadd(w, x1, a##j##1);   \
    if constexpr (NV > 2) a##j##2 = pmadd(w, x2, a##j##2);   \
  }
    const int ks = KS ? KS : kernel;
    const float* p0 = scratch + off[0];
    const float* p1 = scratch + off[1];
    const float* p2 = scratch + off[2];
    for (int c = 0; c < in_channels; ++c)
      for (int ki = 0; ki < ks; ++ki) {
        const std::ptrdiff_t re = (static_cast<std::ptrdiff_t>(c) * in_rows + ki) * ld, ro = re + hw;
#pragma GCC unroll 8
        for (int kj = 0; kj < ks; ++kj, wp += 8) {
          const std::ptrdiff_t in = ((kj & 1) ? ro : re) + kj / 2;
          const Packet x0 = ploadu<Packet>(p0 + in);
          const Packet x1 = NV > 1 ? ploadu<Packet>(p1 + in) : x0;
          const Packet x2 = NV > 2 ? ploadu<Packet>(p2 + in) : x0;
          MEPNAV_CONV_FMA(0) MEPNAV_CONV_FMA(1) MEPNAV_CONV_FMA(2) MEPNAV_CONV_FMA(3)
          MEPNAV_CONV_FMA(4) MEPNAV_CONV_FMA(5) MEPNAV_CONV_FMA(6) MEPNAV_CONV_FMA(7)
        }
      }
#undef MEPNAV_CONV_FMA
    auto put = [&](int j, int i, const Packet& a) {
      float* dst = y + static_cast<std::size_t>(o0 + j) * P + static_cast<std::size_t>(oy[i]) * out_cols + ox[i];
      const int n = std::min(L, out_cols - ox[i]);
      if (n == L) {
        pstoreu(dst, a);
      } else {
        alignas(64) float t[L];
        pstore(t, a);
        std::copy(t, t + n, dst);
      }
    };
#define MEPNAV_CONV_PUT(j)                 \
  put(j, 0, a##j##0);                      \
  if constexpr (NV > 1) put(j, 1, a##j##1); \
  if constexpr (NV > 2) put(j, 2, a##j##2);
    MEPNAV_CONV_PUT(0) MEPNAV_CONV_PUT(1) MEPNAV_CONV_PUT(2) MEPNAV_CONV_PUT(3)
    MEPNAV_CONV_PUT(4) MEPNAV_CONV_PUT(5) MEPNAV_CONV_PUT(6) MEPNAV_CONV_PUT(7)
#undef MEPNAV_CONV_PUT
  }

  // weight_gradient_direct's tile: output channels o0..o0+7 x taps k0..k0+NK-1, output rows y0..y1-1.
  template <int NK>
  void gradient_tile(const float* dyp, const float* scratch, float* grad, int o0, int k0, int y0, int y1) const {
    using namespace Eigen::internal;
    using Packet = detail::FloatPacket;
    constexpr int L = detail::kFloatLanes;
    const int hw = half_width(), ld = 2 * hw, nv = row_packets(), rowp = nv * L;
    const float* tap[3];
    for (int t = 0; t < 3; ++t) {
      const int k = k0 + std::min(t, NK - 1), c = k / (kernel * kernel), ki = (k / kernel) % kernel, kj = k % kernel;
      tap[t] = scratch + (static_cast<std::ptrdiff_t>(c) * in_rows + ki) * ld + (kj & 1) * hw + kj / 2;
    }
    const std::ptrdiff_t ldo = static_cast<std::ptrdiff_t>(out_rows) * rowp;  // one channel of dyp
    const float* d = dyp + static_cast<std::ptrdiff_t>(o0) * ldo;
    const Packet zero = pset1<Packet>(0.0f);
#define MEPNAV_CONV_ACC(j) Packet a##j##0 = zero, a##j##1 = zero, a##j##2 = zero;
    MEPNAV_CONV_ACC(0) MEPNAV_CONV_ACC(1) MEPNAV_CONV_ACC(2) MEPNAV_CONV_ACC(3)
    MEPNAV_CONV_ACC(4) MEPNAV_CONV_ACC(5) MEPNAV_CONV_ACC(6) MEPNAV_CONV_ACC(7)
#undef MEPNAV_CONV_ACC
#define MEPNAV_CONV_FMA(j)                                   \
  {                                                          \
    Packet g = ploadu<Packet>(dj + j * ldo);                 \
    detail::keep_in_register(g);                             \
    a##j##0 = pmadd(g, x0, a##j##0);                         \
    if constexpr (NK > 1) a##j##1 = pmadd(g, x1, a##j##1);   \
    if constexpr (NK > 2) a##j##2 = pmadd(g, x2, a##j##2);   \
  }
    for (int oy = y0; oy < y1; ++oy)
      for (int v = 0; v < nv; ++v) {
        const std::ptrdiff_t in = static_cast<std::ptrdiff_t>(2 * oy) * ld + v * L;
        const float* dj = d + static_cast<std::ptrdiff_t>(oy) * rowp + v * L;
        const Packet x0 = ploadu<Packet>(tap[0] + in);
        const Packet x1 = NK > 1 ? ploadu<Packet>(tap[1] + in) : x0;
        const Packet x2 = NK > 2 ? ploadu<Packet>(tap[2] + in) : x0;
        MEPNAV_CONV_FMA(0) MEPNAV_CONV_FMA(1) MEPNAV_CONV_FMA(2) MEPNAV_CONV_FMA(3)
        MEPNAV_CONV_FMA(4) MEPNAV_CONV_FMA(5) MEPNAV_CONV_FMA(6) MEPNAV_CONV_FMA(7)
      }
#undef MEPNAV_CONV_FMA
    const int K = patch();
    float* gW = grad + weight + static_cast<std::size_t>(o0) * K + k0;
#define MEPNAV_CONV_PUT(j)                                      \
  gW[j * K] += predux(a##j##0);                                 \
  if constexpr (NK > 1) gW[j * K + 1] += predux(a##j##1);       \
  if constexpr (NK > 2) gW[j * K + 2] += predux(a##j##2);
    MEPNAV_CONV_PUT(0) MEPNAV_CONV_PUT(1) MEPNAV_CONV_PUT(2) MEPNAV_CONV_PUT(3)
    MEPNAV_CONV_PUT(4) MEPNAV_CONV_PUT(5) MEPNAV_CONV_PUT(6) MEPNAV_CONV_PUT(7)
#undef MEPNAV_CONV_PUT
  }

  // S = compile-time stride, 0 = use the runtime stride.
  template <int S>
  void im2col_impl(const Scalar* x, Scalar* cols) const {
    if constexpr (S == 2) {
      // Stride 2: every input row is split once into its even and odd columns (on the stack), and
      // each row of the column matrix is then a contiguous copy from one of the halves (the strided
      // gather was 14 % of a training step in the profile). The same values in the same places.
      constexpr int kMaxHalf = 512;
      if ((in_cols + 1) / 2 <= kMaxHalf) {
        alignas(64) Scalar half[2][kMaxHalf];
        const int P = positions(), hw = (in_cols + 1) / 2;
        for (int c = 0; c < in_channels; ++c) {
          const Scalar* plane = x + static_cast<std::size_t>(c) * in_rows * in_cols;
          for (int ki = 0; ki < kernel; ++ki)
            for (int oy = 0; oy < out_rows; ++oy) {
              const Scalar* src = plane + static_cast<std::size_t>(oy * 2 + ki) * in_cols;
              for (int i = 0; i < in_cols / 2; ++i) {
                half[0][i] = src[2 * i];
                half[1][i] = src[2 * i + 1];
              }
              if (in_cols % 2) half[0][hw - 1] = src[in_cols - 1];
              for (int kj = 0; kj < kernel; ++kj) {
                const Scalar* from = half[kj & 1] + kj / 2;
                Scalar* dst = cols + static_cast<std::size_t>((c * kernel + ki) * kernel + kj) * P +
                              static_cast<std::size_t>(oy) * out_cols;
                for (int ox = 0; ox < out_cols; ++ox) dst[ox] = from[ox];
              }
            }
        }
        return;
      }
    }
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
namespace detail {

/// Sequences per fused LSTM block (lstm_step_block's NB). Each block keeps 4 x NB gate accumulators,
/// 4 weight vectors and one broadcast input in vector registers; they must fit in the register file
/// or the accumulators spill to the stack on every k. AVX-512 has 32 registers: NB = 6 uses 29.
/// AVX2 and SSE have 16: NB = 3 uses 17 (one short-lived spill at most), NB = 6 spills. Measured on
/// the AMD EPYC VM with AVX-512 disabled (-march=native -mno-avx512f, BM_SequenceBranch/128, H = 20,
/// docs/performance.md, "Session 12"): NB = 6 2.72-3.01 ms, NB = 4 2.51-2.58, NB = 3 2.28-2.29, NB = 2 2.28-2.29.
/// The summation order of each sequence does not depend on NB, so the results are bit-identical.
inline constexpr int kLstmBlockSequences = EIGEN_ARCH_DEFAULT_NUMBER_OF_REGISTERS >= 32 ? 6 : 3;

/// One fused LSTM step for NB sequences and one block of kFloatLanes hidden units j0..j0+P-1 (P =
/// kFloatLanes): the four gate pre-activations of those units for the NB sequences are accumulated in
/// 4 x NB registers over the I inputs and the H previous outputs, the non-linearities, c_t and h_t are
/// computed in the same registers and only c_t, h_t (and, for training, the post-activation gates) are
/// stored. Memory layouts (all column-major, column = one sequence, pointers at the block's first column):
///   w:      packed weights of this unit block, (I + H) x 4 x P floats, k-major: w[(k*4 + g)*P + l] =
///           [W_ih | W_hh][g*H + j0 + l, k] (Lstm::pack);  bias: 4 x P floats, b_ih + b_hh likewise;
///   x:      input x_t, column s at x + s*ldx (rows 0..I-1);  h: h_{t-1}, column s at h + s*ldh;
///   c_prev, c_out, h_out: rows j0.. of c_{t-1}, c_t, h_t (column stride ldc for c, ldo for h_out);
///   gates:  rows j0.. of gate 0 (then + H, + 2H, + 3H for f, g, o), column stride ldg; nullptr = not kept.
template <int NB>
inline void lstm_step_block(const float* w, const float* bias, int I, int H, const float* x, std::ptrdiff_t ldx,
                            const float* h, std::ptrdiff_t ldh, const float* c_prev, float* c_out, std::ptrdiff_t ldc,
                            float* h_out, std::ptrdiff_t ldo, float* gates, std::ptrdiff_t ldg) {
  static_assert(NB >= 1 && NB <= 6, "lstm_step_block: 1 to 6 sequences");
  using namespace Eigen::internal;
  using Packet = FloatPacket;
  constexpr int P = kFloatLanes;
  // The 4 x NB accumulators are named variables, not an array: GCC keeps an array of 24 vectors on
  // the stack (stored every iteration), named ones stay in registers (kLstmBlockSequences says how
  // many fit).
  const Packet b0 = pload<Packet>(bias), b1 = pload<Packet>(bias + P), b2 = pload<Packet>(bias + 2 * P),
               b3 = pload<Packet>(bias + 3 * P);
#define MEPNAV_LSTM_ACC(s) Packet i##s = b0, f##s = b1, g##s = b2, o##s = b3;
  MEPNAV_LSTM_ACC(0) MEPNAV_LSTM_ACC(1) MEPNAV_LSTM_ACC(2) MEPNAV_LSTM_ACC(3) MEPNAV_LSTM_ACC(4) MEPNAV_LSTM_ACC(5)
#undef MEPNAV_LSTM_ACC
#define MEPNAV_LSTM_FMA(s, src, ld)                      \
  if constexpr (NB > s) {                                \
    const Packet v = pset1<Packet>(src[s * ld + k]);     \
    i##s = pmadd(w0, v, i##s);                           \
    f##s = pmadd(w1, v, f##s);                           \
    g##s = pmadd(w2, v, g##s);                           \
    o##s = pmadd(w3, v, o##s);                           \
  }
#define MEPNAV_LSTM_K_LOOP(count, src, ld)                                                                  \
  for (int k = 0; k < count; ++k, w += 4 * P) {                                                             \
    const Packet w0 = pload<Packet>(w), w1 = pload<Packet>(w + P), w2 = pload<Packet>(w + 2 * P),          \
                 w3 = pload<Packet>(w + 3 * P);                                                             \
    MEPNAV_LSTM_FMA(0, src, ld) MEPNAV_LSTM_FMA(1, src, ld) MEPNAV_LSTM_FMA(2, src, ld)                     \
    MEPNAV_LSTM_FMA(3, src, ld) MEPNAV_LSTM_FMA(4, src, ld) MEPNAV_LSTM_FMA(5, src, ld)                     \
  }
  MEPNAV_LSTM_K_LOOP(I, x, ldx)
  MEPNAV_LSTM_K_LOOP(H, h, ldh)
#undef MEPNAV_LSTM_K_LOOP
#undef MEPNAV_LSTM_FMA
  const scalar_logistic_op<float> logistic;  // the same approximations as Eigen's .logistic(), .tanh()
  auto finish = [&](int s, Packet pi, Packet pf, Packet pg, Packet po) {
    const Packet gi = logistic.packetOp(pi), gf = logistic.packetOp(pf);
    const Packet gg = ptanh(pg), go = logistic.packetOp(po);
    const Packet c = padd(pmul(gf, ploadu<Packet>(c_prev + s * ldc)), pmul(gi, gg));
    pstoreu(c_out + s * ldc, c);
    pstoreu(h_out + s * ldo, pmul(go, ptanh(c)));
    if (gates) {
      float* gs = gates + s * ldg;
      pstoreu(gs, gi);
      pstoreu(gs + H, gf);
      pstoreu(gs + 2 * H, gg);
      pstoreu(gs + 3 * H, go);
    }
  };
  finish(0, i0, f0, g0, o0);
  if constexpr (NB > 1) finish(1, i1, f1, g1, o1);
  if constexpr (NB > 2) finish(2, i2, f2, g2, o2);
  if constexpr (NB > 3) finish(3, i3, f3, g3, o3);
  if constexpr (NB > 4) finish(4, i4, f4, g4, o4);
  if constexpr (NB > 5) finish(5, i5, f5, g5, o5);
}

}  // namespace detail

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
///
/// Forward, two implementations with the same results up to float rounding:
///  * fused (float, H a multiple of the SIMD width): per step and per block of SIMD-width hidden units,
///    the gate pre-activations of a few sequences at a time are accumulated in registers over
///    [x_t; h_{t-1}] with the weights [W_ih | W_hh] packed once per call (pack()), and the
///    non-linearities, c_t and h_t follow in the same registers (detail::lstm_step_block): no gate
///    matrix goes through memory, and the gates are stored only when kept for backward;
///  * generic (double for the gradient checks, other sizes): the input projection W_ih x + b as ONE
///    GEMM over all T*N columns, then per step one (4H x H) * (H x N) GEMM for the four gates of all N
///    sequences and the non-linearities over the gate matrix.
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

  /// True when forward() takes the fused path.
  bool fused() const {
    return std::is_same<Scalar, float>::value && hidden % detail::kFloatLanes == 0 && hidden > 0;
  }
  /// Scalars of the fused path's packed weights: (I + H) x 4H weights then 4H summed biases.
  std::size_t packed_size() const { return static_cast<std::size_t>(4 * hidden) * (input + hidden + 1); }
  /// Packs [W_ih | W_hh] and b_ih + b_hh for detail::lstm_step_block: for each block of P =
  /// kFloatLanes hidden units j0, (I + H) x 4 x P weights (k-major), all blocks back to back, then per
  /// block 4 x P biases.
  void pack(const Scalar* params, Scalar* packed) const {
    const int H = hidden, I = input, P = detail::kFloatLanes;
    const Scalar *Wih = params + weight_ih, *Whh = params + weight_hh;
    Scalar* w = packed;
    for (int j0 = 0; j0 < H; j0 += P)
      for (int k = 0; k < I + H; ++k)
        for (int g = 0; g < 4; ++g)
          for (int l = 0; l < P; ++l, ++w) {
            const int row = g * H + j0 + l;
            *w = k < I ? Wih[static_cast<std::size_t>(row) * I + k] : Whh[static_cast<std::size_t>(row) * H + (k - I)];
          }
    for (int j0 = 0; j0 < H; j0 += P)
      for (int g = 0; g < 4; ++g)
        for (int l = 0; l < P; ++l, ++w) {
          const int row = g * H + j0 + l;
          *w = params[bias_ih + row] + params[bias_hh + row];
        }
  }

  /// hs, cs block 0 must hold h0, c0. Sizes: see the struct comment; hs, cs, gates must be preallocated.
  /// scratch: the fused path's packed weights (resized to packed_size(); pass a workspace member so a
  /// warm call does not allocate; nullptr = a temporary). keep_gates = false (planning) lets the fused
  /// path skip storing the gates; the generic path always fills them.
  void forward(const Scalar* params, const Eigen::Ref<const Mat>& x, int T, int N, Eigen::Ref<Mat> hs,
               Eigen::Ref<Mat> cs, Eigen::Ref<Mat> gates, VectorX<Scalar>* scratch = nullptr,
               bool keep_gates = true) const {
    if constexpr (std::is_same<Scalar, float>::value) {
      if (fused()) {
        VectorX<Scalar> local;
        VectorX<Scalar>& packed = scratch ? *scratch : local;
        packed.resize(static_cast<Eigen::Index>(packed_size()));
        pack(params, packed.data());
        forward_fused(packed.data(), x, T, N, hs, cs, keep_gates ? gates.data() : nullptr, gates.outerStride());
        return;
      }
    }
    forward_generic(params, x, T, N, hs, cs, gates);
  }

  void forward_generic(const Scalar* params, const Eigen::Ref<const Mat>& x, int T, int N, Eigen::Ref<Mat> hs,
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

  /// The fused forward (float only; packed = pack()'s output; gates nullptr = not stored).
  void forward_fused(const float* packed, const Eigen::Ref<const MatrixX<float>>& x, int T, int N,
                     Eigen::Ref<MatrixX<float>> hs, Eigen::Ref<MatrixX<float>> cs, float* gates,
                     std::ptrdiff_t ldg) const {
    constexpr int P = detail::kFloatLanes;
    const int H = hidden, I = input;
    const std::ptrdiff_t ldx = x.outerStride(), ldh = hs.outerStride(), ldc = cs.outerStride();
    const float* bias = packed + static_cast<std::size_t>(4 * H) * (I + H);
    for (int t = 0; t < T; ++t) {
      const std::ptrdiff_t col = static_cast<std::ptrdiff_t>(t) * N;
      for (int j0 = 0; j0 < H; j0 += P) {
        const float* w = packed + static_cast<std::size_t>(j0) * 4 * (I + H);
        const float* b = bias + static_cast<std::size_t>(j0) * 4;
        auto block = [&](auto nb, int n) {
          constexpr int NB = decltype(nb)::value;
          const std::ptrdiff_t c0 = col + n;
          detail::lstm_step_block<NB>(w, b, I, H, x.data() + c0 * ldx, ldx, hs.data() + c0 * ldh, ldh,
                                      cs.data() + c0 * ldc + j0, cs.data() + (c0 + N) * ldc + j0, ldc,
                                      hs.data() + (c0 + N) * ldh + j0, ldh, gates ? gates + c0 * ldg + j0 : nullptr,
                                      ldg);
        };
        constexpr int NB = detail::kLstmBlockSequences;
        int n = 0;
        for (; n + NB <= N; n += NB) block(std::integral_constant<int, NB>{}, n);
        if constexpr (NB > 4) {
          if (n + 4 <= N) block(std::integral_constant<int, 4>{}, n), n += 4;
        }
        if constexpr (NB > 2) {
          if (n + 2 <= N) block(std::integral_constant<int, 2>{}, n), n += 2;
        }
        if (n < N) block(std::integral_constant<int, 1>{}, n);
      }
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
