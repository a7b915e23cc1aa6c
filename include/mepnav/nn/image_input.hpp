// The network's image preprocessing (docs/network.md, "Input"), shared by training (the dataset
// cache) and planning (ErrorPredictor::set_image_history), so that both see exactly the same pixels.
//
// Issue 3 section 2: each frame is resized to rows x cols with cv::INTER_AREA, put in RGB order,
// scaled to x / 127.5 - 1 and the m+1 frames are stacked along channels, current first.
// The work is split in two so that the expensive part (decode + resize) is done once per image file
// and cached as compact uint8, and the cheap part (scaling, stacking) is done per batch.
#pragma once

#include <cstdint>

namespace cv { class Mat; }

namespace mepnav::nn {

/// Resizes and reorders one frame into the network's uint8 layout.
///   bgr:     an 8-bit (CV_8U) image with 1 (grey), 3 (BGR) or 4 (BGRA, alpha dropped) channels, as
///            cv::imread returns it; any size. Grey is replicated to R = G = B.
///   rows, cols: the network's input size (network.image_rows, network.image_cols), both >= 1.
///   out_chw: 3 * rows * cols bytes, channels-first, planes in the order R, G, B; each plane row-major:
///            out_chw[(c * rows + y) * cols + x], c = 0 R, 1 G, 2 B.
/// Resizing uses cv::INTER_AREA (the choice: it averages, so small images do not alias) and is
/// skipped when the image already has rows x cols. Throws mepnav::Error for an empty image, a depth
/// other than 8 bit, an unsupported channel count or a non-positive size.
void preprocess_frame(const cv::Mat& bgr, int rows, int cols, std::uint8_t* out_chw);

/// Stacks a history of preprocessed frames into the network input, current frame first.
///   frames_chw: `frames` pointers, frames_chw[0] the current frame, frames_chw[f] the f-th older one;
///               each 3 * rows * cols bytes as written by preprocess_frame.
///   out:        (3 * frames) * rows * cols floats, channels-first (one sample of an NCHW tensor):
///               out[((3 * f + k) * rows + y) * cols + x] = frames_chw[f][(k * rows + y) * cols + x]
///               / 127.5 - 1, with k = 0 R, 1 G, 2 B; values in [-1, 1].
/// No allocation, no throw; the inner loop is a contiguous uint8 -> float map that compilers vectorise.
void frames_to_input(const std::uint8_t* const* frames_chw, int frames, int rows, int cols, float* out);

}  // namespace mepnav::nn
