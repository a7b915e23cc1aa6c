#include <bzlib.h>
#include <fcntl.h>
#include <lz4frame.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <fstream>
#include <system_error>

#include "bag_internal.hpp"
#include "mepnav/io/yaml.hpp"

namespace mepnav::bag {

std::string to_string(BagFormat f) {
  switch (f) {
    case BagFormat::kRosbag2Sqlite: return "rosbag2 sqlite3";
    case BagFormat::kMcap: return "mcap";
    case BagFormat::kRos1: return "ros1 bag 2.0";
  }
  return "?";
}

std::string canonical_type(const std::string& type) {
  const auto p = type.find("/msg/");
  return p == std::string::npos ? type : type.substr(0, p) + "/" + type.substr(p + 5);
}

std::string describe(const BagReader& reader, const Message& message) {
  const auto& topic = reader.topics().at(message.topic);
  return std::string(message.file) + ": topic '" + topic.name + "' message " + std::to_string(message.index);
}

namespace detail {

MappedFile::MappedFile(const std::filesystem::path& path) : path_(path.string()) {
  const int fd = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error({path_}, std::string("cannot open: ") + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw Error({path_}, "not a regular file");
  }
  size_ = static_cast<std::size_t>(st.st_size);
  if (size_ > 0) {
    data_ = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
    if (data_ == MAP_FAILED) {
      data_ = nullptr;
      ::close(fd);
      throw Error({path_}, std::string("cannot map the file: ") + std::strerror(errno));
    }
    ::madvise(data_, size_, MADV_SEQUENTIAL);
  }
  ::close(fd);
}

MappedFile::~MappedFile() {
  if (data_) ::munmap(data_, size_);
}

void Cursor::fail(const char* what, std::uint64_t wanted) const {
  throw Error({file_}, std::string("truncated: ") + what + " at byte " + std::to_string(base_ + pos_) + " needs " +
                           std::to_string(wanted) + " bytes, only " + std::to_string(remaining()) +
                           " remain");
}

namespace {
std::array<std::array<std::uint32_t, 256>, 8> make_crc_tables() {
  std::array<std::array<std::uint32_t, 256>, 8> t{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    t[0][i] = c;
  }
  for (std::uint32_t i = 0; i < 256; ++i)
    for (int s = 1; s < 8; ++s) t[s][i] = (t[s - 1][i] >> 8) ^ t[0][t[s - 1][i] & 0xFF];
  return t;
}
const auto kCrc = make_crc_tables();
}  // namespace

std::uint32_t crc32(std::string_view data, std::uint32_t crc) {
  crc = ~crc;
  const auto* p = reinterpret_cast<const unsigned char*>(data.data());
  std::size_t n = data.size();
  while (n >= 8) {
    std::uint32_t a, b;
    std::memcpy(&a, p, 4);
    std::memcpy(&b, p + 4, 4);
    a ^= crc;
    crc = kCrc[7][a & 0xFF] ^ kCrc[6][(a >> 8) & 0xFF] ^ kCrc[5][(a >> 16) & 0xFF] ^ kCrc[4][a >> 24] ^
          kCrc[3][b & 0xFF] ^ kCrc[2][(b >> 8) & 0xFF] ^ kCrc[1][(b >> 16) & 0xFF] ^ kCrc[0][b >> 24];
    p += 8;
    n -= 8;
  }
  while (n--) crc = kCrc[0][(crc ^ *p++) & 0xFF] ^ (crc >> 8);
  return ~crc;
}

void decompress(Codec codec, std::string_view in, std::uint64_t size, std::string& out, const std::string& where) {
  if (size > kMaxBlobBytes)
    throw Error({}, where + ": declared uncompressed size " + std::to_string(size) + " bytes exceeds the limit of " +
                        std::to_string(kMaxBlobBytes) + " bytes (corrupt size field?)");
  out.resize(static_cast<std::size_t>(size));
  std::size_t produced = 0;
  switch (codec) {
    case Codec::kNone:
      out.assign(in.data(), in.size());
      produced = in.size();
      break;
    case Codec::kZstd: {
      const std::size_t r = ZSTD_decompress(out.data(), out.size(), in.data(), in.size());
      if (ZSTD_isError(r)) throw Error({}, where + ": zstd: " + ZSTD_getErrorName(r));
      produced = r;
      break;
    }
    case Codec::kLz4Frame: {
      LZ4F_dctx* ctx = nullptr;
      if (LZ4F_isError(LZ4F_createDecompressionContext(&ctx, LZ4F_VERSION)))
        throw Error({}, where + ": lz4: cannot create a decompression context");
      std::size_t src_pos = 0, dst_pos = 0, hint = 1;
      while (hint != 0 && src_pos < in.size()) {
        std::size_t dst_n = out.size() - dst_pos, src_n = in.size() - src_pos;
        hint = LZ4F_decompress(ctx, out.data() + dst_pos, &dst_n, in.data() + src_pos, &src_n, nullptr);
        if (LZ4F_isError(hint)) {
          const std::string msg = LZ4F_getErrorName(hint);
          LZ4F_freeDecompressionContext(ctx);
          throw Error({}, where + ": lz4: " + msg);
        }
        src_pos += src_n;
        dst_pos += dst_n;
        if (src_n == 0 && dst_n == 0) break;  // output full but the frame goes on
      }
      LZ4F_freeDecompressionContext(ctx);
      if (hint != 0) throw Error({}, where + ": lz4: frame incomplete or larger than the declared size");
      produced = dst_pos;
      break;
    }
    case Codec::kBz2: {
      unsigned int n = static_cast<unsigned int>(out.size());
      const int r = BZ2_bzBuffToBuffDecompress(out.data(), &n, const_cast<char*>(in.data()),
                                               static_cast<unsigned int>(in.size()), 0, 0);
      if (r != BZ_OK) throw Error({}, where + ": bz2: decompression failed (code " + std::to_string(r) + ")");
      produced = n;
      break;
    }
  }
  if (produced != size)
    throw Error({}, where + ": decompressed to " + std::to_string(produced) + " bytes, the record declares " +
                        std::to_string(size));
}

void zstd_decompress_any(std::string_view in, std::string& out, const std::string& where) {
  const unsigned long long declared = ZSTD_getFrameContentSize(in.data(), in.size());
  if (declared == ZSTD_CONTENTSIZE_ERROR) throw Error({}, where + ": not a zstd frame");
  if (declared != ZSTD_CONTENTSIZE_UNKNOWN) {
    decompress(Codec::kZstd, in, declared, out, where);
    return;
  }
  ZSTD_DStream* ds = ZSTD_createDStream();
  ZSTD_initDStream(ds);
  out.clear();
  std::string buffer(ZSTD_DStreamOutSize(), '\0');
  ZSTD_inBuffer input{in.data(), in.size(), 0};
  std::size_t r = 1;
  while (input.pos < input.size || r != 0) {
    ZSTD_outBuffer output{buffer.data(), buffer.size(), 0};
    r = ZSTD_decompressStream(ds, &output, &input);
    if (ZSTD_isError(r)) {
      ZSTD_freeDStream(ds);
      throw Error({}, where + ": zstd: " + ZSTD_getErrorName(r));
    }
    out.append(buffer.data(), output.pos);
    if (out.size() > kMaxBlobBytes) {
      ZSTD_freeDStream(ds);
      throw Error({}, where + ": zstd message larger than the limit of " + std::to_string(kMaxBlobBytes) + " bytes");
    }
    if (output.pos == 0 && input.pos == input.size) break;
  }
  ZSTD_freeDStream(ds);
  if (r != 0) throw Error({}, where + ": zstd: truncated frame");
}

void MergedReader::finish_scan() {
  std::stable_sort(spans_.begin(), spans_.end(), [](const Span& a, const Span& b) {
    return a.start_ns != b.start_ns ? a.start_ns < b.start_ns : a.order < b.order;
  });
  total_bytes_ = 0;
  for (const auto& s : spans_) total_bytes_ += s.bytes;
  per_topic_.assign(topics_.size(), 0);
}

bool MergedReader::next(Message& message) {
  while (next_span_ < spans_.size() && (heap_.empty() || spans_[next_span_].start_ns <= heap_.top().time_ns)) {
    const Span& span = spans_[next_span_++];
    scratch_.clear();
    load(span, scratch_);
    loaded_bytes_ += span.bytes;
    // Within a span, file order breaks ties (seq follows the order load() appended).
    for (auto& e : scratch_) {
      e.seq = seq_++;
      heap_.push(std::move(e));
    }
  }
  if (heap_.empty()) return false;
  current_ = heap_.top();
  heap_.pop();
  if (per_topic_.size() < topics_.size()) per_topic_.resize(topics_.size(), 0);
  message.topic = current_.topic;
  message.log_time_ns = current_.time_ns;
  message.data = current_.data;
  message.index = per_topic_[current_.topic]++;
  message.file = files_[current_.file];
  return true;
}

double MergedReader::progress() const {
  return total_bytes_ == 0 ? 1.0 : static_cast<double>(loaded_bytes_) / static_cast<double>(total_bytes_);
}

std::size_t intern_topic(std::vector<Topic>& topics, const std::string& name, const std::string& type,
                         Encoding encoding, const std::string& encoding_name) {
  for (std::size_t i = 0; i < topics.size(); ++i)
    if (topics[i].name == name && topics[i].type == type && topics[i].encoding_name == encoding_name) return i;
  topics.push_back({name, type, encoding, encoding_name});
  return topics.size() - 1;
}

}  // namespace detail

// ---- rosbag2 folders and format detection ----
namespace {


/// rosbag2 with compression_mode "message": every payload is one zstd frame (metadata.yaml).
class MessageDecompressor : public BagReader {
 public:
  explicit MessageDecompressor(std::unique_ptr<BagReader> inner) : inner_(std::move(inner)) {}
  const std::vector<Topic>& topics() const override { return inner_->topics(); }
  bool next(Message& m) override {
    if (!inner_->next(m)) return false;
    detail::zstd_decompress_any(m.data, buffer_, describe(*inner_, m) + ": per-message zstd (metadata.yaml)");
    m.data = buffer_;
    return true;
  }
  double progress() const override { return inner_->progress(); }
  BagFormat format() const override { return inner_->format(); }
  std::vector<std::string> files() const override { return inner_->files(); }

 private:
  std::unique_ptr<BagReader> inner_;
  std::string buffer_;
};

std::string magic_of(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw mepnav::Error({path.string()}, "cannot open the bag file");
  char buf[16] = {};
  in.read(buf, sizeof buf);
  return std::string(buf, static_cast<std::size_t>(in.gcount()));
}

enum class Kind { kMcap, kRos1, kSqlite };
Kind kind_of(const std::filesystem::path& path) {
  const std::string m = magic_of(path);
  if (m.rfind(std::string("\x89MCAP0\r\n", 8), 0) == 0) return Kind::kMcap;
  if (m.rfind("#ROSBAG V2.0\n", 0) == 0) return Kind::kRos1;
  if (m.rfind(std::string("SQLite format 3\0", 16), 0) == 0) return Kind::kSqlite;
  if (m.rfind("#ROSBAG V", 0) == 0)
    throw mepnav::Error({path.string()}, "bad magic: ROS 1 bag version '" + m.substr(9, 3) +
                                             "' is not supported (only 2.0; 'rosbag fix' upgrades 1.2 bags)");
  if (m.size() >= 4 && static_cast<unsigned char>(m[0]) == 0x28 && static_cast<unsigned char>(m[1]) == 0xB5)
    throw mepnav::Error({path.string()}, "bad magic: a zstd-compressed file (rosbag2 compression_mode: file); "
                                         "give the bag folder with its metadata.yaml, or decompress it first");
  throw mepnav::Error({path.string()}, "bad magic: not an MCAP file, a ROS 1 bag 2.0 or a sqlite3 rosbag2 file");
}

std::unique_ptr<BagReader> open_files(const std::vector<std::filesystem::path>& files) {
  const Kind kind = kind_of(files.front());
  for (const auto& f : files)
    if (kind_of(f) != kind) throw mepnav::Error({f.string()}, "a split bag mixes storage formats");
  switch (kind) {
    case Kind::kMcap: return detail::open_mcap(files);
    case Kind::kSqlite: return detail::open_sqlite(files);
    case Kind::kRos1:
      if (files.size() != 1) throw mepnav::Error({files[1].string()}, "several ROS 1 bags: import them one at a time");
      return detail::open_ros1(files.front());
  }
  return nullptr;
}

std::unique_ptr<BagReader> open_rosbag2_folder(const std::filesystem::path& dir) {
  const auto meta_path = dir / "metadata.yaml";
  const std::string meta_name = meta_path.string();
  if (!std::filesystem::exists(meta_path)) {
    // No metadata: take the folder's one storage file, as `ros2 bag reindex` would find it.
    std::vector<std::filesystem::path> found;
    for (const auto& e : std::filesystem::directory_iterator(dir)) {
      const auto ext = e.path().extension();
      if (ext == ".db3" || ext == ".mcap") found.push_back(e.path());
    }
    std::sort(found.begin(), found.end());
    if (found.empty())
      throw mepnav::Error({meta_name}, "missing file: a rosbag2 folder needs metadata.yaml (and .db3 or .mcap files)");
    return open_files(found);
  }
  std::ifstream in(meta_path);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const YAML::Node root = io::load_yaml(text, meta_name);
  const YAML::Node info = root["rosbag2_bagfile_information"];
  if (!info || !info.IsMap()) throw mepnav::Error({meta_name}, "missing 'rosbag2_bagfile_information'");
  std::vector<std::filesystem::path> files;
  const YAML::Node rel = info["relative_file_paths"];
  if (!rel || !rel.IsSequence() || rel.size() == 0)
    throw mepnav::Error(io::yaml_location(meta_name, info, "relative_file_paths"), "expected a list of files");
  for (const auto& f : rel) {
    const auto p = dir / f.as<std::string>();
    if (!std::filesystem::exists(p))
      throw mepnav::Error(io::yaml_location(meta_name, f, "relative_file_paths"),
                          "file '" + f.as<std::string>() + "' not found in " + dir.string());
    files.push_back(p);
  }
  const std::string mode = info["compression_mode"] ? info["compression_mode"].as<std::string>() : "";
  const std::string format = info["compression_format"] ? info["compression_format"].as<std::string>() : "";
  std::string mode_upper = mode;
  for (char& c : mode_upper) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  if (mode_upper == "FILE")
    throw mepnav::Error(io::yaml_location(meta_name, info["compression_mode"], "compression_mode"),
                        "file-compressed bags are not read directly; decompress with 'zstd -d' first "
                        "(or 'ros2 bag decompress') and fix relative_file_paths");
  if (!mode_upper.empty() && mode_upper != "NONE" && mode_upper != "MESSAGE")
    throw mepnav::Error(io::yaml_location(meta_name, info["compression_mode"], "compression_mode"),
                        "unknown compression mode '" + mode + "' (expected '', none, message or file)");
  auto reader = open_files(files);
  if (mode_upper == "MESSAGE") {
    if (format != "zstd")
      throw mepnav::Error(io::yaml_location(meta_name, info["compression_format"], "compression_format"),
                          "unknown compression '" + format + "' (only zstd is supported)");
    return std::make_unique<MessageDecompressor>(std::move(reader));
  }
  return reader;
}

}  // namespace

std::unique_ptr<BagReader> open_bag(const std::filesystem::path& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) return open_rosbag2_folder(path);
  if (!std::filesystem::exists(path, ec)) throw mepnav::Error({path.string()}, "bag not found");
  return open_files({path});
}

}  // namespace mepnav::bag
