// One streaming interface over the three bag formats a ROS robot records (docs/bags.md):
//   - rosbag2 folders: metadata.yaml + one or more .db3 (sqlite3, schema 1-4) or .mcap files, with
//     optional per-message zstd compression;
//   - MCAP files (ros2 or ros1 profile), read linearly without the summary section;
//   - ROS 1 bag format 2.0 files (chunks uncompressed, bz2 or lz4).
// A reader yields every message in log-time order with its topic, log time and raw serialized
// payload; typed decoding is mepnav/bag/messages.hpp.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace mepnav::bag {

/// How a payload is serialized.
enum class Encoding {
  kCdr,   ///< ROS 2: 4-byte encapsulation header, then CDR with alignment counted from byte 4
  kRos1,  ///< ROS 1: little-endian, no alignment, strings without terminator
};

enum class BagFormat { kRosbag2Sqlite, kMcap, kRos1 };
std::string to_string(BagFormat f);

/// Every allocation sized by file data is checked against this bound first (a corrupt length
/// field gives an error, never a multi-gigabyte allocation): 1 GiB per message, chunk or record.
inline constexpr std::uint64_t kMaxBlobBytes = std::uint64_t{1} << 30;

struct Topic {
  std::string name;      ///< e.g. "/odom"
  std::string type;      ///< as recorded: "nav_msgs/msg/Odometry" (ROS 2) or "nav_msgs/Odometry" (ROS 1)
  Encoding encoding = Encoding::kCdr;
  std::string encoding_name;  ///< as recorded: "cdr", "ros1"
};

/// One message. data and file stay valid until the next call to next().
struct Message {
  std::size_t topic = 0;          ///< index into BagReader::topics()
  std::int64_t log_time_ns = 0;   ///< ns, the recorder's clock (Unix time on a real robot)
  std::string_view data;          ///< the serialized payload (decompressed)
  std::uint64_t index = 0;        ///< 0-based position among this topic's messages, in the order read
  std::string_view file;          ///< the file the message came from (for error messages)
};

class BagReader {
 public:
  virtual ~BagReader() = default;
  /// All topics of the bag, known before the first next().
  virtual const std::vector<Topic>& topics() const = 0;
  /// The next message in log-time order (ties in file order); false at the end. Throws
  /// mepnav::Error naming file, byte offset or row, topic and message index for corrupt data.
  virtual bool next(Message& message) = 0;
  /// Fraction of the bag read so far, in [0, 1] (for progress output).
  virtual double progress() const = 0;
  virtual BagFormat format() const = 0;
  /// The files read, in order (one for a single file, several for a split rosbag2 folder).
  virtual std::vector<std::string> files() const = 0;
};

/// Opens PATH by what it is: a directory with metadata.yaml (rosbag2), or a file recognised by its
/// magic bytes (.mcap, ROS 1 .bag, sqlite3 .db3). Throws mepnav::Error for anything else.
std::unique_ptr<BagReader> open_bag(const std::filesystem::path& path);

/// "nav_msgs/msg/Odometry" and "nav_msgs/Odometry" both become "nav_msgs/Odometry".
std::string canonical_type(const std::string& type);

/// "FILE: topic '/odom' message 3" - the prefix of every error about one message.
std::string describe(const BagReader& reader, const Message& message);

}  // namespace mepnav::bag
