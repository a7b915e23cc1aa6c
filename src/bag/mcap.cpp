// MCAP (https://mcap.dev/spec), read linearly: magic, then records {opcode u8, length u64, content}.
// Header, Schema, Channel, Message, Chunk and DataEnd are interpreted; every other record is
// skipped by its length; the summary section's offsets are never used (writers get them wrong).
// Chunks: compression "" (none), "zstd" or "lz4" (LZ4 frame); uncompressed_crc and the data
// section CRC are checked when non-zero (zero means "not computed" in the spec).
#include <map>

#include "bag_internal.hpp"

namespace mepnav::bag::detail {
namespace {

constexpr char kMagic[] = "\x89MCAP0\r\n";
constexpr std::size_t kMagicSize = 8;

enum Op : std::uint8_t {
  kHeader = 0x01, kFooter = 0x02, kSchema = 0x03, kChannel = 0x04, kMessage = 0x05, kChunk = 0x06,
  kDataEnd = 0x0F,
};

std::string hex_op(std::uint8_t op) {
  static const char* d = "0123456789abcdef";
  return std::string("0x") + d[op >> 4] + d[op & 15];
}

class McapReader : public MergedReader {
 public:
  explicit McapReader(const std::vector<std::filesystem::path>& paths) {
    for (const auto& p : paths) {
      maps_.push_back(std::make_unique<MappedFile>(p));
      files_.push_back(p.string());
      channels_.emplace_back();
      schemas_.emplace_back();
      scan(files_.size() - 1);
    }
    finish_scan();
  }
  BagFormat format() const override { return BagFormat::kMcap; }
  std::vector<std::string> files() const override { return files_; }

 private:
  struct SchemaInfo { std::string name, encoding; };
  struct ChannelInfo { std::size_t topic = SIZE_MAX; };

  void scan(std::size_t file) {
    const std::string_view all = maps_[file]->bytes();
    const std::string& name = files_[file];
    if (all.size() < kMagicSize || all.compare(0, kMagicSize, std::string_view(kMagic, kMagicSize)) != 0)
      throw Error({name}, "bad magic: not an MCAP file (expected \\x89MCAP0\\r\\n)");
    Cursor c(all, name);
    c.take(kMagicSize, "magic");
    bool footer = false, header = false, top_level_channels = false;
    const std::size_t first_span = spans_.size();
    while (!c.at_end()) {
      const std::uint64_t at = c.file_offset();
      const std::uint8_t op = c.u8("record opcode");
      const std::uint64_t len = c.u64("record length");
      if (len > c.remaining())
        throw Error({name}, "truncated: record " + hex_op(op) + " at byte " + std::to_string(at) + " declares " +
                                std::to_string(len) + " bytes, only " + std::to_string(c.remaining()) + " remain");
      const std::string_view body = c.take(len, "record");
      if (!header && op != kHeader)
        throw Error({name}, "bad file: the first record at byte " + std::to_string(at) + " is " + hex_op(op) +
                                ", not a Header");
      Cursor r(body, name, at + 9);
      switch (op) {
        case kHeader: {
          header = true;
          profile_ = std::string(r.str32("Header.profile"));
          break;
        }
        case kSchema: schema(file, r); break;
        case kChannel: channel(file, r); break;
        case kMessage: {
          const std::uint16_t ch = r.u16("Message.channel_id");
          r.u32("Message.sequence");
          const auto t = static_cast<std::int64_t>(r.u64("Message.log_time"));
          known_channel(file, ch, at);
          spans_.push_back({t, t, file, at, len + 9, spans_.size()});
          break;
        }
        case kChunk: {
          const auto start = static_cast<std::int64_t>(r.u64("Chunk.message_start_time"));
          const auto end = static_cast<std::int64_t>(r.u64("Chunk.message_end_time"));
          spans_.push_back({start, end, file, at, len + 9, spans_.size()});
          break;
        }
        case kDataEnd: {
          const std::uint32_t crc = r.u32("DataEnd.data_section_crc");
          if (crc != 0) {
            const std::uint32_t got = crc32(all.substr(0, static_cast<std::size_t>(at)));
            if (got != crc)
              throw Error({name}, "CRC mismatch: data section (bytes 0.." + std::to_string(at) + ") has CRC " +
                                      std::to_string(got) + ", DataEnd records " + std::to_string(crc));
          }
          break;
        }
        case kFooter: footer = true; break;
        default: break;  // attachments, metadata, indexes, statistics: skipped by length
      }
      if (op == kChannel) top_level_channels = true;
      if (footer) break;
    }
    if (!footer || c.remaining() != kMagicSize ||
        c.take(kMagicSize, "closing magic") != std::string_view(kMagic, kMagicSize))
      throw Error({name}, "truncated: the file ends at byte " + std::to_string(all.size()) +
                              " without a Footer record and the closing magic (recording interrupted?)");
    // Without a summary section the channels live only inside the chunks: read them now (a second
    // decompression of each chunk) so that topics() is complete before the first message.
    if (!top_level_channels) {
      std::vector<Entry> ignored;
      collect_only_ = true;
      for (std::size_t i = first_span; i < spans_.size(); ++i) load(spans_[i], ignored);
      collect_only_ = false;
    }
  }

  void schema(std::size_t file, Cursor& r) {
    const std::uint16_t id = r.u16("Schema.id");
    SchemaInfo s;
    s.name = std::string(r.str32("Schema.name"));
    s.encoding = std::string(r.str32("Schema.encoding"));
    schemas_[file][id] = s;
  }

  void channel(std::size_t file, Cursor& r) {
    const std::uint16_t id = r.u16("Channel.id");
    const std::uint16_t schema_id = r.u16("Channel.schema_id");
    const std::string topic(r.str32("Channel.topic"));
    const std::string encoding(r.str32("Channel.message_encoding"));
    if (channels_[file].count(id)) return;  // the summary section repeats channels
    std::string type;
    if (schema_id != 0) {
      auto it = schemas_[file].find(schema_id);
      if (it == schemas_[file].end())
        throw Error({files_[file]}, "channel " + std::to_string(id) + " ('" + topic + "') at byte " +
                                        std::to_string(r.file_offset()) + " names schema " +
                                        std::to_string(schema_id) + ", which no earlier Schema record defines");
      type = it->second.name;
    }
    Encoding enc = Encoding::kCdr;
    if (encoding == "ros1") enc = Encoding::kRos1;
    else if (encoding != "cdr")
      throw Error({files_[file]}, "channel '" + topic + "': unsupported message_encoding '" + encoding +
                                      "' (expected cdr or ros1)");
    channels_[file][id].topic = intern_topic(topics_, topic, type, enc, encoding);
  }

  std::size_t known_channel(std::size_t file, std::uint16_t ch, std::uint64_t at) const {
    auto it = channels_[file].find(ch);
    if (it == channels_[file].end())
      throw Error({files_[file]}, "message at byte " + std::to_string(at) + " names channel " + std::to_string(ch) +
                                      ", which no earlier Channel record defines");
    return it->second.topic;
  }

  void load(const Span& span, std::vector<Entry>& out) override {
    const std::string_view all = maps_[span.file]->bytes();
    const std::string& name = files_[span.file];
    const std::string_view body = all.substr(static_cast<std::size_t>(span.offset + 9),
                                             static_cast<std::size_t>(span.bytes - 9));
    const std::uint8_t op = static_cast<std::uint8_t>(all[static_cast<std::size_t>(span.offset)]);
    if (op == kMessage) {
      if (collect_only_) return;
      Cursor r(body, name, span.offset + 9);
      message(span.file, r, body.size(), nullptr, out, span.offset);
      return;
    }
    Cursor r(body, name, span.offset + 9);
    r.u64("Chunk.message_start_time");
    r.u64("Chunk.message_end_time");
    const std::uint64_t size = r.u64("Chunk.uncompressed_size");
    const std::uint32_t crc = r.u32("Chunk.uncompressed_crc");
    const std::string compression(r.str32("Chunk.compression"));
    const std::uint64_t n = r.u64("Chunk.records length");
    const std::string_view compressed = r.take(n, "Chunk.records");
    const std::string where = name + ": chunk at byte " + std::to_string(span.offset);
    std::shared_ptr<std::string> owned;
    std::string_view records;
    if (compression.empty()) {
      if (size != compressed.size())
        throw Error({}, where + ": uncompressed chunk declares " + std::to_string(size) + " bytes, holds " +
                            std::to_string(compressed.size()));
      records = compressed;
    } else {
      Codec codec;
      if (compression == "zstd") codec = Codec::kZstd;
      else if (compression == "lz4") codec = Codec::kLz4Frame;
      else
        throw Error({}, where + ": unknown compression '" + compression + "' (supported: none, zstd, lz4)");
      owned = std::make_shared<std::string>();
      decompress(codec, compressed, size, *owned, where);
      records = *owned;
    }
    if (crc != 0) {
      const std::uint32_t got = crc32(records);
      if (got != crc)
        throw Error({}, where + ": CRC mismatch: uncompressed records have CRC " + std::to_string(got) +
                            ", the chunk records " + std::to_string(crc));
    }
    Cursor c(records, where + " (decompressed)", 0);
    while (!c.at_end()) {
      const std::uint64_t at = c.pos();
      const std::uint8_t rop = c.u8("record opcode");
      const std::uint64_t len = c.u64("record length");
      if (len > c.remaining())
        throw Error({}, where + ": truncated: inner record " + hex_op(rop) + " at byte " + std::to_string(at) +
                            " declares " + std::to_string(len) + " bytes, only " + std::to_string(c.remaining()) +
                            " remain");
      const std::string_view rb = c.take(len, "record");
      Cursor rc(rb, where + " (decompressed)", at + 9);
      if (rop == kSchema) schema(span.file, rc);
      else if (rop == kChannel) channel(span.file, rc);
      else if (rop == kMessage && !collect_only_) message(span.file, rc, rb.size(), owned, out, at);
    }
  }

  void message(std::size_t file, Cursor& r, std::size_t body_size, const std::shared_ptr<std::string>& owned,
               std::vector<Entry>& out, std::uint64_t at) {
    const std::uint16_t ch = r.u16("Message.channel_id");
    r.u32("Message.sequence");
    const auto t = static_cast<std::int64_t>(r.u64("Message.log_time"));
    r.u64("Message.publish_time");
    Entry e;
    e.time_ns = t;
    e.topic = known_channel(file, ch, at);
    e.data = r.take(body_size - r.pos(), "Message.data");
    e.keep = owned;
    e.file = file;
    out.push_back(std::move(e));
  }

  std::vector<std::unique_ptr<MappedFile>> maps_;
  std::vector<std::map<std::uint16_t, ChannelInfo>> channels_;
  std::vector<std::map<std::uint16_t, SchemaInfo>> schemas_;
  std::string profile_;
  bool collect_only_ = false;
};

}  // namespace

std::unique_ptr<BagReader> open_mcap(const std::vector<std::filesystem::path>& files) {
  return std::make_unique<McapReader>(files);
}

}  // namespace mepnav::bag::detail
