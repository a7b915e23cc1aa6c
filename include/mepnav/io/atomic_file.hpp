// Outputs are written to a temporary file beside the target and renamed into place, so that a crash
// or a full disk never leaves a half-written labels.csv or weights file behind.
#pragma once

#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>

namespace mepnav::io {

/// Calls write(stream) on a temporary file "<path>.tmp.<pid>.<n>" in the same directory, flushes and
/// closes it, checks for stream errors, then renames it onto path (atomic on POSIX). On any failure
/// the temporary is removed, the old file at path is left untouched, and mepnav::Error is thrown.
/// Creates the parent directory if needed.
void write_file_atomically(const std::filesystem::path& path,
                           const std::function<void(std::ostream&)>& write, bool binary = false);

/// Convenience: atomically writes a string (text or bytes).
void write_file_atomically(const std::filesystem::path& path, const std::string& contents,
                           bool binary = false);

}  // namespace mepnav::io

namespace cv { class Mat; }

namespace mepnav::io {
/// Atomically writes an image; the format follows the extension (.png, .jpg), encoded with
/// cv::imencode. Throws mepnav::Error when encoding or writing fails.
void write_image_atomically(const std::filesystem::path& path, const cv::Mat& image);
}  // namespace mepnav::io
