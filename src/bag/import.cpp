#include "mepnav/bag/import.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ostream>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mepnav/bag/messages.hpp"
#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/log/run_log.hpp"

namespace mepnav::bag {
namespace {

enum class Kind { kOther, kOdometry, kPoseStamped, kTwist, kTwistStamped, kTwistWithCovarianceStamped, kImage, kCompressedImage };

Kind kind_of(const std::string& type) {
  const std::string t = canonical_type(type);
  if (t == "nav_msgs/Odometry") return Kind::kOdometry;
  if (t == "geometry_msgs/PoseStamped") return Kind::kPoseStamped;
  if (t == "geometry_msgs/Twist") return Kind::kTwist;
  if (t == "geometry_msgs/TwistStamped") return Kind::kTwistStamped;
  if (t == "geometry_msgs/TwistWithCovarianceStamped") return Kind::kTwistWithCovarianceStamped;
  if (t == "sensor_msgs/Image") return Kind::kImage;
  if (t == "sensor_msgs/CompressedImage") return Kind::kCompressedImage;
  return Kind::kOther;
}

std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diag = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}

std::string topic_list(const std::vector<Topic>& topics) {
  std::string out;
  for (const auto& t : topics) out += (out.empty() ? "" : ", ") + t.name + " (" + t.type + ")";
  return out.empty() ? "none" : out;
}

std::string bag_name(const BagReader& r) { return r.files().size() == 1 ? r.files().front() : r.files().front() + " (split bag)"; }

/// The topic's index; the error names the bag's topics and the nearest name.
std::size_t find_topic(const BagReader& reader, const std::string& name, const char* key,
                       const std::vector<Kind>& allowed, const char* allowed_text) {
  const auto& topics = reader.topics();
  for (std::size_t i = 0; i < topics.size(); ++i) {
    if (topics[i].name != name) continue;
    if (std::find(allowed.begin(), allowed.end(), kind_of(topics[i].type)) == allowed.end())
      throw Error({bag_name(reader), 0, 0, std::string("import.") + key},
                  "topic '" + name + "' has type " + topics[i].type + ", which is not supported here (expected " +
                      allowed_text + ")");
    return i;
  }
  std::string hint;
  std::size_t best = SIZE_MAX;
  for (const auto& t : topics) {
    const std::size_t d = edit_distance(t.name, name);
    if (d < best) { best = d; hint = t.name; }
  }
  const std::string suggestion =
      best <= std::max<std::size_t>(2, name.size() / 3) ? " (did you mean '" + hint + "'?)" : "";
  throw Error({bag_name(reader), 0, 0, std::string("import.") + key},
              "topic '" + name + "' is not in the bag" + suggestion + "; the bag's topics: " + topic_list(topics));
}

std::string ns_text(std::int64_t ns) {
  char buf[64];
  const bool neg = ns < 0;
  const std::uint64_t a = neg ? static_cast<std::uint64_t>(-(ns + 1)) + 1 : static_cast<std::uint64_t>(ns);
  std::snprintf(buf, sizeof buf, "%s%llu.%09llu", neg ? "-" : "", static_cast<unsigned long long>(a / 1000000000),
                static_cast<unsigned long long>(a % 1000000000));
  return buf;
}

struct Row {
  std::int64_t t_ns;
  double a, b, c;
  std::string file;
};

/// Sorts by time (stable: log order breaks ties), counts reorders, drops repeated times.
void sort_and_dedup(std::vector<Row>& rows, StreamReport& report, const std::filesystem::path& out_dir) {
  for (std::size_t i = 1; i < rows.size(); ++i)
    if (rows[i].t_ns < rows[i - 1].t_ns) ++report.reordered;
  std::stable_sort(rows.begin(), rows.end(), [](const Row& x, const Row& y) { return x.t_ns < y.t_ns; });
  std::vector<Row> kept;
  kept.reserve(rows.size());
  for (auto& r : rows) {
    if (!kept.empty() && kept.back().t_ns == r.t_ns) {
      ++report.duplicate_times;
      if (!r.file.empty()) std::filesystem::remove(out_dir / r.file);
      continue;
    }
    kept.push_back(std::move(r));
  }
  rows = std::move(kept);
  report.rows = rows.size();
}

void emit_stream(YAML::Emitter& y, const char* name, const StreamReport& s) {
  y << YAML::Key << name << YAML::Value << YAML::BeginMap;
  y << YAML::Key << "topic" << YAML::Value << s.topic << YAML::Key << "type" << YAML::Value << s.type;
  y << YAML::Key << "time" << YAML::Value << s.time_source;
  y << YAML::Key << "messages" << YAML::Value << s.messages << YAML::Key << "rows" << YAML::Value << s.rows;
  y << YAML::Key << "dropped" << YAML::Value << YAML::Flow << YAML::BeginMap;
  y << YAML::Key << "outside_window" << YAML::Value << s.outside_window;
  y << YAML::Key << "skipped_by_rate" << YAML::Value << s.skipped_by_rate;
  y << YAML::Key << "bad_images" << YAML::Value << s.bad_images;
  y << YAML::Key << "duplicate_times" << YAML::Value << s.duplicate_times << YAML::EndMap;
  y << YAML::Key << "reordered" << YAML::Value << s.reordered;
  y << YAML::EndMap;
}

}  // namespace

BagSummary summarize_bag(const std::filesystem::path& path) {
  auto reader = open_bag(path);
  BagSummary s;
  s.format = reader->format();
  s.files = reader->files();
  Message m;
  std::vector<TopicSummary> per;
  while (reader->next(m)) {
    if (per.size() < reader->topics().size()) per.resize(reader->topics().size());
    auto& t = per[m.topic];
    if (t.messages == 0) t.first_ns = m.log_time_ns;
    t.last_ns = std::max(t.last_ns, m.log_time_ns);
    ++t.messages;
    t.bytes += m.data.size();
    if (s.messages == 0) s.start_ns = s.end_ns = m.log_time_ns;
    s.start_ns = std::min(s.start_ns, m.log_time_ns);
    s.end_ns = std::max(s.end_ns, m.log_time_ns);
    ++s.messages;
    s.bytes += m.data.size();
  }
  per.resize(reader->topics().size());
  for (std::size_t i = 0; i < per.size(); ++i) per[i].topic = reader->topics()[i];
  s.topics = std::move(per);
  return s;
}

void print_summary(const BagSummary& s, std::ostream& out) {
  char buf[512];
  out << "Files:      ";
  for (std::size_t i = 0; i < s.files.size(); ++i) out << (i ? "\n            " : "") << s.files[i];
  out << "\nFormat:     " << to_string(s.format) << "\n";
  std::snprintf(buf, sizeof buf, "Duration:   %.3f s\n", (s.end_ns - s.start_ns) * 1e-9);
  out << buf << "Start:      " << ns_text(s.start_ns) << " s (log time)\nEnd:        " << ns_text(s.end_ns)
      << " s (log time)\nMessages:   " << s.messages << " (" << s.bytes << " bytes of message data)\nTopics:\n";
  std::size_t width = 0;
  for (const auto& t : s.topics) width = std::max(width, t.topic.name.size());
  for (const auto& t : s.topics) {
    const double span = (t.last_ns - t.first_ns) * 1e-9;
    char rate[32] = "-";
    if (t.messages > 1 && span > 0) std::snprintf(rate, sizeof rate, "%.2f Hz", (t.messages - 1) / span);
    std::snprintf(buf, sizeof buf, "  %-*s  %-45s  %8llu msgs  %10s  %s\n", static_cast<int>(width),
                  t.topic.name.c_str(), t.topic.type.c_str(), static_cast<unsigned long long>(t.messages), rate,
                  t.topic.encoding_name.c_str());
    out << buf;
  }
}

ImportReport import_bag(const std::filesystem::path& bag, const ImportOptions& options,
                        const std::filesystem::path& out_dir, std::ostream* progress) {
  {
    const auto problems = check(options);
    if (!problems.empty()) throw Error({"", 0, 0, problems.front().first}, problems.front().second);
  }
  auto reader = open_bag(bag);
  const auto& topics = reader->topics();
  const std::size_t odom = find_topic(*reader, options.odometry_topic, "odometry_topic",
                                      {Kind::kOdometry, Kind::kPoseStamped}, "nav_msgs/Odometry or geometry_msgs/PoseStamped");
  const std::size_t cmd = find_topic(*reader, options.command_topic, "command_topic",
                                     {Kind::kTwist, Kind::kTwistStamped, Kind::kTwistWithCovarianceStamped},
                                     "geometry_msgs/Twist, TwistStamped or TwistWithCovarianceStamped");
  std::size_t img = SIZE_MAX;
  if (!options.image_topic.empty()) {
    img = find_topic(*reader, options.image_topic, "image_topic", {Kind::kImage, Kind::kCompressedImage},
                     "sensor_msgs/Image or sensor_msgs/CompressedImage");
  } else {
    std::vector<Topic> images;
    for (std::size_t i = 0; i < topics.size(); ++i) {
      const Kind k = kind_of(topics[i].type);
      if (k == Kind::kImage || k == Kind::kCompressedImage) {
        img = i;
        images.push_back(topics[i]);
      }
    }
    if (images.size() != 1)
      throw Error({bag_name(*reader), 0, 0, "import.image_topic"},
                  (images.empty() ? std::string("the bag has no sensor_msgs/Image or CompressedImage topic")
                                  : "the bag has " + std::to_string(images.size()) + " image topics (" +
                                        topic_list(images) + "); choose one with import.image_topic") +
                      (images.empty() ? "; the bag's topics: " + topic_list(topics) : ""));
  }

  ImportReport report;
  const Kind odom_kind = kind_of(topics[odom].type), cmd_kind = kind_of(topics[cmd].type),
             img_kind = kind_of(topics[img].type);
  auto source_text = [](TimeSource s, bool has_header, const std::string& type) {
    if (s == TimeSource::kLog) return std::string("log");
    return has_header ? std::string("header") : "log (" + type + " has no header)";
  };
  const bool cmd_header = cmd_kind != Kind::kTwist;
  report.odometry.topic = topics[odom].name; report.odometry.type = topics[odom].type;
  report.commands.topic = topics[cmd].name; report.commands.type = topics[cmd].type;
  report.images.topic = topics[img].name; report.images.type = topics[img].type;
  report.odometry.time_source = source_text(options.odometry_time, true, topics[odom].type);
  report.commands.time_source = source_text(options.command_time, cmd_header, topics[cmd].type);
  report.images.time_source = source_text(options.image_time, true, topics[img].type);

  std::vector<Row> odom_rows, cmd_rows, img_rows;
  std::filesystem::create_directories(out_dir / "images");
  Message m;
  bool first = true;
  std::int64_t first_log = 0;
  std::int64_t last_image_ns = 0;
  bool have_image = false;
  const auto t0 = std::chrono::steady_clock::now();
  auto last_progress = t0;
  std::size_t image_counter = 0;

  // The time of one message: its header stamp (checked against the log time) or its log time.
  auto stamp_of = [&](const Message& msg, const Header* header, TimeSource source, const char* key) -> std::int64_t {
    if (source == TimeSource::kLog || header == nullptr) return msg.log_time_ns;
    if (header->stamp_ns == 0)
      throw Error(describe(*reader, msg) + ": header stamp is 0 (never set by the sender); set import." + key +
                  ": log to use the log time");
    const double offset = std::fabs(static_cast<double>(header->stamp_ns - msg.log_time_ns)) * 1e-9;
    if (options.max_clock_offset > 0 && offset > options.max_clock_offset) {
      char buf[96], limit[32];
      std::snprintf(buf, sizeof buf, "%.3f s", offset);
      std::snprintf(limit, sizeof limit, "%g s", options.max_clock_offset);
      throw Error(describe(*reader, msg) + ": header stamp " + ns_text(header->stamp_ns) + " s is " + buf +
                  " from the log time " + ns_text(msg.log_time_ns) + " s, more than import.max_clock_offset (" +
                  limit + "): the sender's and the recorder's clocks " +
                  "disagree and the streams would not share one clock; set import." + key +
                  ": log, or raise import.max_clock_offset");
    }
    return header->stamp_ns;
  };

  while (reader->next(m)) {
    ++report.messages_read;
    report.bytes_read += m.data.size();
    if (first) {
      first = false;
      first_log = m.log_time_ns;
      // Whole seconds: t keeps full nanosecond precision in a double over any run length.
      report.origin_ns = (first_log >= 0 ? first_log : first_log - 999999999) / 1000000000 * 1000000000;
    }
    if (progress) {
      const auto now = std::chrono::steady_clock::now();
      if (now - last_progress > std::chrono::seconds(2)) {
        last_progress = now;
        char buf[160];
        std::snprintf(buf, sizeof buf, "mepnav-import: %llu messages, %.0f%% of the bag, %zu images\n",
                      static_cast<unsigned long long>(report.messages_read), 100.0 * reader->progress(), image_counter);
        *progress << buf << std::flush;
      }
    }
    if (m.topic != odom && m.topic != cmd && m.topic != img) continue;
    StreamReport& stream = m.topic == odom ? report.odometry : m.topic == cmd ? report.commands : report.images;
    ++stream.messages;
    const double since_start = static_cast<double>(m.log_time_ns - first_log) * 1e-9;
    if (since_start < options.start || (options.end > 0 && since_start > options.end)) {
      ++stream.outside_window;
      continue;
    }
    try {
      if (m.topic == odom) {
        if (odom_kind == Kind::kOdometry) {
          const Odometry o = decode_odometry(m.data, topics[odom].encoding);
          odom_rows.push_back({stamp_of(m, &o.header, options.odometry_time, "odometry_time"), o.pose.position.x,
                               o.pose.position.y, planar_yaw(o.pose.orientation), {}});
        } else {
          const PoseStamped p = decode_pose_stamped(m.data, topics[odom].encoding);
          odom_rows.push_back({stamp_of(m, &p.header, options.odometry_time, "odometry_time"), p.pose.position.x,
                               p.pose.position.y, planar_yaw(p.pose.orientation), {}});
        }
      } else if (m.topic == cmd) {
        Twist t;
        std::int64_t when = 0;
        if (cmd_kind == Kind::kTwist) {
          t = decode_twist(m.data, topics[cmd].encoding);
          when = stamp_of(m, nullptr, options.command_time, "command_time");
        } else if (cmd_kind == Kind::kTwistStamped) {
          const TwistStamped s = decode_twist_stamped(m.data, topics[cmd].encoding);
          t = s.twist;
          when = stamp_of(m, &s.header, options.command_time, "command_time");
        } else {
          const TwistWithCovarianceStamped s = decode_twist_with_covariance_stamped(m.data, topics[cmd].encoding);
          t = s.twist;
          when = stamp_of(m, &s.header, options.command_time, "command_time");
        }
        if (!std::isfinite(t.linear.x) || !std::isfinite(t.angular.z))
          throw Error("twist linear.x or angular.z is not finite");
        cmd_rows.push_back({when, t.linear.x, t.angular.z, 0.0, {}});
      } else {
        Header header;
        cv::Mat pixels;
        std::string raw_ext;
        std::string_view raw;
        if (img_kind == Kind::kImage) {
          const Image image = decode_image(m.data, topics[img].encoding);
          header = image.header;
        } else {
          const CompressedImage image = decode_compressed_image(m.data, topics[img].encoding);
          header = image.header;
        }
        const std::int64_t when = stamp_of(m, &header, options.image_time, "image_time");
        if (options.image_rate > 0 && have_image &&
            static_cast<double>(when - last_image_ns) * 1e-9 < 1.0 / options.image_rate - 1e-6) {
          ++stream.skipped_by_rate;
          continue;
        }
        try {
          if (img_kind == Kind::kImage) {
            pixels = image_to_mat(decode_image(m.data, topics[img].encoding));
          } else {
            const CompressedImage image = decode_compressed_image(m.data, topics[img].encoding);
            pixels = compressed_image_to_mat(image);
            raw = image.data;
            raw_ext = raw.size() >= 4 && raw.compare(0, 4, "\x89PNG") == 0 ? ".png" : ".jpg";
          }
        } catch (const Error&) {
          if (!options.skip_bad_images) throw;
          ++stream.bad_images;
          continue;
        }
        char name[32];
        std::snprintf(name, sizeof name, "images/%06zu", image_counter++);
        std::string file = name;
        if (options.image_width > 0) {
          cv::Mat resized;
          cv::resize(pixels, resized, cv::Size(options.image_width, options.image_height), 0, 0, cv::INTER_AREA);
          file += ".png";
          io::write_image_atomically(out_dir / file, resized);
        } else if (!raw.empty()) {
          file += raw_ext;  // the recorded bytes, already verified to decode
          io::write_file_atomically(out_dir / file, std::string(raw), true);
        } else {
          file += ".png";
          io::write_image_atomically(out_dir / file, pixels);
        }
        img_rows.push_back({when, 0, 0, 0, file});
        last_image_ns = when;
        have_image = true;
      }
    } catch (const Error& e) {
      const std::string prefix = describe(*reader, m);
      if (e.message().rfind(prefix, 0) == 0) throw;
      throw Error(prefix + " (" + topics[m.topic].type + "): " + e.message());
    }
  }

  sort_and_dedup(odom_rows, report.odometry, out_dir);
  sort_and_dedup(cmd_rows, report.commands, out_dir);
  sort_and_dedup(img_rows, report.images, out_dir);
  for (const auto* s : {&report.odometry, &report.commands, &report.images}) {
    if (s->rows == 0)
      throw Error({bag_name(*reader)}, "topic '" + s->topic + "' has no messages to import (" +
                                           std::to_string(s->messages) + " in the bag, " +
                                           std::to_string(s->outside_window) + " outside the time window, " +
                                           std::to_string(s->bad_images) + " bad images skipped)");
  }

  RunLog log;
  log.dir = out_dir;
  auto t = [&](std::int64_t ns) { return static_cast<double>(ns - report.origin_ns) * 1e-9; };
  for (const auto& r : odom_rows) log.odometry.push_back(t(r.t_ns), r.a, r.b, r.c);
  for (const auto& r : cmd_rows) log.commands.push_back(t(r.t_ns), r.a, r.b);
  for (const auto& r : img_rows) log.images.push_back(t(r.t_ns), r.file);

  YAML::Emitter y;
  y << YAML::BeginMap;
  y << YAML::Key << "imported_from" << YAML::Value << YAML::BeginMap;
  y << YAML::Key << "bag" << YAML::Value << bag.string();
  y << YAML::Key << "format" << YAML::Value << to_string(reader->format());
  y << YAML::Key << "files" << YAML::Value << reader->files();
  y << YAML::Key << "origin_ns" << YAML::Value << report.origin_ns;
  y << YAML::Key << "time_note" << YAML::Value << "t = (stamp - origin_ns) * 1e-9 s";
  y << YAML::Key << "messages_read" << YAML::Value << report.messages_read;
  y << YAML::EndMap;
  emit_stream(y, "odometry", report.odometry);
  emit_stream(y, "commands", report.commands);
  emit_stream(y, "images", report.images);
  y << YAML::EndMap;
  log.run_yaml = std::string(y.c_str()) + "\n";
  write_run_log(log, out_dir);
  return report;
}

}  // namespace mepnav::bag
