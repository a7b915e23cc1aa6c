// A bag -> a run log (docs/data-format.md) that mepnav-label and mepnav-calibrate read as is.
// Topics, time sources, image rate and size and the time window come from `import:` (ImportOptions,
// docs/bags.md). Everything not imported is counted in ImportReport and written to run.yaml.
#pragma once

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <string>
#include <vector>

#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/config.hpp"

namespace mepnav::bag {

/// Per-topic statistics of a whole bag (what `mepnav-import --list` prints).
struct TopicSummary {
  Topic topic;
  std::uint64_t messages = 0;
  std::uint64_t bytes = 0;
  std::int64_t first_ns = 0, last_ns = 0;  ///< log times
};
struct BagSummary {
  BagFormat format = BagFormat::kMcap;
  std::vector<std::string> files;
  std::vector<TopicSummary> topics;  ///< in the reader's topic order
  std::uint64_t messages = 0, bytes = 0;
  std::int64_t start_ns = 0, end_ns = 0;  ///< first and last log time (0, 0 when empty)
};
/// Reads every message once (no decoding).
BagSummary summarize_bag(const std::filesystem::path& bag);
/// Like `ros2 bag info`: files, duration, start, end, messages; one line per topic with type,
/// message count and mean rate.
void print_summary(const BagSummary& summary, std::ostream& out);

/// What one stream of the import kept and dropped.
struct StreamReport {
  std::string topic, type;
  std::string time_source;          ///< "header" or "log (TYPE has no header)"
  std::uint64_t messages = 0;       ///< messages of the topic in the bag
  std::uint64_t outside_window = 0; ///< before import.start or after import.end
  std::uint64_t skipped_by_rate = 0;  ///< images only: thinned to import.image_rate
  std::uint64_t bad_images = 0;     ///< images only, with import.skip_bad_images
  std::uint64_t duplicate_times = 0;  ///< same time as the previous kept row: first kept
  std::uint64_t reordered = 0;      ///< times not increasing in log order (sorted by time)
  std::uint64_t rows = 0;           ///< rows written
};
struct ImportReport {
  StreamReport odometry, commands, images;
  std::int64_t origin_ns = 0;  ///< run-log time t = (stamp_ns - origin_ns) * 1e-9 (the first log time's whole second)
  std::uint64_t messages_read = 0, bytes_read = 0;
};

/// Imports `bag` (see open_bag) into run directory `out_dir`: odometry.csv, commands.csv,
/// images.csv, images/NNNNNN.{png,jpg}, run.yaml (bag, topics, time sources, counts). Progress lines
/// go to `progress` when not null. Throws mepnav::Error with file, topic and message index for a bad
/// message, a topic that is missing (listing the bag's topics), of the wrong type, or empty.
ImportReport import_bag(const std::filesystem::path& bag, const ImportOptions& options,
                        const std::filesystem::path& out_dir, std::ostream* progress = nullptr);

}  // namespace mepnav::bag
