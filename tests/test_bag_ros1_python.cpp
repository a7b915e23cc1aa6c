// A ROS 1 bag written by an independent writer, Debian's python3-rosbag (the ROS 1 reference
// implementation; scripts/install-deps.sh installs it with its message packages), uncompressed, bz2
// and lz4: read, decode and import it. Skipped when /usr/bin/python3 cannot import rosbag.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include <opencv2/core.hpp>

#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/bag/import.hpp"
#include "mepnav/bag/messages.hpp"
#include "mepnav/log/run_log.hpp"
#include "test_support.hpp"

namespace mepnav::bag {
namespace {

// 4 s of a robot on a circle of radius 2 m at 0.5 m/s: odometry 50 Hz, TwistStamped commands 20 Hz,
// 8 x 6 rgb8 images 10 Hz whose pixel (r, c) is (10 r, 20 c, frame index). Stamps from t0 = 1600000000 s;
// each message is logged 3 ms after its stamp.
constexpr const char* kScript = R"PY(
import math, sys, rosbag, rospy
from nav_msgs.msg import Odometry
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import Image
path, compression = sys.argv[1], sys.argv[2]
T0 = 1600000000
def stamp(t):
    ns = T0 * 10**9 + int(round(t * 1e9))
    return rospy.Time(ns // 10**9, ns % 10**9)
def logged(t):
    return stamp(t + 0.003)
with rosbag.Bag(path, 'w', compression=compression, chunk_threshold=4096) as bag:
    for i in range(200):
        t = i * 0.02
        a = 0.25 * t
        m = Odometry()
        m.header.stamp = stamp(t); m.header.frame_id = 'odom'; m.child_frame_id = 'base_link'
        m.pose.pose.position.x = 2 * math.sin(a); m.pose.pose.position.y = 2 - 2 * math.cos(a)
        m.pose.pose.orientation.z = math.sin(a / 2); m.pose.pose.orientation.w = math.cos(a / 2)
        m.twist.twist.linear.x = 0.5; m.twist.twist.angular.z = 0.25
        bag.write('/odom', m, logged(t))
    for i in range(80):
        t = i * 0.05
        c = TwistStamped()
        c.header.stamp = stamp(t); c.twist.linear.x = 0.5; c.twist.angular.z = 0.25 + 0.001 * i
        bag.write('/cmd_vel', c, logged(t))
    for i in range(40):
        t = i * 0.1 + 0.01
        im = Image()
        im.header.stamp = stamp(t); im.height = 6; im.width = 8; im.encoding = 'rgb8'; im.step = 24
        im.data = bytes(v for r in range(6) for col in range(8) for v in (10 * r, 20 * col, i))
        bag.write('/camera/image_raw', im, logged(t))
)PY";

bool have_rosbag() { return test::run_command("/usr/bin/python3 -c 'import rosbag, nav_msgs.msg, sensor_msgs.msg'") == 0; }

class PythonRosbag : public ::testing::TestWithParam<const char*> {};

TEST_P(PythonRosbag, ReadDecodeAndImport) {
  if (!have_rosbag()) GTEST_SKIP() << "python3-rosbag is not installed (scripts/install-deps.sh installs it)";
  test::TempDir dir;
  {
    std::ofstream(dir / "write.py") << kScript;
  }
  const auto bag = dir / "run.bag";
  std::string out;
  ASSERT_EQ(test::run_command("/usr/bin/python3 " + (dir / "write.py").string() + " " + bag.string() + " " + GetParam(), &out), 0)
      << out;

  auto reader = open_bag(bag);
  EXPECT_EQ(reader->format(), BagFormat::kRos1);
  ASSERT_EQ(reader->topics().size(), 3u);
  std::size_t odom = 0, cmd = 0, img = 0;
  Message m;
  std::int64_t last = 0;
  while (reader->next(m)) {
    EXPECT_GE(m.log_time_ns, last);
    last = m.log_time_ns;
    const Topic& t = reader->topics()[m.topic];
    EXPECT_EQ(t.encoding, Encoding::kRos1);
    if (t.name == "/odom") {
      EXPECT_EQ(t.type, "nav_msgs/Odometry");
      const Odometry o = decode_odometry(m.data, Encoding::kRos1);
      const double time = odom * 0.02, a = 0.25 * time;
      EXPECT_EQ(o.header.stamp_ns, std::int64_t{1600000000} * 1000000000 + std::llround(time * 1e9));
      EXPECT_EQ(m.log_time_ns - o.header.stamp_ns, 3000000);
      EXPECT_EQ(o.header.frame_id, "odom");
      EXPECT_EQ(o.child_frame_id, "base_link");
      EXPECT_NEAR(o.pose.position.x, 2 * std::sin(a), 1e-12);
      EXPECT_NEAR(o.pose.position.y, 2 - 2 * std::cos(a), 1e-12);
      EXPECT_NEAR(planar_yaw(o.pose.orientation), a, 1e-12);
      EXPECT_EQ(o.twist.linear.x, 0.5);
      EXPECT_EQ(o.twist.angular.z, 0.25);
      EXPECT_EQ(m.index, odom);
      ++odom;
    } else if (t.name == "/cmd_vel") {
      const TwistStamped c = decode_twist_stamped(m.data, Encoding::kRos1);
      EXPECT_EQ(c.twist.linear.x, 0.5);
      EXPECT_DOUBLE_EQ(c.twist.angular.z, 0.25 + 0.001 * cmd);
      ++cmd;
    } else {
      ASSERT_EQ(t.name, "/camera/image_raw");
      const Image im = decode_image(m.data, Encoding::kRos1);
      ASSERT_EQ(im.encoding, "rgb8");
      const cv::Mat px = image_to_mat(im);  // BGR
      ASSERT_EQ(px.rows, 6);
      ASSERT_EQ(px.cols, 8);
      const cv::Vec3b p = px.at<cv::Vec3b>(5, 7);
      EXPECT_EQ(p[2], 50);   // R = 10 r
      EXPECT_EQ(p[1], 140);  // G = 20 c
      EXPECT_EQ(p[0], img);  // B = frame index
      ++img;
    }
  }
  EXPECT_EQ(odom, 200u);
  EXPECT_EQ(cmd, 80u);
  EXPECT_EQ(img, 40u);

  const auto report = import_bag(bag, ImportOptions{}, dir / "run");
  EXPECT_EQ(report.odometry.time_source, "header");
  const RunLog log = read_run_log(dir / "run");
  ASSERT_EQ(log.odometry.size(), 200u);
  ASSERT_EQ(log.commands.size(), 80u);
  ASSERT_EQ(log.images.size(), 40u);
  EXPECT_NEAR(log.odometry.t[10], 0.2, 1e-9);  // origin: the first log time's whole second
  EXPECT_NEAR(log.images.t[3], 0.31, 1e-9);
  EXPECT_NEAR(log.odometry.yaw[100], 0.25 * 2.0, 1e-12);
}

INSTANTIATE_TEST_SUITE_P(Compression, PythonRosbag, ::testing::Values("none", "bz2", "lz4"));

}  // namespace
}  // namespace mepnav::bag
