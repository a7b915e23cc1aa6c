// Bags written by another implementation (the rosbags Python library; ../shared/data/rosbag2-fixtures,
// 94 topics x 2 messages, sqlite3 schema 4 and MCAP with one uncompressed chunk): read both, decode
// the message types the importer uses and check their field values; the fixtures' flaws (header
// stamps seconds away from log times, images shorter than height x step, a 10-byte "JPEG") must each
// give a clear error.
#include <gtest/gtest.h>

#include <map>

#include <opencv2/core.hpp>

#include "mepnav/bag/bag_reader.hpp"
#include "mepnav/bag/import.hpp"
#include "mepnav/bag/messages.hpp"
#include "mepnav/error.hpp"
#include "test_support.hpp"

namespace mepnav::bag {
namespace {

std::filesystem::path fixture(const std::string& name) {
  return test::shared_data_dir() / "rosbag2-fixtures" / name;
}

#define SKIP_WITHOUT_FIXTURES()                                                       \
  if (!std::filesystem::exists(fixture("test_bag_sqlite3/metadata.yaml")))            \
  GTEST_SKIP() << "../shared/data/rosbag2-fixtures is absent"

/// All messages by topic name, payloads copied.
std::map<std::string, std::vector<std::pair<std::int64_t, std::string>>> read_all(BagReader& r) {
  std::map<std::string, std::vector<std::pair<std::int64_t, std::string>>> out;
  Message m;
  std::int64_t last = INT64_MIN;
  while (r.next(m)) {
    EXPECT_GE(m.log_time_ns, last) << "messages not in log-time order";
    last = m.log_time_ns;
    auto& v = out[r.topics()[m.topic].name];
    EXPECT_EQ(m.index, v.size());
    v.emplace_back(m.log_time_ns, std::string(m.data));
  }
  return out;
}

class Fixtures : public ::testing::TestWithParam<const char*> {};

TEST_P(Fixtures, ReadsEveryTopicAndDecodesTheFieldValues) {
  SKIP_WITHOUT_FIXTURES();
  auto reader = open_bag(fixture(GetParam()));
  EXPECT_EQ(reader->topics().size(), 94u);
  const auto all = read_all(*reader);
  ASSERT_EQ(all.size(), 94u);
  for (const auto& [name, v] : all) EXPECT_EQ(v.size(), 2u) << name;
  Encoding enc = Encoding::kCdr;

  const auto& odom = all.at("/test/nav_msgs/odometry");
  for (const auto& [t, data] : odom) {
    const Odometry o = decode_odometry(data, enc);
    // The fixtures' clock flaw: header stamps more than a second before the log time.
    EXPECT_GT(t - o.header.stamp_ns, 1000000000) << t << " " << o.header.stamp_ns;
    EXPECT_GT(o.header.stamp_ns, std::int64_t{1749315324} * 1000000000);
    EXPECT_EQ(o.header.frame_id, "test_frame");
    EXPECT_EQ(o.child_frame_id, "base_link");
    EXPECT_EQ(o.pose.position.x, 1.0);
    EXPECT_EQ(o.pose.position.y, 2.0);
    EXPECT_EQ(o.pose.position.z, 0.0);
    EXPECT_EQ(o.pose.orientation.w, 1.0);
    EXPECT_EQ(planar_yaw(o.pose.orientation), 0.0);
    for (double c : o.pose_covariance) EXPECT_EQ(c, 0.1);
    EXPECT_EQ(o.twist.linear.x, 1.0);
    EXPECT_EQ(o.twist.angular.z, 0.1);
  }
  for (const auto& [t, data] : all.at("/test/geometry_msgs/twist")) {
    const Twist w = decode_twist(data, enc);
    EXPECT_EQ(w.linear.x, 1.0);
    EXPECT_EQ(w.linear.y, 0.0);
    EXPECT_EQ(w.angular.z, 0.5);
  }
  for (const auto& [t, data] : all.at("/test/geometry_msgs/twist_stamped")) {
    const TwistStamped w = decode_twist_stamped(data, enc);
    EXPECT_EQ(w.header.frame_id, "test_frame");
    EXPECT_EQ(w.twist.linear.x, 1.0);
    EXPECT_EQ(w.twist.angular.z, 0.5);
  }
  for (const auto& [t, data] : all.at("/test/geometry_msgs/twist_with_covariance_stamped")) {
    const TwistWithCovarianceStamped w = decode_twist_with_covariance_stamped(data, enc);
    EXPECT_EQ(w.twist.linear.x, 1.0);
    EXPECT_EQ(w.twist.angular.z, 0.5);
    for (double c : w.covariance) EXPECT_EQ(c, 0.01);
  }
  for (const auto& [t, data] : all.at("/test/geometry_msgs/pose_stamped")) {
    const PoseStamped p = decode_pose_stamped(data, enc);
    EXPECT_EQ(p.header.frame_id, "test_frame");
    EXPECT_EQ(p.pose.position.x, 1.0);
    EXPECT_EQ(p.pose.position.y, 2.0);
    EXPECT_EQ(p.pose.position.z, 3.0);
    EXPECT_EQ(p.pose.orientation.w, 1.0);
  }
  for (const auto& [t, data] : all.at("/test/sensor_msgs/image")) {
    const Image im = decode_image(data, enc);
    EXPECT_EQ(im.height, 480u);
    EXPECT_EQ(im.width, 640u);
    EXPECT_EQ(im.encoding, "rgb8");
    EXPECT_EQ(im.step, 1920u);
    EXPECT_EQ(im.data.size(), 30u);  // the fixture's flaw: far shorter than 480 x 1920
    EXPECT_EQ(static_cast<unsigned char>(im.data[0]), 0xFF);
    try {
      image_to_mat(im);
      ADD_FAILURE() << "a short image was accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.message(), "sensor_msgs/Image data is 30 bytes, shorter than height x step = 480 x 1920 = 921600");
    }
  }
  for (const auto& [t, data] : all.at("/test/sensor_msgs/compressed_image")) {
    const CompressedImage im = decode_compressed_image(data, enc);
    EXPECT_EQ(im.format, "jpeg");
    EXPECT_EQ(im.data.size(), 10u);
    EXPECT_THROW(compressed_image_to_mat(im), Error);
  }
}

TEST(FixturePair, SqliteAndMcapHoldTheSamePayloads) {
  SKIP_WITHOUT_FIXTURES();
  auto a = open_bag(fixture("test_bag_sqlite3"));
  auto b = open_bag(fixture("test_bag_mcap"));
  const auto x = read_all(*a), y = read_all(*b);
  // Same message contents apart from the header stamps (written at different times): compare the
  // payloads of the headerless types exactly.
  ASSERT_EQ(x.at("/test/geometry_msgs/twist").size(), y.at("/test/geometry_msgs/twist").size());
  for (const char* topic : {"/test/geometry_msgs/twist", "/test/geometry_msgs/pose", "/test/std_msgs/string"}) {
    ASSERT_EQ(x.at(topic).size(), 2u);
    for (std::size_t i = 0; i < 2; ++i) EXPECT_EQ(x.at(topic)[i].second, y.at(topic)[i].second) << topic;
  }
}

INSTANTIATE_TEST_SUITE_P(Rosbag2, Fixtures, ::testing::Values("test_bag_sqlite3", "test_bag_mcap"));

ImportOptions fixture_options() {
  ImportOptions o;
  o.odometry_topic = "/test/nav_msgs/odometry";
  o.command_topic = "/test/geometry_msgs/twist_stamped";
  o.image_topic = "/test/sensor_msgs/image";
  return o;
}

std::string import_error(const std::string& bag, const ImportOptions& o) {
  test::TempDir dir;
  try {
    import_bag(fixture(bag), o, dir / "run");
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(FixtureImport, HeaderStampsSecondsFromTheLogTimeAreAnError) {
  SKIP_WITHOUT_FIXTURES();
  const std::string e = import_error("test_bag_sqlite3", fixture_options());
  EXPECT_NE(e.find("test_bag_sqlite3.db3: topic '/test/geometry_msgs/twist_stamped' message 0: header stamp 1749315324."),
            std::string::npos) << e;
  EXPECT_NE(e.find("s is 2.173 s from the log time 1749315326.875930112 s, more than import.max_clock_offset (1 s)"),
            std::string::npos) << e;
  EXPECT_NE(e.find("set import.command_time: log"), std::string::npos) << e;
}

TEST(FixtureImport, ShortImageDataIsAnErrorNamingTopicAndMessage) {
  SKIP_WITHOUT_FIXTURES();
  ImportOptions o = fixture_options();
  o.odometry_time = o.command_time = o.image_time = TimeSource::kLog;
  const std::string e = import_error("test_bag_mcap", o);
  EXPECT_NE(e.find("test_bag_mcap.mcap: topic '/test/sensor_msgs/image' message 0 (sensor_msgs/msg/Image): "
                   "sensor_msgs/Image data is 30 bytes, shorter than height x step = 480 x 1920 = 921600"),
            std::string::npos) << e;
}

TEST(FixtureImport, UndecodableJpegIsAnErrorOrCountedWhenSkipping) {
  SKIP_WITHOUT_FIXTURES();
  ImportOptions o = fixture_options();
  o.odometry_time = o.command_time = o.image_time = TimeSource::kLog;
  o.image_topic = "/test/sensor_msgs/compressed_image";
  const std::string e = import_error("test_bag_sqlite3", o);
  EXPECT_NE(e.find("test_bag_sqlite3.db3: topic '/test/sensor_msgs/compressed_image' message 0 "
                   "(sensor_msgs/msg/CompressedImage): sensor_msgs/CompressedImage (format 'jpeg', 10 bytes) "
                   "cannot be decoded"), std::string::npos) << e;
  // Skipping: both frames are counted, and with no image left the import says so.
  o.skip_bad_images = true;
  const std::string e2 = import_error("test_bag_sqlite3", o);
  EXPECT_NE(e2.find("topic '/test/sensor_msgs/compressed_image' has no messages to import (2 in the bag, 0 outside "
                    "the time window, 2 bad images skipped)"), std::string::npos) << e2;
}

TEST(FixtureImport, MissingTopicListsTheBagsTopicsAndTheNearestName) {
  SKIP_WITHOUT_FIXTURES();
  ImportOptions o = fixture_options();
  o.odometry_topic = "/test/nav_msgs/odometri";
  const std::string e = import_error("test_bag_mcap", o);
  EXPECT_NE(e.find("test_bag_mcap.mcap: field 'import.odometry_topic': topic '/test/nav_msgs/odometri' is not in the "
                   "bag (did you mean '/test/nav_msgs/odometry'?); the bag's topics: /test/geometry_msgs/accel "
                   "(geometry_msgs/msg/Accel), "), std::string::npos) << e;
  EXPECT_NE(e.find("/test/tf2_msgs/tf_message (tf2_msgs/msg/TFMessage)"), std::string::npos);
  // The default /odom is nowhere near any name: no suggestion, still the list.
  const std::string d = import_error("test_bag_mcap", ImportOptions{});
  EXPECT_NE(d.find("topic '/odom' is not in the bag; the bag's topics: "), std::string::npos) << d;
}

TEST(FixtureImport, UnsupportedTypeNamesTheTopicAndTheExpectedTypes) {
  SKIP_WITHOUT_FIXTURES();
  ImportOptions o = fixture_options();
  o.command_topic = "/test/geometry_msgs/accel";
  EXPECT_EQ(import_error("test_bag_sqlite3", o),
            fixture("test_bag_sqlite3/test_bag_sqlite3.db3").string() +
                ": field 'import.command_topic': topic '/test/geometry_msgs/accel' has type geometry_msgs/msg/Accel, "
                "which is not supported here (expected geometry_msgs/Twist, TwistStamped or TwistWithCovarianceStamped)");
}

TEST(FixtureImport, SeveralImageTopicsMustBeChosenBetween) {
  SKIP_WITHOUT_FIXTURES();
  ImportOptions o = fixture_options();
  o.image_topic.clear();
  const std::string e = import_error("test_bag_mcap", o);
  EXPECT_NE(e.find("the bag has 2 image topics (/test/sensor_msgs/compressed_image (sensor_msgs/msg/CompressedImage), "
                   "/test/sensor_msgs/image (sensor_msgs/msg/Image)); choose one with import.image_topic"),
            std::string::npos) << e;
}

TEST(FixtureImport, ListPrintsTopicsCountsAndSpan) {
  SKIP_WITHOUT_FIXTURES();
  std::string out;
  ASSERT_EQ(test::run_command((test::tools_dir() / "mepnav-import").string() + " --list --bag " +
                                  fixture("test_bag_mcap").string(), &out), 0) << out;
  EXPECT_NE(out.find("Duration:   18.700 s"), std::string::npos) << out;
  EXPECT_NE(out.find("Messages:   188"), std::string::npos) << out;
  EXPECT_NE(out.find("/test/nav_msgs/odometry"), std::string::npos) << out;
  EXPECT_NE(out.find("nav_msgs/msg/Odometry"), std::string::npos) << out;
}

}  // namespace
}  // namespace mepnav::bag
