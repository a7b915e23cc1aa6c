// Typed decoders for the message types the importer uses (docs/bags.md lists the fields read).
// One decoder per type serves both serializations:
//   CDR (ROS 2): 4-byte encapsulation header (0x00 0x00 big-endian or 0x00 0x01 little-endian, two
//     option bytes), then fields with natural alignment counted from byte 4; strings are a uint32
//     length that counts a terminating NUL; std_msgs/Header is {int32 sec, uint32 nanosec, frame_id}.
//   ROS 1: little-endian, no alignment, strings a uint32 length without terminator; Header is
//     {uint32 seq, uint32 sec, uint32 nsec, frame_id}.
// A payload shorter than its fields throws mepnav::Error naming the field and the byte offsets
// (no location prefix: the caller adds file, topic and message index).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "mepnav/bag/bag_reader.hpp"

namespace cv { class Mat; }

namespace mepnav::bag {

struct Header {
  std::int64_t stamp_ns = 0;  ///< sec * 1e9 + nanosec
  std::string frame_id;
};
struct Vector3 { double x = 0, y = 0, z = 0; };
struct Quaternion { double x = 0, y = 0, z = 0, w = 1; };
struct Pose { Vector3 position; Quaternion orientation; };
/// geometry_msgs/Twist: linear m/s, angular rad/s, in the frame of the message (body frame for cmd_vel).
struct Twist { Vector3 linear; Vector3 angular; };

struct TwistStamped { Header header; Twist twist; };
struct TwistWithCovarianceStamped {
  Header header;
  Twist twist;
  std::array<double, 36> covariance{};  ///< row-major 6 x 6 over (x, y, z, roll, pitch, yaw)
};
struct PoseStamped { Header header; Pose pose; };
struct Odometry {
  Header header;
  std::string child_frame_id;
  Pose pose;                                 ///< pose.pose, in header.frame_id
  std::array<double, 36> pose_covariance{};  ///< row-major 6 x 6
  Twist twist;                               ///< twist.twist, in child_frame_id
  std::array<double, 36> twist_covariance{};
};

/// sensor_msgs/Image. data points into the payload (valid as long as it is).
struct Image {
  Header header;
  std::uint32_t height = 0, width = 0;
  std::string encoding;  ///< "rgb8", "bgr8", ...
  std::uint8_t is_bigendian = 0;
  std::uint32_t step = 0;  ///< bytes per row
  std::string_view data;
};
/// sensor_msgs/CompressedImage. data points into the payload.
struct CompressedImage {
  Header header;
  std::string format;  ///< "jpeg", "png", or image_transport's "bgr8; jpeg compressed bgr8"
  std::string_view data;
};

Twist decode_twist(std::string_view payload, Encoding encoding);
TwistStamped decode_twist_stamped(std::string_view payload, Encoding encoding);
TwistWithCovarianceStamped decode_twist_with_covariance_stamped(std::string_view payload, Encoding encoding);
PoseStamped decode_pose_stamped(std::string_view payload, Encoding encoding);
Odometry decode_odometry(std::string_view payload, Encoding encoding);
Image decode_image(std::string_view payload, Encoding encoding);
CompressedImage decode_compressed_image(std::string_view payload, Encoding encoding);

/// Heading of a 3-D orientation projected onto the ground plane (REP-103, counter-clockwise from x):
/// the direction of the body x axis projected to the x-y plane, atan2(R10, R00) =
/// atan2(2 (w z + x y), 1 - 2 (y^2 + z^2)) for the normalised quaternion. Throws for a zero or
/// non-finite quaternion.
double planar_yaw(const Quaternion& q);

/// The pixels as an 8-bit BGR (or, for mono8, single-channel) cv::Mat that owns its data.
/// Encodings: rgb8, bgr8, rgba8, bgra8 (alpha dropped), mono8 (and their OpenCV aliases 8UC1, 8UC3).
/// Throws for any other encoding (listing these), for data shorter than height x step, for a step
/// smaller than width x bytes per pixel, or for a zero size.
cv::Mat image_to_mat(const Image& image);
/// Decodes a jpeg or png payload with OpenCV (8-bit BGR). Throws when OpenCV cannot decode it.
cv::Mat compressed_image_to_mat(const CompressedImage& image);

}  // namespace mepnav::bag
