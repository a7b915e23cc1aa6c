#include "mepnav/io/image_file.hpp"

#include <array>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <vector>

#include <opencv2/imgcodecs.hpp>

namespace mepnav::io {

namespace {

constexpr unsigned char kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};

// CRC-32 of PNG (ISO 3309, polynomial 0xEDB88320, the PNG specification's Annex D).
std::uint32_t crc32(const unsigned char* data, std::size_t size) {
  static const std::array<std::uint32_t, 256> kTable = [] {
    std::array<std::uint32_t, 256> t{};
    for (std::uint32_t n = 0; n < 256; ++n) {
      std::uint32_t c = n;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[n] = c;
    }
    return t;
  }();
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < size; ++i) c = kTable[(c ^ data[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

std::uint32_t be32(const unsigned char* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

}  // namespace

std::string png_structure_problem(const std::string& bytes) {
  const auto* data = reinterpret_cast<const unsigned char*>(bytes.data());
  const std::size_t size = bytes.size();
  if (size < 8 || !std::equal(kPngSignature, kPngSignature + 8, data)) return "";
  std::size_t at = 8;
  bool first = true;
  while (true) {
    if (size - at < 12) return "PNG truncated at byte " + std::to_string(at) + " (no IEND chunk)";
    const std::uint32_t length = be32(data + at);
    const std::string type(reinterpret_cast<const char*>(data + at + 4), 4);
    const std::string where = "PNG chunk at byte " + std::to_string(at);
    for (char c : type)
      if (!((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z'))) return where + ": not a chunk type (corrupt file)";
    if (first && type != "IHDR") return where + ": the first chunk is '" + type + "', not IHDR (corrupt file)";
    if (first && length != 13) return where + ": IHDR has length " + std::to_string(length) + ", not 13";
    if (length > 0x7FFFFFFFu || length > size - at - 12)
      return where + " ('" + type + "'): length " + std::to_string(length) + " runs past the end (truncated file)";
    if (crc32(data + at + 4, 4 + std::size_t{length}) != be32(data + at + 8 + length))
      return where + " ('" + type + "'): CRC mismatch (corrupt file)";
    at += 12 + std::size_t{length};
    first = false;
    if (type == "IEND") return "";
  }
}

cv::Mat read_image_file(const std::string& path, int flags, std::string& problem) {
  problem.clear();
  try {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      problem = "file not found or unreadable";
      return {};
    }
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad()) {
      problem = "read error";
      return {};
    }
    if (bytes.size() > (std::size_t{1} << 30)) {
      problem = "image file larger than the limit of 1 GiB";
      return {};
    }
    problem = png_structure_problem(bytes);
    if (!problem.empty()) return {};
    const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
    cv::Mat image = bytes.empty() ? cv::Mat() : cv::imdecode(raw, flags);
    if (image.empty()) problem = "cannot decode image (not a PNG/JPEG OpenCV can read, or truncated)";
    return image;
  } catch (const std::exception& e) {
    problem = std::string("cannot decode image: ") + e.what();
    return {};
  }
}

}  // namespace mepnav::io
