// The test side's own bag writer: serializes the message types the importer reads (CDR and ROS 1)
// and writes rosbag2 sqlite3 folders, MCAP files and ROS 1 bag 2.0 files from one list of
// messages, with every compression the readers support. Written from the format specifications,
// independently of src/bag (which it is used to test). Also turns a run log into such messages.
#pragma once

#include <bzlib.h>
#include <lz4frame.h>
#include <sqlite3.h>
#include <zstd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mepnav/log/run_log.hpp"

namespace mepnav::test::bagw {

enum class Ser { kCdr, kRos1 };

/// Field-by-field serializer. CDR: little-endian encapsulation 00 01 00 00, natural alignment from
/// byte 4, strings with NUL counted. ROS 1: no alignment, strings without NUL.
class Writer {
 public:
  explicit Writer(Ser s) : ros1_(s == Ser::kRos1) {
    if (!ros1_) out_.append("\x00\x01\x00\x00", 4);
  }
  template <class T> void num(T v) {
    if (!ros1_) while ((out_.size() - 4) % sizeof(T)) out_.push_back('\0');
    out_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void f64(double v) { num(v); }
  void u32(std::uint32_t v) { num(v); }
  void u8(std::uint8_t v) { out_.push_back(static_cast<char>(v)); }
  void str(const std::string& s) {
    u32(static_cast<std::uint32_t>(s.size() + (ros1_ ? 0 : 1)));
    out_ += s;
    if (!ros1_) out_.push_back('\0');
  }
  void bytes(const std::string& b) { u32(static_cast<std::uint32_t>(b.size())); out_ += b; }
  void header(std::int64_t stamp_ns, const std::string& frame) {
    if (ros1_) u32(0);
    if (ros1_) u32(static_cast<std::uint32_t>(stamp_ns / 1000000000));
    else num<std::int32_t>(static_cast<std::int32_t>(stamp_ns / 1000000000));
    u32(static_cast<std::uint32_t>(stamp_ns % 1000000000));
    str(frame);
  }
  std::string take() { return std::move(out_); }

 private:
  bool ros1_;
  std::string out_;
};

inline std::string odometry(Ser s, std::int64_t stamp, double x, double y, double yaw, double vx = 0, double wz = 0) {
  Writer w(s);
  w.header(stamp, "odom");
  w.str("base_link");
  w.f64(x); w.f64(y); w.f64(0.0);
  w.f64(0.0); w.f64(0.0); w.f64(std::sin(yaw / 2)); w.f64(std::cos(yaw / 2));
  for (int i = 0; i < 36; ++i) w.f64(i == 0 ? 0.01 : 0.0);
  w.f64(vx); w.f64(0); w.f64(0); w.f64(0); w.f64(0); w.f64(wz);
  for (int i = 0; i < 36; ++i) w.f64(0.0);
  return w.take();
}
inline std::string twist(Ser s, double v, double w_) {
  Writer w(s);
  w.f64(v); w.f64(0); w.f64(0); w.f64(0); w.f64(0); w.f64(w_);
  return w.take();
}
inline std::string twist_stamped(Ser s, std::int64_t stamp, double v, double w_) {
  Writer w(s);
  w.header(stamp, "base_link");
  w.f64(v); w.f64(0); w.f64(0); w.f64(0); w.f64(0); w.f64(w_);
  return w.take();
}
/// bgr: an 8-bit 3-channel image; written as `encoding` (rgb8, bgr8, rgba8, bgra8 or mono8).
inline std::string image(Ser s, std::int64_t stamp, const cv::Mat& bgr, const std::string& encoding) {
  cv::Mat px;
  if (encoding == "rgb8") cv::cvtColor(bgr, px, cv::COLOR_BGR2RGB);
  else if (encoding == "rgba8") cv::cvtColor(bgr, px, cv::COLOR_BGR2RGBA);
  else if (encoding == "bgra8") cv::cvtColor(bgr, px, cv::COLOR_BGR2BGRA);
  else if (encoding == "mono8") cv::cvtColor(bgr, px, cv::COLOR_BGR2GRAY);
  else px = bgr.clone();
  Writer w(s);
  w.header(stamp, "camera");
  w.u32(static_cast<std::uint32_t>(px.rows));
  w.u32(static_cast<std::uint32_t>(px.cols));
  w.str(encoding);
  w.u8(0);
  const std::size_t step = px.cols * px.elemSize();
  w.u32(static_cast<std::uint32_t>(step));
  std::string data;
  for (int r = 0; r < px.rows; ++r) data.append(px.ptr<char>(r), step);
  w.bytes(data);
  return w.take();
}
inline std::string compressed_image(Ser s, std::int64_t stamp, const std::string& format, const std::string& bytes) {
  Writer w(s);
  w.header(stamp, "camera");
  w.str(format);
  w.bytes(bytes);
  return w.take();
}

struct Msg {
  std::string topic;
  std::int64_t log_ns;
  std::string data;
};
struct TopicDef {
  std::string name, type;  ///< ROS 2 type spelling ("nav_msgs/msg/Odometry"); ROS 1 writers drop "/msg"
};
inline std::string ros1_type(const std::string& t) {
  const auto p = t.find("/msg/");
  return p == std::string::npos ? t : t.substr(0, p) + "/" + t.substr(p + 5);
}

/// A run log as bag messages: odometry (nav_msgs/Odometry on /odom), commands (TwistStamped or
/// Twist on /cmd_vel), images (Image in `image_encoding`, or CompressedImage with the file's own
/// PNG bytes when image_encoding is "png") on /camera. Stamps: base_ns + t; log time = stamp + 2 ms.
struct RunAsBag {
  std::vector<TopicDef> topics;
  std::vector<Msg> messages;  ///< sorted by log time
};
inline RunAsBag run_to_bag(const RunLog& log, Ser s, std::int64_t base_ns, bool stamped_commands = true,
                           const std::string& image_encoding = "rgb8") {
  RunAsBag b;
  b.topics = {{"/odom", "nav_msgs/msg/Odometry"},
              {"/cmd_vel", stamped_commands ? "geometry_msgs/msg/TwistStamped" : "geometry_msgs/msg/Twist"},
              {"/camera", image_encoding == "png" ? "sensor_msgs/msg/CompressedImage" : "sensor_msgs/msg/Image"},
              {"/diagnostics", "std_msgs/msg/String"}};
  auto ns = [&](double t) { return base_ns + static_cast<std::int64_t>(std::llround(t * 1e9)); };
  const std::int64_t latency = 2000000;
  for (std::size_t i = 0; i < log.odometry.size(); ++i) {
    const auto st = ns(log.odometry.t[i]);
    b.messages.push_back({"/odom", st + latency, odometry(s, st, log.odometry.x[i], log.odometry.y[i], log.odometry.yaw[i])});
  }
  for (std::size_t i = 0; i < log.commands.size(); ++i) {
    const auto st = ns(log.commands.t[i]);
    // Twist has no header: the importer uses the log time, so log it at the stamp.
    b.messages.push_back({"/cmd_vel", stamped_commands ? st + latency : st,
                          stamped_commands ? twist_stamped(s, st, log.commands.v[i], log.commands.omega[i])
                                           : twist(s, log.commands.v[i], log.commands.omega[i])});
  }
  for (std::size_t i = 0; i < log.images.size(); ++i) {
    const auto st = ns(log.images.t[i]);
    const auto path = log.dir / log.images.file[i];
    if (image_encoding == "png") {
      std::ifstream in(path, std::ios::binary);
      std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      b.messages.push_back({"/camera", st + latency, compressed_image(s, st, "png", bytes)});
    } else {
      b.messages.push_back({"/camera", st + latency, image(s, st, cv::imread(path.string(), cv::IMREAD_COLOR), image_encoding)});
    }
  }
  // A topic the importer must skip.
  Writer w(s);
  w.str("all good");
  b.messages.push_back({"/diagnostics", base_ns + 500000000, w.take()});
  std::stable_sort(b.messages.begin(), b.messages.end(), [](const Msg& a, const Msg& c) { return a.log_ns < c.log_ns; });
  return b;
}

// ---- compression ----
inline std::string zstd_compress(const std::string& in) {
  std::string out(ZSTD_compressBound(in.size()), '\0');
  out.resize(ZSTD_compress(out.data(), out.size(), in.data(), in.size(), 3));
  return out;
}
inline std::string lz4_compress(const std::string& in) {
  std::string out(LZ4F_compressFrameBound(in.size(), nullptr), '\0');
  out.resize(LZ4F_compressFrame(out.data(), out.size(), in.data(), in.size(), nullptr));
  return out;
}
inline std::string bz2_compress(const std::string& in) {
  unsigned int n = static_cast<unsigned int>(in.size() + in.size() / 100 + 700);
  std::string out(n, '\0');
  if (BZ2_bzBuffToBuffCompress(out.data(), &n, const_cast<char*>(in.data()), static_cast<unsigned int>(in.size()), 9, 0, 0) != BZ_OK)
    throw std::runtime_error("bz2 compression failed");
  out.resize(n);
  return out;
}
inline std::uint32_t crc32_ref(const std::string& d) {  // bitwise, the plain definition
  std::uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : d) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0xEDB88320u : c >> 1;
  }
  return ~c;
}

// ---- rosbag2 sqlite3 ----
struct SqliteOptions {
  int schema = 4;           ///< 3 (Humble) or 4 (Iron+)
  int split_every = 0;      ///< messages per .db3 file; 0 = one file
  bool zstd_messages = false;
};
inline void sql(sqlite3* db, const std::string& s) {
  char* err = nullptr;
  if (sqlite3_exec(db, s.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::string e = err ? err : "?";
    sqlite3_free(err);
    throw std::runtime_error("sqlite: " + e + " in " + s);
  }
}
inline void write_rosbag2_sqlite(const std::filesystem::path& dir, const std::vector<TopicDef>& topics,
                                 const std::vector<Msg>& msgs, const SqliteOptions& o = {}) {
  std::filesystem::create_directories(dir);
  std::vector<std::string> files;
  std::size_t i = 0;
  int n = 0;
  do {
    const std::string name = dir.filename().string() + "_" + std::to_string(n++) + ".db3";
    files.push_back(name);
    sqlite3* db = nullptr;
    std::filesystem::remove(dir / name);
    sqlite3_open((dir / name).string().c_str(), &db);
    sql(db, "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);");
    sql(db, "INSERT INTO schema VALUES(" + std::to_string(o.schema) + ", '" + (o.schema >= 4 ? "iron" : "humble") + "');");
    sql(db, "CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);");
    sql(db, std::string("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
                        "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL") +
                (o.schema >= 4 ? ", type_description_hash TEXT NOT NULL" : "") + ");");
    sql(db, "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL, data BLOB NOT NULL);");
    for (std::size_t t = 0; t < topics.size(); ++t)
      sql(db, "INSERT INTO topics VALUES(" + std::to_string(t + 1) + ", '" + topics[t].name + "', '" + topics[t].type +
                  "', 'cdr', ''" + (o.schema >= 4 ? ", ''" : "") + ");");
    sqlite3_stmt* st = nullptr;
    sqlite3_prepare_v2(db, "INSERT INTO messages(topic_id, timestamp, data) VALUES(?, ?, ?)", -1, &st, nullptr);
    sql(db, "BEGIN");
    const std::size_t end = o.split_every > 0 ? std::min(msgs.size(), i + o.split_every) : msgs.size();
    for (; i < end; ++i) {
      std::size_t tid = 0;
      for (std::size_t t = 0; t < topics.size(); ++t) if (topics[t].name == msgs[i].topic) tid = t + 1;
      const std::string data = o.zstd_messages ? zstd_compress(msgs[i].data) : msgs[i].data;
      sqlite3_bind_int64(st, 1, static_cast<sqlite3_int64>(tid));
      sqlite3_bind_int64(st, 2, msgs[i].log_ns);
      sqlite3_bind_blob(st, 3, data.data(), static_cast<int>(data.size()), SQLITE_TRANSIENT);
      sqlite3_step(st);
      sqlite3_reset(st);
    }
    sql(db, "COMMIT");
    sqlite3_finalize(st);
    sqlite3_close(db);
  } while (i < msgs.size());
  std::ofstream meta(dir / "metadata.yaml");
  meta << "rosbag2_bagfile_information:\n  version: " << (o.schema >= 4 ? 8 : 5) << "\n  storage_identifier: sqlite3\n"
       << "  compression_format: '" << (o.zstd_messages ? "zstd" : "") << "'\n  compression_mode: '"
       << (o.zstd_messages ? "MESSAGE" : "") << "'\n  relative_file_paths:\n";
  for (const auto& f : files) meta << "  - " << f << "\n";
  meta << "  message_count: " << msgs.size() << "\n";
}

// ---- MCAP ----
struct McapOptions {
  std::string compression;       ///< "", "zstd" or "lz4"
  std::size_t chunk_bytes = 1 << 16;  ///< start a new chunk past this many uncompressed bytes
  bool crc = true;               ///< write chunk CRCs
  bool data_crc = true;          ///< write the data-section CRC (DataEnd)
  bool summary = true;           ///< repeat schemas and channels after DataEnd
  bool channels_in_chunks = true;  ///< schemas/channels inside the first chunk that uses them (else before the chunks)
};
class McapOut {
 public:
  static void append_le(std::string& s, std::uint64_t v, int n) { for (int i = 0; i < n; ++i) s.push_back(static_cast<char>(v >> (8 * i))); }
  static void str(std::string& s, const std::string& v) { append_le(s, v.size(), 4); s += v; }
  static std::string record(std::uint8_t op, const std::string& body) {
    std::string r(1, static_cast<char>(op));
    append_le(r, body.size(), 8);
    return r + body;
  }
};
inline void write_mcap(const std::filesystem::path& path, const std::vector<TopicDef>& topics, const std::vector<Msg>& msgs,
                       const McapOptions& o = {}, Ser s = Ser::kCdr) {
  using M = McapOut;
  std::string file("\x89MCAP0\r\n", 8);
  std::string h;
  M::str(h, s == Ser::kCdr ? "ros2" : "ros1");
  M::str(h, "mepnav-test-writer");
  file += M::record(0x01, h);
  std::vector<std::string> defs(topics.size());
  for (std::size_t t = 0; t < topics.size(); ++t) {
    std::string sc;
    M::append_le(sc, t + 1, 2);
    M::str(sc, s == Ser::kCdr ? topics[t].type : ros1_type(topics[t].type));
    M::str(sc, s == Ser::kCdr ? "ros2msg" : "ros1msg");
    M::str(sc, "# definition omitted");
    std::string ch;
    M::append_le(ch, t + 1, 2);
    M::append_le(ch, t + 1, 2);
    M::str(ch, topics[t].name);
    M::str(ch, s == Ser::kCdr ? "cdr" : "ros1");
    M::append_le(ch, 0, 4);  // empty metadata map
    defs[t] = M::record(0x03, sc) + M::record(0x04, ch);
  }
  if (!o.channels_in_chunks) for (const auto& d : defs) file += d;
  std::vector<bool> defined(topics.size(), !o.channels_in_chunks);
  std::string records;
  std::int64_t start = 0, end = 0;
  auto flush = [&] {
    if (records.empty()) return;
    std::string c;
    M::append_le(c, static_cast<std::uint64_t>(start), 8);
    M::append_le(c, static_cast<std::uint64_t>(end), 8);
    M::append_le(c, records.size(), 8);
    M::append_le(c, o.crc ? crc32_ref(records) : 0, 4);
    M::str(c, o.compression);
    const std::string body = o.compression == "zstd" ? zstd_compress(records) : o.compression == "lz4" ? lz4_compress(records) : records;
    M::append_le(c, body.size(), 8);
    c += body;
    file += M::record(0x06, c);
    records.clear();
  };
  std::uint32_t seq = 0;
  for (const auto& m : msgs) {
    std::size_t t = 0;
    while (topics[t].name != m.topic) ++t;
    if (records.empty()) start = end = m.log_ns;
    if (!defined[t]) { records += defs[t]; defined[t] = true; }
    std::string r;
    M::append_le(r, t + 1, 2);
    M::append_le(r, seq++, 4);
    M::append_le(r, static_cast<std::uint64_t>(m.log_ns), 8);
    M::append_le(r, static_cast<std::uint64_t>(m.log_ns), 8);
    r += m.data;
    records += M::record(0x05, r);
    start = std::min(start, m.log_ns);
    end = std::max(end, m.log_ns);
    if (records.size() >= o.chunk_bytes) flush();
  }
  flush();
  std::string de;
  M::append_le(de, o.data_crc ? crc32_ref(file) : 0, 4);
  file += M::record(0x0F, de);
  const std::uint64_t summary_start = o.summary ? file.size() : 0;
  if (o.summary) for (const auto& d : defs) file += d;
  std::string f;
  M::append_le(f, summary_start, 8);
  M::append_le(f, 0, 8);
  M::append_le(f, 0, 4);
  file += M::record(0x02, f);
  file += std::string("\x89MCAP0\r\n", 8);
  std::ofstream(path, std::ios::binary) << file;
}

// ---- ROS 1 bag 2.0 ----
struct Ros1Options {
  std::string compression = "none";  ///< none, bz2 or lz4
  std::size_t chunk_bytes = 1 << 16;
  bool index = true;  ///< write connection and chunk info records after the chunks (a closed bag)
};
class Ros1Out {
 public:
  static void le(std::string& s, std::uint64_t v, int n) { for (int i = 0; i < n; ++i) s.push_back(static_cast<char>(v >> (8 * i))); }
  static std::string field(const std::string& name, const std::string& value) {
    std::string f;
    le(f, name.size() + 1 + value.size(), 4);
    return f + name + "=" + value;
  }
  static std::string u(std::uint64_t v, int n) { std::string s; le(s, v, n); return s; }
  static std::string time(std::int64_t ns) { return u(static_cast<std::uint64_t>(ns / 1000000000), 4) + u(static_cast<std::uint64_t>(ns % 1000000000), 4); }
  static std::string record(const std::string& header, const std::string& data) {
    std::string r;
    le(r, header.size(), 4);
    r += header;
    le(r, data.size(), 4);
    return r + data;
  }
};
inline void write_ros1(const std::filesystem::path& path, const std::vector<TopicDef>& topics, const std::vector<Msg>& msgs,
                       const Ros1Options& o = {}) {
  using R = Ros1Out;
  std::string file = "#ROSBAG V2.0\n";
  const std::size_t header_pos = file.size();
  auto bag_header = [&](std::uint64_t index_pos, std::uint32_t conns, std::uint32_t chunks) {
    const std::string h = R::field("op", "\x03") + R::field("index_pos", R::u(index_pos, 8)) +
                          R::field("conn_count", R::u(conns, 4)) + R::field("chunk_count", R::u(chunks, 4));
    return R::record(h, std::string(4096 - h.size() - 8, ' '));
  };
  file += bag_header(0, 0, 0);
  std::vector<std::string> conn(topics.size());
  for (std::size_t t = 0; t < topics.size(); ++t) {
    const std::string data = R::field("topic", topics[t].name) + R::field("type", ros1_type(topics[t].type)) +
                             R::field("md5sum", "*") + R::field("message_definition", "# omitted");
    conn[t] = R::record(R::field("op", "\x07") + R::field("conn", R::u(t, 4)) + R::field("topic", topics[t].name), data);
  }
  std::vector<bool> written(topics.size(), false);
  std::string records, infos;
  std::int64_t start = 0, end = 0;
  std::uint32_t chunks = 0;
  std::map<std::size_t, std::uint32_t> counts;
  auto flush = [&] {
    if (records.empty()) return;
    const std::uint64_t pos = file.size();
    const std::string body = o.compression == "bz2" ? bz2_compress(records) : o.compression == "lz4" ? lz4_compress(records) : records;
    file += R::record(R::field("op", "\x05") + R::field("compression", o.compression) + R::field("size", R::u(records.size(), 4)), body);
    std::string counts_data;
    for (auto [c, n] : counts) counts_data += R::u(c, 4) + R::u(n, 4);
    infos += R::record(R::field("op", "\x06") + R::field("ver", R::u(1, 4)) + R::field("chunk_pos", R::u(pos, 8)) +
                           R::field("start_time", R::time(start)) + R::field("end_time", R::time(end)) +
                           R::field("count", R::u(counts.size(), 4)),
                       counts_data);
    records.clear();
    counts.clear();
    ++chunks;
  };
  for (const auto& m : msgs) {
    std::size_t t = 0;
    while (topics[t].name != m.topic) ++t;
    if (records.empty()) start = end = m.log_ns;
    if (!written[t]) { records += conn[t]; written[t] = true; }
    records += R::record(R::field("op", "\x02") + R::field("conn", R::u(t, 4)) + R::field("time", R::time(m.log_ns)), m.data);
    ++counts[t];
    start = std::min(start, m.log_ns);
    end = std::max(end, m.log_ns);
    if (records.size() >= o.chunk_bytes) flush();
  }
  flush();
  if (o.index) {
    const std::uint64_t index_pos = file.size();
    for (std::size_t t = 0; t < topics.size(); ++t) if (written[t]) file += conn[t];
    file += infos;
    std::uint32_t n = 0;
    for (bool w : written) n += w;
    file.replace(header_pos, 4096, bag_header(index_pos, n, chunks));
  }
  std::ofstream(path, std::ios::binary) << file;
}

}  // namespace mepnav::test::bagw
