// Central-difference gradient checks in double for every layer (issue 3 section 6), with respect to
// parameters and inputs; relative error (norm of the difference over the larger norm) below 1e-6.
#include <gtest/gtest.h>

#include <random>

#include "mepnav/nn/adam.hpp"
#include "mepnav/nn/layers.hpp"

namespace mepnav::nn {
// Explicit instantiation: every member of every layer compiles in float and in double.
template struct Linear<float>;
template struct Linear<double>;
template struct Conv2d<float>;
template struct Conv2d<double>;
template struct Lstm<float>;
template struct Lstm<double>;
}  // namespace mepnav::nn

namespace {

using namespace mepnav::nn;
using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

constexpr double kStep = 1e-6;
constexpr double kTolerance = 1e-6;

Vec random_vector(std::mt19937_64& rng, Eigen::Index n, double scale = 1.0) {
  std::uniform_real_distribution<double> u(-scale, scale);
  Vec v(n);
  for (Eigen::Index i = 0; i < n; ++i) v[i] = u(rng);
  return v;
}

/// Central differences of loss() with respect to every entry of x (modified in place, restored).
template <class F>
Vec numeric_gradient(F&& loss, double* x, Eigen::Index n) {
  Vec g(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double saved = x[i];
    x[i] = saved + kStep;
    const double lp = loss();
    x[i] = saved - kStep;
    const double lm = loss();
    x[i] = saved;
    g[i] = (lp - lm) / (2 * kStep);
  }
  return g;
}

double relative_error(const Vec& analytic, const Vec& numeric) {
  const double scale = std::max({analytic.norm(), numeric.norm(), 1e-12});
  return (analytic - numeric).norm() / scale;
}

TEST(Linear, GradientsMatchCentralDifferences) {
  std::mt19937_64 rng(1);
  ParameterLayout layout;
  Linear<double> lin(layout, "fc", 5, 4);
  ASSERT_EQ(layout.size(), 5u * 4 + 4);
  ASSERT_EQ(layout.entries()[0].name, "fc.weight");
  ASSERT_EQ(layout.entries()[0].shape, (std::vector<std::int64_t>{4, 5}));
  Vec p = random_vector(rng, static_cast<Eigen::Index>(layout.size()));
  Mat x = random_vector(rng, 15).reshaped(5, 3);
  const Mat w = random_vector(rng, 12).reshaped(4, 3);  // loss = sum(w .* y)
  auto loss = [&] {
    Mat y(4, 3);
    lin.forward(p.data(), x, y);
    return (w.array() * y.array()).sum();
  };
  Vec grad = Vec::Zero(p.size());
  lin.accumulate_gradients(x, w, grad.data());
  Mat dx(5, 3);
  lin.input_gradient(p.data(), w, dx);
  EXPECT_LT(relative_error(grad, numeric_gradient(loss, p.data(), p.size())), kTolerance);
  EXPECT_LT(relative_error(dx.reshaped(), numeric_gradient(loss, x.data(), x.size())), kTolerance);
  // The weight is [out, in] row-major: y_0 = sum_j W[0, j] x_j + b_0.
  Mat y(4, 3);
  lin.forward(p.data(), x, y);
  double y00 = p[20];
  for (int j = 0; j < 5; ++j) y00 += p[j] * x(j, 0);
  EXPECT_NEAR(y(0, 0), y00, 1e-12);
}

TEST(Activations, ReluAndLeakyReluGradients) {
  std::mt19937_64 rng(2);
  Vec x = random_vector(rng, 40);
  const Vec w = random_vector(rng, 40);
  for (double slope : {0.0, 0.01, 0.2}) {
    auto act = [&](Vec v) {
      if (slope == 0.0) relu_inplace(v.data(), static_cast<std::size_t>(v.size()));
      else leaky_relu_inplace(v.data(), static_cast<std::size_t>(v.size()), slope);
      return v;
    };
    auto loss = [&] { return w.dot(act(x)); };
    const Vec y = act(x);
    Vec dx = w;
    if (slope == 0.0) relu_backward_inplace(y.data(), dx.data(), static_cast<std::size_t>(dx.size()));
    else leaky_relu_backward_inplace(y.data(), dx.data(), static_cast<std::size_t>(dx.size()), slope);
    EXPECT_LT(relative_error(dx, numeric_gradient(loss, x.data(), x.size())), kTolerance) << "slope " << slope;
    for (Eigen::Index i = 0; i < x.size(); ++i)
      EXPECT_DOUBLE_EQ(y[i], x[i] > 0 ? x[i] : slope * x[i]);
  }
}

TEST(Mse, ValueAndGradient) {
  std::mt19937_64 rng(3);
  Vec pred = random_vector(rng, 7);
  const Vec target = random_vector(rng, 7);
  Vec d(7);
  const double l = mse_loss(pred.data(), target.data(), 7, d.data());
  EXPECT_NEAR(l, (pred - target).squaredNorm() / 7, 1e-14);
  auto loss = [&] { return mse_loss<double>(pred.data(), target.data(), 7); };
  EXPECT_LT(relative_error(d, numeric_gradient(loss, pred.data(), pred.size())), kTolerance);
}

void check_conv(int in_ch, int out_ch, int k, int s, int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  ParameterLayout layout;
  Conv2d<double> conv(layout, "conv", in_ch, out_ch, k, s, rows, cols);
  ASSERT_EQ(conv.out_rows, (rows - k) / s + 1);
  ASSERT_EQ(layout.entries()[0].shape, (std::vector<std::int64_t>{out_ch, in_ch, k, k}));
  Vec p = random_vector(rng, static_cast<Eigen::Index>(layout.size()));
  Vec x = random_vector(rng, static_cast<Eigen::Index>(conv.input_size()));
  const Vec w = random_vector(rng, static_cast<Eigen::Index>(conv.output_size()));
  Vec cols_ws(static_cast<Eigen::Index>(conv.columns_size())), dcols(static_cast<Eigen::Index>(conv.columns_size()));
  auto loss = [&] {
    Vec y(static_cast<Eigen::Index>(conv.output_size()));
    conv.forward(p.data(), x.data(), y.data(), cols_ws.data());
    return w.dot(y);
  };
  Vec grad = Vec::Zero(p.size()), dx(x.size());
  conv.backward(p.data(), x.data(), w.data(), grad.data(), dx.data(), cols_ws.data(), dcols.data());
  EXPECT_LT(relative_error(grad, numeric_gradient(loss, p.data(), p.size())), kTolerance);
  EXPECT_LT(relative_error(dx, numeric_gradient(loss, x.data(), x.size())), kTolerance);

  // Against the definition (PyTorch's cross-correlation), every output element.
  Vec y(static_cast<Eigen::Index>(conv.output_size()));
  conv.forward(p.data(), x.data(), y.data(), cols_ws.data());
  for (int o = 0; o < out_ch; ++o)
    for (int oy = 0; oy < conv.out_rows; ++oy)
      for (int ox = 0; ox < conv.out_cols; ++ox) {
        double ref = p[static_cast<Eigen::Index>(conv.bias) + o];
        for (int c = 0; c < in_ch; ++c)
          for (int i = 0; i < k; ++i)
            for (int j = 0; j < k; ++j)
              ref += p[((o * in_ch + c) * k + i) * k + j] * x[(c * rows + oy * s + i) * cols + ox * s + j];
        ASSERT_NEAR(y[(o * conv.out_rows + oy) * conv.out_cols + ox], ref, 1e-12) << o << " " << oy << " " << ox;
      }
}

TEST(Conv2d, GradientsStride2) { check_conv(2, 3, 3, 2, 7, 9, 4); }
TEST(Conv2d, GradientsStride1Kernel5) { check_conv(3, 2, 5, 1, 8, 6, 5); }
TEST(Conv2d, GradientsStride3UnevenFit) { check_conv(1, 4, 2, 3, 9, 10, 6); }
// The float direct stride-2 forward (Conv2d::forward_direct: 8 output channels x 3 packets of
// positions per tile) against the double im2col + GEMM path, for output widths below, at and above
// whole packets, odd input widths, kernels 3 and 5 and channel counts of one to three tiles.
TEST(Conv2d, DirectFloatForwardAndWeightGradientMatchDouble) {
  struct Case { int in_ch, out_ch, k, rows, cols; };
  for (const Case& t : {Case{3, 16, 5, 21, 37}, Case{8, 8, 3, 13, 30}, Case{2, 24, 3, 9, 33}, Case{6, 32, 5, 96, 128},
                        Case{1, 8, 3, 5, 3}, Case{4, 16, 4, 35, 70}}) {
    ParameterLayout ld, lf;
    Conv2d<double> cd(ld, "c", t.in_ch, t.out_ch, t.k, 2, t.rows, t.cols);
    Conv2d<float> cf(lf, "c", t.in_ch, t.out_ch, t.k, 2, t.rows, t.cols);
    ASSERT_TRUE(cf.direct());
    ASSERT_FALSE(cd.direct());
    std::mt19937_64 rng(static_cast<std::uint64_t>(t.cols));
    const Vec p = random_vector(rng, static_cast<Eigen::Index>(ld.size()));
    const Vec x = random_vector(rng, static_cast<Eigen::Index>(cd.input_size()));
    const Eigen::VectorXf pf = p.cast<float>(), xf = x.cast<float>();
    Vec y(static_cast<Eigen::Index>(cd.output_size())), ws(static_cast<Eigen::Index>(cd.workspace_size()));
    cd.forward(p.data(), x.data(), y.data(), ws.data());
    // Output and workspace filled with NaN first: every output element must be written, none beyond.
    Eigen::VectorXf yf = Eigen::VectorXf::Constant(static_cast<Eigen::Index>(cf.output_size()) + 16, NAN);
    Eigen::VectorXf wsf = Eigen::VectorXf::Constant(static_cast<Eigen::Index>(cf.workspace_size()), NAN);
    cf.forward(pf.data(), xf.data(), yf.data(), wsf.data());
    const double err = (yf.head(y.size()).cast<double>() - y).cwiseAbs().maxCoeff();
    EXPECT_LT(err, 1e-5 * std::max(1.0, y.cwiseAbs().maxCoeff())) << t.cols;
    EXPECT_TRUE(yf.tail(16).array().isNaN().all()) << t.cols;
    // Backward: the direct weight gradient (added to what grad holds) and dx against double.
    const Vec dy = random_vector(rng, y.size());
    const Eigen::VectorXf dyf = dy.cast<float>();
    Vec g = Vec::Constant(p.size(), 0.5), dx(x.size()), dcols(static_cast<Eigen::Index>(cd.columns_size()));
    cd.backward(p.data(), x.data(), dy.data(), g.data(), dx.data(), ws.data(), dcols.data());
    Eigen::VectorXf gf = Eigen::VectorXf::Constant(pf.size(), 0.5f), dxf(xf.size());
    Eigen::VectorXf dcolsf(static_cast<Eigen::Index>(cf.columns_size()));
    wsf.setConstant(NAN);
    cf.backward(pf.data(), xf.data(), dyf.data(), gf.data(), dxf.data(), wsf.data(), dcolsf.data());
    EXPECT_LT((gf.cast<double>() - g).cwiseAbs().maxCoeff(), 1e-5 * std::max(1.0, g.cwiseAbs().maxCoeff())) << t.cols;
    EXPECT_LT((dxf.cast<double>() - dx).cwiseAbs().maxCoeff(), 1e-5 * std::max(1.0, dx.cwiseAbs().maxCoeff())) << t.cols;
  }
}

// Stride 2 with kernel 5 (conv1's) and odd / even input widths that the kernel does not fit evenly.
TEST(Conv2d, GradientsStride2Kernel5OddWidth) { check_conv(2, 3, 5, 2, 11, 13, 7); }
TEST(Conv2d, GradientsStride2Kernel4EvenWidthUnevenFit) { check_conv(2, 2, 4, 2, 9, 12, 8); }

TEST(Lstm, GradientsMatchCentralDifferences) {
  std::mt19937_64 rng(7);
  const int I = 3, H = 4, T = 5, N = 2;
  ParameterLayout layout;
  Lstm<double> lstm(layout, "lstm", I, H);
  ASSERT_EQ(layout.find("lstm.weight_ih_l0")->shape, (std::vector<std::int64_t>{4 * H, I}));
  ASSERT_EQ(layout.find("lstm.weight_hh_l0")->shape, (std::vector<std::int64_t>{4 * H, H}));
  Vec p = random_vector(rng, static_cast<Eigen::Index>(layout.size()), 0.8);
  Mat x = random_vector(rng, I * T * N).reshaped(I, T * N);
  Mat h0 = random_vector(rng, H * N).reshaped(H, N), c0 = random_vector(rng, H * N).reshaped(H, N);
  const Mat w = random_vector(rng, H * T * N).reshaped(H, T * N);
  Mat hs(H, (T + 1) * N), cs(H, (T + 1) * N), gates(4 * H, T * N);
  auto run = [&] {
    hs.leftCols(N) = h0;
    cs.leftCols(N) = c0;
    lstm.forward(p.data(), x, T, N, hs, cs, gates);
  };
  auto loss = [&] {
    run();
    return (w.array() * hs.rightCols(T * N).array()).sum();
  };
  run();
  Vec grad = Vec::Zero(p.size());
  Mat dgates(4 * H, T * N), dh_run(H, N), dc_run(H, N), dx(I, T * N), dh0(H, N), dc0(H, N);
  lstm.backward(p.data(), x, T, N, hs, cs, gates, w, grad.data(), dgates, dh_run, dc_run, &dx, dh0, dc0);
  EXPECT_LT(relative_error(grad, numeric_gradient(loss, p.data(), p.size())), kTolerance);
  EXPECT_LT(relative_error(dx.reshaped(), numeric_gradient(loss, x.data(), x.size())), kTolerance);
  EXPECT_LT(relative_error(dh0.reshaped(), numeric_gradient(loss, h0.data(), h0.size())), kTolerance);
  EXPECT_LT(relative_error(dc0.reshaped(), numeric_gradient(loss, c0.data(), c0.size())), kTolerance);

  // One step by PyTorch's equations, gate order i, f, g, o.
  run();
  auto sig = [](double v) { return 1 / (1 + std::exp(-v)); };
  Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Wih(p.data(), 4 * H, I);
  Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Whh(
      p.data() + lstm.weight_hh, 4 * H, H);
  const Vec pre = Wih * x.col(1) + Whh * h0.col(1) + p.segment(static_cast<Eigen::Index>(lstm.bias_ih), 4 * H) +
                  p.segment(static_cast<Eigen::Index>(lstm.bias_hh), 4 * H);
  for (int j = 0; j < H; ++j) {
    const double c = sig(pre[H + j]) * c0(j, 1) + sig(pre[j]) * std::tanh(pre[2 * H + j]);
    EXPECT_NEAR(cs(j, N + 1), c, 1e-12);
    EXPECT_NEAR(hs(j, N + 1), sig(pre[3 * H + j]) * std::tanh(c), 1e-12);
  }
}

TEST(Lstm, FloatMatchesDouble) {
  std::mt19937_64 rng(8);
  const int I = 16, H = 8, T = 3, N = 5;
  ParameterLayout layout;
  Lstm<double> ld(layout, "lstm", I, H);
  ParameterLayout layout_f;
  Lstm<float> lf(layout_f, "lstm", I, H);
  Vec p = random_vector(rng, static_cast<Eigen::Index>(layout.size()), 0.5);
  Eigen::VectorXf pf = p.cast<float>();
  Mat x = random_vector(rng, I * T * N).reshaped(I, T * N);
  Eigen::MatrixXf xf = x.cast<float>();
  Mat hs = Mat::Zero(H, (T + 1) * N), cs = Mat::Zero(H, (T + 1) * N), g(4 * H, T * N);
  Eigen::MatrixXf hsf = Eigen::MatrixXf::Zero(H, (T + 1) * N), csf = hsf, gf(4 * H, T * N);
  ld.forward(p.data(), x, T, N, hs, cs, g);
  lf.forward(pf.data(), xf, T, N, hsf, csf, gf);
  EXPECT_LT((hsf.cast<double>() - hs).cwiseAbs().maxCoeff(), 1e-5);
}

// The float forward's fused step (register-blocked gates, detail::lstm_step_block) against the
// double generic path (GEMMs + element-wise non-linearities), for batch sizes that exercise every
// sequence-block width (detail::kLstmBlockSequences and the tails 4, 2, 1) and two blocks of hidden units.
TEST(Lstm, FusedFloatStepMatchesGenericDouble) {
  const int I = 5, H = 2 * mepnav::nn::detail::kFloatLanes, T = 4;
  ParameterLayout layout, layout_f;
  Lstm<double> ld(layout, "lstm", I, H);
  Lstm<float> lf(layout_f, "lstm", I, H);
  ASSERT_TRUE(lf.fused());
  ASSERT_FALSE(ld.fused());
  for (int N : {1, 3, 5, 13, 16}) {
    std::mt19937_64 rng(static_cast<std::uint64_t>(20 + N));
    const Vec p = random_vector(rng, static_cast<Eigen::Index>(layout.size()), 0.6);
    const Eigen::VectorXf pf = p.cast<float>();
    const Mat x = random_vector(rng, I * T * N).reshaped(I, T * N) * 2.0;
    const Eigen::MatrixXf xf = x.cast<float>();
    Mat hs(H, (T + 1) * N), cs(H, (T + 1) * N), g(4 * H, T * N);
    hs.leftCols(N) = random_vector(rng, H * N).reshaped(H, N);
    cs.leftCols(N) = random_vector(rng, H * N).reshaped(H, N) * 3.0;
    Eigen::MatrixXf hsf = hs.cast<float>(), csf = cs.cast<float>(), gf(4 * H, T * N);
    ld.forward(p.data(), x, T, N, hs, cs, g);
    Eigen::VectorXf packed;
    lf.forward(pf.data(), xf, T, N, hsf, csf, gf, &packed);
    EXPECT_LT((hsf.cast<double>() - hs).cwiseAbs().maxCoeff(), 2e-6) << "N = " << N;
    EXPECT_LT((csf.cast<double>() - cs).cwiseAbs().maxCoeff(), 1e-5) << "N = " << N;
    EXPECT_LT((gf.cast<double>() - g).cwiseAbs().maxCoeff(), 2e-6) << "N = " << N;
    // Planning: without keep_gates the gate matrix is not touched, h and c are the same.
    Eigen::MatrixXf hs2 = hs.cast<float>(), cs2 = cs.cast<float>();
    hs2.leftCols(N) = hsf.leftCols(N);
    cs2.leftCols(N) = csf.leftCols(N);
    Eigen::MatrixXf untouched = Eigen::MatrixXf::Constant(4 * H, T * N, 7.0f);
    lf.forward(pf.data(), xf, T, N, hs2, cs2, untouched, &packed, /*keep_gates=*/false);
    EXPECT_EQ(hs2, hsf);
    EXPECT_EQ(cs2, csf);
    EXPECT_TRUE((untouched.array() == 7.0f).all());
  }
}


// The sequence blocking is a register-allocation choice only (detail::kLstmBlockSequences follows the
// instruction set): each sequence's sums run in the same order whatever block it falls in, so a batch
// gives the same bits as every sequence run alone (N = 1, the one-sequence block).
TEST(Lstm, FusedBatchIsBitIdenticalToOneSequenceAtATime) {
  const int I = 7, H = 2 * mepnav::nn::detail::kFloatLanes, T = 3, N = 17;
  ParameterLayout layout;
  Lstm<float> lf(layout, "lstm", I, H);
  ASSERT_TRUE(lf.fused());
  std::mt19937_64 rng(77);
  const Eigen::VectorXf pf = random_vector(rng, static_cast<Eigen::Index>(layout.size()), 0.6).cast<float>();
  const Eigen::MatrixXf x = (random_vector(rng, I * T * N).reshaped(I, T * N) * 2.0).cast<float>();
  Eigen::MatrixXf hs = Eigen::MatrixXf::Zero(H, (T + 1) * N), cs = hs, g(4 * H, T * N);
  hs.leftCols(N) = random_vector(rng, H * N).reshaped(H, N).cast<float>();
  cs.leftCols(N) = (random_vector(rng, H * N).reshaped(H, N) * 3.0).cast<float>();
  const Eigen::MatrixXf h0 = hs.leftCols(N), c0 = cs.leftCols(N);
  Eigen::VectorXf packed;
  lf.forward(pf.data(), x, T, N, hs, cs, g, &packed);
  for (int n = 0; n < N; ++n) {
    Eigen::MatrixXf x1(I, T), hs1 = Eigen::MatrixXf::Zero(H, T + 1), cs1 = hs1, g1(4 * H, T);
    for (int t = 0; t < T; ++t) x1.col(t) = x.col(t * N + n);
    hs1.col(0) = h0.col(n);
    cs1.col(0) = c0.col(n);
    lf.forward(pf.data(), x1, T, 1, hs1, cs1, g1, &packed);
    for (int t = 0; t < T; ++t) {
      EXPECT_EQ(hs1.col(t + 1), hs.col((t + 1) * N + n)) << "sequence " << n << ", step " << t;
      EXPECT_EQ(cs1.col(t + 1), cs.col((t + 1) * N + n)) << "sequence " << n << ", step " << t;
      EXPECT_EQ(g1.col(t), g.col(t * N + n)) << "sequence " << n << ", step " << t;
    }
  }
}

// Adam against PyTorch's update in double (three steps on two tensors), and the trainer's split form:
// update_range over any set of ranges, with the per-chunk gradients summed inside it, gives the same
// bits as one step() on the summed gradient, whatever the arrays' alignment.
TEST(Adam, MatchesPyTorchsUpdateAndSplitRangesAreBitIdentical) {
  ParameterLayout layout;
  layout.add("a.weight", {3, 1000});  // 3000: blocks of 1024 and a tail that is not a whole packet
  layout.add("a.bias", {37});
  const std::size_t P = layout.size();
  std::mt19937_64 rng(5);
  const Vec p0 = random_vector(rng, static_cast<Eigen::Index>(P));
  std::vector<Vec> g1, g2;
  for (int s = 0; s < 3; ++s) {
    g1.push_back(random_vector(rng, static_cast<Eigen::Index>(P), 0.1));
    g2.push_back(random_vector(rng, static_cast<Eigen::Index>(P), 0.1));
  }
  const AdamOptions o{1e-2, 0.9, 0.999, 1e-8};
  // Reference in double (torch.optim.Adam, no weight decay).
  Vec pr = p0, m = Vec::Zero(static_cast<Eigen::Index>(P)), v = m;
  for (int s = 0; s < 3; ++s) {
    const Vec g = (g1[s].cast<float>() + g2[s].cast<float>()).cast<double>();
    m = o.beta1 * m + (1 - o.beta1) * g;
    v = o.beta2 * v + (1 - o.beta2) * g.cwiseProduct(g);
    const double c1 = 1 - std::pow(o.beta1, s + 1), c2 = 1 - std::pow(o.beta2, s + 1);
    pr.array() -= o.lr / c1 * m.array() / (v.array().sqrt() / std::sqrt(c2) + o.eps);
  }
  // One step() on the summed gradient.
  Adam whole(o);
  std::vector<float> pw(P);
  for (std::size_t i = 0; i < P; ++i) pw[i] = static_cast<float>(p0[static_cast<Eigen::Index>(i)]);
  for (int s = 0; s < 3; ++s) {
    const Eigen::VectorXf g = g1[s].cast<float>() + g2[s].cast<float>();
    whole.step(layout, pw.data(), g.data());
  }
  for (std::size_t i = 0; i < P; ++i) EXPECT_NEAR(pw[i], pr[static_cast<Eigen::Index>(i)], 1e-5) << i;
  // Split: two gradient arrays summed inside, odd ranges in reverse order, arrays offset by one float
  // (not 64-byte aligned).
  for (const std::size_t range : {std::size_t{1}, std::size_t{999}, std::size_t{1024}, P}) {
    Adam split(o);
    std::vector<float> storage(P + 1), ga(P + 1), gb(P + 1);
    float* ps = storage.data() + 1;
    for (std::size_t i = 0; i < P; ++i) ps[i] = static_cast<float>(p0[static_cast<Eigen::Index>(i)]);
    for (int s = 0; s < 3; ++s) {
      for (std::size_t i = 0; i < P; ++i) {
        ga[i + 1] = static_cast<float>(g1[s][static_cast<Eigen::Index>(i)]);
        gb[i + 1] = static_cast<float>(g2[s][static_cast<Eigen::Index>(i)]);
      }
      const float* grads[2] = {ga.data() + 1, gb.data() + 1};
      split.begin_step(layout);
      const std::size_t ranges = (P + range - 1) / range;
      for (std::size_t r = ranges; r-- > 0;)
        split.update_range(layout, ps, grads, 2, r * range, std::min(P, (r + 1) * range));
    }
    for (std::size_t i = 0; i < P; ++i) ASSERT_EQ(ps[i], pw[i]) << "range " << range << " element " << i;
    EXPECT_EQ(split.state().at("a.weight").m, whole.state().at("a.weight").m);
    EXPECT_EQ(split.state().at("a.bias").v, whole.state().at("a.bias").v);
  }
}

}  // namespace
