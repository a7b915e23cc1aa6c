// Helpers shared by the tests: temporary directories, paths to shipped and shared data.
#pragma once

#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <initializer_list>
#include <random>
#include <string>
#include <unistd.h>

#include "mepnav/error.hpp"

/// EXPECT that text contains needle (both anything std::string can be made from); prints text if not.
#define EXPECT_CONTAINS(text, needle) EXPECT_NE(std::string(text).find(needle), std::string::npos) << (text)

namespace mepnav::test {

/// Runs f expecting a mepnav::Error; returns its what() ("" and a test failure when nothing was thrown).
template <class F> std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a mepnav::Error";
  return "";
}

/// The bytes of a safetensors file: the 8-byte little-endian header length, the JSON header, the data
/// (for tests that write broken files by hand).
inline std::string safetensors_file_bytes(const std::string& header, const std::string& data) {
  std::string out(8, '\0');
  const std::uint64_t n = header.size();
  for (int i = 0; i < 8; ++i) out[i] = static_cast<char>((n >> (8 * i)) & 0xff);
  return out + header + data;
}

/// The native (little-endian on every supported host) bytes of float32 values, a tensor's data.
inline std::string float_bytes(std::initializer_list<float> values) {
  std::string s;
  for (float f : values) s.append(reinterpret_cast<const char*>(&f), 4);
  return s;
}

/// The repo's root and ../shared/data (real recorded data; tests that need it GTEST_SKIP when absent).
inline std::filesystem::path source_dir() { return MEPNAV_SOURCE_DIR; }
inline std::filesystem::path shared_data_dir() { return MEPNAV_SHARED_DATA_DIR; }
inline std::filesystem::path tools_dir() { return MEPNAV_TOOLS_DIR; }

/// A fresh directory under the system temp dir, removed when the object dies.
class TempDir {
 public:
  TempDir() {
    static std::atomic<int> counter{0};
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = "mepnav-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
    if (info) name += std::string("-") + info->name();
    for (char& c : name) if (c == '/') c = '_';
    path_ = std::filesystem::temp_directory_path() / name;
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& s) const { return path_ / s; }

 private:
  std::filesystem::path path_;
};

/// Runs a shell command, returns its exit status (0 = success) and captures stdout+stderr.
inline int run_command(const std::string& command, std::string* output = nullptr) {
  const std::string full = command + " 2>&1";
  FILE* pipe = ::popen(full.c_str(), "r");
  if (!pipe) return -1;
  std::string text;
  char buffer[4096];
  while (std::fgets(buffer, sizeof buffer, pipe)) text += buffer;
  const int status = ::pclose(pipe);
  if (output) *output = text;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace mepnav::test
