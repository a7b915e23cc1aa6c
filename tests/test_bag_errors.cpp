// Bad input: each kind gives one line naming the file and, where the problem is one message, the
// topic and the message's index; never a crash, never a silent drop.
#include <gtest/gtest.h>

#include <fstream>

#include "bag_test_writer.hpp"
#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/bag/import.hpp"
#include "mepnav/error.hpp"
#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav::bag {
namespace {

namespace w = test::bagw;
constexpr std::int64_t kBase = std::int64_t{1700000000} * 1000000000;

w::RunAsBag example(w::Ser s = w::Ser::kCdr) {
  return w::run_to_bag(read_run_log(test::source_dir() / "examples" / "data" / "example_run"), s, kBase);
}

/// Reads the whole bag; returns the error text ("(no error)" if none).
std::string read_error(const std::filesystem::path& bag) {
  try {
    auto r = open_bag(bag);
    Message m;
    while (r->next(m)) {
    }
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}
std::string import_error(const std::filesystem::path& bag, const ImportOptions& o = {}) {
  test::TempDir out;
  try {
    import_bag(bag, o, out / "run");
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}
std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}
void spit(const std::filesystem::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }
bool one_line(const std::string& s) { return s.find('\n') == std::string::npos; }


TEST(BagErrors, TruncatedMcap) {
  test::TempDir dir;
  const auto b = example();
  w::write_mcap(dir / "a.mcap", b.topics, b.messages, {"zstd"});
  const std::string all = slurp(dir / "a.mcap");
  spit(dir / "a.mcap", all.substr(0, all.size() / 2));
  const std::string e = read_error(dir / "a.mcap");
  EXPECT_CONTAINS(e, (dir / "a.mcap").string() + ": truncated: record 0x06 at byte ");
  EXPECT_CONTAINS(e, " bytes, only ");
  EXPECT_TRUE(one_line(e));
  // Cut exactly after a whole record: no footer and no closing magic.
  spit(dir / "b.mcap", all.substr(0, all.size() - 8));
  EXPECT_CONTAINS(read_error(dir / "b.mcap"), "without a Footer record and the closing magic");
}

TEST(BagErrors, TruncatedRos1) {
  test::TempDir dir;
  const auto b = example(w::Ser::kRos1);
  w::write_ros1(dir / "a.bag", b.topics, b.messages, {"bz2"});
  const std::string all = slurp(dir / "a.bag");
  spit(dir / "a.bag", all.substr(0, all.size() / 2));
  const std::string e = read_error(dir / "a.bag");
  EXPECT_CONTAINS(e, (dir / "a.bag").string() + ": truncated: record at byte ");
  EXPECT_TRUE(one_line(e));
}

TEST(BagErrors, BadMagic) {
  test::TempDir dir;
  spit(dir / "x.mcap", "this is not a bag at all, just text\n");
  EXPECT_EQ(read_error(dir / "x.mcap"),
            (dir / "x.mcap").string() + ": bad magic: not an MCAP file, a ROS 1 bag 2.0 or a sqlite3 rosbag2 file");
  spit(dir / "old.bag", "#ROSBAG V1.2\nrest");
  EXPECT_CONTAINS(read_error(dir / "old.bag"), "bad magic: ROS 1 bag version '1.2' is not supported");
  // A rosbag2 folder whose metadata names a file that is not MCAP or sqlite.
  std::filesystem::create_directories(dir / "bag");
  spit(dir / "bag" / "metadata.yaml", "rosbag2_bagfile_information:\n  relative_file_paths: [data.mcap]\n");
  spit(dir / "bag" / "data.mcap", std::string(64, 'x'));
  EXPECT_CONTAINS(read_error(dir / "bag"), (dir / "bag" / "data.mcap").string() + ": bad magic");
}

TEST(BagErrors, McapChunkCrcMismatch) {
  test::TempDir dir;
  const auto b = example();
  w::McapOptions o;
  o.data_crc = false;  // let the chunk's own CRC catch it
  w::write_mcap(dir / "a.mcap", b.topics, b.messages, o);
  std::string all = slurp(dir / "a.mcap");
  all[all.size() / 2] ^= 0x01;  // inside an uncompressed chunk's records
  spit(dir / "a.mcap", all);
  const std::string e = read_error(dir / "a.mcap");
  EXPECT_CONTAINS(e, (dir / "a.mcap").string() + ": chunk at byte ");
  EXPECT_CONTAINS(e, ": CRC mismatch: uncompressed records have CRC ");
  EXPECT_TRUE(one_line(e));
}

TEST(BagErrors, McapDataSectionCrcMismatch) {
  test::TempDir dir;
  const auto b = example();
  w::write_mcap(dir / "a.mcap", b.topics, b.messages, {"zstd"});
  std::string all = slurp(dir / "a.mcap");
  all[40] ^= 0x01;  // inside the first records: the data-section CRC is checked before any message
  spit(dir / "a.mcap", all);
  EXPECT_CONTAINS(read_error(dir / "a.mcap"), "CRC mismatch: data section (bytes 0..");
}

TEST(BagErrors, UnknownCompression) {
  test::TempDir dir;
  const auto b = example();
  w::write_mcap(dir / "a.mcap", b.topics, b.messages, {"brotli"});
  EXPECT_CONTAINS(read_error(dir / "a.mcap"), ": unknown compression 'brotli' (supported: none, zstd, lz4)");
  const auto r = example(w::Ser::kRos1);
  w::write_ros1(dir / "a.bag", r.topics, r.messages, {"gzip"});
  const std::string e = read_error(dir / "a.bag");
  EXPECT_CONTAINS(e, (dir / "a.bag").string() + ": chunk at byte 4109: unknown compression 'gzip' (supported: none, bz2, lz4)");
  // rosbag2 metadata declaring a per-message compression other than zstd.
  w::write_rosbag2_sqlite(dir / "bag", b.topics, b.messages);
  std::string meta = slurp(dir / "bag" / "metadata.yaml");
  meta.replace(meta.find("compression_format: ''"), 22, "compression_format: 'lz77'");
  meta.replace(meta.find("compression_mode: ''"), 20, "compression_mode: 'MESSAGE'");
  spit(dir / "bag" / "metadata.yaml", meta);
  EXPECT_CONTAINS(read_error(dir / "bag"), "metadata.yaml:");
  EXPECT_CONTAINS(read_error(dir / "bag"), "unknown compression 'lz77' (only zstd is supported)");
}

TEST(BagErrors, ChunkSizeBeyondTheAllocationLimit) {
  test::TempDir dir;
  const auto b = example();
  w::McapOptions zstd_no_data_crc;
  zstd_no_data_crc.compression = "zstd";
  zstd_no_data_crc.data_crc = false;
  w::write_mcap(dir / "a.mcap", b.topics, b.messages, zstd_no_data_crc);
  std::string all = slurp(dir / "a.mcap");
  // The first chunk follows the 8-byte magic and the Header record; uncompressed_size is at +9+16.
  const std::size_t header_len = static_cast<unsigned char>(all[9]) + 9;
  const std::size_t chunk = 8 + header_len;
  ASSERT_EQ(all[chunk], '\x06');
  const std::uint64_t huge = std::uint64_t{1} << 40;
  std::memcpy(&all[chunk + 9 + 16], &huge, 8);
  spit(dir / "a.mcap", all);
  EXPECT_CONTAINS(read_error(dir / "a.mcap"), "declared uncompressed size 1099511627776 bytes exceeds the limit of 1073741824 bytes");
}

TEST(BagErrors, MissingAndMisspelledTopicListTheBagsTopics) {
  test::TempDir dir;
  const auto b = example();
  w::write_mcap(dir / "a.mcap", b.topics, b.messages);
  ImportOptions o;
  o.command_topic = "/cmd_vell";
  EXPECT_EQ(import_error(dir / "a.mcap", o),
            (dir / "a.mcap").string() + ": field 'import.command_topic': topic '/cmd_vell' is not in the bag (did you "
            "mean '/cmd_vel'?); the bag's topics: /odom (nav_msgs/msg/Odometry), /cmd_vel (geometry_msgs/msg/TwistStamped), "
            "/camera (sensor_msgs/msg/Image), /diagnostics (std_msgs/msg/String)");
  o.command_topic = "/robot/teleop/commands";
  EXPECT_CONTAINS(import_error(dir / "a.mcap", o), "topic '/robot/teleop/commands' is not in the bag; the bag's topics: /odom");
}

TEST(BagErrors, UnsupportedMessageType) {
  test::TempDir dir;
  const auto b = example();
  w::write_mcap(dir / "a.mcap", b.topics, b.messages);
  ImportOptions o;
  o.odometry_topic = "/diagnostics";
  EXPECT_EQ(import_error(dir / "a.mcap", o),
            (dir / "a.mcap").string() + ": field 'import.odometry_topic': topic '/diagnostics' has type "
            "std_msgs/msg/String, which is not supported here (expected nav_msgs/Odometry or geometry_msgs/PoseStamped)");
}

TEST(BagErrors, CdrPayloadShorterThanItsFields) {
  test::TempDir dir;
  auto b = example();
  std::size_t seen = 0;
  // Cut inside pose.pose.position.x, which the header (12 bytes), frame_id "odom" and child_frame_id
  // "base_link" with CDR padding place at bytes 44..52.
  for (auto& m : b.messages)
    if (m.topic == "/odom" && seen++ == 7) m.data.resize(50);
  w::write_rosbag2_sqlite(dir / "bag", b.topics, b.messages);
  EXPECT_EQ(import_error(dir / "bag"),
            (dir / "bag" / "bag_0.db3").string() + ": topic '/odom' message 7 (nav_msgs/msg/Odometry): nav_msgs/Odometry "
            "payload is 50 bytes, shorter than its fields: 'pose.pose' needs bytes up to 52");
}

TEST(BagErrors, ImageDataShorterThanHeightTimesStep) {
  test::TempDir dir;
  auto b = example();
  std::size_t seen = 0;
  for (auto& m : b.messages) {
    if (m.topic != "/camera" || seen++ != 4) continue;
    w::Writer x(w::Ser::kCdr);
    x.header(kBase, "camera");
    x.u32(24); x.u32(32); x.str("bgr8"); x.u8(0); x.u32(96);
    x.bytes(std::string(1000, '\x7f'));
    m.data = x.take();
  }
  w::write_mcap(dir / "a.mcap", b.topics, b.messages, {"lz4"});
  EXPECT_EQ(import_error(dir / "a.mcap"),
            (dir / "a.mcap").string() + ": topic '/camera' message 4 (sensor_msgs/msg/Image): sensor_msgs/Image data "
            "is 1000 bytes, shorter than height x step = 24 x 96 = 2304");
  // With skip_bad_images the frame is counted, not silently lost.
  test::TempDir out;
  ImportOptions o;
  o.skip_bad_images = true;
  const auto r = import_bag(dir / "a.mcap", o, out / "run");
  EXPECT_EQ(r.images.bad_images, 1u);
  EXPECT_EQ(r.images.rows, r.images.messages - 1);
  EXPECT_CONTAINS(slurp(out / "run" / "run.yaml"), "bad_images: 1");
}

TEST(BagErrors, CorruptSqlite) {
  test::TempDir dir;
  const auto b = example();
  w::write_rosbag2_sqlite(dir / "bag", b.topics, b.messages);
  const auto db = dir / "bag" / "bag_0.db3";
  std::string all = slurp(db);
  for (std::size_t i = 4096; i < all.size() && i < 4096 * 40; ++i) all[i] = static_cast<char>(i * 131);
  spit(db, all);
  const std::string e = read_error(dir / "bag");
  EXPECT_EQ(e.rfind(db.string() + ": ", 0), 0u) << e;
  EXPECT_CONTAINS(e, "(a corrupt or truncated .db3 file?)");
  EXPECT_TRUE(one_line(e));
}

TEST(BagErrors, CorruptPerMessageZstd) {
  test::TempDir dir;
  auto b = example();
  w::SqliteOptions o;
  o.zstd_messages = true;
  w::write_rosbag2_sqlite(dir / "bag", b.topics, b.messages, o);
  // Replace message 3 of /cmd_vel (topic id 2) with bytes that are not a zstd frame.
  ASSERT_EQ(test::run_command("sqlite3 " + (dir / "bag" / "bag_0.db3").string() +
                              " \"UPDATE messages SET data = x'00112233' WHERE id = (SELECT id FROM messages WHERE "
                              "topic_id = 2 ORDER BY timestamp LIMIT 1 OFFSET 3)\""), 0);
  EXPECT_EQ(import_error(dir / "bag"),
            (dir / "bag" / "bag_0.db3").string() + ": topic '/cmd_vel' message 3: per-message zstd (metadata.yaml): not a zstd frame");
}

TEST(BagErrors, RepeatedStampsAreDroppedAndCounted) {
  test::TempDir dir;
  auto b = example();
  // The same odometry message twice (a republisher): the second is dropped and counted.
  for (std::size_t i = 0; i < b.messages.size(); ++i)
    if (b.messages[i].topic == "/odom" && i > 100) {
      b.messages.insert(b.messages.begin() + i + 1, b.messages[i]);
      break;
    }
  w::write_mcap(dir / "a.mcap", b.topics, b.messages);
  const auto r = import_bag(dir / "a.mcap", {}, dir / "run");
  EXPECT_EQ(r.odometry.messages, 601u);
  EXPECT_EQ(r.odometry.duplicate_times, 1u);
  EXPECT_EQ(r.odometry.rows, 600u);
  EXPECT_CONTAINS(slurp(dir / "run" / "run.yaml"), "duplicate_times: 1");
}

}  // namespace
}  // namespace mepnav::bag
