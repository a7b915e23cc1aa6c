#include "mepnav/bag/messages.hpp"

#include <cmath>
#include <cstring>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mepnav/error.hpp"

namespace mepnav::bag {
namespace {

/// Reads one payload field by field. CDR: alignment to the field's size counted from byte 4 (after
/// the encapsulation header), byte order from the header. ROS 1: no alignment, little-endian.
class PayloadReader {
 public:
  PayloadReader(std::string_view data, Encoding encoding, const char* type)
      : data_(data), ros1_(encoding == Encoding::kRos1), type_(type) {
    if (!ros1_) {
      if (data_.size() < 4) short_payload("the CDR encapsulation header", 4);
      const auto kind = static_cast<unsigned char>(data_[1]);
      if (data_[0] != 0 || kind > 1)
        throw Error(std::string(type_) + ": unsupported CDR encapsulation 0x" + hex(data_[0]) + hex(data_[1]) +
                    " (expected 0x0000 CDR_BE or 0x0001 CDR_LE)");
      big_endian_ = kind == 0;
      pos_ = 4;
    }
  }

  template <class T> T number(const char* field) {
    align(sizeof(T));
    need(sizeof(T), field);
    unsigned char b[sizeof(T)];
    std::memcpy(b, data_.data() + pos_, sizeof(T));
    if (big_endian_) for (std::size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
    T v;
    std::memcpy(&v, b, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  double f64(const char* f) { return number<double>(f); }
  std::uint32_t u32(const char* f) { return number<std::uint32_t>(f); }
  std::string str(const char* field) {
    const std::uint32_t n = u32(field);
    need(n, field);
    std::size_t len = n;
    if (!ros1_) {
      // CDR counts the terminating NUL; tolerate writers that omit it on empty strings.
      if (len > 0 && data_[pos_ + len - 1] == '\0') --len;
    }
    std::string s(data_.data() + pos_, len);
    pos_ += n;
    return s;
  }
  /// uint32 count + that many bytes (sequence<uint8>).
  std::string_view bytes(const char* field) {
    const std::uint32_t n = u32(field);
    need(n, field);
    std::string_view v = data_.substr(pos_, n);
    pos_ += n;
    return v;
  }
  Header header() {
    Header h;
    if (ros1_) {
      u32("header.seq");
      const std::uint32_t sec = u32("header.stamp.sec");
      const std::uint32_t nsec = u32("header.stamp.nsec");
      h.stamp_ns = static_cast<std::int64_t>(sec) * 1000000000 + nsec;
    } else {
      const std::int32_t sec = number<std::int32_t>("header.stamp.sec");
      const std::uint32_t nsec = u32("header.stamp.nanosec");
      h.stamp_ns = static_cast<std::int64_t>(sec) * 1000000000 + nsec;
    }
    h.frame_id = str("header.frame_id");
    return h;
  }
  Vector3 vector3(const char* field) {
    Vector3 v;
    v.x = f64(field); v.y = f64(field); v.z = f64(field);
    return v;
  }
  Pose pose(const char* field) {
    Pose p;
    p.position = vector3(field);
    p.orientation.x = f64(field); p.orientation.y = f64(field);
    p.orientation.z = f64(field); p.orientation.w = f64(field);
    return p;
  }
  Twist twist(const char* field) {
    Twist t;
    t.linear = vector3(field);
    t.angular = vector3(field);
    return t;
  }
  std::array<double, 36> covariance(const char* field) {
    std::array<double, 36> c{};
    for (double& v : c) v = f64(field);
    return c;
  }
  std::uint8_t u8(const char* field) {
    need(1, field);
    return static_cast<std::uint8_t>(data_[pos_++]);
  }

 private:
  static std::string hex(char c) {
    static const char* d = "0123456789abcdef";
    const auto u = static_cast<unsigned char>(c);
    return {d[u >> 4], d[u & 15]};
  }
  void align(std::size_t n) {
    if (ros1_) return;
    const std::size_t rel = pos_ - 4;
    pos_ = 4 + (rel + n - 1) / n * n;
  }
  void need(std::size_t n, const char* field) {
    if (pos_ > data_.size() || n > data_.size() - pos_) short_payload(field, pos_ + n);
  }
  [[noreturn]] void short_payload(const char* field, std::size_t needed) const {
    throw Error(std::string(type_) + " payload is " + std::to_string(data_.size()) +
                " bytes, shorter than its fields: '" + field + "' needs bytes up to " + std::to_string(needed));
  }

  std::string_view data_;
  bool ros1_ = false;
  bool big_endian_ = false;
  std::size_t pos_ = 0;
  const char* type_;
};

}  // namespace

Twist decode_twist(std::string_view payload, Encoding encoding) {
  PayloadReader r(payload, encoding, "geometry_msgs/Twist");
  return r.twist("twist");
}

TwistStamped decode_twist_stamped(std::string_view payload, Encoding encoding) {
  PayloadReader r(payload, encoding, "geometry_msgs/TwistStamped");
  TwistStamped m;
  m.header = r.header();
  m.twist = r.twist("twist");
  return m;
}

TwistWithCovarianceStamped decode_twist_with_covariance_stamped(std::string_view payload, Encoding encoding) {
  PayloadReader r(payload, encoding, "geometry_msgs/TwistWithCovarianceStamped");
  TwistWithCovarianceStamped m;
  m.header = r.header();
  m.twist = r.twist("twist.twist");
  m.covariance = r.covariance("twist.covariance");
  return m;
}

PoseStamped decode_pose_stamped(std::string_view payload, Encoding encoding) {
  PayloadReader r(payload, encoding, "geometry_msgs/PoseStamped");
  PoseStamped m;
  m.header = r.header();
  m.pose = r.pose("pose");
  return m;
}

Odometry decode_odometry(std::string_view payload, Encoding encoding) {
  PayloadReader r(payload, encoding, "nav_msgs/Odometry");
  Odometry m;
  m.header = r.header();
  m.child_frame_id = r.str("child_frame_id");
  m.pose = r.pose("pose.pose");
  m.pose_covariance = r.covariance("pose.covariance");
  m.twist = r.twist("twist.twist");
  m.twist_covariance = r.covariance("twist.covariance");
  return m;
}

Image decode_image(std::string_view payload, Encoding encoding) {
  PayloadReader r(payload, encoding, "sensor_msgs/Image");
  Image m;
  m.header = r.header();
  m.height = r.u32("height");
  m.width = r.u32("width");
  m.encoding = r.str("encoding");
  m.is_bigendian = r.u8("is_bigendian");
  m.step = r.u32("step");
  m.data = r.bytes("data");
  return m;
}

CompressedImage decode_compressed_image(std::string_view payload, Encoding encoding) {
  PayloadReader r(payload, encoding, "sensor_msgs/CompressedImage");
  CompressedImage m;
  m.header = r.header();
  m.format = r.str("format");
  m.data = r.bytes("data");
  return m;
}

double planar_yaw(const Quaternion& q) {
  const double n = std::sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
  if (!(n > 1e-9) || !std::isfinite(n))
    throw Error("orientation quaternion (" + std::to_string(q.x) + ", " + std::to_string(q.y) + ", " +
                std::to_string(q.z) + ", " + std::to_string(q.w) + ") has no direction (zero or non-finite norm)");
  const double x = q.x / n, y = q.y / n, z = q.z / n, w = q.w / n;
  return std::atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
}

cv::Mat image_to_mat(const Image& image) {
  int channels = 0, code = -1;
  const std::string& e = image.encoding;
  if (e == "rgb8") { channels = 3; code = cv::COLOR_RGB2BGR; }
  else if (e == "bgr8" || e == "8UC3") { channels = 3; }
  else if (e == "rgba8") { channels = 4; code = cv::COLOR_RGBA2BGR; }
  else if (e == "bgra8") { channels = 4; code = cv::COLOR_BGRA2BGR; }
  else if (e == "mono8" || e == "8UC1") { channels = 1; }
  else
    throw Error("sensor_msgs/Image encoding '" + e +
                "' is not supported (supported: rgb8, bgr8, rgba8, bgra8, mono8, 8UC1, 8UC3)");
  if (image.width == 0 || image.height == 0 || image.width > 65535 || image.height > 65535)
    throw Error("sensor_msgs/Image size " + std::to_string(image.width) + " x " + std::to_string(image.height) +
                " is empty or larger than 65535");
  const std::uint64_t row = std::uint64_t{image.width} * channels;
  if (image.step < row)
    throw Error("sensor_msgs/Image step " + std::to_string(image.step) + " is smaller than width x " +
                std::to_string(channels) + " bytes (" + std::to_string(row) + ")");
  const std::uint64_t needed = std::uint64_t{image.height} * image.step;
  if (image.data.size() < needed)
    throw Error("sensor_msgs/Image data is " + std::to_string(image.data.size()) + " bytes, shorter than height x step = " +
                std::to_string(image.height) + " x " + std::to_string(image.step) + " = " + std::to_string(needed));
  const cv::Mat view(static_cast<int>(image.height), static_cast<int>(image.width), CV_8UC(channels),
                     const_cast<char*>(image.data.data()), image.step);
  cv::Mat out;
  if (code >= 0) cv::cvtColor(view, out, code);
  else out = view.clone();
  return out;
}

cv::Mat compressed_image_to_mat(const CompressedImage& image) {
  if (image.data.empty()) throw Error("sensor_msgs/CompressedImage (format '" + image.format + "') has no data");
  const cv::Mat buf(1, static_cast<int>(image.data.size()), CV_8U, const_cast<char*>(image.data.data()));
  cv::Mat out;
  try {
    out = cv::imdecode(buf, cv::IMREAD_COLOR);
  } catch (const cv::Exception&) {
    out.release();
  }
  if (out.empty())
    throw Error("sensor_msgs/CompressedImage (format '" + image.format + "', " + std::to_string(image.data.size()) +
                " bytes) cannot be decoded: not a complete JPEG or PNG that OpenCV can read");
  return out;
}

}  // namespace mepnav::bag
