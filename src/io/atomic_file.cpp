#include "mepnav/io/atomic_file.hpp"

#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <system_error>

#include <opencv2/imgcodecs.hpp>

#include "mepnav/error.hpp"

namespace mepnav::io {

namespace {
std::atomic<unsigned> g_temp_counter{0};
}

void write_file_atomically(const std::filesystem::path& path,
                           const std::function<void(std::ostream&)>& write, bool binary) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (path.has_parent_path()) {
    fs::create_directories(path.parent_path(), ec);
    if (ec) {
      throw Error({path.parent_path().string()}, "cannot create directory: " + ec.message());
    }
  }
  const fs::path temp = path.string() + ".tmp." + std::to_string(::getpid()) + "." +
                        std::to_string(g_temp_counter++);
  try {
    std::ofstream out(temp, binary ? std::ios::binary | std::ios::trunc : std::ios::trunc);
    if (!out) throw Error({temp.string()}, std::string("cannot open for writing: ") + std::strerror(errno));
    write(out);
    out.flush();
    if (!out) throw Error({temp.string()}, "write failed (disk full?)");
    out.close();
    if (out.fail()) throw Error({temp.string()}, "close failed");
    fs::rename(temp, path, ec);
    if (ec) throw Error({path.string()}, "cannot rename temporary file into place: " + ec.message());
  } catch (...) {
    fs::remove(temp, ec);
    throw;
  }
}

void write_file_atomically(const std::filesystem::path& path, const std::string& contents,
                           bool binary) {
  write_file_atomically(
      path, [&](std::ostream& out) { out.write(contents.data(), static_cast<std::streamsize>(contents.size())); },
      binary);
}

void write_image_atomically(const std::filesystem::path& path, const cv::Mat& image) {
  std::vector<unsigned char> bytes;
  bool ok = false;
  try {
    ok = cv::imencode(path.extension().string(), image, bytes);
  } catch (const cv::Exception& e) {
    throw Error({path.string()}, std::string("cannot encode image: ") + e.what());
  }
  if (!ok) throw Error({path.string()}, "cannot encode image (unsupported extension?)");
  write_file_atomically(path, std::string(bytes.begin(), bytes.end()), true);
}

}  // namespace mepnav::io
