// Look back (navigator.look_back; include/mepnav/nn/look_back.hpp, docs/planner.md "Look back"):
// LookBackPredictor scores u^past = (prefix, u_0..u_{H-k-1}) with the old view and returns the larger
// tau~; load_error_predictor builds it; the Navigator hands it the frames of t - k dt and exactly the
// k commands it returned since, and does without until both exist.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include <cmath>
#include <memory>
#include <vector>

#include "alloc_counter.hpp"
#include "mepnav/error.hpp"
#include "mepnav/nn/look_back.hpp"
#include "mepnav/nn/model_error_net.hpp"
#include "mepnav/plan/navigator.hpp"
#include "nn_test_config.hpp"
#include "test_support.hpp"

namespace {

using namespace mepnav;
using nn::LookBackPredictor;

/// tau_i = offset + sum_t weight_t v(i, t) with weight_t = t + 1 (so the order of the commands shows);
/// records the frames and sequences it was given.
class RecordingPredictor : public ErrorPredictor {
 public:
  RecordingPredictor(float offset, int horizon = 6, int frames = 2) : offset_(offset), horizon_(horizon), frames_(frames) {}
  int horizon() const override { return horizon_; }
  int history_frames() const override { return frames_; }
  void set_image_history(const std::vector<cv::Mat>& frames) override {
    ++history_calls;
    frames_seen = frames;
  }
  void predict(const Eigen::ArrayXXf& v, const Eigen::ArrayXXf& omega, Eigen::ArrayXf& tau) override {
    ++predict_calls;
    last_v = v;
    last_omega = omega;
    if (tau.size() != v.rows()) tau.resize(v.rows());
    for (Eigen::Index i = 0; i < v.rows(); ++i) {
      float s = offset_;
      for (Eigen::Index t = 0; t < v.cols(); ++t) s += float(t + 1) * v(i, t);
      tau[i] = nan_row == i ? std::nanf("") : s;
    }
  }
  int history_calls = 0, predict_calls = 0;
  Eigen::Index nan_row = -1;
  std::vector<cv::Mat> frames_seen;
  Eigen::ArrayXXf last_v, last_omega;

 private:
  float offset_;
  int horizon_, frames_;
};

cv::Mat frame(int value) { return cv::Mat(24, 32, CV_8UC3, cv::Scalar(value, value, value)); }
int value_of(const cv::Mat& m) { return m.at<cv::Vec3b>(0, 0)[0]; }

struct Pair {
  RecordingPredictor* current = nullptr;
  RecordingPredictor* past = nullptr;
  std::unique_ptr<LookBackPredictor> predictor;
  Pair(float current_offset, float past_offset, int horizon = 6) {
    auto c = std::make_unique<RecordingPredictor>(current_offset, horizon);
    auto p = std::make_unique<RecordingPredictor>(past_offset, horizon);
    current = c.get();
    past = p.get();
    predictor = std::make_unique<LookBackPredictor>(std::move(c), std::move(p));
  }
};

TEST(LookBackPredictor, WithoutAPastViewItIsTheCurrentPredictor) {
  Pair pair(0.5f, 100.0f);
  EXPECT_TRUE(pair.predictor->looks_back());
  EXPECT_EQ(pair.predictor->horizon(), 6);
  EXPECT_EQ(pair.predictor->history_frames(), 2);
  pair.predictor->set_image_history({frame(1), frame(2)});
  EXPECT_EQ(pair.current->history_calls, 1);
  EXPECT_EQ(pair.past->history_calls, 0);
  const Eigen::ArrayXXf v = Eigen::ArrayXXf::Constant(3, 6, 0.1f), omega = Eigen::ArrayXXf::Zero(3, 6);
  Eigen::ArrayXf tau;
  pair.predictor->predict(v, omega, tau);
  ASSERT_EQ(tau.size(), 3);
  for (int i = 0; i < 3; ++i) EXPECT_FLOAT_EQ(tau[i], 0.5f + 0.1f * 21.0f);  // weights 1..6 sum to 21
  EXPECT_EQ(pair.past->predict_calls, 0);  // the past view costs nothing while it is off
  EXPECT_FALSE(pair.predictor->past_view_set());
}

TEST(LookBackPredictor, PastViewScoresThePrefixThenTheCandidateAndTakesTheLarger) {
  Pair pair(0.0f, 0.0f);
  Eigen::ArrayXf prefix_v(2), prefix_omega(2);
  prefix_v << 0.7f, -0.3f;
  prefix_omega << 0.25f, -0.5f;
  pair.predictor->set_past_view({frame(7), frame(8)}, prefix_v, prefix_omega);
  EXPECT_TRUE(pair.predictor->past_view_set());
  ASSERT_EQ(pair.past->frames_seen.size(), 2u);
  EXPECT_EQ(value_of(pair.past->frames_seen[0]), 7);
  EXPECT_EQ(pair.current->history_calls, 0);  // the current view's features are left alone

  // Candidate 0 front-loaded (its early commands weigh more in the old view, where they come later),
  // candidate 1 back-loaded (its late commands fall off the old view's horizon).
  Eigen::ArrayXXf v(2, 6), omega(2, 6);
  v << 1, 1, 0, 0, 0, 0,  //
      0, 0, 0, 0, 1, 1;
  for (int t = 0; t < 6; ++t) omega.col(t).setConstant(0.01f * float(t));
  Eigen::ArrayXf tau;
  pair.predictor->predict(v, omega, tau);
  // The old view's sequences, by hand: (0.7, -0.3, u_0..u_3).
  Eigen::ArrayXXf expect_v(2, 6), expect_omega(2, 6);
  expect_v << 0.7f, -0.3f, 1, 1, 0, 0,  //
      0.7f, -0.3f, 0, 0, 0, 0;
  expect_omega << 0.25f, -0.5f, 0.0f, 0.01f, 0.02f, 0.03f,  //
      0.25f, -0.5f, 0.0f, 0.01f, 0.02f, 0.03f;
  ASSERT_EQ(pair.past->last_v.rows(), 2);
  EXPECT_TRUE(pair.past->last_v.isApprox(expect_v)) << pair.past->last_v;
  EXPECT_TRUE(pair.past->last_omega.isApprox(expect_omega)) << pair.past->last_omega;
  EXPECT_TRUE(pair.predictor->past_v().isApprox(expect_v));
  // current: 1 + 2 = 3 and 5 + 6 = 11; past: 0.7 - 0.6 + 3 + 4 = 7.1 and 0.1.
  EXPECT_FLOAT_EQ(pair.predictor->current_tau()[0], 3.0f);
  EXPECT_FLOAT_EQ(pair.predictor->current_tau()[1], 11.0f);
  EXPECT_NEAR(pair.predictor->past_tau()[0], 7.1f, 1e-5);
  EXPECT_NEAR(pair.predictor->past_tau()[1], 0.1f, 1e-5);
  EXPECT_EQ(tau[0], pair.predictor->past_tau()[0]);  // the old view is the more worried one
  EXPECT_FLOAT_EQ(tau[1], 11.0f);  // the current view is

  // A NaN from either view stays NaN; the other sample is unaffected.
  pair.past->nan_row = 0;
  pair.predictor->predict(v, omega, tau);
  EXPECT_TRUE(std::isnan(tau[0]));
  EXPECT_FLOAT_EQ(tau[1], 11.0f);
  pair.past->nan_row = -1;
  pair.current->nan_row = 1;
  pair.predictor->predict(v, omega, tau);
  EXPECT_NEAR(tau[0], 7.1f, 1e-5);
  EXPECT_TRUE(std::isnan(tau[1]));

  // Empty frames switch the old view off again.
  pair.current->nan_row = -1;
  const int calls = pair.past->predict_calls;
  pair.predictor->set_past_view({}, prefix_v, prefix_omega);
  EXPECT_FALSE(pair.predictor->past_view_set());
  pair.predictor->predict(v, omega, tau);
  EXPECT_EQ(pair.past->predict_calls, calls);
  EXPECT_FLOAT_EQ(tau[0], 3.0f);
}

TEST(LookBackPredictor, RejectsBadPrefixesAndMismatchedPredictors) {
  Pair pair(0.0f, 0.0f);
  const std::vector<cv::Mat> frames{frame(1), frame(2)};
  EXPECT_THROW(pair.predictor->set_past_view(frames, Eigen::ArrayXf(), Eigen::ArrayXf()), Error);
  EXPECT_THROW(pair.predictor->set_past_view(frames, Eigen::ArrayXf::Zero(6), Eigen::ArrayXf::Zero(6)), Error);
  EXPECT_THROW(pair.predictor->set_past_view(frames, Eigen::ArrayXf::Zero(2), Eigen::ArrayXf::Zero(3)), Error);
  EXPECT_FALSE(pair.predictor->past_view_set());
  EXPECT_NO_THROW(pair.predictor->set_past_view(frames, Eigen::ArrayXf::Zero(5), Eigen::ArrayXf::Zero(5)));
  EXPECT_THROW(LookBackPredictor(nullptr, std::make_unique<RecordingPredictor>(0.0f)), Error);
  try {
    LookBackPredictor bad(std::make_unique<RecordingPredictor>(0.0f, 6), std::make_unique<RecordingPredictor>(0.0f, 5));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("horizon 6 and 5"), std::string::npos) << e.what();
  }
}

TEST(LookBackPredictor, WarmPredictDoesNotAllocate) {
  Pair pair(0.0f, 1.0f, 20);
  pair.predictor->set_past_view({frame(1), frame(2)}, Eigen::ArrayXf::Constant(5, 0.5f), Eigen::ArrayXf::Zero(5));
  const Eigen::ArrayXXf v = Eigen::ArrayXXf::Random(128, 20), omega = Eigen::ArrayXXf::Random(128, 20);
  Eigen::ArrayXf tau;
  pair.predictor->predict(v, omega, tau);  // warm for N = 128
  test::g_allocations = 0;
  test::g_count_allocations = true;
  for (int i = 0; i < 3; ++i) pair.predictor->predict(v, omega, tau);
  test::g_count_allocations = false;
  // The stubs copy what they are given (last_v, last_omega) into buffers of the same size.
  EXPECT_EQ(test::g_allocations.load(), 0);
  const Eigen::ArrayXXf v2 = v.topRows(64), omega2 = omega.topRows(64);
  test::g_allocations = 0;
  test::g_count_allocations = true;
  pair.predictor->predict(v2, omega2, tau);  // a new N allocates: the counter works
  test::g_count_allocations = false;
  EXPECT_GT(test::g_allocations.load(), 0);
}

// load_error_predictor with navigator.look_back > 0: two loads of the same network; with a past view,
// the larger of the network on the current history and the network on the old one with the prefix.
TEST(LookBackPredictor, LoadErrorPredictorBuildsOneFromTheSameWeights) {
  test::TempDir dir;
  Config config = test::tiny_network_config();
  nn::ModelErrorNet<float> net(nn::NetworkShape::from_config(config));
  net.initialize(3);
  const std::string path = (dir / "w.safetensors").string();
  nn::save_weights(net, path);
  auto plain = load_error_predictor(path, config);
  EXPECT_FALSE(plain->looks_back());
  config.navigator.look_back = 2 * config.model.dt;
  auto both = load_error_predictor(path, config);
  auto* look_back = dynamic_cast<LookBackPredictor*>(both.get());
  ASSERT_NE(look_back, nullptr);

  cv::Mat now_a(30, 40, CV_8UC3), now_b(30, 40, CV_8UC3), old_a(30, 40, CV_8UC3), old_b(30, 40, CV_8UC3);
  cv::randu(now_a, 0, 255);
  cv::randu(now_b, 0, 255);
  cv::randu(old_a, 0, 255);
  cv::randu(old_b, 0, 255);
  const int N = 7, H = config.label.horizon;
  const Eigen::ArrayXXf v = (Eigen::ArrayXXf::Random(N, H) + 1) * 0.4f, omega = Eigen::ArrayXXf::Random(N, H);
  Eigen::ArrayXf prefix_v(2), prefix_omega(2);
  prefix_v << 0.6f, 0.2f;
  prefix_omega << -0.4f, 0.3f;
  both->set_image_history({now_a, now_b});
  Eigen::ArrayXf tau, expect_now, expect_old;
  both->predict(v, omega, tau);
  plain->set_image_history({now_a, now_b});
  plain->predict(v, omega, expect_now);
  for (int i = 0; i < N; ++i) EXPECT_EQ(tau[i], expect_now[i]);  // no past view yet: the network itself

  both->set_past_view({old_a, old_b}, prefix_v, prefix_omega);
  both->predict(v, omega, tau);
  Eigen::ArrayXXf old_v(N, H), old_omega(N, H);
  old_v << Eigen::ArrayXXf::Constant(N, 1, 0.6f), Eigen::ArrayXXf::Constant(N, 1, 0.2f), v.leftCols(H - 2);
  old_omega << Eigen::ArrayXXf::Constant(N, 1, -0.4f), Eigen::ArrayXXf::Constant(N, 1, 0.3f), omega.leftCols(H - 2);
  plain->set_image_history({old_a, old_b});
  plain->predict(old_v, old_omega, expect_old);
  int differ = 0;
  for (int i = 0; i < N; ++i) {
    EXPECT_EQ(look_back->past_tau()[i], expect_old[i]);  // the same network, the old view's question
    EXPECT_EQ(tau[i], std::max(expect_now[i], expect_old[i]));
    differ += expect_old[i] != expect_now[i];
  }
  EXPECT_EQ(look_back->current_tau().size(), N);
  EXPECT_GT(differ, 0);  // the two views answer differently (else the test would not tell them apart)
}

// --- the Navigator's side --------------------------------------------------------------------------

Config look_back_config(double look_back) {
  Config cfg;  // the paper's dt = 0.1 s, H = 20, two frames spaced history_spacing periods apart
  cfg.navigator.look_back = look_back;
  return cfg;
}

TEST(NavigatorLookBack, NeedsAPredictorThatLooksBackAndAFittingLag) {
  try {
    Navigator nav(look_back_config(0.3), std::make_unique<RecordingPredictor>(0.0f, 20));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("navigator.look_back"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("looks back"), std::string::npos) << e.what();
  }
  for (double bad : {0.04, 2.0, 5.0}) {  // 0, 20 and 50 periods of 0.1 s at H = 20
    try {
      Navigator nav(look_back_config(bad), Pair(0.0f, 0.0f, 20).predictor);
      FAIL() << bad;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("must be 1 to 19 control periods"), std::string::npos) << e.what();
    }
  }
  Navigator goal_only(look_back_config(0.3), nullptr);  // no view to look back with: moot, not an error
  EXPECT_EQ(goal_only.look_back_steps(), 0);
  EXPECT_EQ(goal_only.command(0, {0, 0, 0}, {5, 0}).status, NavStatus::kOk);
  Navigator nav(look_back_config(0.3), Pair(0.0f, 0.0f, 20).predictor);
  EXPECT_EQ(nav.look_back_steps(), 3);
}

/// Pushes the 10 Hz frames up to time t (frame k at time first + 0.1 k is filled with k).
struct Camera {
  double first;
  int next = 0;
  void up_to(Navigator& nav, double t) {
    for (; first + 0.1 * next <= t + 1e-9; ++next) nav.push_image(first + 0.1 * next, frame(next));
  }
};

TEST(NavigatorLookBack, HandsThePredictorTheOldFramesAndTheCommandsSentSince) {
  Pair pair(0.0f, 0.0f, 20);
  RecordingPredictor* past = pair.past;
  Navigator nav(look_back_config(0.3), std::move(pair.predictor));
  const double dt = nav.config().model.dt;
  const double spacing = nav.config().label.history_spacing * dt;  // 1 s
  Camera camera{-2.0};
  std::vector<NavCommand> sent;
  Eigen::Vector3d state(0, 0, 0);
  for (int step = 0; step < 8; ++step) {
    const double t = step * dt;
    camera.up_to(nav, t);
    const NavCommand c = nav.command(t, state, {20, 3});
    ASSERT_EQ(c.status, NavStatus::kOk) << c.message;
    // The command sent at t - 0.3 s exists from the fourth step on (t = 0.3).
    EXPECT_EQ(nav.looked_back(), step >= 3) << step;
    if (step >= 3) {
      ASSERT_EQ(nav.past_history_times().size(), 2u);
      EXPECT_NEAR(nav.past_history_times()[0], t - 0.3, 1e-9);
      EXPECT_NEAR(nav.past_history_times()[1], t - 0.3 - spacing, 1e-9);
      ASSERT_EQ(past->frames_seen.size(), 2u);
      EXPECT_EQ(value_of(past->frames_seen[0]), int(std::lround((t - 0.3 + 2.0) / 0.1)));
      EXPECT_EQ(value_of(past->frames_seen[1]), int(std::lround((t - 1.3 + 2.0) / 0.1)));
      // The old view's sequences start with the three commands returned at t - 0.3, t - 0.2, t - 0.1.
      ASSERT_EQ(past->last_v.cols(), 20);
      for (int j = 0; j < 3; ++j) {
        const NavCommand& c_j = sent[std::size_t(step - 3 + j)];
        EXPECT_TRUE((past->last_v.col(j) == float(c_j.v)).all()) << step << " " << j;
        EXPECT_TRUE((past->last_omega.col(j) == float(c_j.omega)).all()) << step << " " << j;
      }
    }
    sent.push_back(c);
    state += Eigen::Vector3d(c.v * dt, 0, 0);
  }
  EXPECT_GT(sent[5].v, 0.0);  // it drove, so a prefix of zeros would have shown
  EXPECT_EQ(past->predict_calls, 5);
  // reset() forgets the commands: the next plan looks ahead only.
  nav.reset();
  Camera again{-2.0};
  again.up_to(nav, 0.8);
  EXPECT_EQ(nav.command(0.8, state, {20, 3}).status, NavStatus::kOk);
  EXPECT_FALSE(nav.looked_back());
  EXPECT_TRUE(nav.past_history_times().empty());
}

TEST(NavigatorLookBack, AStopIsSentAsZeros) {
  Pair pair(0.0f, 0.0f, 20);
  RecordingPredictor* past = pair.past;
  Navigator nav(look_back_config(0.2), std::move(pair.predictor));
  Camera camera{-2.0};
  const Eigen::Vector2d goal(20, 0);
  NavCommand last;
  for (int step = 0; step <= 5; ++step) {  // drive: the commands of t = 0 .. 0.5
    camera.up_to(nav, 0.1 * step);
    last = nav.command(0.1 * step, {0, 0, 0}, goal);
    ASSERT_EQ(last.status, NavStatus::kOk);
  }
  ASSERT_GT(last.v, 0.0);  // so a stop not logged would show as this command held on
  camera.up_to(nav, 0.6);
  ASSERT_EQ(nav.command(0.6, {0, 0, 0}, {std::nan(""), 0}).status, NavStatus::kInvalidGoal);
  camera.up_to(nav, 0.7);
  const NavCommand at_07 = nav.command(0.7, {0, 0, 0}, goal);
  ASSERT_EQ(at_07.status, NavStatus::kOk);
  camera.up_to(nav, 0.8);
  ASSERT_EQ(nav.command(0.8, {0, 0, 0}, goal).status, NavStatus::kOk);
  ASSERT_TRUE(nav.looked_back());
  // At t = 0.8 the prefix is what was sent at t = 0.6 (the stop: zeros) and at t = 0.7.
  EXPECT_TRUE((past->last_v.col(0) == 0.0f).all());
  EXPECT_TRUE((past->last_omega.col(0) == 0.0f).all());
  EXPECT_TRUE((past->last_v.col(1) == float(at_07.v)).all());
  EXPECT_TRUE((past->last_omega.col(1) == float(at_07.omega)).all());
}

TEST(NavigatorLookBack, WithoutTheOldFramesItLooksAheadOnly) {
  Pair pair(0.0f, 0.0f, 20);
  RecordingPredictor* past = pair.past;
  Navigator nav(look_back_config(0.2), std::move(pair.predictor));
  // Frames only from t = 0: the old view's second frame (t - 0.2 - 1 s) has no image within
  // navigator.max_image_age (0.5 s) before t = 0.7.
  Camera camera{0.0};
  for (int step = 0; step <= 12; ++step) {
    const double t = 0.1 * step;
    camera.up_to(nav, t);
    // The current history itself needs t - 1 s within 0.5 s of a frame too: from t = 0.5.
    const NavCommand c = nav.command(t, {0, 0, 0}, {20, 0});
    if (step < 5) {
      EXPECT_EQ(c.status, NavStatus::kIncompleteHistory) << t;
      continue;
    }
    ASSERT_EQ(c.status, NavStatus::kOk) << t << " " << c.message;
    if (step <= 6) EXPECT_FALSE(nav.looked_back()) << t;
    if (step >= 8) EXPECT_TRUE(nav.looked_back()) << t;
  }
  // t = 0.8 .. 1.2, and t = 0.7 if its rounding puts the old frame inside the tolerance's edge.
  EXPECT_GE(past->predict_calls, 5);
  EXPECT_LE(past->predict_calls, 6);
}

}  // namespace
