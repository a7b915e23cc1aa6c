// ModelErrorNet: whole-network gradient check (double, tiny config), planning path == per-sample path,
// save/load round trip, the ErrorPredictor adapter.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <random>

#include "mepnav/camera.hpp"
#include "mepnav/error.hpp"
#include "mepnav/model/dubins.hpp"
#include "mepnav/nn/bf16.hpp"
#include "mepnav/nn/image_input.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "nn_test_config.hpp"
#include "test_support.hpp"

// Counting allocations (tests/alloc_counter.hpp, plain and ASan builds alike), so a test can assert
// that the warm planning path allocates nothing.
#include "alloc_counter.hpp"
static auto& g_count_mallocs = mepnav::test::g_count_allocations;
static auto& g_mallocs = mepnav::test::g_allocations;

namespace {

using namespace mepnav;
using namespace mepnav::nn;

template <class Scalar>
std::vector<Scalar> random_values(std::mt19937_64& rng, std::size_t n, double lo, double hi) {
  std::uniform_real_distribution<double> u(lo, hi);
  std::vector<Scalar> v(n);
  for (auto& x : v) x = static_cast<Scalar>(u(rng));
  return v;
}

TEST(ModelErrorNet, ParameterNamesAndShapesArePyTorchs) {
  ModelErrorNet<float> net(NetworkShape::from_config(Config{}));
  auto shape = [&](const std::string& n) {
    const auto* p = net.layout().find(n);
    EXPECT_NE(p, nullptr) << n;
    return p ? p->shape : std::vector<std::int64_t>{};
  };
  using S = std::vector<std::int64_t>;
  EXPECT_EQ(shape("conv1.weight"), (S{32, 6, 5, 5}));
  EXPECT_EQ(shape("conv2.weight"), (S{64, 32, 3, 3}));
  EXPECT_EQ(shape("conv3.weight"), (S{64, 64, 3, 3}));
  EXPECT_EQ(shape("conv3.bias"), (S{64}));
  EXPECT_EQ(shape("fc1.weight"), (S{256, 64 * 10 * 14}));  // 96x128 -> 46x62 -> 22x30 -> 10x14
  EXPECT_EQ(shape("fc2.weight"), (S{128, 256}));
  EXPECT_EQ(shape("init1.weight"), (S{128, 128}));
  EXPECT_EQ(shape("init2.weight"), (S{128, 128}));
  EXPECT_EQ(shape("act1.weight"), (S{16, 2}));
  EXPECT_EQ(shape("act2.weight"), (S{16, 16}));
  EXPECT_EQ(shape("lstm.weight_ih_l0"), (S{256, 16}));
  EXPECT_EQ(shape("lstm.weight_hh_l0"), (S{256, 64}));
  EXPECT_EQ(shape("lstm.bias_ih_l0"), (S{256}));
  EXPECT_EQ(shape("lstm.bias_hh_l0"), (S{256}));
  EXPECT_EQ(shape("head1.weight"), (S{64, 1280}));
  EXPECT_EQ(shape("head2.weight"), (S{32, 64}));
  EXPECT_EQ(shape("head3.weight"), (S{1, 32}));
  EXPECT_EQ(shape("head3.bias"), (S{1}));
  EXPECT_EQ(net.layout().entries().size(), 28u);
  EXPECT_EQ(net.layout().size(), 2525601u);  // docs/network.md
  Config per_step;
  per_step.network.output = NetworkOutput::kPerStep;
  ModelErrorNet<float> ps(NetworkShape::from_config(per_step));
  EXPECT_EQ(ps.layout().find("head1.weight")->shape, (S{64, 64}));
  EXPECT_EQ(ps.layout().entries().size(), 28u);
  EXPECT_EQ(ps.layout().size(), 2447777u);  // docs/network.md, "Output forms"
}

TEST(ModelErrorNet, InitializationIsSeededAndBounded) {
  const auto shape = NetworkShape::from_config(test::tiny_network_config());
  ModelErrorNet<float> a(shape), b(shape), c(shape);
  a.initialize(5);
  b.initialize(5);
  c.initialize(6);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_NE(a.parameters(), c.parameters());
  for (const auto& p : a.layout().entries()) {
    const float* w = a.parameters().data() + p.offset;
    const double he = std::sqrt(6.0 / p.fan_in);
    double max_abs = 0;
    for (std::size_t i = 0; i < p.size; ++i) max_abs = std::max(max_abs, std::abs(double(w[i])));
    EXPECT_LE(max_abs, he + 1e-6) << p.name;
    if (p.name.find("bias") != std::string::npos) EXPECT_EQ(max_abs, 0.0) << p.name;
    else EXPECT_GT(max_abs, 0.0) << p.name;
  }
}

// loss = sum_k w_k out_k over the head outputs (K per sample: 1 for paper, H for per_step), so that
// d loss / d out = w and every output carries its own random weight.
/// The tiny network with path features on both conv layers at two heights and two sideways offsets
/// (the centre line and 0.3 m to the right); dt 0.5 s so that the 4-step paths reach 1.6 m and
/// their points fall both inside and outside the frame.
Config tiny_path_config() {
  Config c = test::tiny_network_config();
  c.model.dt = 0.5;
  c.network.path_layers = {1, 2};
  c.network.path_heights = {0.0, 0.6};
  c.network.path_offsets = {0.0, -0.3};
  return c;
}

void whole_network_gradient_check(NetworkOutput output, bool path_features = false) {
  Config cfg = path_features ? tiny_path_config() : test::tiny_network_config();
  cfg.network.output = output;
  const auto shape = NetworkShape::from_config(cfg);
  ModelErrorNet<double> net(shape);
  std::mt19937_64 rng(11);
  // Random parameters everywhere (including biases) so that no gradient is trivially zero.
  net.parameters() = random_values<double>(rng, net.layout().size(), -0.5, 0.5);
  const int B = 2, T = net.horizon();
  auto images = random_values<double>(rng, net.image_size() * B, -1, 1);
  std::vector<double> actions(static_cast<std::size_t>(B) * T * 2);
  for (std::size_t i = 0; i < actions.size(); ++i)
    actions[i] = (i % 2 == 0) ? std::uniform_real_distribution<double>(0, 0.8)(rng)
                              : std::uniform_real_distribution<double>(-1, 1)(rng);
  const int K = net.outputs_per_sample();
  ASSERT_EQ(K, output == NetworkOutput::kPerStep ? T : 1);
  const std::vector<double> w = random_values<double>(rng, static_cast<std::size_t>(K) * B, -1.5, 1.5);
  ModelErrorNet<double>::Workspace ws;
  auto loss = [&] {
    std::vector<double> tau(B);
    net.forward(images.data(), actions.data(), B, ws, tau.data());
    const auto& out = net.outputs(ws);
    EXPECT_EQ(out.rows(), K);
    EXPECT_EQ(out.cols(), B);
    double l = 0;
    for (int i = 0; i < K * B; ++i) l += w[static_cast<std::size_t>(i)] * out.data()[i];
    return l;
  };
  loss();
  std::vector<double> grad(net.layout().size(), 0.0);
  net.backward(images.data(), w.data(), ws, grad.data(), true);
  const Eigen::MatrixXd d_image = ws.d_image;
  const Eigen::MatrixXd d_act = ws.d_act_in;

  auto numeric = [&](std::vector<double>& x) {
    std::vector<double> g(x.size());
    // per_step sums H x B weighted outputs: a larger loss against small gradients in the lower layers,
    // so at h = 1e-6 the difference quotient's rounding error (~ eps |L| / h) reaches 1e-5 relative
    // (it scaled as 1 / h when measured); at 1e-4 rounding and the O(h^2) truncation both stay < 1e-6.
    const double h = output == NetworkOutput::kPerStep ? 1e-4 : 1e-6;
    for (std::size_t i = 0; i < x.size(); ++i) {
      const double s = x[i];
      x[i] = s + h;
      const double lp = loss();
      x[i] = s - h;
      const double lm = loss();
      x[i] = s;
      g[i] = (lp - lm) / (2 * h);
    }
    return g;
  };
  auto rel = [](const std::vector<double>& a, const std::vector<double>& b) {
    double d = 0, na = 0, nb = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
      d += (a[i] - b[i]) * (a[i] - b[i]);
      na += a[i] * a[i];
      nb += b[i] * b[i];
    }
    return std::sqrt(d) / std::max({std::sqrt(na), std::sqrt(nb), 1e-12});
  };
  const auto g_params = numeric(net.parameters());
  EXPECT_LT(rel(grad, g_params), 1e-6);
  // Per tensor too, so that a small tensor's error is not hidden by fc1's large gradient.
  for (const auto& p : net.layout().entries()) {
    std::vector<double> a(grad.begin() + p.offset, grad.begin() + p.offset + p.size);
    std::vector<double> n(g_params.begin() + p.offset, g_params.begin() + p.offset + p.size);
    EXPECT_LT(rel(a, n), 1e-6) << p.name;
  }
  const auto g_images = numeric(images);
  std::vector<double> a_images(d_image.data(), d_image.data() + d_image.size());
  EXPECT_LT(rel(a_images, g_images), 1e-6);
  // With path features the actions also move the sampled points, an effect d_act_in leaves out (its
  // documented meaning), so the action gradient is only compared without them.
  if (path_features) return;
  // d_act_in is w.r.t. the normalised actions (2, T*B) time-major; raw = normalised * (1 / scale).
  const auto g_actions = numeric(actions);
  std::vector<double> a_actions(actions.size());
  for (int b = 0; b < B; ++b)
    for (int t = 0; t < T; ++t) {
      a_actions[(b * T + t) * 2] = d_act(0, t * B + b) / shape.v_max;
      a_actions[(b * T + t) * 2 + 1] = d_act(1, t * B + b) / shape.omega_max;
    }
  EXPECT_LT(rel(a_actions, g_actions), 1e-6);
}

TEST(ModelErrorNet, WholeNetworkGradientCheckDouble) { whole_network_gradient_check(NetworkOutput::kPaper); }

// The per-step head (network.output: per_step): the same check w.r.t. every parameter tensor, the
// images and the actions, with a separate weight on each of the H outputs of each sample.
TEST(ModelErrorNet, WholeNetworkGradientCheckDoublePerStep) { whole_network_gradient_check(NetworkOutput::kPerStep); }

// Path features: the gradients reach the conv layers through both the flattened map (fc1) and the
// bilinear samples along each path (network.path_layers, both layers, two heights).
TEST(ModelErrorNet, WholeNetworkGradientCheckDoublePathFeatures) {
  whole_network_gradient_check(NetworkOutput::kPaper, true);
  whole_network_gradient_check(NetworkOutput::kPerStep, true);
}

// The path features are what docs/network.md says: for each step, the Dubins pose (model/dubins.hpp)
// and each listed layer's ReLU map sampled bilinearly where PinholeCamera::project (camera.hpp, the
// renderer's camera) puts the point at each height, scaled to the network image and walked through
// the strided convolutions. Checked against those classes, not against the network's own arithmetic.
// train.state_group: samples that share an image history run the image branch once. The outputs
// and the gradients must be those of the same samples each with its own copy of the history (the
// parameter gradient and d_image summed over a history's samples), with path features (each sample
// reads its history's maps) and the per-step head; only the summation order differs.
TEST(ModelErrorNet, SharedImageHistoriesEqualDuplicatedOnes) {
  Config cfg = tiny_path_config();
  cfg.network.output = NetworkOutput::kPerStep;
  ModelErrorNet<double> net(NetworkShape::from_config(cfg));
  std::mt19937_64 rng(5);
  net.parameters() = random_values<double>(rng, net.layout().size(), -0.5, 0.5);
  const int U = 2, B = 5, T = net.horizon(), K = net.outputs_per_sample();
  const std::vector<int> image_of = {1, 0, 1, 1, 0};  // first appearance need not be first
  const auto histories = random_values<double>(rng, net.image_size() * U, -1, 1);
  std::vector<double> copies(net.image_size() * B);
  for (int b = 0; b < B; ++b)
    std::copy_n(histories.begin() + static_cast<std::ptrdiff_t>(net.image_size() * image_of[b]), net.image_size(),
                copies.begin() + static_cast<std::ptrdiff_t>(net.image_size() * b));
  std::vector<double> actions(static_cast<std::size_t>(B) * T * 2);
  for (std::size_t i = 0; i < actions.size(); ++i)
    actions[i] = (i % 2 == 0) ? std::uniform_real_distribution<double>(0, 0.8)(rng)
                              : std::uniform_real_distribution<double>(-1, 1)(rng);
  const auto d_out = random_values<double>(rng, static_cast<std::size_t>(K) * B, -1, 1);

  ModelErrorNet<double>::Workspace shared_ws, copies_ws;
  std::vector<double> tau_shared(B), tau_copies(B);
  net.forward(histories.data(), U, image_of.data(), actions.data(), B, shared_ws, tau_shared.data());
  net.forward(copies.data(), actions.data(), B, copies_ws, tau_copies.data());
  for (int b = 0; b < B; ++b) EXPECT_NEAR(tau_shared[b], tau_copies[b], 1e-12) << b;
  const Eigen::MatrixXd out_shared = net.outputs(shared_ws), out_copies = net.outputs(copies_ws);
  EXPECT_LT((out_shared - out_copies).cwiseAbs().maxCoeff(), 1e-12);

  std::vector<double> g_shared(net.layout().size(), 0.0), g_copies(net.layout().size(), 0.0);
  net.backward(histories.data(), d_out.data(), shared_ws, g_shared.data(), true);
  net.backward(copies.data(), d_out.data(), copies_ws, g_copies.data(), true);
  double scale = 0, diff = 0;
  for (std::size_t i = 0; i < g_shared.size(); ++i) {
    scale = std::max(scale, std::abs(g_copies[i]));
    diff = std::max(diff, std::abs(g_shared[i] - g_copies[i]));
  }
  ASSERT_GT(scale, 1e-3);  // the gradient is not trivially zero
  EXPECT_LT(diff, 1e-12 * scale);
  ASSERT_EQ(shared_ws.d_image.cols(), U);
  Eigen::MatrixXd summed = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(net.image_size()), U);
  for (int b = 0; b < B; ++b) summed.col(image_of[b]) += copies_ws.d_image.col(b);
  EXPECT_LT((shared_ws.d_image - summed).cwiseAbs().maxCoeff(), 1e-12 * std::max(1.0, summed.cwiseAbs().maxCoeff()));

  // A map outside [0, U) is refused with the sample named, not read out of bounds.
  const std::vector<int> bad = {0, 1, 2, 0, 1};
  try {
    net.forward(histories.data(), U, bad.data(), actions.data(), B, shared_ws, tau_shared.data());
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("sample 2 refers to image history 2"), std::string::npos) << e.what();
  }
}

TEST(ModelErrorNet, PathFeaturesSampleTheMapWhereTheCameraSeesThePath) {
  Config cfg = tiny_path_config();
  cfg.camera.image_width = 64;  // the network image (16 x 12) is a quarter of the camera's
  cfg.camera.image_height = 48;
  const auto shape = NetworkShape::from_config(cfg);
  ModelErrorNet<double> net(shape);
  std::mt19937_64 rng(5);
  net.parameters() = random_values<double>(rng, net.layout().size(), -0.5, 0.5);
  const int T = net.horizon();
  ASSERT_EQ(net.action_inputs(), 2 + 4 + 2 * 2 * ((3 + 1) + (4 + 1)));
  const auto image = random_values<double>(rng, net.image_size(), -1, 1);
  std::vector<double> actions;
  for (int t = 0; t < T; ++t) actions.insert(actions.end(), {0.7, 0.4 - 0.3 * t});
  ModelErrorNet<double>::Workspace ws;
  double tau = 0;
  net.forward(image.data(), actions.data(), 1, ws, &tau);

  const PinholeCamera camera(cfg.camera);
  DubinsModel<double>::Vector3 pose(0, 0, 0);
  const double L = cfg.model.v_max * T * cfg.model.dt;
  int in_view = 0, out_of_view = 0;
  for (int t = 0; t < T; ++t) {
    pose = DubinsModel<double>::step_with_rates(pose, actions[2 * t], actions[2 * t + 1], cfg.model.dt);
    EXPECT_NEAR(ws.act_in(2, t), pose(0) / L, 1e-12);
    EXPECT_NEAR(ws.act_in(3, t), pose(1) / L, 1e-12);
    EXPECT_NEAR(ws.act_in(4, t), std::cos(pose(2)), 1e-12);
    EXPECT_NEAR(ws.act_in(5, t), std::sin(pose(2)), 1e-12);
    int row = 6;
    for (double offset : cfg.network.path_offsets)
    for (double height : cfg.network.path_heights) {
      Eigen::Vector2d pixel;
      // `offset` to the left of the path: along the normal (-sin yaw, cos yaw) of the heading.
      const Eigen::Vector3d point(pose(0) - offset * std::sin(pose(2)), pose(1) + offset * std::cos(pose(2)), height);
      const bool front = camera.project(Eigen::Vector3d(0, 0, 0), point, pixel);
      ASSERT_TRUE(front);
      // camera pixel -> network pixel (INTER_AREA keeps pixel areas: u' = (u + 0.5) s - 0.5)
      double u = (pixel(0) + 0.5) * 16.0 / 64.0 - 0.5, v = (pixel(1) + 0.5) * 12.0 / 48.0 - 0.5;
      const int strides[2] = {2, 1}, rows[2] = {5, 3}, cols[2] = {7, 5}, channels[2] = {3, 4};
      for (int l = 0; l < 2; ++l) {
        u = (u - 1.0) / strides[l];  // (k - 1) / 2 = 1 for both kernels
        v = (v - 1.0) / strides[l];
        const bool inside = u >= 0 && u <= cols[l] - 1 && v >= 0 && v <= rows[l] - 1;
        (inside ? in_view : out_of_view)++;
        const double* map = ws.conv_out[static_cast<std::size_t>(l)].col(0).data();
        for (int c = 0; c < channels[l]; ++c) {
          double want = 0;
          const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(v));
          for (int dy = 0; dy <= 1; ++dy)
            for (int dx = 0; dx <= 1; ++dx) {
              const int x = x0 + dx, y = y0 + dy;
              if (x < 0 || x >= cols[l] || y < 0 || y >= rows[l]) continue;
              const double w = (dx ? u - x0 : 1 - (u - x0)) * (dy ? v - y0 : 1 - (v - y0));
              want += w * map[(c * rows[l] + y) * cols[l] + x];
            }
          EXPECT_NEAR(ws.act_in(row + c, t), want, 1e-12)
              << "t " << t << " offset " << offset << " height " << height << " layer " << l;
        }
        EXPECT_EQ(ws.act_in(row + channels[l], t), inside ? 1.0 : 0.0);
        row += channels[l] + 1;
      }
    }
  }
  // The path starts below the frame's lower edge and enters it: both cases are exercised.
  EXPECT_GT(in_view, 0);
  EXPECT_GT(out_of_view, 0);
}

void check_planning_equals_per_sample(Config cfg, int N, int per_sample_checks,
                                      NetworkOutput output = NetworkOutput::kPaper) {
  cfg.network.output = output;
  ModelErrorNet<float> net(NetworkShape::from_config(cfg));
  net.initialize(3);
  std::mt19937_64 rng(12);
  // Small random biases so that every path carries signal.
  for (const auto& p : net.layout().entries())
    if (p.name.find("bias") != std::string::npos)
      for (std::size_t i = 0; i < p.size; ++i) net.parameters()[p.offset + i] = std::uniform_real_distribution<float>(-0.1f, 0.1f)(rng);
  const int T = net.horizon();
  const auto image = random_values<float>(rng, net.image_size(), -1, 1);
  Eigen::ArrayXXf v(N, T), omega(N, T);
  for (int i = 0; i < N; ++i)
    for (int t = 0; t < T; ++t) {
      v(i, t) = std::uniform_real_distribution<float>(0, 0.8f)(rng);
      omega(i, t) = std::uniform_real_distribution<float>(-1, 1)(rng);
    }
  ModelErrorNet<float>::Workspace plan_ws;
  net.encode_image(image.data(), plan_ws);
  std::vector<float> tau(N);
  net.predict_sequences(v, omega, plan_ws, tau.data());
  // Twice in a row (warm workspace) gives the same numbers.
  std::vector<float> tau2(N);
  net.predict_sequences(v, omega, plan_ws, tau2.data());
  EXPECT_EQ(tau, tau2);

  ModelErrorNet<float>::Workspace ws;
  double max_abs = 0, max_diff = 0;
  for (int i = 0; i < per_sample_checks; ++i) {
    const int k = (i * 37) % N;
    std::vector<float> actions(T * 2);
    for (int t = 0; t < T; ++t) {
      actions[t * 2] = v(k, t);
      actions[t * 2 + 1] = omega(k, t);
    }
    float one = 0;
    net.forward(image.data(), actions.data(), 1, ws, &one);
    max_diff = std::max(max_diff, std::abs(double(one) - tau[k]));
    max_abs = std::max(max_abs, std::abs(double(one)));
    if (net.per_step()) {
      // tau~ is the largest per-step output, on both paths.
      EXPECT_EQ(one, net.outputs(ws).col(0).maxCoeff());
    }
  }
  EXPECT_GT(max_abs, 1e-4);  // the outputs are not trivially zero
  EXPECT_LT(max_diff, 1e-5 * std::max(1.0, max_abs));
  // Different sequences give different predictions (the action branch is live).
  EXPECT_NE(tau[0], tau[1]);
}

TEST(ModelErrorNet, PlanningPathEqualsPerSamplePathTiny) {
  check_planning_equals_per_sample(test::tiny_network_config(), 9, 9);
}

TEST(ModelErrorNet, PlanningPathEqualsPerSamplePathDefaultNetwork) {
  check_planning_equals_per_sample(Config{}, 128, 6);
}

TEST(ModelErrorNet, PlanningPathEqualsPerSamplePathPathFeatures) {
  // Planning samples every sequence's path from the ONE encoded image's maps; training from each
  // sample's own: the same numbers for the same image.
  Config c = tiny_path_config();
  check_planning_equals_per_sample(c, 9, 9);
  Config quick;
  quick.network.path_layers = {2, 3};
  quick.model.dt = 0.2;
  check_planning_equals_per_sample(quick, 128, 6, NetworkOutput::kPerStep);
}

TEST(ModelErrorNet, PlanningPathEqualsPerSamplePathPerStep) {
  check_planning_equals_per_sample(test::tiny_network_config(), 9, 9, NetworkOutput::kPerStep);
  check_planning_equals_per_sample(Config{}, 128, 6, NetworkOutput::kPerStep);
}

// The paper head is unchanged by the per_step option: outputs of a fixed network on fixed inputs,
// recorded with the build before network.output existed (commit cfbccc9; printed with %a). In float
// the outputs were bit-identical when this test was written; the tolerance only leaves room for
// reordered arithmetic in faster layer kernels.
double u01(std::mt19937_64& r) { return static_cast<double>(r() >> 11) * 0x1.0p-53; }
template <class S>
void paper_head_golden(const Config& cfg, int B, int N, const std::vector<double>& want_forward,
                       const std::vector<double>& want_plan, double tolerance) {
  ModelErrorNet<S> net(NetworkShape::from_config(cfg));
  net.initialize(3);
  std::mt19937_64 rng(21);
  for (const auto& p : net.layout().entries())
    if (p.name.find("bias") != std::string::npos)
      for (std::size_t i = 0; i < p.size; ++i) net.parameters()[p.offset + i] = S(0.2 * u01(rng) - 0.1);
  const int T = net.horizon();
  std::vector<S> images(net.image_size() * B), actions(std::size_t(B) * T * 2);
  for (auto& x : images) x = S(2 * u01(rng) - 1);
  for (std::size_t i = 0; i < actions.size(); ++i) actions[i] = i % 2 ? S(2 * u01(rng) - 1) : S(0.8 * u01(rng));
  typename ModelErrorNet<S>::Workspace ws;
  std::vector<S> tau(B);
  net.forward(images.data(), actions.data(), B, ws, tau.data());
  for (int b = 0; b < B; ++b) EXPECT_NEAR(tau[b], want_forward[b], tolerance * std::abs(want_forward[b])) << b;
  Eigen::Array<S, -1, -1> v(N, T), w(N, T);
  for (int i = 0; i < N; ++i)
    for (int t = 0; t < T; ++t) {
      v(i, t) = S(0.8 * u01(rng));
      w(i, t) = S(2 * u01(rng) - 1);
    }
  net.encode_image(images.data(), ws);
  std::vector<S> out(N);
  net.predict_sequences(v, w, ws, out.data());
  for (int i = 0; i < N; ++i) EXPECT_NEAR(out[i], want_plan[i], tolerance * std::abs(want_plan[i])) << i;
}

// "Valid" convolutions with floor division read only part of the image (docs/network.md, "What the
// convolutions read"): the quick network's kernels 5-3-3 and strides 2-2-2 on 64 x 48 read columns
// 0-56 and rows 0-40, so a change in the right or bottom seven never reaches tau~; at 65 x 49 every
// pixel does.
TEST(ModelErrorNet, ValidConvolutionsReadOnlyTheColumnsAndRowsTheirStridesReach) {
  const auto tau_after_change = [](int rows, int cols, int row, int col) {
    Config cfg;
    cfg.network.image_rows = rows;
    cfg.network.image_cols = cols;
    cfg.network.conv_channels = {8, 16, 16};
    cfg.network.conv_kernels = {5, 3, 3};
    cfg.network.conv_strides = {2, 2, 2};
    cfg.network.image_fc = 16;
    cfg.network.image_embedding = 8;
    ModelErrorNet<double> net(NetworkShape::from_config(cfg));
    net.initialize(5);
    std::mt19937_64 rng(3);
    std::vector<double> images(net.image_size()), actions(std::size_t(net.horizon()) * 2, 0.4);
    for (auto& x : images) x = 2 * u01(rng) - 1;
    ModelErrorNet<double>::Workspace ws;
    double before = 0, after = 0;
    net.forward(images.data(), actions.data(), 1, ws, &before);
    for (int c = 0; c < net.input_channels(); ++c) images[(std::size_t(c) * rows + row) * cols + col] += 1.5;
    net.forward(images.data(), actions.data(), 1, ws, &after);
    return after - before;
  };
  EXPECT_EQ(tau_after_change(48, 64, 10, 57), 0.0);
  EXPECT_EQ(tau_after_change(48, 64, 10, 63), 0.0);
  EXPECT_EQ(tau_after_change(48, 64, 41, 20), 0.0);
  EXPECT_EQ(tau_after_change(48, 64, 47, 20), 0.0);
  EXPECT_NE(tau_after_change(48, 64, 10, 56), 0.0);
  EXPECT_NE(tau_after_change(48, 64, 40, 20), 0.0);
  EXPECT_NE(tau_after_change(49, 65, 10, 64), 0.0);
  EXPECT_NE(tau_after_change(49, 65, 48, 20), 0.0);
}

TEST(ModelErrorNet, PaperHeadOutputsUnchanged) {
  paper_head_golden<double>(test::tiny_network_config(), 3, 5,
                            {0x1.7d1f7a146a31cp-2, 0x1.cc12f38dbccfcp-3, 0x1.8d849a617f519p-2},
                            {0x1.281cc46531862p-3, 0x1.fb496a5b0d961p-3, 0x1.436c309b05ee1p-2, 0x1.b238eaa0cf8adp-2,
                             0x1.ef4c55a3508efp-3},
                            1e-12);
  paper_head_golden<float>(test::tiny_network_config(), 3, 5, {0x1.7d1f7cp-2, 0x1.cc12fcp-3, 0x1.8d849cp-2},
                           {0x1.281cc2p-3, 0x1.fb496cp-3, 0x1.436c2ep-2, 0x1.b238e8p-2, 0x1.ef4c54p-3}, 2e-6);
  paper_head_golden<float>(Config{}, 2, 4, {-0x1.a6929cp-4, 0x1.da2938p-7},
                           {-0x1.e9ff76p-5, -0x1.1087b6p-3, -0x1.a1f5b8p-7, -0x1.cf9714p-4}, 2e-5);
}

// e~_t predicts e_t, the deviation t steps in, which depends on u_0..u_{t-1} only: changing u_k leaves
// e~_1..e~_k unchanged and changes e~_{k+1}.
TEST(ModelErrorNet, PerStepOutputsAreCausal) {
  Config cfg = test::tiny_network_config();
  cfg.network.output = NetworkOutput::kPerStep;
  ModelErrorNet<double> net(NetworkShape::from_config(cfg));
  std::mt19937_64 rng(5);
  net.parameters() = random_values<double>(rng, net.layout().size(), -0.5, 0.5);
  const int T = net.horizon();
  const auto image = random_values<double>(rng, net.image_size(), -1, 1);
  auto actions = random_values<double>(rng, static_cast<std::size_t>(T) * 2, -0.8, 0.8);
  ModelErrorNet<double>::Workspace ws;
  double tau = 0;
  net.forward(image.data(), actions.data(), 1, ws, &tau);
  const Eigen::VectorXd before = net.outputs(ws).col(0);
  ASSERT_EQ(before.size(), T);
  EXPECT_EQ(tau, before.maxCoeff());
  const int k = 2;
  actions[k * 2] += 0.3;
  net.forward(image.data(), actions.data(), 1, ws, &tau);
  const Eigen::VectorXd after = net.outputs(ws).col(0);
  for (int t = 0; t < k; ++t) EXPECT_EQ(after[t], before[t]) << t;
  EXPECT_NE(after[k], before[k]);
}

void expect_warm_predict_does_not_allocate(const Config& cfg) {
  ModelErrorPredictor p(std::make_shared<ModelErrorNet<float>>(NetworkShape::from_config(cfg)));
  const int H = cfg.label.horizon;
  Eigen::ArrayXXf v = (Eigen::ArrayXXf::Random(128, H) + 1) * 0.4f, omega = Eigen::ArrayXXf::Random(128, H);
  Eigen::ArrayXf tau;
  p.predict(v, omega, tau);  // warms the workspace for N = 128
  g_mallocs = 0;
  g_count_mallocs = true;
  for (int i = 0; i < 3; ++i) p.predict(v, omega, tau);
  g_count_mallocs = false;
  EXPECT_EQ(g_mallocs.load(), 0);
  // The counter works: a fresh N allocates.
  Eigen::ArrayXXf v2 = v.topRows(64), omega2 = omega.topRows(64);
  g_mallocs = 0;
  g_count_mallocs = true;
  p.predict(v2, omega2, tau);
  g_count_mallocs = false;
  EXPECT_GT(g_mallocs.load(), 0);
}

TEST(ModelErrorPredictor, WarmPredictDoesNotAllocate) { expect_warm_predict_does_not_allocate(Config{}); }

TEST(ModelErrorPredictor, WarmPredictDoesNotAllocatePerStep) {
  Config c;
  c.network.output = NetworkOutput::kPerStep;
  expect_warm_predict_does_not_allocate(c);
  c.label.horizon = 40;
  expect_warm_predict_does_not_allocate(c);
}

TEST(ModelErrorPredictor, WarmPredictDoesNotAllocatePathFeatures) {
  Config c;
  c.network.path_layers = {2, 3};
  expect_warm_predict_does_not_allocate(c);
}

TEST(ModelErrorNet, SaveLoadRoundTrip) {
  test::TempDir dir;
  const Config cfg = test::tiny_network_config();
  ModelErrorNet<float> a(NetworkShape::from_config(cfg));
  a.initialize(9);
  const std::string path = (dir / "w.safetensors").string();
  save_weights(a, path, {{"training", "{\"epochs\": 1}"}});
  ModelErrorNet<float> b(NetworkShape::from_config(cfg));
  const auto meta = load_weights(b, path);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_EQ(meta.at("format"), "mepnav.model_error_net");
  EXPECT_EQ(meta.at("horizon"), "4");
  EXPECT_EQ(meta.at("training"), "{\"epochs\": 1}");

  // Horizon, history, v_max, omega_max and network options are checked against the configuration.
  auto expect_error = [&](Config c, const std::string& needle) {
    try {
      ModelErrorNet<float> n(NetworkShape::from_config(c));
      load_weights(n, path);
      FAIL() << "no error, expected: " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    }
  };
  Config c = cfg;
  c.label.horizon = 5;
  expect_error(c, "label.horizon is 5");
  c = cfg;
  c.label.history_frames = 3;
  expect_error(c, "label.history_frames is 3");
  c = cfg;
  c.model.v_max = 1.2;
  expect_error(c, "model.v_max is 1.2");
  c = cfg;
  c.model.omega_max = 0.5;
  expect_error(c, "model.omega_max");
  c = cfg;
  c.network.leaky_slope = 0.2;
  expect_error(c, "network.leaky_slope");
  c = cfg;
  c.network.image_fc = 9;
  expect_error(c, "network.image_fc");
  // The step length: H steps of another dt are another horizon.
  EXPECT_EQ(meta.at("dt"), "0.1");
  c = cfg;
  c.model.dt = 0.2;
  expect_error(c, "the weights were trained with dt 0.1 s but model.dt is 0.2 s");
  EXPECT_EQ(meta.count("camera"), 0u);  // only path features depend on the camera
  c = cfg;
  c.camera.pitch_deg = 20;
  ModelErrorNet<float> other_camera(NetworkShape::from_config(c));
  EXPECT_NO_THROW(load_weights(other_camera, path));
  c.network.path_layers = {2};
  expect_error(c, "network.path_layers");  // a paper network's file does not fit a path-feature net
}

TEST(ModelErrorNet, SaveLoadRoundTripPathFeaturesChecksTheCamera) {
  test::TempDir dir;
  const Config cfg = tiny_path_config();
  ModelErrorNet<float> a(NetworkShape::from_config(cfg));
  a.initialize(4);
  const std::string path = (dir / "path.safetensors").string();
  save_weights(a, path);
  ModelErrorNet<float> b(NetworkShape::from_config(cfg));
  const auto meta = load_weights(b, path);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_NE(meta.at("network").find("\"path_layers\":[1,2]"), std::string::npos) << meta.at("network");
  EXPECT_NE(meta.at("camera").find("\"pitch_deg\":10"), std::string::npos) << meta.at("camera");
  Config c = cfg;
  c.camera.pitch_deg = 20;
  ModelErrorNet<float> tilted(NetworkShape::from_config(c));
  const std::string e = test::error_of([&] { load_weights(tilted, path); });
  EXPECT_CONTAINS(e, path);
  EXPECT_CONTAINS(e, "__metadata__.camera");
  EXPECT_CONTAINS(e, "the path features project the path into the frame with it");
  c = cfg;
  c.network.path_heights = {0.0, 0.5};
  ModelErrorNet<float> lower(NetworkShape::from_config(c));
  EXPECT_CONTAINS(test::error_of([&] { load_weights(lower, path); }), "network.path_heights");
}

TEST(ModelErrorNet, SaveLoadRoundTripPerStepAndOutputFormCheck) {
  test::TempDir dir;
  Config per_step = test::tiny_network_config();
  per_step.network.output = NetworkOutput::kPerStep;
  ModelErrorNet<float> a(NetworkShape::from_config(per_step));
  a.initialize(9);
  EXPECT_EQ(a.layout().find("head1.weight")->shape, (std::vector<std::int64_t>{5, 3}));  // [head_hidden[0], lstm_hidden]
  const std::string path = (dir / "per_step.safetensors").string();
  save_weights(a, path);
  ModelErrorNet<float> b(NetworkShape::from_config(per_step));
  const auto meta = load_weights(b, path);
  EXPECT_EQ(a.parameters(), b.parameters());
  EXPECT_NE(meta.at("network").find("\"output\":\"per_step\""), std::string::npos) << meta.at("network");
  // The same predictions after the round trip (through the planner's adapter).
  auto p = load_error_predictor(path, per_step);
  Eigen::ArrayXXf v = Eigen::ArrayXXf::Constant(3, 4, 0.5f), omega = Eigen::ArrayXXf::Constant(3, 4, 0.1f);
  omega(1, 1) = -0.7f;
  Eigen::ArrayXf tau;
  p->predict(v, omega, tau);
  ModelErrorNet<float>::Workspace ws;
  const std::vector<float> zero(a.image_size(), 0.0f);
  a.encode_image(zero.data(), ws);
  std::vector<float> direct(3);
  a.predict_sequences(v, omega, ws, direct.data());
  for (int i = 0; i < 3; ++i) EXPECT_EQ(tau[i], direct[i]);

  // Weights of one form under a configuration of the other: one line naming the file and network.output.
  auto expect_error = [](const Config& c, const std::string& file, const std::string& needle) {
    try {
      ModelErrorNet<float> n(NetworkShape::from_config(c));
      load_weights(n, file);
      FAIL() << "no error, expected: " << needle;
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(needle), std::string::npos) << what;
      EXPECT_NE(what.find(file), std::string::npos) << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    }
  };
  const Config paper = test::tiny_network_config();
  expect_error(paper, path, "the weights were trained with network.output per_step but the configuration has network.output paper");
  ModelErrorNet<float> pn(NetworkShape::from_config(paper));
  pn.initialize(1);
  const std::string paper_path = (dir / "paper.safetensors").string();
  save_weights(pn, paper_path);
  expect_error(per_step, paper_path, "network.output paper but the configuration has network.output per_step");

  // A file without mepnav metadata (PyTorch's) is told apart by head1's shape, with a hint.
  SafetensorsFile f = read_safetensors(path);
  f.has_metadata = false;
  f.metadata.clear();
  const std::string torch_path = (dir / "torch.safetensors").string();
  write_safetensors(torch_path, f);
  expect_error(paper, torch_path, "head1.weight");
  expect_error(paper, torch_path, "with network.output paper its second dimension is label.horizon x network.lstm_hidden");
  ModelErrorNet<float> from_torch(NetworkShape::from_config(per_step));
  load_weights(from_torch, torch_path);
  EXPECT_EQ(from_torch.parameters(), a.parameters());

  // Files written before network.output existed have no "output" entry: they hold the paper head.
  SafetensorsFile old = read_safetensors(paper_path);
  auto net_json = nlohmann::json::parse(old.metadata.at("network"));
  ASSERT_TRUE(net_json.contains("output"));
  net_json.erase("output");
  old.metadata["network"] = net_json.dump();
  const std::string old_path = (dir / "old.safetensors").string();
  write_safetensors(old_path, old);
  ModelErrorNet<float> old_net(NetworkShape::from_config(paper));
  load_weights(old_net, old_path);
  EXPECT_EQ(old_net.parameters(), pn.parameters());
  expect_error(per_step, old_path, "network.output paper but the configuration has network.output per_step");
}

// network.fc1_weights: bf16 (inference only; docs/network.md, "fc1's weights in bf16"). Three nets with
// the same parameters: float, bf16, and float with fc1.weight replaced by its bf16 rounding by hand.
// The bf16 planning path must give the third one's predictions up to summation order (so it uses the
// rounded fc1 weights, in the right layout, and nothing else), differ measurably from the first, and
// leave the training forward exactly the float one's.
struct Fc1Bf16Nets {
  ModelErrorNet<float> plain, bf16, rounded_by_hand;
  explicit Fc1Bf16Nets(Config cfg, std::uint64_t seed)
      : plain(NetworkShape::from_config(cfg)), bf16(NetworkShape::from_config(with_bf16(cfg))),
        rounded_by_hand(NetworkShape::from_config(cfg)) {
    plain.initialize(seed);
    std::mt19937_64 rng(seed + 1);
    for (const auto& p : plain.layout().entries())
      if (p.name.find("bias") != std::string::npos)
        for (std::size_t i = 0; i < p.size; ++i) plain.parameters()[p.offset + i] = std::uniform_real_distribution<float>(-0.1f, 0.1f)(rng);
    bf16.parameters() = plain.parameters();
    bf16.update_inference_weights();
    rounded_by_hand.parameters() = plain.parameters();
    const auto* fc1 = plain.layout().find("fc1.weight");
    for (std::size_t i = 0; i < fc1->size; ++i) {
      float& w = rounded_by_hand.parameters()[fc1->offset + i];
      w = bf16_to_float(float_to_bf16(w));
    }
  }
  static Config with_bf16(Config c) {
    c.network.fc1_weights = Fc1Weights::kBf16;
    return c;
  }
};

std::vector<float> plan(const ModelErrorNet<float>& net, const std::vector<float>& image, const Eigen::ArrayXXf& v,
                        const Eigen::ArrayXXf& omega) {
  ModelErrorNet<float>::Workspace ws;
  net.encode_image(image.data(), ws);
  std::vector<float> tau(static_cast<std::size_t>(v.rows()));
  net.predict_sequences(v, omega, ws, tau.data());
  return tau;
}

void check_fc1_bf16(const Config& cfg, double max_rounding_effect) {
  Fc1Bf16Nets nets(cfg, 17);
  EXPECT_FALSE(nets.plain.fc1_in_bf16());
  ASSERT_TRUE(nets.bf16.fc1_in_bf16());
  EXPECT_EQ(nets.bf16.fc1_bf16().rows(), cfg.network.image_fc);
  std::mt19937_64 rng(18);
  const int N = 64, T = nets.plain.horizon();
  const auto image = random_values<float>(rng, nets.plain.image_size(), -1, 1);
  Eigen::ArrayXXf v(N, T), omega(N, T);
  for (int i = 0; i < N; ++i)
    for (int t = 0; t < T; ++t) {
      v(i, t) = std::uniform_real_distribution<float>(0, 0.8f)(rng);
      omega(i, t) = std::uniform_real_distribution<float>(-1, 1)(rng);
    }
  const auto tau_float = plan(nets.plain, image, v, omega);
  const auto tau_bf16 = plan(nets.bf16, image, v, omega);
  const auto tau_rounded = plan(nets.rounded_by_hand, image, v, omega);
  double largest = 0, to_rounded = 0, to_float = 0;
  for (int i = 0; i < N; ++i) {
    largest = std::max(largest, std::abs(double(tau_float[i])));
    to_rounded = std::max(to_rounded, std::abs(double(tau_bf16[i]) - tau_rounded[i]));
    to_float = std::max(to_float, std::abs(double(tau_bf16[i]) - tau_float[i]));
  }
  ASSERT_GT(largest, 1e-3);
  // Summation order only (the kernel's 32 lanes against Eigen's product): the planning-path bound.
  EXPECT_LT(to_rounded, 1e-5 * std::max(1.0, largest)) << to_rounded;
  // The rounding itself: well above that, and below the measured effect with some room.
  EXPECT_GT(to_float, 10 * to_rounded + 1e-6) << to_float;
  EXPECT_LT(to_float, max_rounding_effect) << to_float << " (largest |tau~| " << largest << ")";

  // Training never sees the bf16 copy: forward() is the float net's, bit for bit.
  const auto actions = random_values<float>(rng, static_cast<std::size_t>(2) * T * 2, -0.8, 0.8);
  const auto images = random_values<float>(rng, 2 * nets.plain.image_size(), -1, 1);
  ModelErrorNet<float>::Workspace ws_plain, ws_bf16;
  std::vector<float> out_plain(2), out_bf16(2);
  nets.plain.forward(images.data(), actions.data(), 2, ws_plain, out_plain.data());
  nets.bf16.forward(images.data(), actions.data(), 2, ws_bf16, out_bf16.data());
  EXPECT_EQ(out_plain, out_bf16);
}

TEST(ModelErrorNet, Fc1Bf16PlanningUsesTheRoundedWeights) {
  // The default (paper-size) network: fc1 is 8960 -> 256. Measured when written (64 sequences,
  // |tau~| up to 0.33 / 0.30 / 0.88): max |delta tau~| 2.1e-4 (paper head), 5.8e-4 (per_step), 3.4e-4
  // (tiny); the difference to the hand-rounded net 1.9e-7 / 4.2e-7 / 2.4e-7.
  check_fc1_bf16(Config{}, 1e-3);
  Config per_step;
  per_step.network.output = NetworkOutput::kPerStep;
  check_fc1_bf16(per_step, 1.5e-3);
  // The tiny network: fc1's 96 inputs end in a partial 32-column block.
  check_fc1_bf16(test::tiny_network_config(), 1.5e-3);
}

TEST(ModelErrorNet, Fc1Bf16CopyFollowsTheParameters) {
  Fc1Bf16Nets nets(test::tiny_network_config(), 5);
  std::mt19937_64 rng(6);
  const auto image = random_values<float>(rng, nets.bf16.image_size(), -1, 1);
  Eigen::ArrayXXf v = Eigen::ArrayXXf::Constant(3, nets.bf16.horizon(), 0.4f), omega = Eigen::ArrayXXf::Zero(3, nets.bf16.horizon());
  const auto before = plan(nets.bf16, image, v, omega);
  const std::size_t fc1 = nets.bf16.layout().find("fc1.weight")->offset;
  for (std::size_t i = 0; i < 96; ++i) nets.bf16.parameters()[fc1 + i] += 0.5f;
  // A stale copy is refused, not silently used.
  ModelErrorNet<float>::Workspace ws;
  EXPECT_THROW(nets.bf16.encode_image(image.data(), ws), Error);
  nets.bf16.update_inference_weights();
  const auto after = plan(nets.bf16, image, v, omega);
  EXPECT_NE(before, after);
  // initialize() re-makes it too.
  nets.bf16.initialize(5);
  EXPECT_NO_THROW(nets.bf16.encode_image(image.data(), ws));
  // The float net never refuses.
  nets.plain.parameters()[fc1] += 0.5f;
  EXPECT_NO_THROW(nets.plain.encode_image(image.data(), ws));
}

// A weights file does not record fc1_weights: one file serves both settings, and load_error_predictor
// with bf16 gives the bf16 planning path of the file's parameters.
TEST(ModelErrorPredictor, Fc1Bf16FromAWeightsFile) {
  test::TempDir dir;
  const Config cfg = test::tiny_network_config();
  Fc1Bf16Nets nets(cfg, 8);
  const std::string from_float = (dir / "float.safetensors").string(), from_bf16 = (dir / "bf16.safetensors").string();
  save_weights(nets.plain, from_float);
  save_weights(nets.bf16, from_bf16);
  ModelErrorNet<float> loaded(NetworkShape::from_config(Fc1Bf16Nets::with_bf16(cfg)));
  load_weights(loaded, from_float);
  ModelErrorNet<float> loaded_float(NetworkShape::from_config(cfg));
  load_weights(loaded_float, from_bf16);
  EXPECT_EQ(loaded_float.parameters(), nets.plain.parameters());  // the file holds the float weights

  cv::Mat current(12, 16, CV_8UC3), previous(12, 16, CV_8UC3);
  cv::randu(current, 0, 255);
  cv::randu(previous, 0, 255);
  const int N = 5, T = cfg.label.horizon;
  Eigen::ArrayXXf v = (Eigen::ArrayXXf::Random(N, T) + 1) * 0.4f, omega = Eigen::ArrayXXf::Random(N, T);
  auto predict_with = [&](const Config& c) {
    auto predictor = load_error_predictor(from_float, c);
    predictor->set_image_history({current, previous});
    Eigen::ArrayXf tau;
    predictor->predict(v, omega, tau);
    return tau;
  };
  const Eigen::ArrayXf tau_bf16 = predict_with(Fc1Bf16Nets::with_bf16(cfg));
  const Eigen::ArrayXf tau_float = predict_with(cfg);
  std::vector<std::uint8_t> f0(3 * 12 * 16), f1(3 * 12 * 16);
  preprocess_frame(current, 12, 16, f0.data());
  preprocess_frame(previous, 12, 16, f1.data());
  const std::uint8_t* frames[] = {f0.data(), f1.data()};
  std::vector<float> input(loaded.image_size());
  frames_to_input(frames, 2, 12, 16, input.data());
  const auto tau_loaded = plan(loaded, input, v, omega);
  const auto tau_rounded = plan(nets.rounded_by_hand, input, v, omega);
  for (int i = 0; i < N; ++i) {
    EXPECT_EQ(tau_bf16[i], tau_loaded[static_cast<std::size_t>(i)]) << i;
    EXPECT_NEAR(tau_bf16[i], tau_rounded[static_cast<std::size_t>(i)], 1e-5) << i;
  }
  EXPECT_GT((tau_bf16 - tau_float).abs().maxCoeff(), 0.0f);
}

TEST(ModelErrorPredictor, MatchesForwardOnPreprocessedImages) {
  test::TempDir dir;
  const Config cfg = test::tiny_network_config();
  ModelErrorNet<float> net(NetworkShape::from_config(cfg));
  net.initialize(4);
  const std::string path = (dir / "w.safetensors").string();
  save_weights(net, path);
  auto predictor = load_error_predictor(path, cfg);
  EXPECT_EQ(predictor->horizon(), 4);
  EXPECT_EQ(predictor->history_frames(), 2);

  cv::Mat current(30, 40, CV_8UC3), previous(30, 40, CV_8UC3);
  cv::randu(current, 0, 255);
  cv::randu(previous, 0, 255);
  predictor->set_image_history({current, previous});
  const int N = 3, T = 4;
  Eigen::ArrayXXf v(N, T), omega(N, T);
  v.setConstant(0.4f);
  omega.setConstant(0.2f);
  v(1, 2) = 0.8f;
  omega(2, 0) = -1.0f;
  Eigen::ArrayXf tau;
  predictor->predict(v, omega, tau);
  ASSERT_EQ(tau.size(), N);

  const int rows = cfg.network.image_rows, cols = cfg.network.image_cols;
  std::vector<std::uint8_t> f0(3 * rows * cols), f1(3 * rows * cols);
  preprocess_frame(current, rows, cols, f0.data());
  preprocess_frame(previous, rows, cols, f1.data());
  const std::uint8_t* frames[] = {f0.data(), f1.data()};
  std::vector<float> input(net.image_size());
  frames_to_input(frames, 2, rows, cols, input.data());
  ModelErrorNet<float>::Workspace ws;
  for (int i = 0; i < N; ++i) {
    std::vector<float> a(T * 2);
    for (int t = 0; t < T; ++t) {
      a[t * 2] = v(i, t);
      a[t * 2 + 1] = omega(i, t);
    }
    float one = 0;
    net.forward(input.data(), a.data(), 1, ws, &one);
    EXPECT_NEAR(tau[i], one, 1e-5);
  }
  // The image matters: swapping current and previous changes the prediction.
  predictor->set_image_history({previous, current});
  Eigen::ArrayXf tau_swapped;
  predictor->predict(v, omega, tau_swapped);
  EXPECT_GT((tau - tau_swapped).abs().maxCoeff(), 0.0f);

  EXPECT_THROW(predictor->set_image_history({current}), Error);
  EXPECT_THROW(load_error_predictor((dir / "missing.safetensors").string(), cfg), Error);
}

}  // namespace
