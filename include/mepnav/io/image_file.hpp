// Reading an image file from outside data without a second line on stderr. OpenCV's PNG decoder
// leaves libpng's default error handler in place, which prints "libpng error: ..." before mepnav's
// one-line error; a structural check of the PNG (chunk lengths, CRC-32 of every chunk, IHDR first,
// IEND last) catches truncated and corrupted files before libpng sees them, and its finding becomes
// part of the one line.
#pragma once

#include <string>

#include <opencv2/core.hpp>

namespace mepnav::io {

/// Empty if bytes are not a PNG (no PNG signature) or a structurally sound one; otherwise why not,
/// e.g. "PNG chunk 'IDAT' at byte 57: CRC mismatch (corrupt file)".
std::string png_structure_problem(const std::string& bytes);

/// Reads and decodes path (cv::imdecode flags, e.g. cv::IMREAD_COLOR). On failure returns an empty
/// Mat and sets problem to one line without the path ("file not found", "PNG chunk ...", "cannot
/// decode ..."). Never throws; thread-safe.
cv::Mat read_image_file(const std::string& path, int flags, std::string& problem);

}  // namespace mepnav::io
