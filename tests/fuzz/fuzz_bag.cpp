// ROS bags (docs/bags.md): open_bag on the input's bytes (written to a per-process temporary file,
// since the readers take a path; the magic bytes pick MCAP, ROS 1 bag or sqlite3 rosbag2), every
// message read, and each payload given to the typed decoders and image conversions of messages.hpp
// that its topic's type names, with both encodings tried when the type is unknown.
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include <opencv2/core.hpp>

#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/bag/messages.hpp"
#include "mepnav/error.hpp"

namespace {

void decode(const mepnav::bag::Topic& topic, std::string_view payload) {
  using namespace mepnav::bag;
  const std::string type = canonical_type(topic.type);
  try {
    if (type == "nav_msgs/Odometry") (void)planar_yaw(decode_odometry(payload, topic.encoding).pose.orientation);
    else if (type == "geometry_msgs/Twist") (void)decode_twist(payload, topic.encoding);
    else if (type == "geometry_msgs/TwistStamped") (void)decode_twist_stamped(payload, topic.encoding);
    else if (type == "geometry_msgs/TwistWithCovarianceStamped")
      (void)decode_twist_with_covariance_stamped(payload, topic.encoding);
    else if (type == "geometry_msgs/PoseStamped") (void)decode_pose_stamped(payload, topic.encoding);
    else if (type == "sensor_msgs/Image") (void)image_to_mat(decode_image(payload, topic.encoding));
    else if (type == "sensor_msgs/CompressedImage")
      (void)compressed_image_to_mat(decode_compressed_image(payload, topic.encoding));
    else (void)decode_odometry(payload, topic.encoding);
  } catch (const mepnav::Error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("mepnav-fuzz-bag-" + std::to_string(::getpid()) + ".bag");
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    auto reader = mepnav::bag::open_bag(path);
    mepnav::bag::Message message;
    for (int n = 0; n < 10000 && reader->next(message); ++n) {
      if (message.topic >= reader->topics().size()) __builtin_trap();  // an index the reader promised
      decode(reader->topics()[message.topic], message.data);
    }
    (void)reader->progress();
  } catch (const mepnav::Error&) {
  }
  return 0;
}
