// Shared pieces of the bag readers (not installed): a read-only memory map, a bounds-checked
// little-endian cursor, CRC-32, the decompressors and the log-time merge over chunks.
#pragma once

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <memory>
#include <queue>
#include <string>
#include <string_view>
#include <vector>

#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/error.hpp"

namespace mepnav::bag::detail {

/// A whole file mapped read-only (PROT_READ, MAP_PRIVATE); empty files map to an empty view.
class MappedFile {
 public:
  explicit MappedFile(const std::filesystem::path& path);
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  std::string_view bytes() const { return {static_cast<const char*>(data_), size_}; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  void* data_ = nullptr;
  std::size_t size_ = 0;
};

/// Reads little-endian integers and length-prefixed fields from [begin, end) of a buffer; every
/// read checks the bounds and throws mepnav::Error "FILE: WHAT at byte N: ..." past the end.
class Cursor {
 public:
  Cursor(std::string_view buffer, std::string file, std::uint64_t base_offset = 0)
      : buffer_(buffer), file_(std::move(file)), base_(base_offset) {}
  std::size_t pos() const { return pos_; }
  std::size_t remaining() const { return buffer_.size() - pos_; }
  bool at_end() const { return pos_ >= buffer_.size(); }
  std::uint64_t file_offset() const { return base_ + pos_; }
  void seek(std::size_t p) { pos_ = p; }

  std::string_view take(std::uint64_t n, const char* what) {
    if (n > remaining()) fail(what, n);
    std::string_view out = buffer_.substr(pos_, static_cast<std::size_t>(n));
    pos_ += static_cast<std::size_t>(n);
    return out;
  }
  template <class T> T le(const char* what) {
    std::string_view b = take(sizeof(T), what);
    T v;
    std::memcpy(&v, b.data(), sizeof(T));  // the readers are for little-endian hosts (x86, ARM)
    return v;
  }
  std::uint8_t u8(const char* w) { return le<std::uint8_t>(w); }
  std::uint16_t u16(const char* w) { return le<std::uint16_t>(w); }
  std::uint32_t u32(const char* w) { return le<std::uint32_t>(w); }
  std::uint64_t u64(const char* w) { return le<std::uint64_t>(w); }
  std::string_view str32(const char* w) { return take(u32(w), w); }  ///< uint32 length + bytes
  [[noreturn]] void fail(const char* what, std::uint64_t wanted) const;
  const std::string& file() const { return file_; }

 private:
  std::string_view buffer_;
  std::string file_;
  std::uint64_t base_ = 0;
  std::size_t pos_ = 0;
};

/// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320, as zlib and MCAP), slice-by-8.
std::uint32_t crc32(std::string_view data, std::uint32_t crc = 0);

/// Decompress a whole buffer whose decompressed size is known (chunks record it). Throws
/// mepnav::Error naming `where` on failure or when the result has another size.
enum class Codec { kNone, kZstd, kLz4Frame, kBz2 };
void decompress(Codec codec, std::string_view in, std::uint64_t size, std::string& out, const std::string& where);
/// zstd frame of unknown size (rosbag2 per-message compression); bounded by kMaxBlobBytes.
void zstd_decompress_any(std::string_view in, std::string& out, const std::string& where);

/// Merges chunks (or single messages) into log-time order. A subclass lists every span with its
/// time range in a first, cheap pass; spans are loaded lazily, only once the earliest pending
/// message is not earlier than the span's start, so memory holds just the chunks that overlap in time.
class MergedReader : public BagReader {
 public:
  const std::vector<Topic>& topics() const override { return topics_; }
  bool next(Message& message) override;
  double progress() const override;

 protected:
  struct Span {
    std::int64_t start_ns = 0, end_ns = 0;
    std::size_t file = 0;        ///< index into files_
    std::uint64_t offset = 0;    ///< byte offset of the span's record in its file
    std::uint64_t bytes = 0;     ///< record size (for progress)
    std::uint64_t order = 0;     ///< file order, for stable ties
  };
  struct Entry {
    std::int64_t time_ns = 0;
    std::uint64_t seq = 0;       ///< set by the merger: stable order for equal times
    std::size_t topic = 0;
    std::string_view data;
    std::shared_ptr<const std::string> keep;  ///< owner of data when decompressed
    std::size_t file = 0;
  };
  /// Appends the span's messages (any order) to out.
  virtual void load(const Span& span, std::vector<Entry>& out) = 0;
  /// Sorts spans_ by start time; call once after the scan.
  void finish_scan();

  std::vector<Topic> topics_;
  std::vector<Span> spans_;
  std::vector<std::string> files_;
  std::uint64_t total_bytes_ = 0;

 private:
  struct Later {
    bool operator()(const Entry& a, const Entry& b) const {
      return a.time_ns != b.time_ns ? a.time_ns > b.time_ns : a.seq > b.seq;
    }
  };
  std::priority_queue<Entry, std::vector<Entry>, Later> heap_;
  std::size_t next_span_ = 0;
  std::uint64_t seq_ = 0, loaded_bytes_ = 0;
  Entry current_;
  std::vector<std::uint64_t> per_topic_;
  std::vector<Entry> scratch_;
};

/// Returns topics' index for (name, type, encoding), adding it when new.
std::size_t intern_topic(std::vector<Topic>& topics, const std::string& name, const std::string& type,
                         Encoding encoding, const std::string& encoding_name);

std::unique_ptr<BagReader> open_mcap(const std::vector<std::filesystem::path>& files);
std::unique_ptr<BagReader> open_ros1(const std::filesystem::path& file);
std::unique_ptr<BagReader> open_sqlite(const std::vector<std::filesystem::path>& files);

}  // namespace mepnav::bag::detail
