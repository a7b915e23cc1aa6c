#include "mepnav/nn/image_input.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cstddef>
#include <string>
#include <vector>

#include "mepnav/error.hpp"

namespace mepnav::nn {

void preprocess_frame(const cv::Mat& bgr, int rows, int cols, std::uint8_t* out_chw) {
  if (rows < 1 || cols < 1) {
    throw Error("preprocess_frame: target size must be positive, got " + std::to_string(rows) + " x " +
                std::to_string(cols));
  }
  if (bgr.empty()) throw Error("image is empty (0 x 0)");
  if (bgr.depth() != CV_8U) {
    throw Error("image must be 8 bit per channel (CV_8U), got OpenCV depth " + std::to_string(bgr.depth()));
  }
  const int channels = bgr.channels();
  int code = 0;
  switch (channels) {
    case 1: code = cv::COLOR_GRAY2RGB; break;
    case 3: code = cv::COLOR_BGR2RGB; break;
    case 4: code = cv::COLOR_BGRA2RGB; break;
    default:
      throw Error("image must have 1, 3 or 4 channels, got " + std::to_string(channels));
  }
  // Resize first (cheaper when shrinking a camera frame); both steps act per channel, so the order
  // does not change the result.
  cv::Mat sized;
  if (bgr.rows == rows && bgr.cols == cols) {
    sized = bgr;
  } else {
    cv::resize(bgr, sized, cv::Size(cols, rows), 0.0, 0.0, cv::INTER_AREA);
  }
  cv::Mat rgb;
  cv::cvtColor(sized, rgb, code);
  // Interleaved HWC -> planar CHW: cv::split writes each plane straight into the output buffer.
  const std::size_t plane = static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols);
  std::vector<cv::Mat> planes{cv::Mat(rows, cols, CV_8UC1, out_chw),
                              cv::Mat(rows, cols, CV_8UC1, out_chw + plane),
                              cv::Mat(rows, cols, CV_8UC1, out_chw + 2 * plane)};
  cv::split(rgb, planes);
  // cv::split reallocates a destination only if its size/type is wrong; ours are right, so the data
  // lands in out_chw. Guard against a silent reallocation anyway.
  if (planes[0].data != out_chw || planes[1].data != out_chw + plane || planes[2].data != out_chw + 2 * plane) {
    throw Error("preprocess_frame: internal error, cv::split did not write into the output buffer");
  }
}

void frames_to_input(const std::uint8_t* const* frames_chw, int frames, int rows, int cols, float* out) {
  const std::size_t per_frame = 3 * static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols);
  for (int f = 0; f < frames; ++f) {
    const std::uint8_t* __restrict src = frames_chw[f];
    float* __restrict dst = out + static_cast<std::size_t>(f) * per_frame;
    for (std::size_t i = 0; i < per_frame; ++i) dst[i] = static_cast<float>(src[i]) / 127.5f - 1.0f;
  }
}

}  // namespace mepnav::nn
