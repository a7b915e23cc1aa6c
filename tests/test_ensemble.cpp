// EnsemblePredictor (include/mepnav/nn/ensemble.hpp) and load_error_predictor with several weights
// files: mean + kappa * population std over the members, the shared image-history call, no allocation
// once warm, one file unchanged, errors naming the file.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include <atomic>
#include <cmath>
#include <memory>
#include <vector>

#include "mepnav/error.hpp"
#include "mepnav/nn/ensemble.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "nn_test_config.hpp"
#include "test_support.hpp"

// Counting malloc, as in test_model_error_net.cpp: the warm ensemble must not allocate.
extern "C" void* __libc_malloc(std::size_t);
static std::atomic<bool> g_count_mallocs{false};
static std::atomic<long> g_mallocs{0};
extern "C" void* malloc(std::size_t n) {
  if (g_count_mallocs.load(std::memory_order_relaxed)) g_mallocs.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(n);
}

namespace {

using namespace mepnav;
using namespace mepnav::nn;

/// tau = offset + scale * (sum of v over the steps); counts image-history calls.
class StubPredictor : public ErrorPredictor {
 public:
  StubPredictor(float offset, float scale, int horizon = 3, int frames = 2)
      : offset_(offset), scale_(scale), horizon_(horizon), frames_(frames) {}
  int horizon() const override { return horizon_; }
  int history_frames() const override { return frames_; }
  void set_image_history(const std::vector<cv::Mat>& frames) override {
    ++history_calls;
    last_frame_count = frames.size();
  }
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf&, Eigen::ArrayXf& tau) override {
    if (tau.size() != v.rows()) tau.resize(v.rows());
    tau = offset_ + scale_ * v.rowwise().sum();
  }
  int history_calls = 0;
  std::size_t last_frame_count = 0;

 private:
  float offset_, scale_;
  int horizon_, frames_;
};

std::vector<std::unique_ptr<ErrorPredictor>> stubs(const std::vector<std::pair<float, float>>& params) {
  std::vector<std::unique_ptr<ErrorPredictor>> out;
  for (auto [o, s] : params) out.push_back(std::make_unique<StubPredictor>(o, s));
  return out;
}

TEST(EnsemblePredictor, MeanPlusKappaTimesPopulationStd) {
  // Members predict 0.1, 0.3, 0.8 for the first sequence (v sums to 0): mean 0.4, population std
  // sqrt(((0.3)^2 + (0.1)^2 + (0.4)^2) / 3) = sqrt(0.26 / 3).
  EnsemblePredictor e(stubs({{0.1f, 1.0f}, {0.3f, 1.0f}, {0.8f, 2.0f}}), 1.5);
  EXPECT_EQ(e.size(), 3u);
  EXPECT_EQ(e.horizon(), 3);
  EXPECT_EQ(e.history_frames(), 2);
  Eigen::ArrayXXf v = Eigen::ArrayXXf::Zero(2, 3), omega = Eigen::ArrayXXf::Zero(2, 3);
  v.row(1).setConstant(0.1f);  // sums to 0.3: members 0.4, 0.6, 1.4
  Eigen::ArrayXf tau;
  e.predict(v, omega, tau);
  ASSERT_EQ(tau.size(), 2);
  EXPECT_NEAR(tau[0], 0.4 + 1.5 * std::sqrt(0.26 / 3), 1e-6);
  const double m1 = (0.4 + 0.6 + 1.4) / 3;
  const double s1 = std::sqrt(((0.4 - m1) * (0.4 - m1) + (0.6 - m1) * (0.6 - m1) + (1.4 - m1) * (1.4 - m1)) / 3);
  EXPECT_NEAR(tau[1], m1 + 1.5 * s1, 1e-6);
  EXPECT_NEAR(e.member_predictions(2)[1], 1.4f, 1e-6);

  // kappa 0: the plain mean; identical members: no spread.
  EnsemblePredictor mean_only(stubs({{0.1f, 1.0f}, {0.3f, 1.0f}, {0.8f, 2.0f}}), 0.0);
  mean_only.predict(v, omega, tau);
  EXPECT_NEAR(tau[0], 0.4, 1e-6);
  EnsemblePredictor same(stubs({{0.2f, 1.0f}, {0.2f, 1.0f}}), 3.0);
  same.predict(v, omega, tau);
  EXPECT_FLOAT_EQ(tau[0], 0.2f);
  EXPECT_FLOAT_EQ(tau[1], 0.5f);
}

TEST(EnsemblePredictor, OneImageHistoryCallReachesEveryMember) {
  std::vector<std::unique_ptr<ErrorPredictor>> members;
  std::vector<StubPredictor*> raw;
  for (int k = 0; k < 3; ++k) {
    auto m = std::make_unique<StubPredictor>(0.1f * k, 1.0f);
    raw.push_back(m.get());
    members.push_back(std::move(m));
  }
  EnsemblePredictor e(std::move(members), 1.0);
  const cv::Mat frame(8, 8, CV_8UC3, cv::Scalar(1, 2, 3));
  e.set_image_history({frame, frame});
  for (auto* m : raw) {
    EXPECT_EQ(m->history_calls, 1);
    EXPECT_EQ(m->last_frame_count, 2u);
  }
}

TEST(EnsemblePredictor, RejectsBadMembersAndKappa) {
  EXPECT_THROW(EnsemblePredictor({}, 1.0), Error);
  auto mixed = stubs({{0.1f, 1.0f}});
  mixed.push_back(std::make_unique<StubPredictor>(0.1f, 1.0f, 4));
  try {
    EnsemblePredictor e(std::move(mixed), 1.0);
    FAIL();
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("member 2 has horizon 4"), std::string::npos) << err.what();
  }
  EXPECT_THROW(EnsemblePredictor(stubs({{0.1f, 1.0f}}), -1.0), Error);
  EXPECT_THROW(EnsemblePredictor(stubs({{0.1f, 1.0f}}), std::nan("")), Error);
}

// Three tiny networks with different seeds, saved and loaded as "a,b,c": the ensemble equals the
// combination of the three predictors driven separately; one file is exactly the single predictor.
struct ThreeNetworks {
  test::TempDir dir;
  Config config = test::tiny_network_config();
  std::vector<std::string> paths;
  ThreeNetworks() {
    for (int k = 0; k < 3; ++k) {
      ModelErrorNet<float> net(NetworkShape::from_config(config));
      net.initialize(static_cast<std::uint64_t>(10 + k));
      paths.push_back((dir / ("w" + std::to_string(k) + ".safetensors")).string());
      save_weights(net, paths.back());
    }
  }
  std::string list() const { return paths[0] + "," + paths[1] + ", " + paths[2]; }
};

TEST(LoadErrorPredictor, SeveralFilesGiveTheEnsembleOfTheirNetworks) {
  ThreeNetworks t;
  t.config.reward.ensemble_kappa = 2.0;
  auto ensemble = load_error_predictor(t.list(), t.config);
  auto* as_ensemble = dynamic_cast<EnsemblePredictor*>(ensemble.get());
  ASSERT_NE(as_ensemble, nullptr);
  EXPECT_EQ(as_ensemble->size(), 3u);
  EXPECT_EQ(as_ensemble->kappa(), 2.0);

  cv::Mat current(30, 40, CV_8UC3), previous(30, 40, CV_8UC3);
  cv::randu(current, 0, 255);
  cv::randu(previous, 0, 255);
  const int N = 5, T = t.config.label.horizon;
  Eigen::ArrayXXf v = (Eigen::ArrayXXf::Random(N, T) + 1) * 0.4f, omega = Eigen::ArrayXXf::Random(N, T);
  ensemble->set_image_history({current, previous});
  Eigen::ArrayXf tau;
  ensemble->predict(v, omega, tau);

  std::vector<Eigen::ArrayXf> single(3);
  for (int k = 0; k < 3; ++k) {
    auto p = load_error_predictor(t.paths[k], t.config);
    EXPECT_NE(dynamic_cast<ModelErrorPredictor*>(p.get()), nullptr);  // one file: the plain predictor
    p->set_image_history({current, previous});
    p->predict(v, omega, single[k]);
    for (int i = 0; i < N; ++i) EXPECT_EQ(as_ensemble->member_predictions(k)[i], single[k][i]);
  }
  double max_spread = 0;
  for (int i = 0; i < N; ++i) {
    const double m = (single[0][i] + single[1][i] + single[2][i]) / 3.0;
    double var = 0;
    for (int k = 0; k < 3; ++k) var += (single[k][i] - m) * (single[k][i] - m) / 3.0;
    max_spread = std::max(max_spread, std::sqrt(var));
    EXPECT_NEAR(tau[i], m + 2.0 * std::sqrt(var), 1e-5);
  }
  EXPECT_GT(max_spread, 1e-4);  // the seeds differ, so the members do
  // The vector overload with one entry is the single predictor too.
  auto one = load_error_predictor(std::vector<std::string>{t.paths[1]}, t.config);
  EXPECT_NE(dynamic_cast<ModelErrorPredictor*>(one.get()), nullptr);
}

TEST(LoadErrorPredictor, WarmEnsembleDoesNotAllocate) {
  ThreeNetworks t;
  auto ensemble = load_error_predictor(t.list(), t.config);
  const int T = t.config.label.horizon;
  Eigen::ArrayXXf v = (Eigen::ArrayXXf::Random(128, T) + 1) * 0.4f, omega = Eigen::ArrayXXf::Random(128, T);
  Eigen::ArrayXf tau;
  ensemble->predict(v, omega, tau);  // warm-up for N = 128
  g_mallocs = 0;
  g_count_mallocs = true;
  for (int i = 0; i < 3; ++i) ensemble->predict(v, omega, tau);
  g_count_mallocs = false;
  EXPECT_EQ(g_mallocs.load(), 0);
  Eigen::ArrayXXf v2 = v.topRows(64), omega2 = omega.topRows(64);
  g_mallocs = 0;
  g_count_mallocs = true;
  ensemble->predict(v2, omega2, tau);  // a new N allocates: the counter works
  g_count_mallocs = false;
  EXPECT_GT(g_mallocs.load(), 0);
}

TEST(LoadErrorPredictor, ListErrorsNameTheFile) {
  ThreeNetworks t;
  const std::string missing = (t.dir / "missing.safetensors").string();
  try {
    load_error_predictor(t.paths[0] + "," + missing, t.config);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
  // A member for another horizon names that member's file and key.
  Config h5 = t.config;
  h5.label.horizon = 5;
  ModelErrorNet<float> other(NetworkShape::from_config(h5));
  const std::string other_path = (t.dir / "h5.safetensors").string();
  save_weights(other, other_path);
  try {
    load_error_predictor(t.paths[0] + "," + other_path, t.config);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(other_path + ": field '__metadata__.horizon'"), std::string::npos) << e.what();
  }
  try {
    load_error_predictor(t.paths[0] + ",," + t.paths[1], t.config);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("field '--weights': empty entry"), std::string::npos) << e.what();
  }
  EXPECT_EQ(split_weights_list(" a.safetensors , b.safetensors"),
            (std::vector<std::string>{"a.safetensors", "b.safetensors"}));
  EXPECT_EQ(split_weights_list("a.safetensors"), (std::vector<std::string>{"a.safetensors"}));
}

}  // namespace
