// Shared by the libFuzzer targets: a scratch directory per process and small valid images.
// A target accepts mepnav::Error (the one error outside data may cause) and nothing else: any
// other exception escapes and libFuzzer reports it, as it reports crashes, leaks, sanitizer
// findings, timeouts and inputs that need more than -rss_limit_mb.
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace mepnav::fuzz {

/// $TMPDIR/mepnav-fuzz-PID/NAME, created on first use (the fuzzer runs one input at a time).
inline std::filesystem::path scratch_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / ("mepnav-fuzz-" + std::to_string(::getpid())) / name;
  std::filesystem::create_directories(dir);
  return dir;
}

inline void write_file(const std::filesystem::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
}

/// A small valid PNG at path (written once).
inline void ensure_png(const std::filesystem::path& path, int rows = 8, int cols = 8) {
  if (std::filesystem::exists(path)) return;
  std::filesystem::create_directories(path.parent_path());
  cv::Mat image(rows, cols, CV_8UC3, cv::Scalar(40, 120, 200));
  cv::imwrite(path.string(), image);
}

/// Splits the input at form feeds ('\f'): one fuzz input carries several files.
inline std::vector<std::string> split_files(const std::uint8_t* data, std::size_t size, std::size_t parts) {
  std::vector<std::string> out(parts);
  std::size_t k = 0;
  for (std::size_t i = 0; i < size; ++i) {
    if (data[i] == '\f' && k + 1 < parts) { ++k; continue; }
    out[k].push_back(static_cast<char>(data[i]));
  }
  return out;
}

/// Removes the scratch directory when the fuzzer exits.
struct ScratchCleanup {
  ~ScratchCleanup() {
    std::error_code ec;
    std::filesystem::remove_all(std::filesystem::temp_directory_path() / ("mepnav-fuzz-" + std::to_string(::getpid())), ec);
  }
};
inline ScratchCleanup g_scratch_cleanup;

}  // namespace mepnav::fuzz
