// ROS 1 bag format 2.0 (wiki.ros.org/Bags/Format/2.0): "#ROSBAG V2.0\n", then records
// {header_len u32, header = fields {len u32, "name=value"}, data_len u32, data}. Read: bag header
// (op 0x03), chunk (0x05; compression none, bz2 or lz4 = LZ4 frame), connection (0x07), message
// data (0x02) and chunk info (0x06, for each chunk's time range); index data (0x04) is skipped.
// Chunks without a chunk info record (an unindexed bag) are decompressed once more in the scan
// to find their time range and connections.
#include <map>

#include "bag_internal.hpp"

namespace mepnav::bag::detail {
namespace {

constexpr std::string_view kMagic = "#ROSBAG V2.0\n";

enum Op : std::uint8_t { kMsgData = 0x02, kBagHeader = 0x03, kIndexData = 0x04, kChunk = 0x05, kChunkInfo = 0x06, kConnection = 0x07 };

struct Record {
  std::uint64_t offset = 0;  ///< of the record in its buffer (file or decompressed chunk)
  std::map<std::string, std::string_view, std::less<>> fields;
  std::string_view data;
  std::uint8_t op = 0;
};

std::int64_t ros_time(std::string_view v, const std::string& where) {
  if (v.size() != 8) throw Error({}, where + ": time field has " + std::to_string(v.size()) + " bytes, expected 8");
  std::uint32_t sec, nsec;
  std::memcpy(&sec, v.data(), 4);
  std::memcpy(&nsec, v.data() + 4, 4);
  return static_cast<std::int64_t>(sec) * 1000000000 + nsec;
}
template <class T> T field_int(const Record& r, const char* name, const std::string& where) {
  auto it = r.fields.find(name);
  if (it == r.fields.end()) throw Error({}, where + ": record at byte " + std::to_string(r.offset) + " has no field '" + name + "'");
  if (it->second.size() != sizeof(T))
    throw Error({}, where + ": record at byte " + std::to_string(r.offset) + ": field '" + name + "' has " +
                        std::to_string(it->second.size()) + " bytes, expected " + std::to_string(sizeof(T)));
  T v;
  std::memcpy(&v, it->second.data(), sizeof(T));
  return v;
}
std::string_view field_text(const Record& r, const char* name, const std::string& where) {
  auto it = r.fields.find(name);
  if (it == r.fields.end()) throw Error({}, where + ": record at byte " + std::to_string(r.offset) + " has no field '" + name + "'");
  return it->second;
}

/// Parses the header fields of a record (or a connection record's data, which has the same form).
void parse_fields(std::string_view header, Record& r, const std::string& where) {
  Cursor c(header, where, 0);
  while (!c.at_end()) {
    const std::string_view f = c.str32("header field");
    const auto eq = f.find('=');
    if (eq == std::string_view::npos)
      throw Error({}, where + ": record at byte " + std::to_string(r.offset) + ": header field without '='");
    r.fields.emplace(std::string(f.substr(0, eq)), f.substr(eq + 1));
  }
}

bool read_record(Cursor& c, Record& r, const std::string& where) {
  if (c.at_end()) return false;
  r = Record{};
  r.offset = c.file_offset();
  const std::uint32_t hlen = c.u32("record header length");
  if (hlen > c.remaining())
    throw Error({}, where + ": truncated: record at byte " + std::to_string(r.offset) + " declares a " +
                        std::to_string(hlen) + "-byte header, only " + std::to_string(c.remaining()) + " bytes remain");
  parse_fields(c.take(hlen, "record header"), r, where);
  const std::uint32_t dlen = c.u32("record data length");
  if (dlen > c.remaining())
    throw Error({}, where + ": truncated: record at byte " + std::to_string(r.offset) + " declares " +
                        std::to_string(dlen) + " bytes of data, only " + std::to_string(c.remaining()) + " remain");
  r.data = c.take(dlen, "record data");
  auto op = r.fields.find("op");
  if (op == r.fields.end() || op->second.size() != 1)
    throw Error({}, where + ": record at byte " + std::to_string(r.offset) + " has no 1-byte 'op' field");
  r.op = static_cast<std::uint8_t>(op->second[0]);
  return true;
}

class Ros1Reader : public MergedReader {
 public:
  explicit Ros1Reader(const std::filesystem::path& path) : map_(path) {
    files_.push_back(path.string());
    const std::string& name = files_[0];
    const std::string_view all = map_.bytes();
    if (all.substr(0, kMagic.size()) != kMagic)
      throw Error({name}, "bad magic: not a ROS 1 bag 2.0 (expected '#ROSBAG V2.0')");
    Cursor c(all, name);
    c.take(kMagic.size(), "magic");
    Record r;
    std::uint32_t conn_count = 0;
    bool header = false;
    std::map<std::uint64_t, std::pair<std::int64_t, std::int64_t>> infos;
    while (read_record(c, r, name)) {
      if (!header && r.op != kBagHeader)
        throw Error({name}, "bad file: the first record (byte " + std::to_string(r.offset) + ") is not the bag header");
      switch (r.op) {
        case kBagHeader:
          header = true;
          conn_count = field_int<std::uint32_t>(r, "conn_count", name);
          break;
        case kChunk:
          spans_.push_back({0, 0, 0, r.offset, c.file_offset() - r.offset, spans_.size()});
          break;
        case kConnection: connection(r, name); break;
        case kChunkInfo: {
          const auto pos = field_int<std::uint64_t>(r, "chunk_pos", name);
          infos[pos] = {ros_time(field_text(r, "start_time", name), name), ros_time(field_text(r, "end_time", name), name)};
          break;
        }
        case kMsgData:
          throw Error({name}, "message data record at byte " + std::to_string(r.offset) +
                                  " outside a chunk (not a bag 2.0 layout)");
        default: break;  // index data: skipped
      }
    }
    const bool connections_complete = header && conn_count > 0 && conns_.size() >= conn_count;
    for (auto& span : spans_) {
      auto it = infos.find(span.offset);
      if (it != infos.end() && connections_complete) {
        span.start_ns = it->second.first;
        span.end_ns = it->second.second;
        continue;
      }
      // Unindexed (or partly indexed) bag: read the chunk now for its times and connections.
      std::vector<Entry> entries;
      load(span, entries);
      span.start_ns = INT64_MAX;
      span.end_ns = INT64_MIN;
      for (const auto& e : entries) {
        span.start_ns = std::min(span.start_ns, e.time_ns);
        span.end_ns = std::max(span.end_ns, e.time_ns);
      }
      if (entries.empty()) span.start_ns = span.end_ns = 0;
      if (it != infos.end()) span.start_ns = std::min(span.start_ns, it->second.first);
    }
    finish_scan();
  }
  BagFormat format() const override { return BagFormat::kRos1; }
  std::vector<std::string> files() const override { return files_; }

 private:
  void connection(const Record& r, const std::string& where) {
    const auto id = field_int<std::uint32_t>(r, "conn", where);
    if (conns_.count(id)) return;
    const std::string topic(field_text(r, "topic", where));
    Record data;
    data.offset = r.offset;
    parse_fields(r.data, data, where);
    const std::string type(field_text(data, "type", where));
    conns_[id] = intern_topic(topics_, topic, type, Encoding::kRos1, "ros1");
  }

  void load(const Span& span, std::vector<Entry>& out) override {
    const std::string& name = files_[0];
    Cursor c(map_.bytes().substr(static_cast<std::size_t>(span.offset), static_cast<std::size_t>(span.bytes)), name,
             span.offset);
    Record r;
    read_record(c, r, name);
    const std::string where = name + ": chunk at byte " + std::to_string(span.offset);
    const std::string compression(field_text(r, "compression", name));
    const auto size = field_int<std::uint32_t>(r, "size", name);
    std::shared_ptr<std::string> owned;
    std::string_view records;
    if (compression == "none") {
      if (size != r.data.size())
        throw Error({}, where + ": uncompressed chunk declares " + std::to_string(size) + " bytes, holds " +
                            std::to_string(r.data.size()));
      records = r.data;
    } else {
      Codec codec;
      if (compression == "bz2") codec = Codec::kBz2;
      else if (compression == "lz4") codec = Codec::kLz4Frame;
      else throw Error({}, where + ": unknown compression '" + compression + "' (supported: none, bz2, lz4)");
      owned = std::make_shared<std::string>();
      decompress(codec, r.data, size, *owned, where);
      records = *owned;
    }
    const std::string inner = where + " (decompressed)";
    Cursor ic(records, inner, 0);
    Record m;
    while (read_record(ic, m, inner)) {
      if (m.op == kConnection) {
        connection(m, inner);
      } else if (m.op == kMsgData) {
        const auto conn = field_int<std::uint32_t>(m, "conn", inner);
        auto it = conns_.find(conn);
        if (it == conns_.end())
          throw Error({}, inner + ": message at byte " + std::to_string(m.offset) + " names connection " +
                              std::to_string(conn) + ", which no connection record defines");
        Entry e;
        e.time_ns = ros_time(field_text(m, "time", inner), inner);
        e.topic = it->second;
        e.data = m.data;
        e.keep = owned;
        out.push_back(std::move(e));
      }
    }
  }

  MappedFile map_;
  std::map<std::uint32_t, std::size_t> conns_;
};

}  // namespace

std::unique_ptr<BagReader> open_ros1(const std::filesystem::path& file) {
  return std::make_unique<Ros1Reader>(file);
}

}  // namespace mepnav::bag::detail
