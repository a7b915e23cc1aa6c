// Tests for the network's image preprocessing (include/mepnav/nn/image_input.hpp): channel order,
// planar layout, INTER_AREA resizing, scaling and history stacking.
#include "mepnav/nn/image_input.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "mepnav/error.hpp"
#include "test_support.hpp"

namespace {

using mepnav::nn::frames_to_input;
using mepnav::nn::preprocess_frame;

// A BGR image whose every pixel is distinct per channel: B = 3x + y, G = 100 + x, R = 200 + y % 50.
cv::Mat pattern_bgr(int rows, int cols) {
  cv::Mat m(rows, cols, CV_8UC3);
  for (int y = 0; y < rows; ++y) {
    for (int x = 0; x < cols; ++x) {
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<std::uint8_t>((3 * x + y) % 256),
                                        static_cast<std::uint8_t>(100 + x),
                                        static_cast<std::uint8_t>(200 + y % 50));
    }
  }
  return m;
}

std::string error_of(const cv::Mat& m, int rows, int cols) {
  std::vector<std::uint8_t> out(3 * static_cast<std::size_t>(std::max(rows, 1)) * std::max(cols, 1));
  return mepnav::test::error_of([&] { preprocess_frame(m, rows, cols, out.data()); });
}

TEST(PreprocessFrame, SameSizeIsPlanarRgbRowMajor) {
  const int rows = 5, cols = 7;
  const cv::Mat bgr = pattern_bgr(rows, cols);
  std::vector<std::uint8_t> out(3 * rows * cols, 0);
  preprocess_frame(bgr, rows, cols, out.data());
  for (int y = 0; y < rows; ++y) {
    for (int x = 0; x < cols; ++x) {
      const cv::Vec3b p = bgr.at<cv::Vec3b>(y, x);
      EXPECT_EQ(out[(0 * rows + y) * cols + x], p[2]) << "R at " << y << "," << x;
      EXPECT_EQ(out[(1 * rows + y) * cols + x], p[1]) << "G at " << y << "," << x;
      EXPECT_EQ(out[(2 * rows + y) * cols + x], p[0]) << "B at " << y << "," << x;
    }
  }
}

TEST(PreprocessFrame, PureColoursLandInTheirPlanes) {
  // A pure red pixel in BGR is (0, 0, 255): it must appear in plane 0 only.
  cv::Mat bgr(2, 3, CV_8UC3, cv::Scalar(0, 0, 0));
  bgr.at<cv::Vec3b>(0, 0) = cv::Vec3b(0, 0, 255);  // red
  bgr.at<cv::Vec3b>(0, 1) = cv::Vec3b(0, 255, 0);  // green
  bgr.at<cv::Vec3b>(1, 2) = cv::Vec3b(255, 0, 0);  // blue
  std::vector<std::uint8_t> out(18, 7);
  preprocess_frame(bgr, 2, 3, out.data());
  const std::vector<std::uint8_t> expected{
      255, 0, 0, 0, 0, 0,   // R plane
      0, 255, 0, 0, 0, 0,   // G plane
      0, 0, 0, 0, 0, 255};  // B plane
  EXPECT_EQ(out, expected);
}

TEST(PreprocessFrame, GreyIsReplicatedAndAlphaDropped) {
  cv::Mat grey(3, 4, CV_8UC1);
  for (int i = 0; i < 12; ++i) grey.data[i] = static_cast<std::uint8_t>(10 * i);
  std::vector<std::uint8_t> out(36);
  preprocess_frame(grey, 3, 4, out.data());
  for (int c = 0; c < 3; ++c) {
    for (int i = 0; i < 12; ++i) EXPECT_EQ(out[c * 12 + i], 10 * i);
  }

  cv::Mat bgra(3, 4, CV_8UC4, cv::Scalar(1, 2, 3, 99));
  preprocess_frame(bgra, 3, 4, out.data());
  for (int i = 0; i < 12; ++i) {
    EXPECT_EQ(out[i], 3);
    EXPECT_EQ(out[12 + i], 2);
    EXPECT_EQ(out[24 + i], 1);
  }
}

TEST(PreprocessFrame, InterAreaAveragesBlocks) {
  // Halving both sides with INTER_AREA averages each 2 x 2 block. Within a block two pixels are
  // base and two are base + 8, so the mean base + 4 is exact (no rounding question); G and R are
  // offset by 40 and 80.
  const int rows = 6, cols = 8;
  cv::Mat bgr(rows, cols, CV_8UC3);
  for (int y = 0; y < rows; ++y) {
    for (int x = 0; x < cols; ++x) {
      const int base = 4 * ((x / 2) + (y / 2));
      const int wiggle = ((x + y) % 2) * 8;  // two pixels +8, two pixels +0 -> block mean +4
      bgr.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<std::uint8_t>(base + wiggle),
                                          static_cast<std::uint8_t>(base + wiggle + 40),
                                          static_cast<std::uint8_t>(base + wiggle + 80));
    }
  }
  std::vector<std::uint8_t> out(3 * 3 * 4);
  preprocess_frame(bgr, 3, 4, out.data());
  for (int y = 0; y < 3; ++y) {
    for (int x = 0; x < 4; ++x) {
      const int mean_b = 4 * (x + y) + 4;
      EXPECT_EQ(out[(0 * 3 + y) * 4 + x], mean_b + 80) << y << "," << x;
      EXPECT_EQ(out[(1 * 3 + y) * 4 + x], mean_b + 40) << y << "," << x;
      EXPECT_EQ(out[(2 * 3 + y) * 4 + x], mean_b) << y << "," << x;
    }
  }
}

TEST(PreprocessFrame, MatchesOpenCvInterAreaOnNonIntegerScale) {
  // 96 x 128 -> 24 x 32 is the test size; 50 x 70 -> 24 x 32 is a non-integer factor.
  const cv::Mat bgr = pattern_bgr(50, 70);
  cv::Mat expected_bgr, expected_rgb;
  cv::resize(bgr, expected_bgr, cv::Size(32, 24), 0, 0, cv::INTER_AREA);
  cv::cvtColor(expected_bgr, expected_rgb, cv::COLOR_BGR2RGB);
  std::vector<std::uint8_t> out(3 * 24 * 32);
  preprocess_frame(bgr, 24, 32, out.data());
  for (int y = 0; y < 24; ++y) {
    for (int x = 0; x < 32; ++x) {
      for (int c = 0; c < 3; ++c) {
        ASSERT_EQ(out[(c * 24 + y) * 32 + x], expected_rgb.at<cv::Vec3b>(y, x)[c]);
      }
    }
  }
  // INTER_AREA differs from the default bilinear on this input (it averages, bilinear samples).
  cv::Mat bilinear;
  cv::resize(bgr, bilinear, cv::Size(32, 24), 0, 0, cv::INTER_LINEAR);
  EXPECT_GT(cv::norm(bilinear, expected_bgr, cv::NORM_L1), 0.0);
}

TEST(PreprocessFrame, AcceptsNonContinuousRoi) {
  const cv::Mat big = pattern_bgr(20, 30);
  const cv::Mat roi = big(cv::Rect(3, 2, 7, 5));
  ASSERT_FALSE(roi.isContinuous());
  std::vector<std::uint8_t> out(3 * 5 * 7);
  preprocess_frame(roi, 5, 7, out.data());
  EXPECT_EQ(out[0], big.at<cv::Vec3b>(2, 3)[2]);
  EXPECT_EQ(out[2 * 35 + 4 * 7 + 6], big.at<cv::Vec3b>(6, 9)[0]);
}

TEST(PreprocessFrame, RejectsBadImages) {
  EXPECT_NE(error_of(cv::Mat(), 4, 4).find("image is empty"), std::string::npos);
  EXPECT_NE(error_of(cv::Mat(4, 4, CV_16UC3, cv::Scalar(0)), 4, 4).find("must be 8 bit"), std::string::npos);
  EXPECT_NE(error_of(cv::Mat(4, 4, CV_32FC3, cv::Scalar(0)), 4, 4).find("must be 8 bit"), std::string::npos);
  EXPECT_NE(error_of(cv::Mat(4, 4, CV_8UC2, cv::Scalar(0)), 4, 4).find("1, 3 or 4 channels, got 2"),
            std::string::npos);
  EXPECT_NE(error_of(pattern_bgr(4, 4), 0, 4).find("target size must be positive"), std::string::npos);
}

TEST(FramesToInput, StacksCurrentFirstAndScales) {
  const int rows = 2, cols = 3, n = 3 * rows * cols;
  std::vector<std::uint8_t> current(n), previous(n);
  for (int i = 0; i < n; ++i) {
    current[i] = static_cast<std::uint8_t>(i);         // 0..17
    previous[i] = static_cast<std::uint8_t>(255 - i);  // 255..238
  }
  const std::uint8_t* frames[] = {current.data(), previous.data()};
  std::vector<float> out(2 * n, 42.0f);
  frames_to_input(frames, 2, rows, cols, out.data());
  for (int k = 0; k < 3; ++k) {
    for (int y = 0; y < rows; ++y) {
      for (int x = 0; x < cols; ++x) {
        const int src = (k * rows + y) * cols + x;
        EXPECT_FLOAT_EQ(out[((3 * 0 + k) * rows + y) * cols + x], current[src] / 127.5f - 1.0f);
        EXPECT_FLOAT_EQ(out[((3 * 1 + k) * rows + y) * cols + x], previous[src] / 127.5f - 1.0f);
      }
    }
  }
  // End points of the scale: 0 -> -1, 255 -> +1 exactly.
  EXPECT_EQ(out[0], -1.0f);
  EXPECT_EQ(out[n], 1.0f);
  EXPECT_FLOAT_EQ(out[5], 5.0f / 127.5f - 1.0f);
}

TEST(FramesToInput, EndToEndChannelMeaning) {
  // Current frame pure blue, previous pure red: channel 2 (current B) and channel 3 (previous R) are
  // +1, all others -1.
  const int rows = 4, cols = 5;
  const cv::Mat blue(rows, cols, CV_8UC3, cv::Scalar(255, 0, 0));
  const cv::Mat red(rows, cols, CV_8UC3, cv::Scalar(0, 0, 255));
  std::vector<std::uint8_t> a(3 * rows * cols), b(3 * rows * cols);
  preprocess_frame(blue, rows, cols, a.data());
  preprocess_frame(red, rows, cols, b.data());
  const std::uint8_t* frames[] = {a.data(), b.data()};
  std::vector<float> out(6 * rows * cols);
  frames_to_input(frames, 2, rows, cols, out.data());
  for (int c = 0; c < 6; ++c) {
    const float expected = (c == 2 || c == 3) ? 1.0f : -1.0f;
    for (int i = 0; i < rows * cols; ++i) ASSERT_EQ(out[c * rows * cols + i], expected) << "channel " << c;
  }
}

}  // namespace
